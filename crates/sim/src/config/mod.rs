//! Experiment files: the YAML schema ([`ExperimentFile`]), its validation, and the
//! typed, checked [`Experiment`] that the runner consumes.
//!
//! *Parse, don't validate*: [`load`] either returns an [`Experiment`] whose
//! invariants hold (positive finite rates, sensor periods that are whole numbers
//! of filter steps, positive-definite covariances, known estimators, events inside
//! the run, …) or a [`ConfigError`] listing **every** problem it found, each with
//! the file, line and column, the field path, what was found and what is allowed.
//! Nothing downstream re-checks.
//!
//! The plant is chosen with `plant: { kind: … }` (default `pendulum`); its
//! `plant`, `noise` and `controller` sections are read by the plant's own module
//! ([`crate::plants`]). Defaults are documented in `docs/`; a file states only
//! what it changes.

pub mod sweep;
mod validate;

pub use crate::problems::{Problem, locate};
pub use validate::{builtin_plant_file, check_model_text, check_model_text_with, is_safe_name};

use crate::plants::{PlantSpec, Truth};
use crate::registry::Registry;
use estlab_estimators::Params;
use serde::Deserialize;
use std::any::Any;
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Arc;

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
    /// Time left out of the analysis averages `rmse_state_a` and `spread_a`
    /// (DAPPER's `BurnIn`): they average the steps with a reading at
    /// `t > burn_in_s` (default 0 s).
    #[serde(default)]
    pub burn_in_s: f64,
    /// A NEES above this ends a run as the estimator's divergence (default
    /// 10⁶; `.inf`: never, for deterministic systems whose filters are judged
    /// by their error alone, as DAPPER's benchmarks are).
    #[serde(default)]
    pub divergence_nees: Option<f64>,
    /// Measure each estimator's wall time per observation cycle into
    /// `reports/<name>/timing.md` (default false): a measurement of this
    /// machine, kept out of the outputs that are bit-identical run to run.
    #[serde(default)]
    pub timing: bool,
    /// Filter/controller and sensor rates.
    #[serde(default)]
    pub rates: RatesCfg,
    /// The plant: `kind` (default `pendulum`) and its parameters.
    #[serde(default)]
    pub plant: Option<serde_yaml::Value>,
    /// Process and measurement noise of the truth (fields depend on the plant).
    #[serde(default)]
    pub noise: Option<serde_yaml::Value>,
    /// The filters' prior, from which the initial truth is drawn.
    #[serde(default)]
    pub prior: PriorCfg,
    /// The controller (fields depend on the plant).
    #[serde(default)]
    pub controller: Option<serde_yaml::Value>,
    /// Settings shared by every filter.
    #[serde(default)]
    pub filter: FilterCfg,
    /// The estimators to compare (default: all four).
    #[serde(default = "defaults::estimators")]
    pub estimators: Vec<EstimatorCfg>,
    /// The label the paired comparisons are made against (default: the first
    /// estimator).
    #[serde(default)]
    pub baseline: Option<String>,
    /// The model-free reference whose cost the verdict states (default: the
    /// first `naive-diff`, if any).
    #[serde(default)]
    pub reference: Option<String>,
    /// Optional parameter sweep, expanded into one estimator per value.
    #[serde(default)]
    pub sweep: Option<SweepCfg>,
    /// A published table to set the results beside (summary.md prints both).
    #[serde(default)]
    pub published: Option<PublishedCfg>,
    /// The scenarios; each runs every estimator on the same random numbers.
    pub scenarios: Vec<ScenarioCfg>,
}

/// `published:` — values from the literature for some estimators, to be
/// printed beside estlab's.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PublishedCfg {
    /// Where the values come from, in words (paper, table, tool and version).
    pub source: String,
    /// The metric they are values of (a column of `metrics.parquet`, e.g.
    /// `rmse_state_a`).
    pub metric: String,
    /// Estimator label → published value.
    pub values: serde_yaml::Mapping,
}

/// A checked `published:` section.
#[derive(Debug, Clone, PartialEq)]
pub struct Published {
    /// Where the values come from.
    pub source: String,
    /// The metric.
    pub metric: String,
    /// `(estimator index, value)`, in the file's order.
    pub values: Vec<(usize, f64)>,
}

/// Rates in Hz.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RatesCfg {
    /// Filter and controller rate (default 50 Hz).
    pub filter_hz: f64,
    /// Rate of every sensor (default 10 Hz); must divide `filter_hz`.
    pub sensor_hz: f64,
    /// Per-sensor rates by sensor name, overriding `sensor_hz`.
    pub sensors: Option<serde_yaml::Mapping>,
}

impl Default for RatesCfg {
    fn default() -> Self {
        Self {
            filter_hz: 50.0,
            sensor_hz: 10.0,
            sensors: None,
        }
    }
}

/// A Gaussian prior: its mean and either standard deviations (a diagonal
/// covariance) or a full covariance, in the plant's state order.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PriorCfg {
    /// The mean (default: the plant's).
    #[serde(default)]
    pub mean: Option<Vec<f64>>,
    /// Standard deviations; exclusive with `cov`.
    #[serde(default)]
    pub std: Option<Vec<f64>>,
    /// Full covariance (rows); exclusive with `std`.
    #[serde(default)]
    pub cov: Option<Vec<Vec<f64>>>,
}

/// Shared filter settings.
#[derive(Debug, Clone, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct FilterCfg {
    /// Filter `Q = q_scale · Q_true` (default: 4 for the built-in plants, a
    /// model file's own `q_scale`, else 1).
    pub q_scale: Option<f64>,
}

/// One estimator entry: a registry name and the parameters it takes. Written
/// either as the bare name (`- ukf`) or as a map (`- { name: ukf, alpha: 0.5 }`);
/// every key besides `name`, `label`, `q_scale` and `r_scale` is a parameter
/// that the estimator reads itself.
#[derive(Debug, Clone, Deserialize)]
#[serde(remote = "Self")]
pub struct EstimatorCfg {
    /// Registry name: `ekf-analytic`, `ekf-fd`, `ukf`, `naive-diff`, ….
    pub name: String,
    /// Name in the outputs (default: `name`); needed to run one estimator twice.
    #[serde(default)]
    pub label: Option<String>,
    /// Overrides `filter.q_scale` for this estimator.
    #[serde(default)]
    pub q_scale: Option<f64>,
    /// The filter's `R = r_scale · R_plant` (default 1; `estlab tune
    /// --params q,r` chooses it).
    #[serde(default)]
    pub r_scale: Option<f64>,
    /// The estimator's own parameters, in file order.
    #[serde(flatten)]
    pub params: serde_yaml::Mapping,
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
            r_scale: None,
            params: serde_yaml::Mapping::new(),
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
    /// A recorded run to replay instead of simulating (`docs/replay.md`).
    #[serde(default)]
    pub log: Option<crate::log::LogCfg>,
    /// Fields of this scenario (by path) and the values to sweep them over:
    /// one scenario per combination ([`sweep`](self::sweep)).
    #[serde(default)]
    pub sweep: Option<serde_yaml::Mapping>,
    /// This scenario's actuator, in place of the plant section's
    /// (docs/actuator.md).
    #[serde(default)]
    pub actuator: Option<crate::actuator::ActuatorCfg>,
}

/// A scenario event. Written as a one-key map, e.g. `- kick: { t: 6.0, delta_omega: 2.2 }`.
#[derive(Debug, Clone, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EventCfg {
    /// Add `delta_<state>` to the truth's state when time reaches `t` (s). The
    /// filters are not told.
    Kick(serde_yaml::Mapping),
    /// No measurement arrives for `start ≤ t < end` (s).
    Dropout(DropoutCfg),
    /// The truth's parameters differ from the filters' (fields depend on the plant).
    ModelMismatch(serde_yaml::Value),
    /// The prior (and so the initial truth) differs from `prior`.
    Initial(PriorCfg),
    /// A real sensor differs from the nominal one the filters assume.
    Sensor(SensorCfg),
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

/// See [`EventCfg::Sensor`].
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorCfg {
    /// Which sensor (required when the plant has more than one).
    #[serde(default)]
    pub name: Option<String>,
    /// Real sensor rate (Hz); must divide the filter rate.
    #[serde(default)]
    pub rate_hz: Option<f64>,
    /// Real noise standard deviation.
    #[serde(default)]
    pub sigma: Option<f64>,
    /// Constant bias added to every reading.
    #[serde(default)]
    pub bias: Option<f64>,
    /// Probability that a reading is an outlier.
    #[serde(default)]
    pub outlier_prob: Option<f64>,
    /// Standard deviation of an outlier's error.
    #[serde(default)]
    pub outlier_sigma: Option<f64>,
    /// From this time (s) on; before it, the sensor as the events before this
    /// one left it (default: the whole run). Not with `rate_hz`.
    #[serde(default)]
    pub from_t: Option<f64>,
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
    pub fn estimators() -> Vec<EstimatorCfg> {
        ["ekf-analytic", "ekf-fd", "ukf", "naive-diff"]
            .into_iter()
            .map(EstimatorCfg::named)
            .collect()
    }
}

// ---------------------------------------------------------------------------
// The checked experiment
// ---------------------------------------------------------------------------

/// A Gaussian prior with a positive-definite covariance.
#[derive(Debug, Clone, PartialEq)]
pub struct Prior {
    /// `x̂₀` (`n` entries).
    pub mean: Vec<f64>,
    /// `P₀`, row-major (`n × n` entries).
    pub cov: Vec<f64>,
}

/// A real sensor of a scenario (one measurement component).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sensor {
    /// A reading arrives on steps `k` with `k % every == 0` (outside dropouts).
    pub every: u64,
    /// Noise standard deviation.
    pub sigma: f64,
    /// Bias.
    pub bias: f64,
    /// Outlier probability.
    pub outlier_prob: f64,
    /// Outlier standard deviation.
    pub outlier_sigma: f64,
}

/// A kick: `delta` is added to state `state` of the truth at step `step`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kick {
    /// The step whose state receives it (time `step·dt` reached).
    pub step: u64,
    /// The state kicked.
    pub state: usize,
    /// The amount added.
    pub delta: f64,
}

/// A checked scenario, in steps.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Name (safe for file names).
    pub name: String,
    /// Description.
    pub description: String,
    /// The truth's parameters.
    pub truth: Truth,
    /// The filters' prior and the distribution of the initial truth.
    pub prior: Prior,
    /// The real sensors, one per measurement component.
    pub sensors: Vec<Sensor>,
    /// The kicks, sorted by step.
    pub kicks: Vec<Kick>,
    /// Sensors that change during the run: `(from step, sensor, settings)`,
    /// sorted by step (a `sensor` event with `from_t`).
    pub sensor_changes: Vec<(u64, usize, Sensor)>,
    /// `[start, end)` step ranges without measurements, sorted, disjoint.
    pub dropouts: Vec<(u64, u64)>,
    /// Steps of this scenario (`Experiment::steps` unless it replays a log).
    pub steps: u64,
    /// The log it replays, open loop, instead of simulating.
    pub log: Option<std::sync::Arc<crate::log::Log>>,
    /// The actuator between the command and the applied input (`None`: the
    /// plant's limits alone, as before actuators existed).
    pub actuator: Option<crate::actuator::Actuator>,
}

impl Scenario {
    /// Sensor `j`'s settings at step `k` (its last change at or before `k`).
    #[inline]
    pub fn sensor_at(&self, j: usize, k: u64) -> &Sensor {
        self.sensor_changes
            .iter()
            .rev()
            .find(|(step, s, _)| *s == j && *step <= k)
            .map_or(&self.sensors[j], |(_, _, s)| s)
    }

    /// Whether sensor `j` delivers a reading at step `k`.
    pub fn sensor_measures_at(&self, j: usize, k: u64) -> bool {
        k.is_multiple_of(self.sensors[j].every) && !self.in_dropout(k)
    }

    fn in_dropout(&self, k: u64) -> bool {
        self.dropouts.iter().any(|&(a, b)| (a..b).contains(&k))
    }

    /// Whether any reading arrives at step `k`.
    pub fn measures_at(&self, k: u64) -> bool {
        (0..self.sensors.len()).any(|j| self.sensor_measures_at(j, k))
    }

    /// The number of measurement components that arrive at step `k` (the NIS's
    /// degrees of freedom there).
    pub fn readings_at(&self, k: u64) -> usize {
        (0..self.sensors.len())
            .filter(|&j| self.sensor_measures_at(j, k))
            .count()
    }

    /// The step of the first disturbance (kick, dropout start or sensor
    /// change), if any: the boundary of the metric windows.
    pub fn disturbance_step(&self) -> Option<u64> {
        self.kicks
            .iter()
            .map(|k| k.step)
            .chain(self.dropouts.iter().map(|d| d.0))
            .chain(self.sensor_changes.iter().map(|c| c.0))
            .min()
    }
}

/// The registry entry a checked estimator builds from, typed for the
/// experiment's plant (downcast by the runner).
#[derive(Clone)]
pub struct EntryHandle(pub Arc<dyn Any + Send + Sync>);

impl fmt::Debug for EntryHandle {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("EntryHandle")
    }
}

/// A checked estimator entry.
#[derive(Debug, Clone)]
pub struct EstimatorSpec {
    /// Name in the outputs.
    pub label: String,
    /// Registry name.
    pub name: &'static str,
    /// Its parsed parameters.
    pub params: Params,
    /// Whether it uses the model (and so `Q`).
    pub model_based: bool,
    /// Whether it adapts `Q` and `R` (and reports them).
    pub adapts_noise: bool,
    /// Whether its estimates are smoothed (use later readings).
    pub smooths: bool,
    /// `Q = q_scale · Q_true`.
    pub q_scale: f64,
    /// `R = r_scale · R` of the plant's sensors.
    pub r_scale: f64,
    /// What builds it.
    pub entry: EntryHandle,
}

/// Two specs are equal when they name the same entry with the same parameters
/// (builders are not comparable).
impl PartialEq for EstimatorSpec {
    fn eq(&self, o: &Self) -> bool {
        self.label == o.label
            && self.name == o.name
            && self.params == o.params
            && self.model_based == o.model_based
            && self.adapts_noise == o.adapts_noise
            && self.smooths == o.smooths
            && self.q_scale == o.q_scale
            && self.r_scale == o.r_scale
    }
}

/// One logged entry of an adaptive filter's noise covariances.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NoiseEntry {
    /// `Q[(a, b)]`.
    Q(usize, usize),
    /// `R[(i, j)]`.
    R(usize, usize),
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
    /// The analysis averages count the steps after this one
    /// (`burn_in_s / dt`, rounded).
    pub burn_in_steps: u64,
    /// A NEES above this ends a run ([`crate::runner::NEES_DIVERGENCE`] unless set).
    pub divergence_nees: f64,
    /// Whether the runner times the estimators ([`crate::runner::WallTime`]).
    pub timing: bool,
    /// A published table to compare with.
    pub published: Option<Published>,
    /// The plant (what the filters believe, the controller, the noise).
    pub plant: PlantSpec,
    /// The estimators.
    pub estimators: Vec<EstimatorSpec>,
    /// The scenarios.
    pub scenarios: Vec<Scenario>,
    /// Index of the estimator the paired comparisons are made against.
    pub baseline: usize,
    /// Index of the model-free reference whose cost the verdict states.
    pub reference: Option<usize>,
    /// The experiment file's text as it was read (shown in the recordings).
    pub source: Source,
}

/// The text an experiment was parsed from. Its `Debug` form omits the text, so
/// that an experiment's fingerprint (`{exp:?}`) is its resolved fields alone,
/// not its comments and layout.
#[derive(Clone, Default, PartialEq)]
pub struct Source(pub std::sync::Arc<str>);

impl std::fmt::Debug for Source {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Source(..)")
    }
}

impl Experiment {
    /// Whether an estimator adapts its noise covariances: then every trace
    /// carries [`noise_entries`](Self::noise_entries) columns.
    pub fn adapts_noise(&self) -> bool {
        self.estimators.iter().any(|e| e.adapts_noise)
    }

    /// The adapted-noise columns, `(name, which)`: the entries of `Q` in the
    /// layout's covariance order, `q_<a>_<b>` with the states' names, then the
    /// upper triangle of `R`, `r_<sensor>` on the diagonal and
    /// `r_<sensor>_<sensor>` off it. Empty unless [`adapts_noise`](Self::adapts_noise).
    pub fn noise_entries(&self) -> Vec<(String, NoiseEntry)> {
        if !self.adapts_noise() {
            return Vec::new();
        }
        let l = self.layout();
        let mut v: Vec<(String, NoiseEntry)> = l
            .cov_entries()
            .into_iter()
            .map(|(a, b)| {
                (
                    format!("q_{}_{}", l.states[a].name, l.states[b].name),
                    NoiseEntry::Q(a, b),
                )
            })
            .collect();
        for i in 0..l.m() {
            for j in i..l.m() {
                let name = if i == j {
                    format!("r_{}", l.sensors[i].name)
                } else {
                    format!("r_{}_{}", l.sensors[i].name, l.sensors[j].name)
                };
                v.push((name, NoiseEntry::R(i, j)));
            }
        }
        v
    }

    /// The most modes of any multiple-model estimator (`imm`'s
    /// `ImmParams::modes`), 0 without one: every trace then carries that many
    /// mode-probability columns, `mode_p_0 …` (null for the estimators with
    /// fewer modes or none).
    pub fn mode_count(&self) -> usize {
        self.estimators
            .iter()
            .filter_map(|e| e.params.get::<estlab_estimators::ImmParams>())
            .map(|p| p.modes.len())
            .max()
            .unwrap_or(0)
    }

    /// The mode-probability columns, `mode_p_<i>` for `i < mode_count()`.
    pub fn mode_columns(&self) -> Vec<String> {
        (0..self.mode_count())
            .map(|i| format!("mode_p_{i}"))
            .collect()
    }

    /// Whether its scenarios replay logs (then every one does).
    pub fn is_replay(&self) -> bool {
        self.scenarios.iter().any(|s| s.log.is_some())
    }

    /// The states with a held-out reference in the logs, in order (empty for
    /// a simulation): the `<state>_ref` columns of `runs.parquet`.
    pub fn reference_states(&self) -> Vec<usize> {
        let mut v: Vec<usize> = self
            .scenarios
            .iter()
            .filter_map(|s| s.log.as_ref())
            .flat_map(|l| l.reference.iter().map(|r| r.0))
            .collect();
        v.sort_unstable();
        v.dedup();
        v
    }

    /// This experiment with `runs` Monte-Carlo runs (what `--runs` and a merge
    /// of shards set): refused when `runs` is 0.
    pub fn with_runs(mut self, runs: u64) -> Result<Self, String> {
        if runs == 0 {
            return Err("at least one run is required".into());
        }
        self.runs = runs;
        Ok(self)
    }

    /// This experiment from base seed `seed` (run `r` uses `seed + r`,
    /// wrapping): every `u64` is a valid seed.
    pub fn with_seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }

    /// This experiment with estimator `e`'s filters told `q_scale·Q_true` and
    /// `r_scale·R`: refused unless both are positive and finite, and `e` exists.
    pub fn with_scales(mut self, e: usize, q_scale: f64, r_scale: f64) -> Result<Self, String> {
        for (name, v) in [("q_scale", q_scale), ("r_scale", r_scale)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} = {v}: must be positive and finite"));
            }
        }
        let spec = self
            .estimators
            .get_mut(e)
            .ok_or_else(|| format!("no estimator {e}"))?;
        (spec.q_scale, spec.r_scale) = (q_scale, r_scale);
        Ok(self)
    }

    /// Rows of `runs.parquet`: runs × scenarios × estimators × steps.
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

    /// The plant's layout.
    pub fn layout(&self) -> &'static estlab_model::Layout {
        self.plant.layout()
    }
}

// Errors
// ---------------------------------------------------------------------------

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
    let base = path.parent().unwrap_or(Path::new("."));
    parse_in(&name, &text, registry, base).map_err(|problems| ConfigError {
        file: path.to_path_buf(),
        problems,
    })
}

/// Sets parameters of the filters' model in an experiment document (its
/// `plant:` section as YAML): a built-in plant's `plant.<name>`, a model
/// file's `plant.parameters.<name>`. A `plant: { file: … }` of a built-in kind
/// is inlined first (relative to `base`). Problems in the values are left to
/// the experiment's own check.
pub fn set_plant_values(
    doc: &mut serde_yaml::Value,
    base: &Path,
    values: &[(String, f64)],
) -> Result<(), String> {
    use serde_yaml::{Mapping, Value};
    let root = doc
        .as_mapping_mut()
        .ok_or("the experiment is not a YAML map")?;
    let plant = root
        .entry(Value::from("plant"))
        .or_insert_with(|| Value::Mapping(Mapping::new()));
    if plant.is_null() {
        *plant = Value::Mapping(Mapping::new());
    }
    if let Some(file) = plant.get("file").and_then(Value::as_str)
        && let Some(section) = builtin_plant_file(&base.join(file))
    {
        *plant = section;
    }
    let is_model =
        plant.get("file").is_some() || plant.get("kind").and_then(Value::as_str) == Some("model");
    let map = plant.as_mapping_mut().ok_or("`plant:` is not a map")?;
    let target = if is_model {
        let p = map
            .entry(Value::from("parameters"))
            .or_insert_with(|| Value::Mapping(Mapping::new()));
        p.as_mapping_mut()
            .ok_or("`plant.parameters` is not a map")?
    } else {
        map
    };
    for (name, v) in values {
        target.insert(Value::from(name.as_str()), Value::from(*v));
    }
    Ok(())
}

/// Sets fields of the filters' actuator (docs/actuator.md) in an experiment
/// document: `values` are `(field, value)` with the fields of
/// [`crate::actuator::FIELDS`], written over the filters' actuator — the
/// plant section's `actuator:` (a built-in kind's plant file is inlined
/// first, as [`set_plant_values`] does; a model file's own `actuator:` is
/// copied next to `file:`), with `filters_know_actuator: true`, since a
/// fitted actuator is the filters' model. A scenario's own actuator that the
/// filters know gets the values too; one they do not know is the truth's
/// alone and gives way to the filters' (the data the fit scores are fixed, so
/// only what the filters do changes).
pub fn set_actuator_values(
    doc: &mut serde_yaml::Value,
    base: &Path,
    values: &[(String, f64)],
) -> Result<(), String> {
    use serde_yaml::{Mapping, Value};
    if values.is_empty() {
        return Ok(());
    }
    set_plant_values(doc, base, &[])?;
    let set = |section: &mut Value| -> Result<(), String> {
        if section.is_null() {
            *section = Value::Mapping(Mapping::new());
        }
        let m = section
            .as_mapping_mut()
            .ok_or("an `actuator:` section is not a map")?;
        for (name, v) in values {
            m.insert(Value::from(name.as_str()), Value::from(*v));
        }
        m.insert(Value::from("filters_know_actuator"), Value::from(true));
        Ok(())
    };
    let root = doc
        .as_mapping_mut()
        .ok_or("the experiment is not a YAML map")?;
    let plant = root
        .get_mut("plant")
        .and_then(Value::as_mapping_mut)
        .ok_or("`plant:` is not a map")?;
    if plant.get("actuator").is_none()
        && let Some(file) = plant.get("file").and_then(Value::as_str)
    {
        let path = base.join(file);
        let text =
            std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        let model: Value =
            serde_yaml::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
        if let Some(own) = model.get("actuator") {
            plant.insert(Value::from("actuator"), own.clone());
        }
    }
    let section = plant
        .entry(Value::from("actuator"))
        .or_insert_with(|| Value::Mapping(Mapping::new()));
    set(section)?;
    let filters = section.clone();
    if let Some(scenarios) = root.get_mut("scenarios").and_then(Value::as_sequence_mut) {
        for s in scenarios {
            if let Some(a) = s.get_mut("actuator") {
                let known = a
                    .get("filters_know_actuator")
                    .and_then(Value::as_bool)
                    .unwrap_or(true);
                if known {
                    set(a)?;
                } else {
                    *a = filters.clone();
                }
            }
        }
    }
    Ok(())
}

/// Parses and validates experiment text; `name` names the experiment.
pub fn parse(name: &str, text: &str, registry: &Registry) -> Result<Experiment, Vec<Problem>> {
    parse_in(name, text, registry, Path::new("."))
}

/// [`parse`] with relative log files resolved against `base` (the experiment
/// file's folder).
pub fn parse_in(
    name: &str,
    text: &str,
    registry: &Registry,
    base: &Path,
) -> Result<Experiment, Vec<Problem>> {
    let file: ExperimentFile = serde_yaml::from_str(text).map_err(|e| vec![yaml_problem(&e)])?;
    // The scenarios as written, for sweeps (which substitute values by path).
    let raw: serde_yaml::Value = serde_yaml::from_str(text).map_err(|e| vec![yaml_problem(&e)])?;
    let raw_scenarios: Vec<serde_yaml::Value> = raw
        .get("scenarios")
        .and_then(|s| s.as_sequence())
        .cloned()
        .unwrap_or_default();
    let mut v = crate::problems::Validator::new(text);
    let mut experiment = v.experiment(name, file, registry, base, &raw_scenarios);
    let muted = std::mem::replace(&mut v.muted, false);
    if muted && v.problems.is_empty() {
        // A muted check stands a pendulum in for a plant that did not load; it
        // must never be run as if it were the experiment's.
        v.problem(
            "plant",
            "was refused without a stated reason (an estlab bug: please report it with this file)",
        );
    }
    experiment.source = Source(text.into());
    if v.problems.is_empty() {
        Ok(experiment)
    } else {
        v.problems.sort_by_key(|p| p.line.unwrap_or(usize::MAX));
        Err(v.problems)
    }
}

pub(crate) fn yaml_problem(e: &serde_yaml::Error) -> Problem {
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

impl Experiment {
    /// The checked experiment as YAML: every value a run uses, defaults
    /// resolved and times in steps, for people to read (the recordings'
    /// "config"). The plant is its one-line description and its noise
    /// matrices; each estimator its label, registry name and noise scales, with
    /// its own parameters as the experiment file wrote them (the rest are the
    /// estimator's documented defaults).
    pub fn resolved_yaml(&self) -> String {
        use serde_yaml::{Mapping, Value};
        fn map(entries: Vec<(&str, Value)>) -> Value {
            Value::Mapping(
                entries
                    .into_iter()
                    .map(|(k, v)| (Value::from(k), v))
                    .collect::<Mapping>(),
            )
        }
        fn floats(v: &[f64]) -> Value {
            Value::Sequence(v.iter().map(|x| Value::from(*x)).collect())
        }
        let layout = self.layout();
        let state = |i: usize| Value::from(layout.states[i].name);
        let (q, r) = self.plant.nominal_noise();
        let written: Vec<Value> = serde_yaml::from_str::<Value>(&self.source.0)
            .ok()
            .and_then(|d| d.get("estimators").and_then(Value::as_sequence).cloned())
            .unwrap_or_default();
        let estimators = self
            .estimators
            .iter()
            .map(|e| {
                // The file's entry for it: by label, else by name (a sweep's
                // copies keep their entry's parameters).
                let text =
                    |w: &Value, key: &str| w.get(key).and_then(Value::as_str).map(str::to_string);
                let entry = written
                    .iter()
                    .find(|w| text(w, "label").as_deref() == Some(e.label.as_str()))
                    .or_else(|| {
                        written.iter().find(|w| {
                            text(w, "label").is_none() && text(w, "name").as_deref() == Some(e.name)
                        })
                    });
                let mut own: Vec<(String, Value)> = entry
                    .and_then(Value::as_mapping)
                    .map(|m| {
                        m.iter()
                            .filter_map(|(k, v)| Some((k.as_str()?.to_string(), v.clone())))
                            .filter(|(k, _)| {
                                !matches!(k.as_str(), "name" | "label" | "q_scale" | "r_scale")
                            })
                            .collect()
                    })
                    .unwrap_or_default();
                own.sort_by(|a, b| a.0.cmp(&b.0));
                let mut m = vec![
                    ("label", Value::from(e.label.as_str())),
                    ("name", Value::from(e.name)),
                    ("q_scale", Value::from(e.q_scale)),
                    ("r_scale", Value::from(e.r_scale)),
                ];
                let params =
                    Value::Mapping(own.into_iter().map(|(k, v)| (Value::from(k), v)).collect());
                m.push(("parameters", params));
                map(m)
            })
            .collect();
        let scenarios = self
            .scenarios
            .iter()
            .map(|s| {
                let sensor = |x: &Sensor| {
                    map(vec![
                        ("every_steps", Value::from(x.every)),
                        ("sigma", Value::from(x.sigma)),
                        ("bias", Value::from(x.bias)),
                        ("outlier_prob", Value::from(x.outlier_prob)),
                        ("outlier_sigma", Value::from(x.outlier_sigma)),
                    ])
                };
                let mut m = vec![
                    ("name", Value::from(s.name.as_str())),
                    ("steps", Value::from(s.steps)),
                    ("prior_mean", floats(&s.prior.mean)),
                    ("prior_cov", floats(&s.prior.cov)),
                    ("truth", Value::from(s.truth.describe())),
                    (
                        "sensors",
                        Value::Sequence(s.sensors.iter().map(sensor).collect()),
                    ),
                ];
                if !s.kicks.is_empty() {
                    let kicks = s
                        .kicks
                        .iter()
                        .map(|k| {
                            map(vec![
                                ("step", Value::from(k.step)),
                                ("state", state(k.state)),
                                ("delta", Value::from(k.delta)),
                            ])
                        })
                        .collect();
                    m.push(("kicks", Value::Sequence(kicks)));
                }
                if !s.sensor_changes.is_empty() {
                    let changes = s
                        .sensor_changes
                        .iter()
                        .map(|(k, j, x)| {
                            map(vec![
                                ("from_step", Value::from(*k)),
                                ("sensor", Value::from(*j as u64)),
                                ("to", sensor(x)),
                            ])
                        })
                        .collect();
                    m.push(("sensor_changes", Value::Sequence(changes)));
                }
                if !s.dropouts.is_empty() {
                    let d = s
                        .dropouts
                        .iter()
                        .map(|(a, b)| Value::Sequence(vec![Value::from(*a), Value::from(*b)]))
                        .collect();
                    m.push(("dropouts_steps", Value::Sequence(d)));
                }
                if let Some(log) = &s.log {
                    m.push(("log", Value::from(log.file.display().to_string())));
                }
                map(m)
            })
            .collect();
        let doc = map(vec![
            ("experiment", Value::from(self.name.as_str())),
            ("description", Value::from(self.description.as_str())),
            ("runs", Value::from(self.runs)),
            ("seed", Value::from(self.seed)),
            ("steps", Value::from(self.steps)),
            ("dt_s", Value::from(self.dt)),
            (
                "plant",
                map(vec![
                    ("description", Value::from(self.plant.describe())),
                    ("q_true", floats(&q)),
                    ("r", floats(&r)),
                ]),
            ),
            ("estimators", Value::Sequence(estimators)),
            (
                "baseline",
                Value::from(self.estimators[self.baseline].label.as_str()),
            ),
            (
                "reference",
                self.reference.map_or(Value::Null, |i| {
                    Value::from(self.estimators[i].label.as_str())
                }),
            ),
            ("scenarios", Value::Sequence(scenarios)),
        ]);
        serde_yaml::to_string(&doc).unwrap_or_else(|e| format!("# could not be written: {e}\n"))
    }
}
