//! The tables of a replayed log (`docs/replay.md`), judged without ground truth
//! (NIS against its χ² band, whiteness of the innovations) and against the
//! log's held-out reference where it has one.
//!
//! Per run and estimator ([`RunStats`]): the RMSE of each referenced state
//! against its reference, the time-averaged NIS over the run's `K` updates, the
//! Ljung–Box statistic and p-value of the normalised innovations, and their
//! normalised autocorrelations at lags 1…10. Per (log, estimator)
//! ([`ReplayRow`]): the RMSE's mean with its 95 % CI over the noise seeds, the
//! mean time-averaged NIS with the single-run band χ²(K·m)/K and the share of
//! runs inside it, the medians of Q and p, and the share of runs whose
//! whiteness test rejects at 5 %.

use crate::{Context, TableError, finite};
use estlab_metrics::chi2::{Band, monte_carlo_band};
use estlab_metrics::stats::{MeanCi, mean_ci, median};
use estlab_metrics::whiteness::{self, LAGS, LjungBox};
use estlab_sim::sink::{Accept, Prepare, Prepared, Sink, SinkError, prepared};
use estlab_sim::{Experiment, Outcome, RunOutput, RunTrace, with_plant};
use polars_core::prelude::*;
use std::fmt::Write as _;

/// One trace's statistics.
#[derive(Debug, Clone, PartialEq)]
pub struct RunStats {
    /// Scenario (log) index.
    pub scenario: usize,
    /// Estimator index.
    pub estimator: usize,
    /// Run index.
    pub run: u64,
    /// Run seed.
    pub seed: u64,
    /// Whether the run completed.
    pub completed: bool,
    /// RMSE against each reference (in `reference_states` order).
    pub rmse_ref: Vec<f64>,
    /// Updates `K`.
    pub updates: usize,
    /// Time-averaged NIS.
    pub tanis: f64,
    /// Ljung–Box over [`LAGS`] lags.
    pub ljung_box: Option<LjungBox>,
    /// Normalised autocorrelation at lags 1…[`LAGS`].
    pub rho: Vec<f64>,
    /// The innovations' Gaussian log-likelihood per reading,
    /// `Σ −½(ln det 2πS + ν'S⁻¹ν) / Σ m`, of the run's filter replayed
    /// ([`estlab_sim::refilter`], the score `estlab tune` and `estlab
    /// identify` maximise); NaN for a diverged run.
    pub loglik_per_reading: f64,
}

impl RunStats {
    /// The statistics of one trace.
    pub fn of(exp: &Experiment, tr: &RunTrace) -> Self {
        let refs = exp.reference_states();
        let rmse_ref = refs
            .iter()
            .zip(&tr.reference)
            .map(|(&s, r)| {
                let (mut sum, mut n) = (0.0, 0usize);
                for (x, y) in tr.estimate[s].iter().zip(r) {
                    if x.is_finite() && y.is_finite() {
                        sum += (x - y) * (x - y);
                        n += 1;
                    }
                }
                if n == 0 {
                    f64::NAN
                } else {
                    (sum / n as f64).sqrt()
                }
            })
            .collect();
        let nis: Vec<f64> = tr.nis.iter().flatten().copied().collect();
        let tanis = if nis.is_empty() {
            f64::NAN
        } else {
            nis.iter().sum::<f64>() / nis.len() as f64
        };
        let e: Vec<f64> = tr.innovation.iter().flatten().copied().collect();
        let completed = tr.outcome == Outcome::Completed;
        let spec = &exp.estimators[tr.estimator];
        let loglik_per_reading = completed
            .then(|| {
                estlab_sim::refilter::refilter(exp, tr, spec.q_scale, spec.r_scale, usize::MAX).ok()
            })
            .flatten()
            .filter(|s| s.nis_dof > 0)
            .map_or(f64::NAN, |s| s.log_likelihood / s.nis_dof as f64);
        Self {
            scenario: tr.scenario,
            estimator: tr.estimator,
            run: tr.run,
            seed: tr.seed,
            completed,
            rmse_ref,
            updates: nis.len(),
            tanis,
            ljung_box: whiteness::ljung_box(&e, LAGS),
            rho: whiteness::normalised_autocorrelation(&e, LAGS),
            loglik_per_reading,
        }
    }
}

/// The per-run statistics of every run, and the per-step NIS sums over runs.
#[derive(Debug, Clone, Default)]
pub struct ReplayCollector {
    /// In run order, then scenario, then estimator.
    pub rows: Vec<RunStats>,
    /// Per (scenario, estimator): per step, the sum of NIS and the count.
    nis_sums: Vec<Vec<(f64, usize)>>,
    /// Per (scenario, estimator) and adapted noise entry, each completed
    /// run's average over its last third ([`crate::collect::adapted_average`]).
    adapted: Vec<Vec<Vec<f64>>>,
    estimators: usize,
}

impl ReplayCollector {
    /// An empty collector for `exp`.
    pub fn new(exp: &Experiment) -> Self {
        let pairs = exp.scenarios.len() * exp.estimators.len();
        Self {
            rows: Vec::new(),
            nis_sums: vec![vec![(0.0, 0); exp.steps as usize]; pairs],
            adapted: vec![vec![Vec::new(); exp.noise_entries().len()]; pairs],
            estimators: exp.estimators.len(),
        }
    }

    /// Adds one run (its statistics computed by [`RunStats::of`]).
    pub fn add(&mut self, out: &RunOutput, stats: Vec<RunStats>) {
        for tr in &out.traces {
            let pair = tr.scenario * self.estimators + tr.estimator;
            if tr.outcome == estlab_sim::Outcome::Completed {
                for (acc, col) in self.adapted[pair].iter_mut().zip(&tr.noise) {
                    acc.extend(crate::collect::adapted_average(col));
                }
            }
            let sums = &mut self.nis_sums[pair];
            for (k, v) in tr.nis.iter().enumerate() {
                if let (Some(v), Some(slot)) = (v, sums.get_mut(k)) {
                    slot.0 += v;
                    slot.1 += 1;
                }
            }
        }
        self.rows.extend(stats);
    }

    /// The adaptive filters' noise estimates over the noise seeds, as in a
    /// simulated experiment's "Adapted noise" table (no truth: the log's).
    pub fn adapted(&self, exp: &Experiment) -> Vec<crate::summary::AdaptedRow> {
        crate::summary::adapted_rows(exp, |pair| &self.adapted[pair])
    }

    /// ANIS per step of one (scenario, estimator) over the runs that updated
    /// there (NaN on steps without a reading), and the runs counted.
    pub fn anis(&self, scenario: usize, estimator: usize) -> Vec<(f64, usize)> {
        self.nis_sums[scenario * self.estimators + estimator]
            .iter()
            .map(|&(s, n)| (if n == 0 { f64::NAN } else { s / n as f64 }, n))
            .collect()
    }
}

/// The replay collector as a sink: statistics on the workers, sums in order.
pub struct ReplaySink<'a> {
    exp: StatsOf<'a>,
    /// What has been collected.
    pub collector: ReplayCollector,
}

struct StatsOf<'a>(&'a Experiment);

impl<'a> ReplaySink<'a> {
    /// A sink for `exp`.
    pub fn new(exp: &'a Experiment) -> Self {
        Self {
            exp: StatsOf(exp),
            collector: ReplayCollector::new(exp),
        }
    }
}

impl Prepare for StatsOf<'_> {
    fn prepare(&self, out: &RunOutput) -> Result<Prepared, SinkError> {
        let v: Vec<RunStats> = out.traces.iter().map(|t| RunStats::of(self.0, t)).collect();
        Ok(Box::new(v))
    }
}

impl Accept for ReplayCollector {
    fn accept(&mut self, out: &RunOutput, p: Prepared) -> Result<(), SinkError> {
        let stats = prepared::<Vec<RunStats>>(p, "replay statistics")?;
        self.add(out, stats);
        Ok(())
    }
}

impl Sink for ReplaySink<'_> {
    fn parts(&mut self) -> (&dyn Prepare, &mut dyn Accept) {
        (&self.exp, &mut self.collector)
    }
}

/// One (log, estimator) of the replay summary.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayRow {
    /// Scenario (log) name.
    pub scenario: String,
    /// Estimator label.
    pub estimator: String,
    /// Runs (noise seeds).
    pub runs: usize,
    /// Runs that did not complete.
    pub diverged: usize,
    /// RMSE against each reference over the completed runs.
    pub rmse_ref: Vec<MeanCi>,
    /// Mean over runs of the time-averaged NIS.
    pub anis: f64,
    /// The single-run band of the time-averaged NIS, χ²(K·m)/K.
    pub anis_band: Option<Band>,
    /// Share of runs whose time-averaged NIS is inside its band.
    pub anis_in_band_share: f64,
    /// Median Ljung–Box Q.
    pub ljung_box_q: f64,
    /// Median Ljung–Box p.
    pub ljung_box_p: f64,
    /// Share of runs whose Ljung–Box test rejects whiteness at 5 %.
    pub whiteness_reject_share: f64,
    /// Median normalised autocorrelation per lag.
    pub rho: Vec<f64>,
    /// The ±1.96/√K band of `rho`.
    pub rho_band: f64,
    /// The mean over completed runs of [`RunStats::loglik_per_reading`].
    pub loglik_per_reading: f64,
}

/// What the model fit and the reference's own noise are, per log.
#[derive(Debug, Clone, PartialEq)]
pub struct LogFacts {
    /// Scenario name.
    pub scenario: String,
    /// The log file.
    pub file: String,
    /// RMS one-sensor-period open-loop prediction error of the measured state
    /// and the windows it is over.
    pub model_fit: Option<(f64, usize)>,
    /// Per reference: state name, column, and its own noise estimated from
    /// second differences of the raw rows, `std(x_{i+1} − 2x_i + x_{i−1})/√6`.
    pub reference_noise: Vec<(String, String, f64)>,
    /// The logged inputs outside the plant's actuator limits.
    pub beyond_limits: Vec<estlab_sim::log::BeyondLimits>,
}

/// The summary rows, in scenario then estimator order.
pub fn rows(exp: &Experiment, c: &ReplayCollector) -> Vec<ReplayRow> {
    let m = exp.layout().m();
    let mut out = Vec::new();
    for (s, sc) in exp.scenarios.iter().enumerate() {
        for (e, es) in exp.estimators.iter().enumerate() {
            let all: Vec<&RunStats> = c
                .rows
                .iter()
                .filter(|r| r.scenario == s && r.estimator == e)
                .collect();
            let done: Vec<&RunStats> = all.iter().copied().filter(|r| r.completed).collect();
            let k = done.first().map_or(0, |r| r.updates);
            let band = monte_carlo_band(k, m);
            let tanis: Vec<f64> = done.iter().map(|r| r.tanis).collect();
            let share = |f: &dyn Fn(&RunStats) -> bool| {
                if done.is_empty() {
                    f64::NAN
                } else {
                    done.iter().filter(|r| f(r)).count() as f64 / done.len() as f64
                }
            };
            let q: Vec<f64> = done
                .iter()
                .map(|r| r.ljung_box.map_or(f64::NAN, |l| l.q))
                .collect();
            let p: Vec<f64> = done
                .iter()
                .map(|r| r.ljung_box.map_or(f64::NAN, |l| l.p))
                .collect();
            let refs = exp.reference_states().len();
            out.push(ReplayRow {
                scenario: sc.name.clone(),
                estimator: es.label.clone(),
                runs: all.len(),
                diverged: all.len() - done.len(),
                rmse_ref: (0..refs)
                    .map(|j| mean_ci(&done.iter().map(|r| r.rmse_ref[j]).collect::<Vec<_>>()))
                    .collect(),
                anis: mean_ci(&tanis).mean,
                anis_band: band,
                anis_in_band_share: share(&|r| band.is_some_and(|b| b.contains(r.tanis))),
                ljung_box_q: median(&q),
                ljung_box_p: median(&p),
                whiteness_reject_share: share(&|r| {
                    r.ljung_box
                        .is_some_and(|l| whiteness::whiteness_rejected(&l))
                }),
                rho: (0..LAGS)
                    .map(|j| median(&done.iter().map(|r| r.rho[j]).collect::<Vec<_>>()))
                    .collect(),
                rho_band: whiteness::autocorrelation_band(k.max(1)),
                loglik_per_reading: mean_ci(
                    &done
                        .iter()
                        .map(|r| r.loglik_per_reading)
                        .collect::<Vec<_>>(),
                )
                .mean,
            });
        }
    }
    out
}

/// The model fit and the references' own noise of every log.
pub fn log_facts(exp: &Experiment) -> Vec<LogFacts> {
    let layout = exp.layout();
    exp.scenarios
        .iter()
        .enumerate()
        .filter_map(|(s, sc)| {
            let log = sc.log.as_ref()?;
            let fit = with_plant!(&exp.plant, p => estlab_sim::replay::model_fit(exp, p, s));
            let reference_noise = log
                .reference
                .iter()
                .map(|(state, column, v)| {
                    let d: Vec<f64> = v.windows(3).map(|w| w[2] - 2.0 * w[1] + w[0]).collect();
                    let n = d.len().max(1) as f64;
                    let mean = d.iter().sum::<f64>() / n;
                    let var = d.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n;
                    (
                        layout.states[*state].name.to_string(),
                        column.clone(),
                        (var / 6.0).sqrt(),
                    )
                })
                .collect();
            Some(LogFacts {
                scenario: sc.name.clone(),
                file: log.file.file_name().map_or_else(
                    || log.file.display().to_string(),
                    |f| f.to_string_lossy().into_owned(),
                ),
                model_fit: fit,
                reference_noise,
                beyond_limits: log.beyond_limits.clone(),
            })
        })
        .collect()
}

/// `summary.csv` of a replay: one row per (log, estimator).
pub fn summary_frame(
    exp: &Experiment,
    rows: &[ReplayRow],
    facts: &[LogFacts],
) -> Result<DataFrame, TableError> {
    let layout = exp.layout();
    let n = rows.len();
    let f = |g: &dyn Fn(&ReplayRow) -> f64| rows.iter().map(|r| finite(g(r))).collect::<Vec<_>>();
    let mut cols = vec![
        Column::new(
            "scenario".into(),
            rows.iter().map(|r| r.scenario.as_str()).collect::<Vec<_>>(),
        ),
        Column::new(
            "estimator".into(),
            rows.iter()
                .map(|r| r.estimator.as_str())
                .collect::<Vec<_>>(),
        ),
        Column::new(
            "runs".into(),
            rows.iter().map(|r| r.runs as u64).collect::<Vec<_>>(),
        ),
        Column::new(
            "diverged".into(),
            rows.iter().map(|r| r.diverged as u64).collect::<Vec<_>>(),
        ),
    ];
    for (j, s) in exp.reference_states().into_iter().enumerate() {
        let name = layout.states[s].name;
        cols.push(Column::new(
            format!("rmse_{name}_ref").into(),
            f(&|r| r.rmse_ref[j].mean),
        ));
        cols.push(Column::new(
            format!("rmse_{name}_ref_ci95").into(),
            f(&|r| r.rmse_ref[j].half_width),
        ));
    }
    cols.extend([
        Column::new("anis".into(), f(&|r| r.anis)),
        Column::new(
            "anis_band_lo".into(),
            f(&|r| r.anis_band.map_or(f64::NAN, |b| b.lo)),
        ),
        Column::new(
            "anis_band_hi".into(),
            f(&|r| r.anis_band.map_or(f64::NAN, |b| b.hi)),
        ),
        Column::new("anis_in_band_share".into(), f(&|r| r.anis_in_band_share)),
        Column::new("ljung_box_q".into(), f(&|r| r.ljung_box_q)),
        Column::new("ljung_box_p".into(), f(&|r| r.ljung_box_p)),
        Column::new(
            "whiteness_reject_share".into(),
            f(&|r| r.whiteness_reject_share),
        ),
    ]);
    for j in 0..LAGS {
        cols.push(Column::new(
            format!("rho_{}", j + 1).into(),
            f(&|r| r.rho[j]),
        ));
    }
    cols.push(Column::new("rho_band".into(), f(&|r| r.rho_band)));
    let fit = |r: &ReplayRow| {
        facts
            .iter()
            .find(|x| x.scenario == r.scenario)
            .and_then(|x| x.model_fit)
            .map_or(f64::NAN, |x| x.0)
    };
    cols.push(Column::new(
        format!(
            "model_fit_rmse_{}",
            layout.states[layout.sensors[0].state].name
        )
        .into(),
        f(&fit),
    ));
    cols.push(Column::new(
        "loglik_per_reading".into(),
        f(&|r| r.loglik_per_reading),
    ));
    DataFrame::new(n, cols).ctx(|| "building the replay summary frame".into())
}

/// `metrics.parquet` of a replay: one row per (run, log, estimator).
pub fn metrics_frame(exp: &Experiment, c: &ReplayCollector) -> Result<DataFrame, TableError> {
    let layout = exp.layout();
    let r = &c.rows;
    let n = r.len();
    let mut cols = vec![
        Column::new("experiment".into(), vec![exp.name.as_str(); n]),
        Column::new(
            "scenario".into(),
            r.iter()
                .map(|x| exp.scenarios[x.scenario].name.as_str())
                .collect::<Vec<_>>(),
        ),
        Column::new(
            "estimator".into(),
            r.iter()
                .map(|x| exp.estimators[x.estimator].label.as_str())
                .collect::<Vec<_>>(),
        ),
        Column::new("seed".into(), r.iter().map(|x| x.seed).collect::<Vec<_>>()),
        Column::new("run".into(), r.iter().map(|x| x.run).collect::<Vec<_>>()),
        Column::new(
            "status".into(),
            r.iter()
                .map(|x| if x.completed { "completed" } else { "diverged" })
                .collect::<Vec<_>>(),
        ),
    ];
    for (j, s) in exp.reference_states().into_iter().enumerate() {
        cols.push(Column::new(
            format!("rmse_{}_ref", layout.states[s].name).into(),
            r.iter().map(|x| finite(x.rmse_ref[j])).collect::<Vec<_>>(),
        ));
    }
    cols.extend([
        Column::new(
            "updates".into(),
            r.iter().map(|x| x.updates as u64).collect::<Vec<_>>(),
        ),
        Column::new(
            "time_averaged_nis".into(),
            r.iter().map(|x| finite(x.tanis)).collect::<Vec<_>>(),
        ),
        Column::new(
            "ljung_box_q".into(),
            r.iter()
                .map(|x| x.ljung_box.map(|l| l.q))
                .collect::<Vec<_>>(),
        ),
        Column::new(
            "ljung_box_p".into(),
            r.iter()
                .map(|x| x.ljung_box.map(|l| l.p))
                .collect::<Vec<_>>(),
        ),
    ]);
    for j in 0..LAGS {
        cols.push(Column::new(
            format!("rho_{}", j + 1).into(),
            r.iter().map(|x| finite(x.rho[j])).collect::<Vec<_>>(),
        ));
    }
    DataFrame::new(n, cols).ctx(|| "building the replay metrics frame".into())
}

/// `consistency.parquet` of a replay: ANIS per step over the noise seeds with
/// its Monte-Carlo band (steps without a reading: null).
pub fn consistency_frame(exp: &Experiment, c: &ReplayCollector) -> Result<DataFrame, TableError> {
    let m = exp.layout().m();
    let (mut sc, mut es, mut step, mut t, mut anis, mut runs, mut lo, mut hi) = (
        vec![],
        vec![],
        vec![],
        vec![],
        vec![],
        vec![],
        vec![],
        vec![],
    );
    for (s, scn) in exp.scenarios.iter().enumerate() {
        for (e, est) in exp.estimators.iter().enumerate() {
            for (k, (a, n)) in c
                .anis(s, e)
                .into_iter()
                .enumerate()
                .take(scn.steps as usize)
            {
                let band = monte_carlo_band(n, m);
                sc.push(scn.name.as_str());
                es.push(est.label.as_str());
                step.push(k as u64);
                t.push(exp.time(k as u64));
                anis.push(finite(a));
                runs.push(n as u64);
                lo.push(band.map(|b| b.lo));
                hi.push(band.map(|b| b.hi));
            }
        }
    }
    let n = sc.len();
    DataFrame::new(
        n,
        vec![
            Column::new("scenario".into(), sc),
            Column::new("estimator".into(), es),
            Column::new("step".into(), step),
            Column::new("t".into(), t),
            Column::new("runs".into(), runs),
            Column::new("anis".into(), anis),
            Column::new("anis_band_lo".into(), lo),
            Column::new("anis_band_hi".into(), hi),
        ],
    )
    .ctx(|| "building the replay consistency frame".into())
}

fn num(v: f64) -> String {
    crate::summary::num(v)
}

/// The replay's Markdown: a verdict line per log, then per log the table and
/// what the reference is.
pub fn markdown(exp: &Experiment, rows: &[ReplayRow], facts: &[LogFacts]) -> String {
    let layout = exp.layout();
    let refs = exp.reference_states();
    let mut out = String::new();
    let _ = writeln!(out, "## Verdict\n");
    for sc in &exp.scenarios {
        let rs: Vec<&ReplayRow> = rows.iter().filter(|r| r.scenario == sc.name).collect();
        let mut line = format!("- **{}**:", sc.name);
        if let Some(&first) = refs.first() {
            let name = layout.states[first].name;
            if let Some(best) = rs
                .iter()
                .filter(|r| r.rmse_ref[0].mean.is_finite())
                .min_by(|a, b| a.rmse_ref[0].mean.total_cmp(&b.rmse_ref[0].mean))
            {
                let _ = write!(
                    line,
                    " lowest {} error against the reference: `{}` ({} {});",
                    layout.states[first].quantity,
                    best.estimator,
                    num(best.rmse_ref[0].mean),
                    layout.states[first].unit
                );
                let _ = name;
            }
        }
        let white: Vec<&str> = rs
            .iter()
            .filter(|r| r.whiteness_reject_share < 0.5)
            .map(|r| r.estimator.as_str())
            .collect();
        let in_band: Vec<&str> = rs
            .iter()
            .filter(|r| r.anis_in_band_share >= 0.5)
            .map(|r| r.estimator.as_str())
            .collect();
        let _ = write!(
            line,
            " time-averaged NIS in its band on most seeds: {}; innovations white on most seeds: {}.",
            if in_band.is_empty() {
                "none".into()
            } else {
                in_band.join(", ")
            },
            if white.is_empty() {
                "none".into()
            } else {
                white.join(", ")
            }
        );
        let _ = writeln!(out, "{line}");
    }
    for sc in &exp.scenarios {
        let rs: Vec<&ReplayRow> = rows.iter().filter(|r| r.scenario == sc.name).collect();
        let fact = facts.iter().find(|f| f.scenario == sc.name);
        let _ = writeln!(
            out,
            "\n### {} — {} ({} noise seeds)\n",
            sc.name,
            fact.map_or("", |f| f.file.as_str()),
            rs.first().map_or(0, |r| r.runs)
        );
        out.push_str("| estimator | diverged |");
        for &s in &refs {
            let st = &layout.states[s];
            let _ = write!(out, " RMSE {} vs reference ({}) |", st.symbol, st.unit);
        }
        out.push_str(" time-avg NIS | its band | in band | Ljung–Box Q | p | whiteness rejected |\n|---|---:|");
        for _ in &refs {
            out.push_str("---:|");
        }
        out.push_str("---:|---|---:|---:|---:|---:|\n");
        for r in &rs {
            let _ = write!(out, "| `{}` | {} |", r.estimator, r.diverged);
            for ci in &r.rmse_ref {
                let _ = write!(out, " {} ± {} |", num(ci.mean), num(ci.half_width));
            }
            let band = r
                .anis_band
                .map_or("—".into(), |b| format!("[{}, {}]", num(b.lo), num(b.hi)));
            let _ = writeln!(
                out,
                " {} | {band} | {:.0} % | {} | {} | {:.0} % |",
                num(r.anis),
                100.0 * r.anis_in_band_share,
                num(r.ljung_box_q),
                num(r.ljung_box_p),
                100.0 * r.whiteness_reject_share
            );
        }
        if let Some(f) = fact {
            for (state, column, noise) in &f.reference_noise {
                let unit = layout
                    .state_index(state)
                    .map_or("", |i| layout.states[i].unit);
                let _ = writeln!(
                    out,
                    "\nReference for {state}: the log's `{column}` column, which no estimator sees; it is noisy itself, σ at most about {} {unit} (from its second differences, which also hold the signal's own curvature).",
                    num(*noise)
                );
            }
            for b in &f.beyond_limits {
                let _ = writeln!(out, "\n**Input beyond the actuator's limits:** {b}.");
            }
            if let Some((rms, n)) = f.model_fit {
                let st = &layout.states[layout.sensors[0].state];
                let _ = writeln!(
                    out,
                    "\nModel fit: started from the logged {} and the reference, the filters' model predicts {} one sensor period ahead with an RMS error of {} {} ({n} windows).",
                    st.symbol,
                    st.symbol,
                    num(rms),
                    st.unit
                );
            }
        }
    }
    out
}
