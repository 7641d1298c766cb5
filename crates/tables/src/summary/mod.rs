//! The tables a reader acts on: `metrics.parquet`, `consistency.parquet`,
//! `summary.csv`, `paired.csv` and `summary.md` (verdict first).
//!
//! * this module — the table model: the summary and paired rows computed from
//!   the collected runs ([`tables`]);
//! * [`frames`] — the same as polars frames and files;
//! * [`verdict`] — the generated verdict;
//! * [`markdown`] — `summary.md` and the terminal tables.

mod frames;
mod markdown;
mod verdict;

pub use frames::{
    consistency_frame, metrics_frame, paired_frame, summary_frame, write_csv, write_parquet,
};
pub use markdown::{
    REPRODUCED_WITHIN, adapted_markdown, bound_markdown, markdown_tables, num, published_section,
    summary_markdown, timing_markdown,
};
pub use verdict::{CONSISTENT_SHARE, verdict};

use crate::collect::{Collector, MetricsRow};
use estlab_metrics::run::{RunMetrics, Windows};
use estlab_metrics::stats::{MeanCi, mean_ci};
use estlab_sim::{Experiment, Outcome};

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
    pub(crate) fn ci(&self, name: &str) -> MeanCi {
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

/// What an adaptive filter made of one noise entry in one scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct AdaptedRow {
    /// Scenario name.
    pub scenario: String,
    /// Estimator label.
    pub estimator: String,
    /// The entry's column name (`r_theta`, `q_omega_omega`, …).
    pub entry: String,
    /// What the filter was told: `q_scale·Q_true` or `r_scale·R`.
    pub told: f64,
    /// Mean and CI over the completed runs of each run's time average over
    /// its last third ([`crate::collect::adapted_average`]).
    pub adapted: MeanCi,
    /// The variance of the sensor's noise at the run's last step, for a
    /// diagonal `R` entry (outliers aside); `None` for the others and in a
    /// replayed log.
    pub truth: Option<f64>,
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
    /// The adaptive filters' noise estimates (empty without one).
    pub adapted: Vec<AdaptedRow>,
}

/// The adaptive filters' noise estimates, scenario-major, in
/// [`Experiment::noise_entries`] order; `adapted(pair)` gives the per-entry
/// run averages of (scenario, estimator) pair `s·estimators + e`.
pub(crate) fn adapted_rows<'a>(
    exp: &Experiment,
    adapted: impl Fn(usize) -> &'a [Vec<f64>],
) -> Vec<AdaptedRow> {
    let entries = exp.noise_entries();
    let (q, r) = exp.plant.nominal_noise();
    let (n, m) = (exp.layout().n(), exp.layout().m());
    let last = exp.steps.saturating_sub(1);
    let mut rows = Vec::new();
    for (s, sc) in exp.scenarios.iter().enumerate() {
        for (e, es) in exp.estimators.iter().enumerate() {
            if !es.adapts_noise {
                continue;
            }
            for ((name, entry), values) in entries.iter().zip(adapted(s * exp.estimators.len() + e))
            {
                let (told, truth) = match *entry {
                    estlab_sim::config::NoiseEntry::Q(a, b) => (es.q_scale * q[a * n + b], None),
                    estlab_sim::config::NoiseEntry::R(i, j) => (
                        es.r_scale * r[i * m + j],
                        // A replayed log's readings carry the rig's own noise,
                        // which nothing here knows.
                        (i == j && !exp.is_replay()).then(|| sc.sensor_at(i, last).sigma.powi(2)),
                    ),
                };
                rows.push(AdaptedRow {
                    scenario: sc.name.clone(),
                    estimator: es.label.clone(),
                    entry: name.clone(),
                    told,
                    adapted: mean_ci(values),
                    truth,
                });
            }
        }
    }
    rows
}

/// The baseline named in the experiment (default: its first estimator).
pub fn baseline(exp: &Experiment) -> usize {
    exp.baseline
}

pub(crate) fn windows(exp: &Experiment, s: usize) -> Windows {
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
        adapted: adapted_rows(exp, |pair| &c.series[pair].adapted),
    }
}

/// An estimator's RMSE of `state` in a window (`suffix`: `""` for the whole
/// run, `_pre`, `_post`, `_rest`) over the posterior Cramér–Rao bound's RMS
/// there along the same runs' truth, pooled over its completed runs where
/// both are finite and the bound positive: `√(Σ_r rmse_r² / Σ_r pcrb_r²)`,
/// the root of the mean squared error over the bound's mean, since a
/// completed run's windows all have the same steps. (A mean of per-run
/// ratios would be pulled below 1 by `E√X ≤ √EX`, most in short windows.)
/// Its 95 % interval is the jackknife's over runs: `mean` is the pooled
/// ratio, `half_width` the t-quantile times the leave-one-run-out standard
/// error (NaN below two runs). An estimator at the bound has 1.
pub fn bound_ratio(
    exp: &Experiment,
    c: &Collector,
    s: usize,
    e: usize,
    state: &str,
    suffix: &str,
) -> MeanCi {
    let defs = metric_defs(exp);
    let col = |name: String| defs.iter().position(|d| d.name == name);
    let (Some(err), Some(bound)) = (
        col(format!("rmse_{state}{suffix}")),
        col(format!("pcrb_{state}{suffix}")),
    ) else {
        return mean_ci(&[]);
    };
    let pairs: Vec<(f64, f64)> = c
        .rows
        .iter()
        .filter(|r| r.scenario == s && r.estimator == e && r.outcome == Outcome::Completed)
        .map(|r| (r.metrics.values[err], r.metrics.values[bound]))
        .filter(|(x, b)| x.is_finite() && b.is_finite() && *b > 0.0)
        .map(|(x, b)| (x * x, b * b))
        .collect();
    pooled_ratio(&pairs)
}

/// `√(Σ aᵢ / Σ bᵢ)` with its jackknife 95 % interval over the pairs (see
/// [`bound_ratio`]).
pub fn pooled_ratio(pairs: &[(f64, f64)]) -> MeanCi {
    let n = pairs.len();
    let (sa, sb) = pairs
        .iter()
        .fold((0.0, 0.0), |(a, b), (x, y)| (a + x, b + y));
    let ratio = (sa / sb).sqrt();
    if n == 0 {
        return mean_ci(&[]);
    }
    // Jackknife pseudo-values n·R − (n − 1)·R₋ᵢ: their t-interval's half
    // width is the t-quantile times the jackknife standard error.
    let pseudo: Vec<f64> = pairs
        .iter()
        .map(|(x, y)| n as f64 * ratio - (n - 1) as f64 * ((sa - x) / (sb - y)).sqrt())
        .collect();
    MeanCi {
        n,
        mean: ratio,
        half_width: if n < 2 {
            f64::NAN
        } else {
            mean_ci(&pseudo).half_width
        },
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
    let column = metric_defs(exp).iter().position(|d| d.name == name);
    let value = |m: &RunMetrics| column.map_or(f64::NAN, |i| m.values[i]);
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
        let (x, y) = (value(&r.metrics), value(&q.metrics));
        if x.is_finite() && y.is_finite() {
            diffs.push(x - y);
            bases.push(y);
        }
    }
    (mean_ci(&diffs), mean_ci(&bases).mean)
}
