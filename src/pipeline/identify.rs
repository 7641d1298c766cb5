//! `estlab identify`: the filters' model's parameters fitted to data by the
//! prediction-error method (docs/identification.md), with 95 %
//! profile-likelihood intervals, checked on logs the fit never saw, into
//! `reports/<name>/identification.{md,csv}` and `identified-plant.yaml`.
//!
//! The data are held fixed: a log's readings and torques (each noise seed's
//! readings), or a simulation's closed-loop inputs and readings. Each
//! candidate parameter set is an experiment of its own (the experiment's YAML
//! with the values set, checked as any experiment is), whose filter runs open
//! loop over the data ([`estlab_sim::refilter`]).

use super::replay::{LogColumns, log_name, logs_experiment_text, parse_generated};
use super::{Layout, install_interrupt, resolve};
use crate::Failure;
use anyhow::anyhow;
use clap::ValueEnum;
use estlab_metrics::chi2::chi2_quantile;
use estlab_metrics::stats::mean_ci;
use estlab_metrics::whiteness::{
    LAGS, autocorrelation_band, ljung_box, sample_autocorrelation, whiteness_rejected,
};
use estlab_sim::config::{self, set_actuator_values, set_plant_values};
use estlab_sim::output::Staging;
use estlab_sim::refilter::{Scores, refilter, refilter_innovations};
use estlab_sim::{Experiment, Registry, RunOutput, RunTrace, simulate_run};
use estlab_tables::{TableError, plots};
use estlab_tune::CHI2_1_95;
use estlab_tune::identify::{FitError, FitOptions, Fitted, ParamSpec, fit};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde_yaml::Value;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

/// What the parameters are chosen by.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum IdObjective {
    /// The innovations' Gaussian log-likelihood (the prediction-error method).
    Likelihood,
    /// The one-sensor-period-ahead prediction error (least squares).
    Prediction,
}

/// How the 95 % intervals are found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum IdIntervals {
    /// Profile likelihood: `2·(ℓ̂ − ℓ_p) ≤ χ²₁(0.95)`.
    Profile,
    /// Wald: the information matrix's standard errors.
    Wald,
}

/// The filter whose innovations are scored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum IdEstimator {
    /// `ekf-analytic`.
    Ekf,
    /// `ukf`.
    Ukf,
}

/// `estlab identify`.
#[derive(Debug, clap::Args)]
pub struct IdentifyArgs {
    /// An experiment (experiments/<name>.yaml or a path), or one or more logs
    /// (CSV) fitted jointly.
    #[arg(required = true)]
    pub sources: Vec<String>,
    /// The parameters to fit, by their YAML keys (comma-separated).
    #[arg(long, value_delimiter = ',', required = true)]
    pub params: Vec<String>,
    /// For logs: the plant whose model is fitted (a built-in kind, a model
    /// file, or a plant file `identify` wrote).
    #[arg(long)]
    pub plant: Option<String>,
    /// Also fit the filter's `q_scale`.
    #[arg(long)]
    pub with_q: bool,
    /// What the parameters are chosen by.
    #[arg(long, value_enum, default_value_t = IdObjective::Likelihood)]
    pub objective: IdObjective,
    /// The filter whose innovations are scored.
    #[arg(long, value_enum, default_value_t = IdEstimator::Ekf)]
    pub estimator: IdEstimator,
    /// The intervals: profile likelihood (each parameter's profile searched
    /// and plotted), or Wald (from the information matrix at the optimum,
    /// `ŷ ± 1.96·se` on the fitted scale: no profile, far fewer evaluations).
    #[arg(long, value_enum, default_value_t = IdIntervals::Profile)]
    pub intervals: IdIntervals,
    /// Logs the fit never sees, scored before and after with the same columns.
    #[arg(long, num_args = 1..)]
    pub validate: Vec<PathBuf>,
    /// Runs (a log's noise seeds; a simulation's Monte-Carlo runs).
    #[arg(long)]
    pub runs: Option<u64>,
    /// Base seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// For logs: their columns, as for `estlab replay`.
    #[command(flatten)]
    pub columns: LogColumns,
    /// Worker threads (0: all cores). Results do not depend on it.
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Root folder for reports/.
    #[arg(long, default_value = ".")]
    pub out: PathBuf,
    /// The name of the outputs (default: `identify-<experiment or first log>`).
    #[arg(long)]
    pub name: Option<String>,
    /// No progress, no report on the terminal.
    #[arg(long)]
    pub quiet: bool,
}

fn bad(msg: impl std::fmt::Display) -> Failure {
    Failure::BadInput(anyhow!("{msg}"))
}

/// The actuator's fields are fitted as `actuator.<field>` (docs/actuator.md).
const ACTUATOR_PREFIX: &str = "actuator.";

/// Builds the experiment of a parameter set: the document with the values set.
struct Builder {
    doc: Value,
    base: PathBuf,
    name: String,
    /// The plant parameters, in θ's order (then `q_scale` if fitted).
    plant: Vec<String>,
    with_q: bool,
}

impl Builder {
    fn doc_at(&self, theta: &[f64]) -> Result<Value, String> {
        let mut d = self.doc.clone();
        type Values = Vec<(String, f64)>;
        let (actuator, plant): (Values, Values) = self
            .plant
            .iter()
            .cloned()
            .zip(theta.iter().copied())
            .partition(|(name, _)| name.starts_with(ACTUATOR_PREFIX));
        set_plant_values(&mut d, &self.base, &plant)?;
        let actuator: Vec<(String, f64)> = actuator
            .into_iter()
            .map(|(n, v)| (n[ACTUATOR_PREFIX.len()..].to_string(), v))
            .collect();
        set_actuator_values(&mut d, &self.base, &actuator)?;
        Ok(d)
    }

    fn at(&self, theta: &[f64]) -> Result<Experiment, String> {
        self.build_doc(self.doc_at(theta)?, theta)
    }

    fn build_doc(&self, d: Value, theta: &[f64]) -> Result<Experiment, String> {
        let text = serde_yaml::to_string(&d).map_err(|e| e.to_string())?;
        let exp =
            config::parse_in(&self.name, &text, &Registry::builtin(), &self.base).map_err(|p| {
                p.iter()
                    .map(|p| format!("{}: {}", p.path, p.message))
                    .collect::<Vec<_>>()
                    .join("; ")
            })?;
        if self.with_q {
            let q = theta[self.plant.len()];
            let r = exp.estimators[0].r_scale;
            exp.with_scales(0, q, r)
        } else {
            Ok(exp)
        }
    }
}

/// The data one fit or check scores: an experiment's runs of its one
/// estimator, and each trace's scored steps.
struct Data {
    outs: Vec<RunOutput>,
    until: Vec<usize>,
    replay: bool,
    runs: u64,
}

impl Data {
    fn new(exp: &Experiment) -> Self {
        let outs: Vec<RunOutput> = (0..exp.runs)
            .into_par_iter()
            .map(|r| simulate_run(exp, r))
            .collect();
        let until = outs
            .iter()
            .flat_map(|o| o.traces.iter())
            .map(|t| {
                exp.scenarios[t.scenario]
                    .disturbance_step()
                    .map_or(usize::MAX, |d| d as usize)
            })
            .collect();
        Self {
            outs,
            until,
            replay: exp.is_replay(),
            runs: exp.runs,
        }
    }

    fn traces(&self) -> Vec<&RunTrace> {
        self.outs.iter().flat_map(|o| o.traces.iter()).collect()
    }

    /// Each trace's weight in the objective: a log's seeds share one log's
    /// information (their mean), a simulation's runs are independent.
    fn weight(&self) -> f64 {
        if self.replay {
            1.0 / self.runs as f64
        } else {
            1.0
        }
    }

    /// Every trace's scores under `exp`, in order; `None` if any fails.
    fn scores(&self, exp: &Experiment) -> Option<Vec<Scores>> {
        let spec = &exp.estimators[0];
        let traces = self.traces();
        let each: Vec<Option<Scores>> = traces
            .par_iter()
            .zip(self.until.par_iter())
            .map(|(t, &u)| refilter(exp, t, spec.q_scale, spec.r_scale, u).ok())
            .collect();
        each.into_iter().collect()
    }

    fn objective(&self, exp: &Experiment, objective: IdObjective) -> Option<f64> {
        let s = self.scores(exp)?;
        let w = self.weight();
        Some(match objective {
            IdObjective::Likelihood => s.iter().map(|s| w * s.log_likelihood).sum(),
            IdObjective::Prediction => {
                let sse: f64 = s.iter().map(|s| w * s.innovation_sq_sum).sum();
                let n: f64 = s.iter().map(|s| w * s.nis_dof as f64).sum();
                if n <= 0.0 || sse <= 0.0 {
                    return None;
                }
                -0.5 * n * (sse / n).ln()
            }
        })
    }
}

/// One log's (or scenario's) figures under one parameter set.
struct Row {
    scenario: String,
    loglik_per_reading: f64,
    nis: f64,
    nis_band: Option<(f64, f64)>,
    white: (usize, usize),
    rmse: estlab_metrics::stats::MeanCi,
    /// Each state's RMSE against its reference with its CI over the runs, in
    /// state order (NaN for a state without a reference).
    rmse_states: Vec<estlab_metrics::stats::MeanCi>,
    prediction_rms: f64,
    failed: usize,
    /// The mean autocorrelation of the normalised innovations, lags 1…20.
    acf: Vec<f64>,
    acf_len: usize,
}

const ACF_LAGS: usize = 20;

/// A trace's scenario, and its scores with its normalised innovations.
type Scored = (usize, Option<(Scores, Vec<f64>)>);

fn rows(exp: &Experiment, data: &Data) -> Vec<Row> {
    let spec = &exp.estimators[0];
    let traces = data.traces();
    let each: Vec<Scored> = traces
        .par_iter()
        .zip(data.until.par_iter())
        .map(|(t, &u)| {
            (
                t.scenario,
                refilter_innovations(exp, t, spec.q_scale, spec.r_scale, u).ok(),
            )
        })
        .collect();
    (0..exp.scenarios.len())
        .map(|sc| {
            let mine: Vec<&(Scores, Vec<f64>)> = each
                .iter()
                .filter(|(s, _)| *s == sc)
                .filter_map(|(_, r)| r.as_ref())
                .collect();
            let failed = each.iter().filter(|(s, r)| *s == sc && r.is_none()).count();
            let ll: Vec<f64> = mine
                .iter()
                .map(|(s, _)| s.log_likelihood / s.nis_dof.max(1) as f64)
                .collect();
            let nis: Vec<f64> = mine
                .iter()
                .map(|(s, _)| s.nis_sum / s.nis_dof.max(1) as f64)
                .collect();
            let dof = mine.first().map_or(0, |(s, _)| s.nis_dof) as f64;
            let nis_band = (dof > 0.0)
                .then(|| {
                    Some((
                        chi2_quantile(dof, 0.025)? / dof,
                        chi2_quantile(dof, 0.975)? / dof,
                    ))
                })
                .flatten();
            let mut white = (0, 0);
            let mut acf = vec![0.0; ACF_LAGS];
            let mut acf_n = 0usize;
            let mut acf_len = 0usize;
            for (_, e) in &mine {
                if let Some(lb) = ljung_box(e, LAGS) {
                    white.1 += 1;
                    white.0 += usize::from(whiteness_rejected(&lb));
                }
                if e.len() > ACF_LAGS + 1 {
                    for (a, r) in acf.iter_mut().zip(sample_autocorrelation(e, ACF_LAGS)) {
                        *a += r;
                    }
                    acf_n += 1;
                    acf_len += e.len();
                }
            }
            match acf_len.checked_div(acf_n) {
                Some(len) => {
                    acf.iter_mut().for_each(|a| *a /= acf_n as f64);
                    acf_len = len;
                }
                None => acf.fill(f64::NAN),
            }
            let rmse: Vec<f64> = mine.iter().map(|(s, _)| s.focus_rmse()).collect();
            let rmse_states = (0..exp.layout().n())
                .map(|i| {
                    mean_ci(
                        &mine
                            .iter()
                            .map(|(s, _)| s.state_rmse(i))
                            .collect::<Vec<_>>(),
                    )
                })
                .collect();
            let sse: f64 = mine.iter().map(|(s, _)| s.innovation_sq_sum).sum();
            let n: usize = mine.iter().map(|(s, _)| s.nis_dof).sum();
            Row {
                scenario: exp.scenarios[sc].name.clone(),
                loglik_per_reading: mean(&ll),
                nis: mean(&nis),
                nis_band,
                white,
                rmse: mean_ci(&rmse),
                rmse_states,
                prediction_rms: if n > 0 {
                    (sse / n as f64).sqrt()
                } else {
                    f64::NAN
                },
                failed,
                acf,
                acf_len,
            }
        })
        .collect()
}

fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

fn num(v: f64) -> String {
    if !v.is_finite() {
        return "—".into();
    }
    let a = v.abs();
    if a != 0.0 && !(1e-3..1e5).contains(&a) {
        format!("{v:.4e}")
    } else {
        format!("{v:.5}")
            .trim_end_matches('0')
            .trim_end_matches('.')
            .to_string()
    }
}

/// The experiment document the fit starts from, its folder, a display name of
/// the data and whether they are logs (their column flags then matter), from
/// the command's sources.
fn source_doc(args: &IdentifyArgs) -> Result<(Value, PathBuf, String, bool), Failure> {
    let all_logs = args
        .sources
        .iter()
        .all(|s| s.ends_with(".csv") || s.ends_with(".CSV"));
    if args.sources.len() == 1 && !all_logs {
        if args.plant.is_some() {
            return Err(bad(format!(
                "--plant is for logs: the experiment `{}` names its own plant (its `plant:` section)",
                args.sources[0]
            )));
        }
        let path = resolve(&args.sources[0])?;
        let text =
            std::fs::read_to_string(&path).map_err(|e| bad(format!("{}: {e}", path.display())))?;
        // The experiment as written must be valid before anything else.
        config::load(&path, &Registry::builtin()).map_err(bad)?;
        let doc: Value =
            serde_yaml::from_str(&text).map_err(|e| bad(format!("{}: {e}", path.display())))?;
        let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
        let stem = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "experiment".into());
        return Ok((doc, base, stem, false));
    }
    if !all_logs {
        return Err(bad(format!(
            "identify takes one experiment, or logs (.csv) only: {} mixes them",
            args.sources.join(" ")
        )));
    }
    let mut logs: Vec<(String, PathBuf)> = Vec::new();
    for s in &args.sources {
        let p = std::path::absolute(s).map_err(|e| bad(format!("{s}: {e}")))?;
        if !p.is_file() {
            return Err(bad(format!("{s}: no such log file")));
        }
        let mut name = log_name(&p);
        if logs.iter().any(|(n, _)| *n == name) {
            name = format!("{name}-{}", logs.len() + 1);
        }
        logs.push((name, p));
    }
    // Five noise seeds per log by default: the seeds only average the
    // emulated sensor noise (the objective is their mean per log).
    let plant = args.plant.as_deref().unwrap_or("dfki-pendulum");
    let text = logs_experiment_text(&logs, plant, &args.columns, 5, 2026)?;
    // The logs as replayed must fit the plant before anything else.
    parse_generated(&logs[0].0, &text)?;
    let doc: Value = serde_yaml::from_str(&text).map_err(|e| Failure::Run(anyhow!("{e}")))?;
    Ok((doc, PathBuf::from("."), logs[0].0.clone(), true))
}

/// `estlab identify`.
pub fn identify(args: &IdentifyArgs) -> Result<(), Failure> {
    let started = Instant::now();
    let (mut doc, base, source, from_logs) = source_doc(args)?;
    let name = args
        .name
        .clone()
        .unwrap_or_else(|| format!("identify-{source}"));
    if !config::is_safe_name(&name) {
        return Err(bad(format!(
            "--name {name}: not a safe file name (lower-case letters, digits, `-`, `_`, `.`, at most 64 characters)"
        )));
    }
    // Parameters: each once.
    let mut seen = Vec::new();
    for p in &args.params {
        let p = p.trim();
        if p.is_empty() {
            return Err(bad("--params: an empty name (write --params a,b,c)"));
        }
        if seen.contains(&p) {
            return Err(bad(format!("--params: `{p}` is given twice")));
        }
        seen.push(p);
    }
    // The identification's own estimator, alone: the chosen filter with the
    // experiment's `filter:` settings.
    let filter = match args.estimator {
        IdEstimator::Ekf => "ekf-analytic",
        IdEstimator::Ukf => "ukf",
    };
    {
        let root = doc
            .as_mapping_mut()
            .ok_or_else(|| bad("the experiment is not a YAML map"))?;
        for k in ["baseline", "reference", "sweep", "published", "timing"] {
            root.remove(k);
        }
        root.insert(
            Value::from("estimators"),
            serde_yaml::from_str(&format!("[{{ name: {filter} }}]"))
                .map_err(|e| Failure::Run(anyhow!("{e}")))?,
        );
        if let Some(r) = args.runs {
            if r == 0 {
                return Err(bad("--runs 0: at least one run is required"));
            }
            root.insert(Value::from("runs"), Value::from(r));
        }
        if let Some(s) = args.seed {
            root.insert(Value::from("seed"), Value::from(s));
        }
    }
    let nominal_text = serde_yaml::to_string(&doc).map_err(|e| Failure::Run(anyhow!("{e}")))?;
    let exp0 =
        config::parse_in(&name, &nominal_text, &Registry::builtin(), &base).map_err(|p| {
            bad(p
                .iter()
                .map(|p| format!("{}: {}", p.path, p.message))
                .collect::<Vec<_>>()
                .join("\n"))
        })?;
    let mut available = exp0.plant.parameters();
    // The actuator's fields, for a plant with inputs: from the first
    // scenario's actuator (the ideal one without).
    let layout0 = exp0.layout();
    if let Some(input) = layout0.inputs.first() {
        let a = filters_actuator(&doc, &base, &exp0);
        for (field, unit, positive) in estlab_sim::actuator::FIELDS {
            available.push(estlab_sim::plants::PlantParameter {
                name: format!("{ACTUATOR_PREFIX}{field}"),
                unit: unit.replace("input", input.unit),
                value: a.field(field).unwrap_or(f64::NAN),
                positive,
            });
        }
    }
    let kind = exp0.layout().plant;
    let list = || {
        available
            .iter()
            .map(|p| {
                if p.unit.is_empty() {
                    p.name.clone()
                } else {
                    format!("{} ({})", p.name, p.unit)
                }
            })
            .collect::<Vec<_>>()
            .join(", ")
    };
    let mut specs = Vec::new();
    let mut units = Vec::new();
    for p in &seen {
        let Some(a) = available.iter().find(|a| a.name == *p) else {
            let own = available
                .iter()
                .any(|a| !a.name.starts_with(ACTUATOR_PREFIX));
            return Err(bad(if !own {
                format!(
                    "--params {p}: the plant `{kind}` has no parameters identify can fit but its actuator's ({}); write it as a model file (docs/plants/model-files.md) and identify that",
                    list()
                )
            } else {
                format!(
                    "--params: unknown parameter `{p}` of the plant `{kind}` (its parameters: {})",
                    list()
                )
            }));
        };
        if a.positive && !(a.value > 0.0 && a.value.is_finite()) {
            return Err(bad(match p.strip_prefix(ACTUATOR_PREFIX) {
                Some(field) => format!(
                    "--params {p}: its start value {} is outside its domain (finite and > 0; it is fitted on a log scale): give the actuator a start, `actuator: {{ {field}: … }}` in the plant section or plant file (docs/actuator.md)",
                    a.value
                ),
                None => format!(
                    "--params {p}: its start value {} is outside its domain (> 0; it is fitted on a log scale): give the plant a positive `{p}` to start from",
                    a.value
                ),
            }));
        }
        specs.push(ParamSpec {
            name: a.name.clone(),
            start: a.value,
            log_scale: a.positive,
        });
        units.push(a.unit.clone());
    }
    if args.with_q {
        specs.push(ParamSpec {
            name: "q_scale".into(),
            start: exp0.estimators[0].q_scale,
            log_scale: true,
        });
        units.push(String::new());
    }
    if !args.validate.is_empty() && !exp0.is_replay() {
        return Err(bad(format!(
            "--validate needs logs to fit: `{source}` is a simulation (give logs, or a log-replay experiment)"
        )));
    }
    let builder = Builder {
        doc: doc.clone(),
        base: base.clone(),
        name: name.clone(),
        plant: seen.iter().map(|s| s.to_string()).collect(),
        with_q: args.with_q,
    };
    // The validation logs: the first scenario's log settings, another file.
    let validation = if args.validate.is_empty() {
        None
    } else {
        let first = doc
            .get("scenarios")
            .and_then(|s| s.get(0))
            .cloned()
            .ok_or_else(|| bad("the experiment has no scenario"))?;
        let mut scenarios = Vec::new();
        let mut names: Vec<String> = Vec::new();
        for v in &args.validate {
            let p = std::path::absolute(v)
                .map_err(|e| bad(format!("--validate {}: {e}", v.display())))?;
            if !p.is_file() {
                return Err(bad(format!("--validate {}: no such log file", v.display())));
            }
            let mut n = log_name(&p);
            if names.contains(&n) {
                n = format!("{n}-{}", names.len() + 1);
            }
            names.push(n.clone());
            let mut s = first.clone();
            let m = s
                .as_mapping_mut()
                .ok_or_else(|| bad("a scenario is not a map"))?;
            m.insert(Value::from("name"), Value::from(n));
            m.insert(
                Value::from("description"),
                Value::from(format!("validation log {}", p.display())),
            );
            m.remove("events");
            if let Some(log) = m.get_mut("log").and_then(Value::as_mapping_mut) {
                log.insert(Value::from("file"), Value::from(p.display().to_string()));
            }
            scenarios.push(s);
        }
        let mut vdoc = doc.clone();
        vdoc.as_mapping_mut()
            .ok_or_else(|| bad("the experiment is not a YAML map"))?
            .insert(Value::from("scenarios"), Value::Sequence(scenarios));
        let vb = Builder {
            doc: vdoc,
            base: base.clone(),
            name: name.clone(),
            plant: builder.plant.clone(),
            with_q: args.with_q,
        };
        let start: Vec<f64> = specs.iter().map(|s| s.start).collect();
        let vexp = vb.at(&start).map_err(|e| {
            bad(format!(
                "--validate {}: {e}",
                args.validate
                    .iter()
                    .map(|p| p.display().to_string())
                    .collect::<Vec<_>>()
                    .join(" ")
            ))
        })?;
        Some((vb, vexp))
    };

    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads)
        .build()
        .map_err(|e| Failure::Run(anyhow!("threads: {e}")))?;
    let cancel = install_interrupt()?;
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        let b = ProgressBar::new_spinner();
        b.set_style(
            ProgressStyle::with_template("{elapsed_precise} {spinner} {msg}")
                .map_err(|e| Failure::Run(anyhow!("{e}")))?,
        );
        b
    };
    bar.set_message(format!("replaying {} runs", exp0.runs));
    let data = pool.install(|| Data::new(&exp0));
    let vdata = validation
        .as_ref()
        .map(|(_, v)| pool.install(|| Data::new(v)));
    let evaluations = AtomicUsize::new(0);
    let ll = |theta: &[f64]| -> Option<f64> {
        if cancel.load(Ordering::SeqCst) {
            return None;
        }
        let n = evaluations.fetch_add(1, Ordering::Relaxed) + 1;
        if n.is_multiple_of(10) {
            bar.set_message(format!(
                "fitting {}: {n} evaluations",
                builder.plant.join(", ")
            ));
            bar.tick();
        }
        let exp = builder.at(theta).ok()?;
        pool.install(|| data.objective(&exp, args.objective))
    };
    let fitted = fit(
        ll,
        &specs,
        &FitOptions {
            profiles: args.intervals == IdIntervals::Profile,
            ..FitOptions::default()
        },
    );
    bar.finish_and_clear();
    if cancel.load(Ordering::SeqCst) {
        return Err(Failure::Interrupted("nothing was written".into()));
    }
    let fitted: Fitted = match fitted {
        Ok(f) => f,
        Err(e @ FitError::StartFails(_)) => return Err(bad(e)),
        Err(e) => return Err(Failure::Run(anyhow!("identify: {e}; nothing was written"))),
    };
    let theta: Vec<f64> = fitted.params.iter().map(|p| p.value).collect();
    let exp_hat = builder.at(&theta).map_err(|e| {
        Failure::Run(anyhow!(
            "the identified values do not make a valid experiment: {e}"
        ))
    })?;
    // "Start" is the fit's own start: the candidate at the start values (with
    // fitted actuator fields, the filters' actuator known to them).
    let start: Vec<f64> = specs.iter().map(|s| s.start).collect();
    let exp_start = builder.at(&start).map_err(|e| {
        Failure::Run(anyhow!(
            "the start values do not make a valid experiment: {e}"
        ))
    })?;
    let (before, after) = pool.install(|| (rows(&exp_start, &data), rows(&exp_hat, &data)));
    let vrows = match (&validation, &vdata) {
        (Some((vb, vexp)), Some(vd)) => {
            let vhat = vb.at(&theta).map_err(|e| {
                Failure::Run(anyhow!("the identified values on the validation logs: {e}"))
            })?;
            Some(pool.install(|| (rows(vexp, vd), rows(&vhat, vd))))
        }
        _ => None,
    };

    // Outputs, staged and committed together.
    let layout = Layout::new(&args.out, &exp0);
    let staging = Staging::new();
    let stage = |file: &str| -> Result<PathBuf, TableError> {
        let p = layout.reports.join(file);
        staging.stage(&p).map_err(|source| TableError::Io {
            context: format!("staging {}", p.display()),
            source,
        })
    };
    let mut command = format!("estlab identify {}", args.sources.join(" "));
    if let Some(p) = &args.plant {
        command += &format!(" --plant {p}");
    }
    command += &format!(" --params {}", seen.join(","));
    if args.with_q {
        command += " --with-q";
    }
    if args.objective != IdObjective::Likelihood {
        command += " --objective prediction";
    }
    if args.estimator != IdEstimator::Ekf {
        command += " --estimator ukf";
    }
    if args.intervals != IdIntervals::Profile {
        command += " --intervals wald";
    }
    if !args.validate.is_empty() {
        command += &format!(
            " --validate {}",
            args.validate
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(" ")
        );
    }
    if from_logs {
        command += &args.columns.changed_flags();
    }
    command += &format!(" --runs {} --seed {}", exp0.runs, exp0.seed);
    if args.name.is_some() {
        command += &format!(" --name {name}");
    }

    let mut csv = String::from("parameter,unit,start,value,lo,hi,identifiable\n");
    for (p, u) in fitted.params.iter().zip(&units) {
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{}",
            p.name,
            u,
            p.start,
            p.value,
            p.lo.map_or(String::new(), |v| v.to_string()),
            p.hi.map_or(String::new(), |v| v.to_string()),
            p.identifiable()
        );
    }
    let plant_yaml = identified_plant(&builder, &theta, &command)
        .map_err(|e| Failure::Run(anyhow!("writing identified-plant.yaml: {e}")))?;

    let mut md = String::new();
    let objective = match args.objective {
        IdObjective::Likelihood => "the innovations' log-likelihood",
        IdObjective::Prediction => {
            "the one-sensor-period-ahead prediction error (its concentrated Gaussian likelihood, −(n/2)·ln(SSE/n))"
        }
    };
    let _ = writeln!(
        md,
        "# {name}: the plant's parameters identified from data\n\n`{filter}` run open loop over {} ({} {}, seeds {}–{}), scored by {objective} ([docs/identification.md](../../docs/identification.md)). {}\n\nPlant: {}.\n",
        if exp0.is_replay() {
            format!(
                "the log{} {}",
                if exp0.scenarios.len() == 1 { "" } else { "s" },
                exp0.scenarios
                    .iter()
                    .map(|s| format!("`{}`", s.name))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        } else {
            format!("the closed-loop inputs and readings of `{source}`")
        },
        exp0.runs,
        if exp0.is_replay() {
            "noise seeds of each"
        } else {
            "runs"
        },
        exp0.seed,
        exp0.seed + exp0.runs - 1,
        if exp0.is_replay() {
            "A log's noise seeds are one log's data: the objective is their mean per log, summed over the logs, so the intervals do not shrink with the seed count."
        } else {
            "Each run is independent data: the objective is summed over the runs, on the quiet window before each scenario's first disturbance."
        },
        exp0.plant.describe()
    );
    let _ = writeln!(
        md,
        "| parameter | unit | start | identified | 95 % interval | identifiable |\n|---|---|---:|---:|---|---|"
    );
    for (p, u) in fitted.params.iter().zip(&units) {
        let _ = writeln!(
            md,
            "| `{}` | {} | {} | {} | [{}, {}] | {} |",
            p.name,
            if u.is_empty() { "—" } else { u },
            num(p.start),
            if p.identifiable() {
                num(p.value)
            } else {
                format!("({})", num(p.value))
            },
            p.lo.map_or("—".into(), num),
            p.hi.map_or("—".into(), num),
            if p.identifiable() { "yes" } else { "**no**" }
        );
    }
    let dl = fitted.log_likelihood - fitted.start_log_likelihood;
    let _ = writeln!(
        md,
        "\nObjective at the start {}, at the optimum {} (Δ = {}; {} evaluations). {}\n",
        num(fitted.start_log_likelihood),
        num(fitted.log_likelihood),
        num(dl),
        fitted.evaluations,
        match args.intervals {
            IdIntervals::Profile => format!(
                "The interval is the profile-likelihood set 2·(ℓ̂ − ℓ_p) ≤ χ²₁(0.95) = {}.",
                num(CHI2_1_95)
            ),
            IdIntervals::Wald => format!(
                "The interval is Wald's, ŷ ± {}·se on the fitted scale (ln of a positive parameter) from the information matrix at the optimum (`--intervals wald`: no profile was searched, so none is plotted; it is the profile interval where the log-likelihood is quadratic).",
                num(CHI2_1_95.sqrt())
            ),
        }
    );
    if fitted.params.len() > 1 {
        let _ = writeln!(
            md,
            "Correlation at the optimum (from the Hessian; condition number of the information {}):\n",
            if fitted.condition.is_finite() {
                format!("{:.3e}", fitted.condition)
            } else {
                "∞".into()
            }
        );
        let _ = writeln!(
            md,
            "| | {} |\n|---|{}",
            fitted
                .params
                .iter()
                .map(|p| format!("`{}`", p.name))
                .collect::<Vec<_>>()
                .join(" | "),
            "---:|".repeat(fitted.params.len())
        );
        for (i, p) in fitted.params.iter().enumerate() {
            let _ = writeln!(
                md,
                "| `{}` | {} |",
                p.name,
                fitted.correlation[i]
                    .iter()
                    .map(|v| if v.is_finite() {
                        format!("{v:.3}")
                    } else {
                        "—".into()
                    })
                    .collect::<Vec<_>>()
                    .join(" | ")
            );
        }
        md.push('\n');
    }
    if !fitted.warnings.is_empty() {
        let _ = writeln!(md, "**Identifiability warnings**\n");
        for w in &fitted.warnings {
            let _ = writeln!(md, "- {w}");
        }
        md.push('\n');
    }
    let l0 = exp0.layout();
    let focus = format!(
        "RMSE {} ({})",
        l0.states[l0.focus].symbol, l0.states[l0.focus].unit
    );
    // The states with a reference: a log's held-out channels, or every state
    // of a simulation (its truth).
    let referenced: Vec<usize> = if exp0.is_replay() {
        exp0.reference_states()
    } else {
        (0..l0.n()).collect()
    };
    let rmse_heads: Vec<String> = referenced
        .iter()
        .map(|&i| format!("RMSE {} ({})", l0.states[i].symbol, l0.states[i].unit))
        .collect();
    let rmse_what = if referenced == [l0.focus] {
        focus.clone()
    } else {
        format!("RMSE of each state ({})", rmse_heads.join(", "))
    };
    let _ = writeln!(
        md,
        "## Before and after\n\nPer {}: the log-likelihood per reading (mean over the seeds), the time-averaged NIS against one run's 95 % band, the runs whose innovations fail Ljung–Box ({LAGS} lags, 5 %), the {rmse_what} against the {} with its 95 % CI over the runs, and the RMS one-sensor-period prediction error of the readings.\n\n| {} | data | parameters | ℓ per reading | NIS | whiteness rejected | {} | RMS prediction error |\n|---|---|---|---:|---|---|{}---:|",
        if exp0.is_replay() { "log" } else { "scenario" },
        if exp0.is_replay() {
            "log's held-out reference"
        } else {
            "truth"
        },
        if exp0.is_replay() { "log" } else { "scenario" },
        rmse_heads.join(" | "),
        "---|".repeat(referenced.len()),
    );
    let mut table = |role: &str, b: &[Row], a: &[Row]| {
        for (rb, ra) in b.iter().zip(a) {
            for (what, r) in [("start", rb), ("identified", ra)] {
                let _ = writeln!(
                    md,
                    "| `{}` | {role} | {what} | {} | {} | {} | {} | {} |",
                    r.scenario,
                    num(r.loglik_per_reading),
                    match r.nis_band {
                        Some((lo, hi)) => format!("{} [{}, {}]", num(r.nis), num(lo), num(hi)),
                        None => num(r.nis),
                    },
                    if r.white.1 == 0 {
                        "—".to_string()
                    } else {
                        format!("{} of {}", r.white.0, r.white.1)
                    },
                    referenced
                        .iter()
                        .map(|&i| {
                            let m = &r.rmse_states[i];
                            if m.half_width.is_finite() {
                                format!("{} ± {}", num(m.mean), num(m.half_width))
                            } else {
                                num(m.mean)
                            }
                        })
                        .collect::<Vec<_>>()
                        .join(" | "),
                    num(r.prediction_rms)
                        + &if r.failed > 0 {
                            format!(" ({} runs failed)", r.failed)
                        } else {
                            String::new()
                        }
                );
            }
        }
    };
    table("fitted", &before, &after);
    if let Some((vb, va)) = &vrows {
        table("**validation**", vb, va);
    }
    md.push('\n');
    if let Some((vb, va)) = &vrows {
        let better = vb
            .iter()
            .zip(va)
            .filter(|(b, a)| a.loglik_per_reading > b.loglik_per_reading)
            .count();
        let (rb, ra): (Vec<f64>, Vec<f64>) = vb
            .iter()
            .zip(va)
            .map(|(b, a)| (b.rmse.mean, a.rmse.mean))
            .unzip();
        let _ = writeln!(
            md,
            "On the {} validation log{}, the identified parameters raise the log-likelihood per reading on {better}, and the mean {focus} over them goes from {} to {} ({:+.1} %).\n",
            vb.len(),
            if vb.len() == 1 { "" } else { "s" },
            num(mean(&rb)),
            num(mean(&ra)),
            100.0 * (mean(&ra) / mean(&rb) - 1.0)
        );
    }
    // Plots: the profiles and the innovations' autocorrelation.
    let mut images = Vec::new();
    // `fit` returns the parameters in the order of `specs`.
    for ((p, profile), spec) in fitted.params.iter().zip(&fitted.profiles).zip(&specs) {
        if profile.is_empty() {
            continue;
        }
        let plot = plots::ProfilePlot {
            title: format!("{name}: profile likelihood of {}", p.name),
            x_label: p.name.clone(),
            y_label: "2·(ℓmax − ℓ), profile".into(),
            points: profile.clone(),
            thresholds: vec![CHI2_1_95],
            value: p.value,
            interval: (p.lo, p.hi),
            log_x: spec.log_scale,
        };
        let svg = plots::draw_profile(&plot, &format!("identify_profile_{}", p.name), &stage)
            .map_err(|e| Failure::Run(anyhow!("{e}")))?;
        images.push(format!("![profile of {}]({svg})", p.name));
    }
    let pooled = |rows: &[Row]| -> (Vec<f64>, usize) {
        let ok: Vec<&Row> = rows
            .iter()
            .filter(|r| r.acf.iter().all(|v| v.is_finite()))
            .collect();
        let n = ok.len().max(1) as f64;
        (
            (0..ACF_LAGS)
                .map(|k| ok.iter().map(|r| r.acf[k]).sum::<f64>() / n)
                .collect(),
            ok.iter().map(|r| r.acf_len).min().unwrap_or(0),
        )
    };
    let ((acf_b, len), (acf_a, _)) = (pooled(&before), pooled(&after));
    if len > 0 {
        let plot = plots::AutocorrelationPlot {
            title: format!("{name}: innovations' autocorrelation (fitted data)"),
            series: vec![("start".into(), acf_b), ("identified".into(), acf_a)],
            band: autocorrelation_band(len),
        };
        let svg = plots::draw_autocorrelation(&plot, "identify_autocorrelation", &stage)
            .map_err(|e| Failure::Run(anyhow!("{e}")))?;
        images.push(format!("![innovations' autocorrelation]({svg})"));
    }
    if !images.is_empty() {
        let _ = writeln!(md, "## Plots\n\n{}\n", images.join("\n\n"));
    }
    let _ = writeln!(
        md,
        "## Using the result\n\n`identified-plant.yaml` is the plant with the identified values: `plant: {{ file: reports/{name}/identified-plant.yaml }}` in an experiment (the path relative to the experiment file), or `estlab replay LOG --plant reports/{name}/identified-plant.yaml`.{}\n",
        if args.with_q {
            format!(
                " The filter's noise scale goes in the experiment: `filter: {{ q_scale: {} }}`.",
                num(*theta.last().unwrap_or(&f64::NAN))
            )
        } else {
            String::new()
        }
    );
    let _ = writeln!(
        md,
        "## Reproduce\n\n```\n{command}\n```\n\nWall time: {:.1} s on {} threads.",
        started.elapsed().as_secs_f64(),
        pool.current_num_threads()
    );
    let write = |file: &str, text: &str| -> Result<(), Failure> {
        let p = stage(file).map_err(|e| Failure::Run(anyhow!("{e}")))?;
        std::fs::write(&p, text).map_err(|e| Failure::Run(anyhow!("{}: {e}", p.display())))
    };
    // The before/after figures of identification.md, machine-readable.
    let rmse_cols: String = referenced
        .iter()
        .map(|&i| {
            let n = l0.states[i].name;
            format!("rmse_{n},rmse_{n}_ci95,")
        })
        .collect();
    let mut checks = format!(
        "log,data,parameters,loglik_per_reading,nis,nis_band_lo,nis_band_hi,whiteness_rejected,whiteness_runs,{rmse_cols}prediction_rms,failed_runs\n"
    );
    let mut check_rows = |role: &str, b: &[Row], a: &[Row]| {
        for (rb, ra) in b.iter().zip(a) {
            for (what, r) in [("start", rb), ("identified", ra)] {
                let v = |x: f64| {
                    if x.is_finite() {
                        x.to_string()
                    } else {
                        String::new()
                    }
                };
                let _ = writeln!(
                    checks,
                    "{},{role},{what},{},{},{},{},{},{},{}{},{}",
                    r.scenario,
                    v(r.loglik_per_reading),
                    v(r.nis),
                    r.nis_band.map_or(String::new(), |b| v(b.0)),
                    r.nis_band.map_or(String::new(), |b| v(b.1)),
                    r.white.0,
                    r.white.1,
                    referenced
                        .iter()
                        .map(|&i| format!(
                            "{},{},",
                            v(r.rmse_states[i].mean),
                            v(r.rmse_states[i].half_width)
                        ))
                        .collect::<String>(),
                    v(r.prediction_rms),
                    r.failed
                );
            }
        }
    };
    check_rows("fitted", &before, &after);
    if let Some((vb, va)) = &vrows {
        check_rows("validation", vb, va);
    }
    write("identification.csv", &csv)?;
    write("identification_checks.csv", &checks)?;
    write("identification.md", &md)?;
    write("identified-plant.yaml", &plant_yaml)?;
    if cancel.load(Ordering::SeqCst) {
        return Err(Failure::Interrupted("nothing was written".into()));
    }
    staging
        .commit(&layout.data, &[])
        .map_err(|e| Failure::Run(anyhow!("committing outputs: {e}")))?;
    if !args.quiet {
        println!("{md}");
        println!("→ {}/identification.md", layout.reports.display());
    }
    Ok(())
}

/// The actuator in the filters' model, where a fit of its fields starts: the
/// first scenario's if the filters know it, else the plant section's (a
/// scenario's unknown actuator is the truth's alone), else the ideal one.
fn filters_actuator(doc: &Value, base: &Path, exp0: &Experiment) -> estlab_sim::actuator::Actuator {
    use estlab_sim::actuator::{Actuator, ActuatorCfg};
    if let Some(a) = exp0.scenarios[0].actuator.filter(|a| a.filters_know) {
        return a;
    }
    let mut d = doc.clone();
    if set_plant_values(&mut d, base, &[]).is_err() {
        return Actuator::IDEAL;
    }
    d.get("plant")
        .and_then(|p| p.get("actuator"))
        .and_then(|a| serde_yaml::from_value::<ActuatorCfg>(a.clone()).ok())
        .and_then(|cfg| Actuator::check(&cfg, "plant.actuator").ok())
        .unwrap_or(Actuator::IDEAL)
}

/// The identified plant as a file: a built-in plant's `plant:` section with
/// the values, or the model file with its parameters replaced (and a fitted
/// actuator as its own `actuator:`).
fn identified_plant(b: &Builder, theta: &[f64], command: &str) -> Result<String, String> {
    let d = b.doc_at(theta)?;
    let mut plant = d.get("plant").cloned().unwrap_or(Value::Null);
    if plant.is_null() || plant.as_mapping().is_some_and(|m| m.is_empty()) {
        plant = serde_yaml::from_str("{ kind: pendulum }").map_err(|e| e.to_string())?;
    }
    let map = plant.as_mapping_mut().ok_or("`plant:` is not a map")?;
    if map.get("kind").is_none() && map.get("file").is_none() {
        map.insert(Value::from("kind"), Value::from("pendulum"));
    }
    let body = if let Some(file) = map.get("file").and_then(Value::as_str) {
        let path = b.base.join(file);
        let text =
            std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        let mut model: Value =
            serde_yaml::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
        let overrides = map
            .get("parameters")
            .and_then(Value::as_mapping)
            .cloned()
            .unwrap_or_default();
        if !overrides.is_empty() {
            let params = model
                .get_mut("parameters")
                .and_then(Value::as_mapping_mut)
                .ok_or_else(|| format!("{}: no parameters", path.display()))?;
            for (k, v) in overrides {
                params.insert(k, v);
            }
        }
        // The fitted actuator goes into the model file's own `actuator:`.
        if let (Some(a), Some(m)) = (map.get("actuator"), model.as_mapping_mut()) {
            m.insert(Value::from("actuator"), a.clone());
        }
        model
    } else {
        plant
    };
    let yaml = serde_yaml::to_string(&body).map_err(|e| e.to_string())?;
    Ok(format!(
        "# The plant with its parameters identified from data by\n#   {command}\n# (reports/<name>/identification.md has the intervals and the checks).\n{yaml}"
    ))
}
