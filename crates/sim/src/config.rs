//! Experiment files: the YAML schema ([`ExperimentFile`]), its validation, and the
//! typed, checked [`Experiment`] that the runner consumes.
//!
//! *Parse, don't validate*: [`load`] either returns an [`Experiment`] whose
//! invariants hold (positive finite rates, a sensor period that is a whole number
//! of filter steps, positive-definite covariances, known estimators, events inside
//! the run, …) or a [`ConfigError`] listing **every** problem it found, each with
//! the file, line and column, the field path, what was found and what is allowed.
//! Nothing downstream re-checks.
//!
//! Defaults are those of `shared/DOMAIN.md`; a file states only what it changes.

use crate::registry::{EstimatorKind, Registry};
use estlab_model::PendulumParams;
use nalgebra::{Cholesky, Matrix2, Vector2};
use serde::Deserialize;
use std::fmt;
use std::path::{Path, PathBuf};

/// The most rows (`runs × scenarios × estimators × steps`) one experiment may
/// write to `runs.parquet`: about 2.5 GB of Parquet, 15 GB in memory if read back
/// whole. Larger studies should be split with `--shard`.
pub const MAX_ROWS: u64 = 100_000_000;

// ---------------------------------------------------------------------------
// The file as written
// ---------------------------------------------------------------------------

/// One experiment file, as written. Every field but `description` and `scenarios`
/// has a default.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentFile {
    /// One or two sentences shown by `estlab list`.
    pub description: String,
    /// Monte-Carlo runs per scenario (default 100).
    #[serde(default = "defaults::runs")]
    pub runs: u64,
    /// Base seed; run `i` uses seed `seed + i` (default 2026).
    #[serde(default = "defaults::seed")]
    pub seed: u64,
    /// Simulated time per run in seconds (default 10).
    #[serde(default = "defaults::duration")]
    pub duration_s: f64,
    /// Filter/controller and sensor rates.
    #[serde(default)]
    pub rates: RatesCfg,
    /// The true plant.
    #[serde(default)]
    pub plant: PlantCfg,
    /// Process and measurement noise of the truth.
    #[serde(default)]
    pub noise: NoiseCfg,
    /// The filters' prior, from which the initial truth is drawn.
    #[serde(default)]
    pub prior: PriorCfg,
    /// The PD controller.
    #[serde(default)]
    pub controller: ControllerCfg,
    /// Settings shared by every filter.
    #[serde(default)]
    pub filter: FilterCfg,
    /// The estimators to compare (default: all four).
    #[serde(default = "defaults::estimators")]
    pub estimators: Vec<EstimatorCfg>,
    /// Optional parameter sweep, expanded into one estimator per value.
    #[serde(default)]
    pub sweep: Option<SweepCfg>,
    /// The scenarios; each runs every estimator on the same random numbers.
    pub scenarios: Vec<ScenarioCfg>,
}

/// Rates in Hz.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RatesCfg {
    /// Filter and controller rate (default 50 Hz).
    pub filter_hz: f64,
    /// Sensor rate (default 10 Hz); must divide `filter_hz`.
    pub sensor_hz: f64,
}

impl Default for RatesCfg {
    fn default() -> Self {
        Self {
            filter_hz: 50.0,
            sensor_hz: 10.0,
        }
    }
}

/// Pendulum parameters and the truth integrator.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantCfg {
    /// g (m/s²).
    pub g: f64,
    /// L (m).
    pub length: f64,
    /// m (kg).
    pub mass: f64,
    /// b (1/s).
    pub damping: f64,
    /// RK4 substeps per filter step for the truth (default 10).
    pub substeps: u32,
}

impl Default for PlantCfg {
    fn default() -> Self {
        let p = PendulumParams::default();
        Self {
            g: p.g,
            length: p.length,
            mass: p.mass,
            damping: p.damping,
            substeps: 10,
        }
    }
}

/// Noise of the truth.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NoiseCfg {
    /// Spectral density q of the white angular-acceleration noise (rad²/s³).
    pub q: f64,
    /// Standard deviation of the angle sensor (rad).
    pub sigma_z: f64,
}

impl Default for NoiseCfg {
    fn default() -> Self {
        Self {
            q: 0.05,
            sigma_z: 0.06,
        }
    }
}

/// A Gaussian prior on `[θ, ω]`: its mean and either standard deviations
/// (a diagonal covariance) or a full covariance.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PriorCfg {
    /// `[θ, ω]` (rad, rad/s).
    #[serde(default = "defaults::prior_mean")]
    pub mean: [f64; 2],
    /// Standard deviations `[σθ, σω]`; exclusive with `cov`.
    #[serde(default)]
    pub std: Option<[f64; 2]>,
    /// Full covariance `[[Pθθ, Pθω], [Pωθ, Pωω]]`; exclusive with `std`.
    #[serde(default)]
    pub cov: Option<[[f64; 2]; 2]>,
}

impl Default for PriorCfg {
    fn default() -> Self {
        Self {
            mean: defaults::prior_mean(),
            std: None,
            cov: None,
        }
    }
}

/// `u = clip(−kp·θ̂ − kd·ω̂, ±torque_limit)`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerCfg {
    /// N·m/rad (default 30).
    pub kp: f64,
    /// N·m·s/rad (default 8).
    pub kd: f64,
    /// N·m (default 15).
    pub torque_limit: f64,
}

impl Default for ControllerCfg {
    fn default() -> Self {
        Self {
            kp: 30.0,
            kd: 8.0,
            torque_limit: 15.0,
        }
    }
}

/// Shared filter settings.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FilterCfg {
    /// Filter `Q = q_scale · Q_true` (default 4).
    pub q_scale: f64,
}

impl Default for FilterCfg {
    fn default() -> Self {
        Self { q_scale: 4.0 }
    }
}

/// One estimator entry: a registry name and the parameters it takes. Written
/// either as the bare name (`- ukf`) or as a map (`- { name: ukf, alpha: 0.5 }`).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
#[serde(remote = "Self")]
pub struct EstimatorCfg {
    /// Registry name: `ekf-analytic`, `ekf-fd`, `ukf`, `naive-diff`.
    pub name: String,
    /// Name in the outputs (default: `name`); needed to run one estimator twice.
    #[serde(default)]
    pub label: Option<String>,
    /// Overrides `filter.q_scale` for this estimator.
    #[serde(default)]
    pub q_scale: Option<f64>,
    /// `ekf-fd` only: `central` (default) or `forward`.
    #[serde(default)]
    pub scheme: Option<String>,
    /// `ukf` only: α (default 1).
    #[serde(default)]
    pub alpha: Option<f64>,
    /// `ukf` only: β (default 2).
    #[serde(default)]
    pub beta: Option<f64>,
    /// `ukf` only: κ (default 3 − n).
    #[serde(default)]
    pub kappa: Option<f64>,
}

impl<'de> Deserialize<'de> for EstimatorCfg {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = EstimatorCfg;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("an estimator name or a map with `name` and its parameters")
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<EstimatorCfg, E> {
                Ok(EstimatorCfg::named(v))
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                map: A,
            ) -> Result<EstimatorCfg, A::Error> {
                EstimatorCfg::deserialize(serde::de::value::MapAccessDeserializer::new(map))
            }
        }
        d.deserialize_any(V)
    }
}

impl EstimatorCfg {
    fn named(name: &str) -> Self {
        Self {
            name: name.into(),
            label: None,
            q_scale: None,
            scheme: None,
            alpha: None,
            beta: None,
            kappa: None,
        }
    }
}

/// A sweep over a filter parameter: every model-based estimator is run once per
/// value, labelled `<name>@q<value>`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepCfg {
    /// The `q_scale` values.
    pub q_scale: Vec<f64>,
}

/// A named scenario: the events that make it differ from the nominal run.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioCfg {
    /// Lower-case letters, digits, `-` and `_`; used in file names.
    pub name: String,
    /// What the scenario tests.
    #[serde(default)]
    pub description: Option<String>,
    /// The events (none: the nominal run). Written as one-key maps
    /// (`- kick: {…}`), which serde_yaml reads through `singleton_map_recursive`.
    #[serde(default, with = "serde_yaml::with::singleton_map_recursive")]
    pub events: Vec<EventCfg>,
}

/// A scenario event. Written as a one-key map, e.g. `- kick: { t: 6.0, delta_omega: 2.2 }`.
#[derive(Debug, Clone, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EventCfg {
    /// Add `delta_omega` (rad/s) to the truth's ω when time reaches `t` (s). The
    /// filters are not told.
    Kick(KickCfg),
    /// No measurement arrives for `start ≤ t < end` (s).
    Dropout(DropoutCfg),
    /// The truth's parameters differ from the filters' (which keep `plant`).
    ModelMismatch(MismatchCfg),
    /// The prior (and so the initial truth) differs from `prior`.
    Initial(PriorPatchCfg),
    /// The real sensor differs from the nominal one the filters assume.
    Sensor(SensorCfg),
}

/// See [`EventCfg::Kick`].
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KickCfg {
    /// Time of the kick (s).
    pub t: f64,
    /// Added angular velocity (rad/s).
    pub delta_omega: f64,
}

/// See [`EventCfg::Dropout`].
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DropoutCfg {
    /// Start (s), inclusive.
    pub start: f64,
    /// End (s), exclusive.
    pub end: f64,
}

/// See [`EventCfg::ModelMismatch`]: the truth's values.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MismatchCfg {
    /// True L (m).
    #[serde(default)]
    pub length: Option<f64>,
    /// True m (kg).
    #[serde(default)]
    pub mass: Option<f64>,
    /// True b (1/s).
    #[serde(default)]
    pub damping: Option<f64>,
}

/// See [`EventCfg::Initial`].
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PriorPatchCfg {
    /// Prior mean `[θ, ω]`.
    #[serde(default)]
    pub mean: Option<[f64; 2]>,
    /// Prior standard deviations.
    #[serde(default)]
    pub std: Option<[f64; 2]>,
    /// Prior covariance.
    #[serde(default)]
    pub cov: Option<[[f64; 2]; 2]>,
}

/// See [`EventCfg::Sensor`].
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorCfg {
    /// Real sensor rate (Hz); must divide the filter rate.
    #[serde(default)]
    pub rate_hz: Option<f64>,
    /// Real noise standard deviation (rad).
    #[serde(default)]
    pub sigma: Option<f64>,
    /// Constant bias added to every reading (rad).
    #[serde(default)]
    pub bias: Option<f64>,
    /// Probability that a reading is an outlier.
    #[serde(default)]
    pub outlier_prob: Option<f64>,
    /// Standard deviation of an outlier's error (rad).
    #[serde(default)]
    pub outlier_sigma: Option<f64>,
}

mod defaults {
    use super::EstimatorCfg;
    pub fn runs() -> u64 {
        100
    }
    pub fn seed() -> u64 {
        2026
    }
    pub fn duration() -> f64 {
        10.0
    }
    pub fn prior_mean() -> [f64; 2] {
        [0.1, 0.0]
    }
    pub fn estimators() -> Vec<EstimatorCfg> {
        ["ekf-analytic", "ekf-fd", "ukf", "naive-diff"]
            .into_iter()
            .map(EstimatorCfg::named)
            .collect()
    }
}

/// Default prior standard deviations `[σθ, σω]`.
pub const DEFAULT_PRIOR_STD: [f64; 2] = [0.1, 0.5];

// ---------------------------------------------------------------------------
// The checked experiment
// ---------------------------------------------------------------------------

/// A Gaussian prior with a positive-definite covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prior {
    /// `x̂₀`.
    pub mean: Vector2<f64>,
    /// `P₀`.
    pub cov: Matrix2<f64>,
}

/// The real sensor of a scenario.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sensor {
    /// A reading arrives on steps `k` with `k % every == 0` (outside dropouts).
    pub every: u64,
    /// Noise standard deviation (rad).
    pub sigma: f64,
    /// Bias (rad).
    pub bias: f64,
    /// Outlier probability.
    pub outlier_prob: f64,
    /// Outlier standard deviation (rad).
    pub outlier_sigma: f64,
}

/// A checked scenario, in steps.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Name (safe for file names).
    pub name: String,
    /// Description.
    pub description: String,
    /// The truth's parameters.
    pub truth: PendulumParams,
    /// The filters' prior and the distribution of the initial truth.
    pub prior: Prior,
    /// The real sensor.
    pub sensor: Sensor,
    /// `(step, Δω)`: the kick is added to `x_step` (time `step·dt` reached).
    pub kicks: Vec<(u64, f64)>,
    /// `[start, end)` step ranges without measurements, sorted, disjoint.
    pub dropouts: Vec<(u64, u64)>,
}

impl Scenario {
    /// Whether a reading arrives at step `k`.
    pub fn measures_at(&self, k: u64) -> bool {
        k.is_multiple_of(self.sensor.every)
            && !self.dropouts.iter().any(|&(a, b)| (a..b).contains(&k))
    }

    /// The step of the first disturbance (kick or dropout start), if any: the
    /// boundary of the metric windows.
    pub fn disturbance_step(&self) -> Option<u64> {
        self.kicks
            .iter()
            .map(|k| k.0)
            .chain(self.dropouts.iter().map(|d| d.0))
            .min()
    }
}

/// A checked estimator entry.
#[derive(Debug, Clone, PartialEq)]
pub struct EstimatorSpec {
    /// Name in the outputs.
    pub label: String,
    /// What to build.
    pub kind: EstimatorKind,
    /// `Q = q_scale · Q_true`.
    pub q_scale: f64,
}

/// A checked experiment: every invariant holds.
#[derive(Debug, Clone, PartialEq)]
pub struct Experiment {
    /// From the file name.
    pub name: String,
    /// Description.
    pub description: String,
    /// Monte-Carlo runs.
    pub runs: u64,
    /// Base seed.
    pub seed: u64,
    /// Steps per run.
    pub steps: u64,
    /// Filter step (s).
    pub dt: f64,
    /// RK4 substeps of the truth.
    pub substeps: u32,
    /// What the filters believe about the plant.
    pub plant: PendulumParams,
    /// Spectral density of the truth's process noise.
    pub q: f64,
    /// The nominal sensor standard deviation, which the filters assume (R = σ²).
    pub sigma_z: f64,
    /// Controller gains and limit.
    pub kp: f64,
    /// Derivative gain.
    pub kd: f64,
    /// Torque limit (N·m).
    pub torque_limit: f64,
    /// The estimators.
    pub estimators: Vec<EstimatorSpec>,
    /// The scenarios.
    pub scenarios: Vec<Scenario>,
}

impl Experiment {
    /// Rows this experiment writes to `runs.parquet`.
    pub fn rows(&self) -> u64 {
        self.runs
            .saturating_mul(self.scenarios.len() as u64)
            .saturating_mul(self.estimators.len() as u64)
            .saturating_mul(self.steps)
    }

    /// Seed of run `i`.
    pub fn run_seed(&self, run: u64) -> u64 {
        self.seed.wrapping_add(run)
    }

    /// Time of step `k` (s).
    pub fn time(&self, k: u64) -> f64 {
        k as f64 * self.dt
    }
}

// ---------------------------------------------------------------------------
// Errors
// ---------------------------------------------------------------------------

/// One problem in an experiment file.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    /// 1-based line, where known.
    pub line: Option<usize>,
    /// 1-based column, where known.
    pub column: Option<usize>,
    /// Field path, e.g. `rates.sensor_hz` or `scenarios[0].events[1]`.
    pub path: String,
    /// What was found and what is allowed.
    pub message: String,
}

/// Everything wrong with one experiment file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub struct ConfigError {
    /// The file.
    pub file: PathBuf,
    /// The problems, in file order where known.
    pub problems: Vec<Problem>,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, p) in self.problems.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, "{}", self.file.display())?;
            if let Some(line) = p.line {
                write!(f, ":{line}")?;
                if let Some(col) = p.column {
                    write!(f, ":{col}")?;
                }
            }
            if p.path.is_empty() {
                write!(f, ": {}", p.message)?;
            } else {
                write!(f, ": {}: {}", p.path, p.message)?;
            }
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------
// Loading
// ---------------------------------------------------------------------------

/// Reads, parses and validates an experiment file. The experiment is named after
/// the file stem.
pub fn load(path: &Path, registry: &Registry) -> Result<Experiment, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
        file: path.to_path_buf(),
        problems: vec![Problem {
            line: None,
            column: None,
            path: String::new(),
            message: format!("cannot read the file: {e}"),
        }],
    })?;
    let name = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    parse(&name, &text, registry).map_err(|problems| ConfigError {
        file: path.to_path_buf(),
        problems,
    })
}

/// Parses and validates experiment text; `name` names the experiment.
pub fn parse(name: &str, text: &str, registry: &Registry) -> Result<Experiment, Vec<Problem>> {
    let file: ExperimentFile = serde_yaml::from_str(text).map_err(|e| vec![yaml_problem(&e)])?;
    let mut v = Validator {
        text,
        problems: Vec::new(),
    };
    let experiment = v.experiment(name, file, registry);
    if v.problems.is_empty() {
        Ok(experiment)
    } else {
        v.problems.sort_by_key(|p| p.line.unwrap_or(usize::MAX));
        Err(v.problems)
    }
}

fn yaml_problem(e: &serde_yaml::Error) -> Problem {
    let loc = e.location();
    // serde_yaml's message reads "path: message at line L column C"; the location is
    // reported separately, so strip the suffix.
    let msg = strip_location(&e.to_string());
    let (path, message) = match msg.split_once(": ") {
        Some((p, m)) if !p.contains(' ') && !p.is_empty() => (p.to_string(), m.to_string()),
        _ => (String::new(), msg),
    };
    let message = message.replace("expected one of", "allowed:");
    Problem {
        line: loc.as_ref().map(|l| l.line()),
        column: loc.as_ref().map(|l| l.column()),
        path,
        message,
    }
}

/// Removes serde_yaml's ` at line L column C` (reported separately) from a message.
fn strip_location(msg: &str) -> String {
    let Some(i) = msg.find(" at line ") else {
        return msg.to_string();
    };
    let rest = &msg[i + " at line ".len()..];
    let digits = |s: &str| s.len() - s.trim_start_matches(|c: char| c.is_ascii_digit()).len();
    let n = digits(rest);
    let Some(after) = rest[n..].strip_prefix(" column ") else {
        return msg.to_string();
    };
    let m = digits(after);
    format!("{}{}", &msg[..i], &after[m..])
}

struct Validator<'a> {
    text: &'a str,
    problems: Vec<Problem>,
}

/// Whether a name is safe to use as a file name component.
pub fn is_safe_name(s: &str) -> bool {
    !s.is_empty()
        && s.len() <= 64
        && s.bytes().all(|b| {
            b.is_ascii_lowercase()
                || b.is_ascii_digit()
                || b == b'-'
                || b == b'_'
                || b == b'.'
                || b == b'@'
        })
        && !s.starts_with('.')
        && !s.contains("..")
}

impl Validator<'_> {
    fn problem(&mut self, path: &str, message: impl Into<String>) {
        let (line, column) =
            locate(self.text, path).map_or((None, None), |(l, c)| (Some(l), Some(c)));
        self.problems.push(Problem {
            line,
            column,
            path: path.to_string(),
            message: message.into(),
        });
    }

    /// A positive finite number, or a problem.
    fn positive(&mut self, path: &str, v: f64, unit: &str) -> bool {
        if v.is_finite() && v > 0.0 {
            true
        } else {
            self.problem(
                path,
                format!("{v}{unit} is not allowed: a positive finite number is required"),
            );
            false
        }
    }

    fn non_negative(&mut self, path: &str, v: f64, unit: &str) -> bool {
        if v.is_finite() && v >= 0.0 {
            true
        } else {
            self.problem(
                path,
                format!("{v}{unit} is not allowed: a finite number ≥ 0 is required"),
            );
            false
        }
    }

    fn finite(&mut self, path: &str, v: f64) -> bool {
        if v.is_finite() {
            true
        } else {
            self.problem(
                path,
                format!("{v} is not allowed: a finite number is required"),
            );
            false
        }
    }

    /// Steps per sensor reading for a sensor rate, or a problem.
    fn sensor_every(&mut self, path: &str, filter_hz: f64, sensor_hz: f64) -> u64 {
        if !(self.positive(path, sensor_hz, " Hz") && filter_hz.is_finite() && filter_hz > 0.0) {
            return 1;
        }
        let ratio = filter_hz / sensor_hz;
        let every = ratio.round();
        if every < 1.0 || (ratio - every).abs() > 1e-9 * ratio.max(1.0) {
            self.problem(
                path,
                format!(
                    "{sensor_hz} Hz does not divide the filter rate of {filter_hz} Hz (allowed: {filter_hz}/k Hz for a whole k ≥ 1, e.g. {})",
                    divisors_hint(filter_hz)
                ),
            );
            return 1;
        }
        every as u64
    }

    fn prior(
        &mut self,
        path: &str,
        mean: [f64; 2],
        std: Option<[f64; 2]>,
        cov: Option<[[f64; 2]; 2]>,
    ) -> Prior {
        for (i, m) in mean.iter().enumerate() {
            self.finite(&format!("{path}.mean[{i}]"), *m);
        }
        let cov = match (std, cov) {
            (Some(_), Some(_)) => {
                self.problem(path, "give either `std` or `cov`, not both");
                Matrix2::identity()
            }
            (Some(s), None) => {
                for (i, v) in s.iter().enumerate() {
                    self.positive(&format!("{path}.std[{i}]"), *v, "");
                }
                Matrix2::new(s[0] * s[0], 0.0, 0.0, s[1] * s[1])
            }
            (None, Some(c)) => {
                let m = Matrix2::new(c[0][0], c[0][1], c[1][0], c[1][1]);
                if !m.iter().all(|v| v.is_finite())
                    || m != m.transpose()
                    || Cholesky::new(m).is_none()
                {
                    self.problem(
                        &format!("{path}.cov"),
                        format!(
                            "{c:?} is not a symmetric positive-definite covariance (need Pθθ > 0, Pθω = Pωθ, Pθθ·Pωω > Pθω²)"
                        ),
                    );
                }
                m
            }
            (None, None) => {
                let s = DEFAULT_PRIOR_STD;
                Matrix2::new(s[0] * s[0], 0.0, 0.0, s[1] * s[1])
            }
        };
        Prior {
            mean: Vector2::new(mean[0], mean[1]),
            cov,
        }
    }

    fn experiment(&mut self, name: &str, f: ExperimentFile, registry: &Registry) -> Experiment {
        if !is_safe_name(name) {
            self.problem("", format!("the file name `{name}` is not a safe experiment name (lower-case letters, digits, `-`, `_`)"));
        }
        if f.description.trim().is_empty() {
            self.problem(
                "description",
                "is empty: say in a sentence what the experiment shows",
            );
        }
        if f.runs == 0 {
            self.problem("runs", "0 is not allowed: at least 1 run is required");
        }
        self.positive("duration_s", f.duration_s, " s");
        self.positive("rates.filter_hz", f.rates.filter_hz, " Hz");
        let every = self.sensor_every("rates.sensor_hz", f.rates.filter_hz, f.rates.sensor_hz);
        let dt = if f.rates.filter_hz > 0.0 {
            1.0 / f.rates.filter_hz
        } else {
            1.0
        };
        let steps = if f.duration_s.is_finite() && f.duration_s > 0.0 && f.rates.filter_hz > 0.0 {
            (f.duration_s * f.rates.filter_hz).round().max(1.0) as u64
        } else {
            1
        };
        self.positive("plant.g", f.plant.g, " m/s²");
        self.positive("plant.length", f.plant.length, " m");
        self.positive("plant.mass", f.plant.mass, " kg");
        self.non_negative("plant.damping", f.plant.damping, " 1/s");
        if f.plant.substeps == 0 {
            self.problem(
                "plant.substeps",
                "0 is not allowed: at least 1 RK4 substep is required",
            );
        }
        self.non_negative("noise.q", f.noise.q, " rad²/s³");
        self.positive("noise.sigma_z", f.noise.sigma_z, " rad");
        self.finite("controller.kp", f.controller.kp);
        self.finite("controller.kd", f.controller.kd);
        self.positive("controller.torque_limit", f.controller.torque_limit, " N·m");
        self.positive("filter.q_scale", f.filter.q_scale, "");
        let prior = self.prior("prior", f.prior.mean, f.prior.std, f.prior.cov);
        let plant = PendulumParams {
            g: f.plant.g,
            length: f.plant.length,
            mass: f.plant.mass,
            damping: f.plant.damping,
        };

        let estimators = self.estimators(&f, registry);
        if f.scenarios.is_empty() {
            self.problem(
                "scenarios",
                "is empty: at least one scenario is required (a nominal one has no events)",
            );
        }
        let nominal_sensor = Sensor {
            every,
            sigma: f.noise.sigma_z,
            bias: 0.0,
            outlier_prob: 0.0,
            outlier_sigma: 0.0,
        };
        let mut scenarios = Vec::new();
        let mut seen = Vec::<String>::new();
        for (i, s) in f.scenarios.iter().enumerate() {
            let path = format!("scenarios[{i}]");
            if !is_safe_name(&s.name) {
                self.problem(&format!("{path}.name"), format!("`{}` is not allowed: use lower-case letters, digits, `-` and `_` (it names files)", s.name));
            }
            if seen.contains(&s.name) {
                self.problem(
                    &format!("{path}.name"),
                    format!(
                        "`{}` is used by two scenarios: names must be unique",
                        s.name
                    ),
                );
            }
            seen.push(s.name.clone());
            scenarios.push(self.scenario(&path, s, &f, dt, steps, plant, prior, nominal_sensor));
        }

        let experiment = Experiment {
            name: name.to_string(),
            description: f.description.trim().to_string(),
            runs: f.runs,
            seed: f.seed,
            steps,
            dt,
            substeps: f.plant.substeps,
            plant,
            q: f.noise.q,
            sigma_z: f.noise.sigma_z,
            kp: f.controller.kp,
            kd: f.controller.kd,
            torque_limit: f.controller.torque_limit,
            estimators,
            scenarios,
        };
        let rows = experiment.rows();
        if rows > MAX_ROWS {
            self.problem(
                "runs",
                format!(
                    "{} runs × {} scenarios × {} estimators × {} steps = {rows} rows exceeds the limit of {MAX_ROWS} rows (≈ {:.0} GB of runs.parquet): reduce runs or duration_s, or split the study with --shard",
                    experiment.runs,
                    experiment.scenarios.len(),
                    experiment.estimators.len(),
                    experiment.steps,
                    rows as f64 * 25.0 / 1e9
                ),
            );
        }
        experiment
    }

    fn estimators(&mut self, f: &ExperimentFile, registry: &Registry) -> Vec<EstimatorSpec> {
        if f.estimators.is_empty() {
            self.problem(
                "estimators",
                format!(
                    "is empty: list at least one of {}",
                    registry.names().join(", ")
                ),
            );
        }
        let mut out = Vec::new();
        for (i, e) in f.estimators.iter().enumerate() {
            let path = format!("estimators[{i}]");
            let Some(entry) = registry.get(&e.name) else {
                self.problem(
                    &format!("{path}.name"),
                    format!(
                        "unknown estimator `{}` (known: {})",
                        e.name,
                        registry.names().join(", ")
                    ),
                );
                continue;
            };
            let q_scale = e.q_scale.unwrap_or(f.filter.q_scale);
            if e.q_scale.is_some() {
                self.positive(&format!("{path}.q_scale"), q_scale, "");
            }
            match entry.parse(e) {
                Ok(kind) => {
                    let label = e.label.clone().unwrap_or_else(|| e.name.clone());
                    match &f.sweep {
                        Some(sweep) if kind.is_model_based() => {
                            for &qs in &sweep.q_scale {
                                out.push(EstimatorSpec {
                                    label: format!("{label}@q{qs}"),
                                    kind: kind.clone(),
                                    q_scale: qs,
                                });
                            }
                        }
                        _ => out.push(EstimatorSpec {
                            label,
                            kind,
                            q_scale,
                        }),
                    }
                }
                Err((field, msg)) => self.problem(&format!("{path}.{field}"), msg),
            }
        }
        if let Some(sweep) = &f.sweep {
            if sweep.q_scale.is_empty() {
                self.problem(
                    "sweep.q_scale",
                    "is empty: list the q_scale values to sweep",
                );
            }
            for (i, v) in sweep.q_scale.iter().enumerate() {
                self.positive(&format!("sweep.q_scale[{i}]"), *v, "");
            }
        }
        let mut labels: Vec<&str> = Vec::new();
        for (i, e) in out.iter().enumerate() {
            if !is_safe_name(&e.label) {
                self.problem(
                    &format!("estimators[{i}].label"),
                    format!(
                        "`{}` is not allowed: use lower-case letters, digits, `-`, `_`, `.`, `@`",
                        e.label
                    ),
                );
            }
            if labels.contains(&e.label.as_str()) {
                self.problem(
                    &format!("estimators[{i}]"),
                    format!(
                        "`{}` appears twice: give one of them a distinct `label`",
                        e.label
                    ),
                );
            }
            labels.push(&e.label);
        }
        out
    }

    #[allow(clippy::too_many_arguments)]
    fn scenario(
        &mut self,
        path: &str,
        s: &ScenarioCfg,
        f: &ExperimentFile,
        dt: f64,
        steps: u64,
        plant: PendulumParams,
        prior: Prior,
        nominal_sensor: Sensor,
    ) -> Scenario {
        let mut sc = Scenario {
            name: s.name.clone(),
            description: s.description.clone().unwrap_or_default(),
            truth: plant,
            prior,
            sensor: nominal_sensor,
            kicks: Vec::new(),
            dropouts: Vec::new(),
        };
        let duration = steps as f64 * dt;
        let to_step = |t: f64| (t / dt - 1e-9).ceil().max(0.0) as u64;
        let mut dropout_times: Vec<(f64, f64, String)> = Vec::new();
        for (j, ev) in s.events.iter().enumerate() {
            let ep = format!("{path}.events[{j}]");
            match ev {
                EventCfg::Kick(k) => {
                    let p = format!("{ep}.kick");
                    self.finite(&format!("{p}.delta_omega"), k.delta_omega);
                    if !(k.t.is_finite() && k.t > 0.0 && k.t < duration) {
                        self.problem(&format!("{p}.t"), format!("{} s is outside the run: allowed 0 < t < duration_s = {duration} s", k.t));
                    } else {
                        sc.kicks.push((to_step(k.t), k.delta_omega));
                    }
                }
                EventCfg::Dropout(d) => {
                    let p = format!("{ep}.dropout");
                    if !(d.start.is_finite()
                        && d.end.is_finite()
                        && 0.0 <= d.start
                        && d.start < d.end
                        && d.end <= duration)
                    {
                        self.problem(&p, format!("[{}, {}) s is not a window inside the run: allowed 0 ≤ start < end ≤ duration_s = {duration} s", d.start, d.end));
                    } else {
                        for (a, b, other) in &dropout_times {
                            if d.start < *b && *a < d.end {
                                self.problem(&p, format!("[{}, {}) s overlaps the dropout [{a}, {b}) s of {other}: merge them into one window", d.start, d.end));
                            }
                        }
                        dropout_times.push((d.start, d.end, ep.clone()));
                        sc.dropouts.push((to_step(d.start), to_step(d.end)));
                    }
                }
                EventCfg::ModelMismatch(m) => {
                    let p = format!("{ep}.model_mismatch");
                    if let Some(v) = m.length {
                        self.positive(&format!("{p}.length"), v, " m");
                        sc.truth.length = v;
                    }
                    if let Some(v) = m.mass {
                        self.positive(&format!("{p}.mass"), v, " kg");
                        sc.truth.mass = v;
                    }
                    if let Some(v) = m.damping {
                        self.non_negative(&format!("{p}.damping"), v, " 1/s");
                        sc.truth.damping = v;
                    }
                }
                EventCfg::Initial(i) => {
                    let p = format!("{ep}.initial");
                    let mean = i.mean.unwrap_or([prior.mean[0], prior.mean[1]]);
                    let (std, cov) = match (i.std, i.cov) {
                        (None, None) => {
                            let c = prior.cov;
                            (None, Some([[c[(0, 0)], c[(0, 1)]], [c[(1, 0)], c[(1, 1)]]]))
                        }
                        other => other,
                    };
                    sc.prior = self.prior(&p, mean, std, cov);
                }
                EventCfg::Sensor(c) => {
                    let p = format!("{ep}.sensor");
                    if let Some(r) = c.rate_hz {
                        sc.sensor.every =
                            self.sensor_every(&format!("{p}.rate_hz"), f.rates.filter_hz, r);
                    }
                    if let Some(v) = c.sigma {
                        self.positive(&format!("{p}.sigma"), v, " rad");
                        sc.sensor.sigma = v;
                    }
                    if let Some(v) = c.bias {
                        self.finite(&format!("{p}.bias"), v);
                        sc.sensor.bias = v;
                    }
                    if let Some(v) = c.outlier_prob {
                        if !(0.0..=1.0).contains(&v) {
                            self.problem(
                                &format!("{p}.outlier_prob"),
                                format!("{v} is not a probability: allowed 0 ≤ p ≤ 1"),
                            );
                        }
                        sc.sensor.outlier_prob = v;
                    }
                    if let Some(v) = c.outlier_sigma {
                        self.non_negative(&format!("{p}.outlier_sigma"), v, " rad");
                        sc.sensor.outlier_sigma = v;
                    }
                    if sc.sensor.outlier_prob > 0.0 && sc.sensor.outlier_sigma == 0.0 {
                        self.problem(
                            &format!("{p}.outlier_sigma"),
                            "is required (> 0) when outlier_prob > 0",
                        );
                    }
                }
            }
        }
        sc.kicks.sort_by_key(|k| k.0);
        sc.dropouts.sort();
        sc
    }
}

fn divisors_hint(filter_hz: f64) -> String {
    let mut v = Vec::new();
    for k in 1..=10u32 {
        let r = filter_hz / f64::from(k);
        if (r - r.round()).abs() < 1e-9 {
            v.push(format!("{}", r));
        }
        if v.len() == 4 {
            break;
        }
    }
    v.join(", ")
}

/// Best-effort line and column of a field path such as `scenarios[1].events[0].kick.t`
/// in block- or flow-style YAML. Falls back to the nearest ancestor that can be found.
pub fn locate(text: &str, path: &str) -> Option<(usize, usize)> {
    if path.is_empty() {
        return None;
    }
    let lines: Vec<&str> = text.lines().collect();
    // Current search window: [lo, hi) lines, with the parent's indentation.
    let (mut lo, mut hi) = (0usize, lines.len());
    let mut parent_indent: isize = -1;
    let mut found: Option<(usize, usize)> = None;
    for segment in path.split('.') {
        let (key, indices) = split_indices(segment);
        // Find `key:` in the window, deeper than the parent.
        let mut hit = None;
        for (n, line) in lines.iter().enumerate().take(hi).skip(lo) {
            let indent = line.len() - line.trim_start().len();
            let trimmed = line.trim_start().trim_start_matches("- ");
            if (indent as isize) <= parent_indent
                && n > lo
                && !line.trim().is_empty()
                && !line.trim_start().starts_with('#')
            {
                break;
            }
            if let Some(col) = find_key(line, key)
                && (trimmed.starts_with(key)
                    || line[..col].contains('{')
                    || line[..col].trim_end().ends_with(',')
                    || line[..col].trim_end().ends_with('-'))
            {
                hit = Some((n, col, indent));
                break;
            }
        }
        let Some((n, col, indent)) = hit else {
            return found;
        };
        found = Some((n + 1, col + 1));
        lo = n;
        parent_indent = indent as isize;
        hi = block_end(&lines, n, indent);
        // Descend into list items.
        for idx in indices {
            let mut count = 0usize;
            let mut item = None;
            for (m, line) in lines.iter().enumerate().take(hi).skip(lo + 1) {
                if line.trim_start().starts_with("- ") || line.trim() == "-" {
                    if count == idx {
                        item = Some(m);
                        break;
                    }
                    count += 1;
                }
            }
            let Some(m) = item else { return found };
            let ind = lines[m].len() - lines[m].trim_start().len();
            found = Some((m + 1, ind + 1));
            lo = m;
            hi = item_end(&lines, m, ind);
            parent_indent = ind as isize - 1;
        }
    }
    found
}

fn split_indices(segment: &str) -> (&str, Vec<usize>) {
    let key_end = segment.find('[').unwrap_or(segment.len());
    let idx = segment[key_end..]
        .split(['[', ']'])
        .filter(|s| !s.is_empty())
        .filter_map(|s| s.parse().ok())
        .collect();
    (&segment[..key_end], idx)
}

fn find_key(line: &str, key: &str) -> Option<usize> {
    let pat = format!("{key}:");
    let mut start = 0;
    while let Some(i) = line[start..].find(&pat) {
        let at = start + i;
        let before = line[..at].chars().last();
        if before.is_none_or(|c| !(c.is_alphanumeric() || c == '_')) {
            return Some(at);
        }
        start = at + pat.len();
    }
    None
}

fn block_end(lines: &[&str], n: usize, indent: usize) -> usize {
    for (m, line) in lines.iter().enumerate().skip(n + 1) {
        if line.trim().is_empty() || line.trim_start().starts_with('#') {
            continue;
        }
        let ind = line.len() - line.trim_start().len();
        // A list may sit at the same indentation as its key.
        if ind < indent || (ind == indent && !line.trim_start().starts_with('-')) {
            return m;
        }
    }
    lines.len()
}

fn item_end(lines: &[&str], m: usize, indent: usize) -> usize {
    for (k, line) in lines.iter().enumerate().skip(m + 1) {
        if line.trim().is_empty() || line.trim_start().starts_with('#') {
            continue;
        }
        let ind = line.len() - line.trim_start().len();
        if ind <= indent {
            return k;
        }
    }
    lines.len()
}
