//! The tables a reader acts on: `metrics.parquet`, `consistency.parquet`,
//! `summary.csv`, `paired.csv` and `summary.md` (verdict first).

use crate::collect::{Collector, MetricsRow};
use crate::{Context, TableError, finite};
use estlab_metrics::run::{RunMetrics, Windows};
use estlab_metrics::stats::{MeanCi, mean_ci};
use estlab_sim::{Experiment, Outcome};
use polars::prelude::*;
use std::fmt::Write as _;
use std::fs::File;
use std::path::Path;

pub use estlab_metrics::run::MetricDef;

/// Every per-run metric of the experiment's plant, in table order.
pub fn metric_defs(exp: &Experiment) -> Vec<MetricDef> {
    estlab_metrics::run::metric_defs(exp.layout())
}

/// Metrics compared pairwise against the baseline estimator: the RMSE of the
/// upright and the focus state, the focus state's RMSE in the first second after
/// the disturbance and its peak error, the recovery time and the mean NEES.
pub fn paired_metrics(exp: &Experiment) -> Vec<String> {
    let l = exp.layout();
    let (up, focus) = (l.states[l.upright].name, l.states[l.focus].name);
    vec![
        format!("rmse_{up}"),
        format!("rmse_{focus}"),
        format!("rmse_{focus}_post"),
        format!("peak_{focus}_error"),
        "recovery_time".into(),
        "mean_nees".into(),
    ]
}

fn value(m: &RunMetrics, defs: &[MetricDef], name: &str) -> f64 {
    defs.iter()
        .position(|d| d.name == name)
        .map_or(f64::NAN, |i| m.values[i])
}

/// The across-run summary of one (scenario, estimator).
#[derive(Debug, Clone, PartialEq)]
pub struct SummaryRow {
    /// Scenario name.
    pub scenario: String,
    /// Estimator label.
    pub estimator: String,
    /// Runs.
    pub runs: usize,
    /// Completed runs (the metrics are over these).
    pub completed: usize,
    /// Diverged runs.
    pub diverged: usize,
    /// The metric names, in [`metric_defs`] order.
    pub names: std::sync::Arc<Vec<String>>,
    /// Mean and CI of every metric in [`metric_defs`] order.
    pub metrics: Vec<MeanCi>,
    /// Time-averaged ANEES.
    pub anees: f64,
    /// ANEES band.
    pub anees_band: (f64, f64),
    /// Share of steps with ANEES in band: all, pre, post, rest.
    pub anees_in_band: [f64; 4],
    /// Time-averaged ANEES in the windows all, pre, post, rest.
    pub anees_windows: [f64; 4],
    /// Average ANIS.
    pub anis: f64,
    /// ANIS band.
    pub anis_band: (f64, f64),
    /// Share of update steps with ANIS in band: all, pre, post, rest.
    pub anis_in_band: [f64; 4],
}

impl SummaryRow {
    /// Mean of metric `name`.
    pub fn mean(&self, name: &str) -> f64 {
        self.names
            .iter()
            .position(|m| m == name)
            .map_or(f64::NAN, |i| self.metrics[i].mean)
    }
    fn ci(&self, name: &str) -> MeanCi {
        self.names.iter().position(|m| m == name).map_or(
            MeanCi {
                n: 0,
                mean: f64::NAN,
                half_width: f64::NAN,
            },
            |i| self.metrics[i],
        )
    }
}

/// A paired difference `estimator − baseline` over the seeds where both completed.
#[derive(Debug, Clone, PartialEq)]
pub struct PairedRow {
    /// Scenario name.
    pub scenario: String,
    /// Estimator label.
    pub estimator: String,
    /// Baseline label.
    pub baseline: String,
    /// Metric name.
    pub metric: String,
    /// Mean of the baseline over the paired seeds.
    pub baseline_mean: f64,
    /// Mean difference and its CI.
    pub diff: MeanCi,
}

impl PairedRow {
    /// Relative difference `Δ / baseline`.
    pub fn relative(&self) -> f64 {
        self.diff.mean / self.baseline_mean
    }
    /// Whether the 95 % CI excludes zero.
    pub fn significant(&self) -> bool {
        self.diff.lo() > 0.0 || self.diff.hi() < 0.0
    }
}

/// All tables of an experiment.
#[derive(Debug, Clone)]
pub struct Tables {
    /// Summary rows, scenario-major.
    pub summary: Vec<SummaryRow>,
    /// Paired comparisons.
    pub paired: Vec<PairedRow>,
    /// The baseline estimator of the paired comparisons.
    pub baseline: usize,
}

/// The baseline named in the experiment (default: its first estimator).
pub fn baseline(exp: &Experiment) -> usize {
    exp.baseline
}

fn windows(exp: &Experiment, s: usize) -> Windows {
    Windows::new(
        exp.steps as usize,
        exp.dt,
        exp.scenarios[s].disturbance_step().map(|d| d as usize),
    )
}

/// Builds the summary and paired tables.
pub fn tables(exp: &Experiment, c: &Collector) -> Tables {
    let ne = exp.estimators.len();
    let steps = exp.steps as usize;
    let defs = metric_defs(exp);
    let names = std::sync::Arc::new(defs.iter().map(|d| d.name.clone()).collect::<Vec<_>>());
    let mut summary = Vec::new();
    for (s, sc) in exp.scenarios.iter().enumerate() {
        let w = windows(exp, s);
        let ranges = [
            Some(0..steps),
            w.pre.clone(),
            w.post.clone(),
            w.rest.clone(),
        ];
        for (e, es) in exp.estimators.iter().enumerate() {
            let rows: Vec<&MetricsRow> = c
                .rows
                .iter()
                .filter(|r| r.scenario == s && r.estimator == e)
                .collect();
            let completed: Vec<&MetricsRow> = rows
                .iter()
                .copied()
                .filter(|r| r.outcome == Outcome::Completed)
                .collect();
            let metrics = (0..defs.len())
                .map(|i| {
                    mean_ci(
                        &completed
                            .iter()
                            .map(|r| r.metrics.values[i])
                            .collect::<Vec<_>>(),
                    )
                })
                .collect();
            let cons = c.consistency(s, e);
            let band = |b: Option<estlab_metrics::chi2::Band>| {
                b.map_or((f64::NAN, f64::NAN), |b| (b.lo, b.hi))
            };
            let share = |f: &dyn Fn(std::ops::Range<usize>) -> f64| {
                ranges
                    .clone()
                    .map(|r| r.map_or(f64::NAN, |r| if r.is_empty() { f64::NAN } else { f(r) }))
            };
            summary.push(SummaryRow {
                scenario: sc.name.clone(),
                estimator: es.label.clone(),
                runs: rows.len(),
                completed: completed.len(),
                diverged: rows.len() - completed.len(),
                names: names.clone(),
                metrics,
                anees: cons.mean_anees(0..steps),
                anees_band: band(cons.nees_band),
                anees_in_band: share(&|r| cons.anees_in_band(r)),
                anees_windows: share(&|r| cons.mean_anees(r)),
                anis: cons.mean_anis(0..steps),
                anis_band: band(cons.nis_band),
                anis_in_band: share(&|r| cons.anis_in_band(r)),
            });
        }
    }
    let base = baseline(exp);
    let mut paired = Vec::new();
    for s in 0..exp.scenarios.len() {
        for e in (0..ne).filter(|&e| e != base) {
            for name in paired_metrics(exp) {
                let (diff, baseline_mean) = paired_diff(exp, c, s, e, base, &name);
                paired.push(PairedRow {
                    scenario: exp.scenarios[s].name.clone(),
                    estimator: exp.estimators[e].label.clone(),
                    baseline: exp.estimators[base].label.clone(),
                    metric: name,
                    baseline_mean,
                    diff,
                });
            }
        }
    }
    Tables {
        summary,
        paired,
        baseline: base,
    }
}

/// The per-seed difference `a − b` of metric `name` in scenario `s`, over the
/// seeds where both runs completed with a finite value; and the mean of `b` there.
pub fn paired_diff(
    exp: &Experiment,
    c: &Collector,
    s: usize,
    a: usize,
    b: usize,
    name: &str,
) -> (MeanCi, f64) {
    let defs = metric_defs(exp);
    let pick = |e: usize| -> Vec<&MetricsRow> {
        c.rows
            .iter()
            .filter(|r| r.scenario == s && r.estimator == e)
            .collect()
    };
    // Index the second estimator's rows by run, so pairing is linear in runs.
    let rows_b: std::collections::HashMap<u64, &MetricsRow> =
        pick(b).into_iter().map(|q| (q.run, q)).collect();
    let (mut diffs, mut bases) = (Vec::new(), Vec::new());
    for r in pick(a) {
        let Some(q) = rows_b.get(&r.run) else {
            continue;
        };
        if r.outcome != Outcome::Completed || q.outcome != Outcome::Completed {
            continue;
        }
        let (x, y) = (
            value(&r.metrics, &defs, name),
            value(&q.metrics, &defs, name),
        );
        if x.is_finite() && y.is_finite() {
            diffs.push(x - y);
            bases.push(y);
        }
    }
    (mean_ci(&diffs), mean_ci(&bases).mean)
}

// ---------------------------------------------------------------------------
// Frames and files
// ---------------------------------------------------------------------------

/// `metrics.parquet`: one row per (scenario, estimator, run).
pub fn metrics_frame(exp: &Experiment, c: &Collector) -> Result<DataFrame, TableError> {
    let n = c.rows.len();
    let mut cols = vec![
        Column::new("experiment".into(), vec![exp.name.as_str(); n]),
        Column::new(
            "scenario".into(),
            c.rows
                .iter()
                .map(|r| exp.scenarios[r.scenario].name.as_str())
                .collect::<Vec<_>>(),
        ),
        Column::new(
            "estimator".into(),
            c.rows
                .iter()
                .map(|r| exp.estimators[r.estimator].label.as_str())
                .collect::<Vec<_>>(),
        ),
        Column::new(
            "seed".into(),
            c.rows.iter().map(|r| r.seed).collect::<Vec<_>>(),
        ),
        Column::new(
            "run".into(),
            c.rows.iter().map(|r| r.run).collect::<Vec<_>>(),
        ),
        Column::new(
            "status".into(),
            c.rows
                .iter()
                .map(|r| r.outcome.status())
                .collect::<Vec<_>>(),
        ),
        Column::new(
            "diverged_t".into(),
            c.rows
                .iter()
                .map(|r| match r.outcome {
                    Outcome::Diverged { t, .. } => Some(t),
                    _ => None,
                })
                .collect::<Vec<_>>(),
        ),
        Column::new(
            "reason".into(),
            c.rows
                .iter()
                .map(|r| match &r.outcome {
                    Outcome::Diverged { reason, .. } => Some(reason.as_str()),
                    _ => None,
                })
                .collect::<Vec<_>>(),
        ),
    ];
    for (i, m) in metric_defs(exp).iter().enumerate() {
        if m.name == "stayed_up" {
            cols.push(Column::new(
                m.name.as_str().into(),
                c.rows
                    .iter()
                    .map(|r| r.metrics.stayed_up)
                    .collect::<Vec<_>>(),
            ));
        } else {
            cols.push(Column::new(
                m.name.as_str().into(),
                c.rows
                    .iter()
                    .map(|r| finite(r.metrics.values[i]))
                    .collect::<Vec<_>>(),
            ));
        }
    }
    DataFrame::new(n, cols).ctx(|| "building the metrics frame".into())
}

/// `consistency.parquet`: per (scenario, estimator, step) ANEES, ANIS, bands, and
/// the RMS errors across runs.
pub fn consistency_frame(exp: &Experiment, c: &Collector) -> Result<DataFrame, TableError> {
    let steps = exp.steps as usize;
    let (mut sc, mut es, mut step, mut t) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut anees, mut anis, mut runs) = (Vec::new(), Vec::new(), Vec::new());
    let (mut nlo, mut nhi, mut ilo, mut ihi) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let layout = exp.layout();
    let mut rmse: Vec<Vec<Option<f64>>> = vec![Vec::new(); layout.n()];
    for (s, scn) in exp.scenarios.iter().enumerate() {
        for (e, est) in exp.estimators.iter().enumerate() {
            let cons = c.consistency(s, e);
            let per_state = c.rmse_per_step(s, e);
            for k in 0..steps {
                sc.push(scn.name.as_str());
                es.push(est.label.as_str());
                step.push(k as u64);
                t.push(exp.time(k as u64));
                anees.push(finite(cons.anees[k]));
                anis.push(cons.anis[k]);
                runs.push(cons.runs as u64);
                nlo.push(cons.nees_band.map(|b| b.lo));
                nhi.push(cons.nees_band.map(|b| b.hi));
                ilo.push(cons.nis_bands[k].map(|b| b.lo));
                ihi.push(cons.nis_bands[k].map(|b| b.hi));
                for (dst, src) in rmse.iter_mut().zip(&per_state) {
                    dst.push(finite(src[k]));
                }
            }
        }
    }
    let n = sc.len();
    let mut cols = vec![
        Column::new("scenario".into(), sc),
        Column::new("estimator".into(), es),
        Column::new("step".into(), step),
        Column::new("t".into(), t),
        Column::new("runs".into(), runs),
        Column::new("anees".into(), anees),
        Column::new("anees_band_lo".into(), nlo),
        Column::new("anees_band_hi".into(), nhi),
        Column::new("anis".into(), anis),
        Column::new("anis_band_lo".into(), ilo),
        Column::new("anis_band_hi".into(), ihi),
    ];
    for (st, col) in layout.states.iter().zip(rmse) {
        cols.push(Column::new(format!("rmse_{}", st.name).into(), col));
    }
    DataFrame::new(n, cols).ctx(|| "building the consistency frame".into())
}

/// `summary.csv`: the required columns first, then every metric's mean and CI.
pub fn summary_frame(exp: &Experiment, t: &Tables) -> Result<DataFrame, TableError> {
    let layout = exp.layout();
    let defs = metric_defs(exp);
    let whole: Vec<String> = layout
        .states
        .iter()
        .map(|s| format!("rmse_{}", s.name))
        .collect();
    let r = &t.summary;
    let n = r.len();
    let f = |g: &dyn Fn(&SummaryRow) -> f64| r.iter().map(|x| finite(g(x))).collect::<Vec<_>>();
    let mut cols = vec![
        Column::new(
            "scenario".into(),
            r.iter().map(|x| x.scenario.as_str()).collect::<Vec<_>>(),
        ),
        Column::new(
            "estimator".into(),
            r.iter().map(|x| x.estimator.as_str()).collect::<Vec<_>>(),
        ),
        Column::new(
            "runs".into(),
            r.iter().map(|x| x.runs as u64).collect::<Vec<_>>(),
        ),
    ];
    for name in &whole {
        cols.push(Column::new(name.as_str().into(), f(&|x| x.mean(name))));
    }
    cols.extend([
        Column::new("anees".into(), f(&|x| x.anees)),
        Column::new("anees_band_lo".into(), f(&|x| x.anees_band.0)),
        Column::new("anees_band_hi".into(), f(&|x| x.anees_band.1)),
        Column::new("anees_in_band_share".into(), f(&|x| x.anees_in_band[0])),
        Column::new("anis".into(), f(&|x| x.anis)),
        Column::new("anis_band_lo".into(), f(&|x| x.anis_band.0)),
        Column::new("anis_band_hi".into(), f(&|x| x.anis_band.1)),
        Column::new("anis_in_band_share".into(), f(&|x| x.anis_in_band[0])),
        Column::new(
            "diverged".into(),
            r.iter().map(|x| x.diverged as u64).collect::<Vec<_>>(),
        ),
        Column::new(
            "completed".into(),
            r.iter().map(|x| x.completed as u64).collect::<Vec<_>>(),
        ),
    ]);
    for (i, w) in ["pre", "post", "rest"].iter().enumerate() {
        cols.push(Column::new(
            format!("anees_in_band_{w}").into(),
            f(&|x| x.anees_in_band[i + 1]),
        ));
        cols.push(Column::new(
            format!("anis_in_band_{w}").into(),
            f(&|x| x.anis_in_band[i + 1]),
        ));
    }
    for (i, m) in defs.iter().enumerate() {
        if !whole.contains(&m.name) {
            cols.push(Column::new(
                m.name.as_str().into(),
                f(&|x| x.metrics[i].mean),
            ));
        }
        cols.push(Column::new(
            format!("{}_ci95", m.name).into(),
            f(&|x| x.metrics[i].half_width),
        ));
    }
    DataFrame::new(n, cols).ctx(|| "building the summary frame".into())
}

/// `paired.csv`.
pub fn paired_frame(t: &Tables) -> Result<DataFrame, TableError> {
    let p = &t.paired;
    let f = |g: &dyn Fn(&PairedRow) -> f64| p.iter().map(|x| finite(g(x))).collect::<Vec<_>>();
    DataFrame::new(
        p.len(),
        vec![
            Column::new(
                "scenario".into(),
                p.iter().map(|x| x.scenario.as_str()).collect::<Vec<_>>(),
            ),
            Column::new(
                "estimator".into(),
                p.iter().map(|x| x.estimator.as_str()).collect::<Vec<_>>(),
            ),
            Column::new(
                "baseline".into(),
                p.iter().map(|x| x.baseline.as_str()).collect::<Vec<_>>(),
            ),
            Column::new(
                "metric".into(),
                p.iter().map(|x| x.metric.as_str()).collect::<Vec<_>>(),
            ),
            Column::new(
                "pairs".into(),
                p.iter().map(|x| x.diff.n as u64).collect::<Vec<_>>(),
            ),
            Column::new("baseline_mean".into(), f(&|x| x.baseline_mean)),
            Column::new("diff_mean".into(), f(&|x| x.diff.mean)),
            Column::new("diff_ci_lo".into(), f(&|x| x.diff.lo())),
            Column::new("diff_ci_hi".into(), f(&|x| x.diff.hi())),
            Column::new("relative".into(), f(&|x| x.relative())),
            Column::new(
                "significant".into(),
                p.iter().map(|x| x.significant()).collect::<Vec<_>>(),
            ),
        ],
    )
    .ctx(|| "building the paired frame".into())
}

/// Writes a frame as Parquet.
pub fn write_parquet(df: &mut DataFrame, path: &Path) -> Result<(), TableError> {
    let file = File::create(path).ctx(|| format!("creating {}", path.display()))?;
    ParquetWriter::new(file)
        .with_compression(ParquetCompression::Zstd(None))
        .finish(df)
        .ctx(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// Writes a frame as CSV with a header.
pub fn write_csv(df: &mut DataFrame, path: &Path) -> Result<(), TableError> {
    let mut file = File::create(path).ctx(|| format!("creating {}", path.display()))?;
    CsvWriter::new(&mut file)
        .include_header(true)
        .finish(df)
        .ctx(|| format!("writing {}", path.display()))?;
    Ok(())
}

// ---------------------------------------------------------------------------
// Markdown
// ---------------------------------------------------------------------------

/// A signed number for prose.
struct Num(f64);

impl std::fmt::Display for Num {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let s = num(self.0);
        if f.sign_plus() && self.0 >= 0.0 {
            write!(f, "+{s}")
        } else {
            f.write_str(&s)
        }
    }
}

/// A number for a table: 3–4 significant digits, `—` when undefined.
pub fn num(v: f64) -> String {
    if !v.is_finite() {
        return "—".into();
    }
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if a >= 100.0 {
        format!("{v:.1}")
    } else if a >= 10.0 {
        format!("{v:.2}")
    } else if a >= 0.1 {
        format!("{v:.3}")
    } else if a >= 0.001 {
        format!("{v:.4}")
    } else {
        format!("{v:.2e}")
    }
}

fn pct(v: f64) -> String {
    if v.is_finite() {
        format!("{:.0} %", 100.0 * v)
    } else {
        "—".into()
    }
}

fn ci(m: &MeanCi) -> String {
    if m.half_width.is_finite() {
        format!("{} ± {}", num(m.mean), num(m.half_width))
    } else {
        num(m.mean)
    }
}

/// A per-window value (`[all, pre, post, rest]`) outside the disturbance: the
/// pre and rest windows weighted by their lengths, or the whole run when the
/// scenario has no disturbance.
fn quiet(exp: &Experiment, s: usize, per_window: &[f64; 4]) -> f64 {
    let w = windows(exp, s);
    match (w.pre, w.rest) {
        (Some(pre), Some(rest)) => {
            let (a, b) = (pre.len() as f64, rest.len() as f64);
            let (x, y) = (per_window[1], per_window[3]);
            match (x.is_finite(), y.is_finite()) {
                (true, true) => (x * a + y * b) / (a + b),
                (true, false) => x,
                (false, true) => y,
                _ => f64::NAN,
            }
        }
        _ => per_window[0],
    }
}

/// Share of steps with ANEES in band outside the disturbance.
fn quiet_share(exp: &Experiment, s: usize, r: &SummaryRow) -> f64 {
    quiet(exp, s, &r.anees_in_band)
}

/// Time-averaged ANEES outside the disturbance.
fn quiet_anees(exp: &Experiment, s: usize, r: &SummaryRow) -> f64 {
    quiet(exp, s, &r.anees_windows)
}

/// The share of quiet steps in band above which a filter is called consistent.
pub const CONSISTENT_SHARE: f64 = 0.9;

/// The generated verdict: best estimator per metric, consistency, the cost of
/// naive differencing, divergences. Plain statements of the numbers.
pub fn verdict(exp: &Experiment, c: &Collector, t: &Tables) -> String {
    let mut out = String::new();
    for (s, sc) in exp.scenarios.iter().enumerate() {
        let rows: Vec<&SummaryRow> = t.summary.iter().filter(|r| r.scenario == sc.name).collect();
        let _ = write!(out, "**{}**", sc.name);
        if !sc.description.is_empty() {
            let _ = write!(out, " ({})", sc.description.trim_end_matches('.'));
        }
        out.push_str(". ");
        let layout = exp.layout();
        let defs = metric_defs(exp);
        let (fs, us) = (&layout.states[layout.focus], &layout.states[layout.upright]);
        let focus_metric = format!("rmse_{}", fs.name);
        for (metric, what) in [
            (focus_metric.clone(), format!("{} error", fs.quantity)),
            (
                format!("rmse_{}", us.name),
                format!("{} error", us.quantity),
            ),
        ] {
            let metric = metric.as_str();
            let mut ranked: Vec<&&SummaryRow> =
                rows.iter().filter(|r| r.mean(metric).is_finite()).collect();
            ranked.sort_by(|a, b| a.mean(metric).total_cmp(&b.mean(metric)));
            let Some(best) = ranked.first() else { continue };
            let unit = defs
                .iter()
                .find(|d| d.name == metric)
                .map_or("", |d| d.unit.as_str());
            let _ = write!(
                out,
                "Lowest {what}: `{}` (RMSE {} {unit})",
                best.estimator,
                num(best.mean(metric))
            );
            let idx = |label: &str| {
                exp.estimators
                    .iter()
                    .position(|e| e.label == label)
                    .unwrap_or(0)
            };
            let mut others = Vec::new();
            for other in ranked.iter().skip(1) {
                let (d, base) = paired_diff(
                    exp,
                    c,
                    s,
                    idx(&other.estimator),
                    idx(&best.estimator),
                    metric,
                );
                let verdict = if d.mean.abs() <= 1e-9 * base.abs() {
                    "identical up to round-off".to_string()
                } else if !d.half_width.is_finite() {
                    String::new()
                } else if d.lo() > 0.0 {
                    format!("[{}, {}], beyond noise", num(d.lo()), num(d.hi()))
                } else {
                    format!("[{}, {}], within noise", num(d.lo()), num(d.hi()))
                };
                let rel = if base == 0.0 || d.mean.abs() <= 1e-9 * base.abs() {
                    String::new()
                } else {
                    let r = 100.0 * d.mean / base;
                    if r.abs() >= 1.0 {
                        format!(" ({r:+.1} %)")
                    } else {
                        format!(" ({r:+.3} %)")
                    }
                };
                others.push(format!(
                    "`{}` {:+}{rel} {verdict}",
                    other.estimator,
                    Num(d.mean)
                ));
            }
            if !others.is_empty() {
                let _ = write!(out, "; paired differences: {}", others.join("; "));
            }
            let missing: Vec<String> = rows
                .iter()
                .filter(|r| !r.mean(metric).is_finite())
                .map(|r| format!("`{}`", r.estimator))
                .collect();
            if !missing.is_empty() {
                let _ = write!(out, " ({} completed no run)", missing.join(", "));
            }
            out.push_str(". ");
        }
        // Consistency.
        // Consistency, judged outside the disturbance window, against each
        // estimator's own band (its number of completed runs sets the band).
        let same_n = rows.windows(2).all(|w| w[0].completed == w[1].completed);
        let (mut ok, mut low, mut high, mut mixed, mut none) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for r in &rows {
            if r.completed == 0 {
                none.push(format!("`{}`", r.estimator));
                continue;
            }
            let share = quiet_share(exp, s, r);
            let quiet = quiet_anees(exp, s, r);
            let band = if same_n {
                String::new()
            } else {
                format!(
                    ", band [{}, {}] for its {} completed runs",
                    num(r.anees_band.0),
                    num(r.anees_band.1),
                    r.completed
                )
            };
            let label = format!(
                "`{}` (ANEES {}, {} of steps in band{band})",
                r.estimator,
                num(quiet),
                pct(share)
            );
            if share >= CONSISTENT_SHARE {
                ok.push(label);
            } else if quiet < r.anees_band.0 {
                low.push(label);
            } else if quiet > r.anees_band.1 {
                high.push(label);
            } else {
                mixed.push(label);
            }
        }
        let window = if sc.disturbance_step().is_some() {
            "outside the first second after the disturbance"
        } else {
            "over the run"
        };
        let band = match rows.iter().find(|r| r.completed > 0) {
            Some(r) if same_n => format!(" [{}, {}]", num(r.anees_band.0), num(r.anees_band.1)),
            _ => String::new(),
        };
        let _ = write!(
            out,
            "Consistency (ANEES in its 95 % band{band} on ≥ {:.0} % of steps {window}): ",
            100.0 * CONSISTENT_SHARE
        );
        let mut parts = Vec::new();
        for (name, v) in [
            ("consistent", &ok),
            ("conservative (ANEES below the band)", &low),
            ("overconfident or biased (above it)", &high),
            ("in the band on average but not step by step", &mixed),
            ("no completed run to judge", &none),
        ] {
            if !v.is_empty() || name == "consistent" {
                parts.push(format!(
                    "{name}: {}",
                    if v.is_empty() {
                        "none".to_string()
                    } else {
                        v.join(", ")
                    }
                ));
            }
        }
        let _ = write!(out, "{}. ", parts.join("; "));
        // Naive differencing.
        let fm = focus_metric.as_str();
        let reference = exp.reference.map(|i| exp.estimators[i].label.as_str());
        if let Some(naive) = reference.and_then(|l| rows.iter().find(|r| r.estimator == l)) {
            let best = rows
                .iter()
                .filter(|r| r.estimator != naive.estimator && r.mean(fm).is_finite())
                .min_by(|a, b| a.mean(fm).total_cmp(&b.mean(fm)));
            if let Some(best) = best.filter(|_| naive.mean(fm).is_finite()) {
                let ratio = naive.mean(fm) / best.mean(fm);
                let who = if exp
                    .estimators
                    .iter()
                    .any(|e| e.label == naive.estimator && e.name == "naive-diff")
                {
                    "Naive differencing".to_string()
                } else {
                    format!("`{}`", naive.estimator)
                };
                let _ = write!(
                    out,
                    "{who} costs {}× the {} error of `{}` ({} vs {} {}). ",
                    num(ratio),
                    fs.quantity,
                    best.estimator,
                    num(naive.mean(fm)),
                    num(best.mean(fm)),
                    fs.unit
                );
            }
        }
        let diverged: Vec<String> = rows
            .iter()
            .filter(|r| r.diverged > 0)
            .map(|r| format!("`{}` {} of {}", r.estimator, r.diverged, r.runs))
            .collect();
        if diverged.is_empty() {
            out.push_str("No run diverged.");
        } else {
            let _ = write!(
                out,
                "Diverged runs: {} (their metrics are left out of the means).",
                diverged.join(", ")
            );
        }
        out.push_str("\n\n");
    }
    out
}

/// The error and consistency tables in Markdown (also printed to the terminal).
pub fn markdown_tables(exp: &Experiment, t: &Tables) -> String {
    let mut out = String::new();
    for sc in &exp.scenarios {
        let rows: Vec<&SummaryRow> = t.summary.iter().filter(|r| r.scenario == sc.name).collect();
        let has_dist = sc.disturbance_step().is_some();
        let _ = writeln!(
            out,
            "### {} — error and control (mean ± 95 % CI over completed runs)\n",
            sc.name
        );
        let layout = exp.layout();
        let fs = &layout.states[layout.focus];
        out.push_str("| estimator | runs | diverged |");
        for st in &layout.states {
            let _ = write!(out, " RMSE {} ({}) |", st.symbol, st.unit);
        }
        if has_dist {
            let _ = write!(
                out,
                " RMSE {0} 1 s after ({1}) | peak {0} err ({1}) | recovery (s) |",
                fs.symbol, fs.unit
            );
        }
        for st in &layout.states {
            let _ = write!(out, " 2σ cov. {} |", st.symbol);
        }
        let input = &layout.inputs[0];
        let _ = write!(
            out,
            " RMS u ({}) | saturated |\n|---|---:|---:|",
            input.unit
        );
        for _ in &layout.states {
            out.push_str("---:|");
        }
        if has_dist {
            out.push_str("---:|---:|---:|");
        }
        for _ in &layout.states {
            out.push_str("---:|");
        }
        out.push_str("---:|---:|\n");
        for r in &rows {
            let _ = write!(out, "| `{}` | {} | {} |", r.estimator, r.runs, r.diverged);
            for st in &layout.states {
                let _ = write!(out, " {} |", ci(&r.ci(&format!("rmse_{}", st.name))));
            }
            if has_dist {
                let _ = write!(
                    out,
                    " {} | {} | {} |",
                    ci(&r.ci(&format!("rmse_{}_post", fs.name))),
                    ci(&r.ci(&format!("peak_{}_error", fs.name))),
                    ci(&r.ci("recovery_time"))
                );
            }
            for st in &layout.states {
                let _ = write!(out, " {} |", pct(r.mean(&format!("coverage_{}", st.name))));
            }
            let _ = writeln!(
                out,
                " {} | {} |",
                num(r.mean(&format!("rms_{}", input.name))),
                pct(r.mean("saturated_share"))
            );
        }
        let n = rows.first().map_or(0, |r| r.completed);
        let _ = writeln!(
            out,
            "\n### {} — consistency (Monte-Carlo over {n} completed runs)\n",
            sc.name
        );
        if has_dist {
            out.push_str("| estimator | ANEES: whole run | before | first 1 s after | rest | 95 % band | in band: before | first 1 s after | rest | ANIS | 95 % band | in band |\n|---|---:|---:|---:|---:|---|---:|---:|---:|---:|---|---:|\n");
        } else {
            out.push_str("| estimator | ANEES | 95 % band | in band | ANIS | 95 % band | in band |\n|---|---:|---|---:|---:|---|---:|\n");
        }
        for r in &rows {
            let band = |b: (f64, f64)| format!("[{}, {}]", num(b.0), num(b.1));
            if has_dist {
                let _ = writeln!(
                    out,
                    "| `{}` | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                    r.estimator,
                    num(r.anees),
                    num(r.anees_windows[1]),
                    num(r.anees_windows[2]),
                    num(r.anees_windows[3]),
                    band(r.anees_band),
                    pct(r.anees_in_band[1]),
                    pct(r.anees_in_band[2]),
                    pct(r.anees_in_band[3]),
                    num(r.anis),
                    band(r.anis_band),
                    pct(r.anis_in_band[0])
                );
            } else {
                let _ = writeln!(
                    out,
                    "| `{}` | {} | {} | {} | {} | {} | {} |",
                    r.estimator,
                    num(r.anees),
                    band(r.anees_band),
                    pct(r.anees_in_band[0]),
                    num(r.anis),
                    band(r.anis_band),
                    pct(r.anis_in_band[0])
                );
            }
        }
        out.push('\n');
    }
    out
}

fn paired_markdown(exp: &Experiment, t: &Tables) -> String {
    let defs = metric_defs(exp);
    let mut out = String::new();
    let Some(first) = t.paired.first() else {
        return out;
    };
    let _ = writeln!(
        out,
        "Per-seed differences `estimator − {}` (all estimators share their random numbers), mean with 95 % CI; “yes” where the interval excludes 0.\n",
        first.baseline
    );
    out.push_str("| scenario | estimator | metric | baseline mean | Δ mean [95 % CI] | relative | beyond noise |\n|---|---|---|---:|---|---:|---|\n");
    for p in &t.paired {
        let Some(m) = defs.iter().find(|d| d.name == p.metric) else {
            continue;
        };
        let unit = if m.unit.is_empty() {
            String::new()
        } else {
            format!(" ({})", m.unit)
        };
        let _ = writeln!(
            out,
            "| {} | `{}` | {}{} | {} | {} [{}, {}] | {} | {} |",
            p.scenario,
            p.estimator,
            m.label,
            unit,
            num(p.baseline_mean),
            num(p.diff.mean),
            num(p.diff.lo()),
            num(p.diff.hi()),
            if p.relative().is_finite() {
                format!("{:+.1} %", 100.0 * p.relative())
            } else {
                "—".into()
            },
            if p.significant() { "yes" } else { "no" }
        );
    }
    out
}

/// The whole `summary.md`.
pub fn summary_markdown(
    exp: &Experiment,
    c: &Collector,
    t: &Tables,
    command: &str,
    plots: &[String],
) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "# {} — summary\n\n{}\n", exp.name, exp.description);
    let _ = writeln!(
        out,
        "{} runs × {} scenario(s) × {} estimators, {} s at {} Hz (sensor every {} steps), seed {}.\n",
        exp.runs,
        exp.scenarios.len(),
        exp.estimators.len(),
        num(exp.steps as f64 * exp.dt),
        num(1.0 / exp.dt),
        exp.scenarios
            .first()
            .and_then(|s| s.sensors.first())
            .map_or(0, |s| s.every),
        exp.seed
    );
    out.push_str("## Verdict\n\n");
    out.push_str(&verdict(exp, c, t));
    let _ = writeln!(out, "Plant: {}.\n", exp.plant.describe());
    let units: Vec<&str> = {
        let l = exp.layout();
        let mut u: Vec<&str> = l
            .states
            .iter()
            .map(|s| s.unit)
            .chain(["s"])
            .chain(l.inputs.iter().map(|i| i.unit))
            .collect();
        u.dedup();
        u
    };
    let _ = write!(out, "## Tables\n\nUnits: {}.", units.join(", "));
    out.push_str(" Coverage: share of steps with the error inside the filter's own ±2σ (≈ 95 % for an honest filter). Windows: before the disturbance, its first second, the rest.\n\n");
    out.push_str(&markdown_tables(exp, t));
    out.push_str("### Paired comparisons\n\n");
    out.push_str(&paired_markdown(exp, t));
    if !plots.is_empty() {
        out.push_str("\n## Plots\n\n");
        for p in plots {
            let _ = writeln!(out, "![{p}]({p})\n");
        }
    }
    let _ = writeln!(
        out,
        "## Reproduce\n\n```sh\n{command}\n```\n\nPer-step data: `data/{0}/runs.parquet`; per-run metrics: `data/{0}/metrics.parquet`; ANEES/ANIS per step: `data/{0}/consistency.parquet`; all columns of this table: `reports/{0}/summary.csv`, `reports/{0}/paired.csv`.",
        exp.name
    );
    out
}
