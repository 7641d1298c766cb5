//! Validation: the file as written becomes a checked [`Experiment`], or every
//! problem is reported with its line.

use super::{
    DropoutCfg, EntryHandle, EstimatorSpec, EventCfg, Experiment, ExperimentFile, Kick, MAX_ROWS,
    Prior, PriorCfg, Published, Scenario, ScenarioCfg, Sensor, SensorCfg,
};
use crate::plants::{ModelPlant, ModelSpec, PendulumPlant, PlantSpec};
use crate::problems::Problem;
use crate::problems::Validator;
use crate::registry::Registry;
use estlab_estimators::ParamValue;
use estlab_estimators::registry::Registry as EstimatorRegistry;
use estlab_model::{Layout, Model};
use nalgebra::DMatrix;
use std::sync::Arc;

/// The estimators of an experiment for its plant's registry, from
/// `plant_table!`; internal: invoked once, in `config/validate.rs`.
#[doc(hidden)]
#[macro_export]
macro_rules! estimators_from_table {
    (($v:expr, $f:expr, $plant:expr, $reg:expr, $layout:expr) $( $variant:ident($ty:ty; $n:literal, $m:literal, $u:literal; $field:ident; $kind:literal; $doc:literal) ),+ $(,)?) => {
        match $plant {
            $( $crate::plants::PlantSpec::$variant(_) => $v.estimators($f, &$reg.$field, $layout), )+
        }
    };
}

/// [`Validator::model_plant`]'s match on a model file's shape, from
/// `model_shape_table!`; internal.
#[doc(hidden)]
#[macro_export]
macro_rules! model_plant_arms {
    (($v:expr, $spec:expr) $( $variant:ident($ty:ty; $n:literal, $m:literal, $u:literal; $field:ident; $kind:literal; $doc:literal) ),+ $(,)?) => {
        match $spec.shape() {
            $( ($n, $m, $u) => $v.model_of($spec, $crate::plants::PlantSpec::$variant), )+
            shape => $v.unsupported_shape(&$spec, shape),
        }
    };
}

/// What [`is_safe_name`] allows, for the messages that refuse a name.
pub const SAFE_NAME_RULE: &str = "lower-case letters, digits, `-`, `_`, `.` and `@`, at most 64 characters, not starting with `.` and without `..`";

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

    /// A prior for `n` states; `base` supplies what `cfg` leaves out.
    fn prior(&mut self, path: &str, n: usize, cfg: &PriorCfg, base: &Prior) -> Prior {
        let mean = match &cfg.mean {
            Some(m) if m.len() != n => {
                self.problem(
                    &format!("{path}.mean"),
                    format!("has {} entries: the plant has {n} states", m.len()),
                );
                base.mean.clone()
            }
            Some(m) => {
                for (i, x) in m.iter().enumerate() {
                    self.finite(&format!("{path}.mean[{i}]"), *x);
                }
                m.clone()
            }
            None => base.mean.clone(),
        };
        let cov = match (&cfg.std, &cfg.cov) {
            (Some(_), Some(_)) => {
                self.problem(path, "give either `std` or `cov`, not both");
                base.cov.clone()
            }
            (Some(s), None) => {
                if s.len() != n {
                    self.problem(
                        &format!("{path}.std"),
                        format!("has {} entries: the plant has {n} states", s.len()),
                    );
                    base.cov.clone()
                } else {
                    for (i, v) in s.iter().enumerate() {
                        self.positive(&format!("{path}.std[{i}]"), *v, "");
                    }
                    diagonal(s)
                }
            }
            (None, Some(c)) => {
                if c.len() != n || c.iter().any(|r| r.len() != n) {
                    self.problem(
                        &format!("{path}.cov"),
                        format!("is not a {n} × {n} matrix (one row per state)"),
                    );
                    base.cov.clone()
                } else {
                    let m = DMatrix::from_fn(n, n, |i, j| c[i][j]);
                    if !m.iter().all(|v| v.is_finite())
                        || m != m.transpose()
                        || m.clone().cholesky().is_none()
                    {
                        self.problem(
                            &format!("{path}.cov"),
                            format!(
                                "{c:?} is not a symmetric positive-definite covariance (need a symmetric matrix whose leading minors are positive)"
                            ),
                        );
                    }
                    c.iter().flatten().copied().collect()
                }
            }
            (None, None) => base.cov.clone(),
        };
        Prior { mean, cov }
    }

    /// `actuator:` in the plant section (inline, next to a model file's
    /// `file:`, in a plant file of a built-in kind, or in the model file
    /// itself), taken out of the section and checked; a built-in kind's plant
    /// file becomes the section.
    fn plant_actuator(
        &mut self,
        mut f: ExperimentFile,
        base: &std::path::Path,
    ) -> (ExperimentFile, Option<crate::actuator::Actuator>) {
        let Some(plant) = f.plant.as_mut() else {
            return (f, None);
        };
        let file = plant
            .get("file")
            .and_then(|p| p.as_str())
            .map(str::to_string);
        // A model file's own `actuator:` is checked with the file's lines by
        // the model-file check: read here without reporting twice.
        let mut quiet = false;
        let (raw, at) = match file
            .as_deref()
            .and_then(|file| Some((file, builtin_plant_file(&base.join(file))?)))
        {
            Some((file, mut section)) => {
                if plant.as_mapping().is_some_and(|m| m.len() > 1) {
                    self.problem(
                        "plant",
                        format!("`file: {file}` is a `kind: {}` plant file: its values are set in the file (its actuator too), so nothing goes next to `file`", section.get("kind").and_then(|k| k.as_str()).unwrap_or("?")),
                    );
                }
                let raw = section.as_mapping_mut().and_then(|m| m.remove("actuator"));
                *plant = section;
                (raw, "plant.actuator".to_string())
            }
            None => match plant.as_mapping_mut().and_then(|m| m.remove("actuator")) {
                Some(raw) => (Some(raw), "plant.actuator".to_string()),
                // A model file's own `actuator:`, unless one is next to `file:`.
                None => {
                    quiet = true;
                    (
                        file.as_deref().and_then(|file| {
                            let text = std::fs::read_to_string(base.join(file)).ok()?;
                            let doc: serde_yaml::Value = serde_yaml::from_str(&text).ok()?;
                            doc.get("actuator").cloned()
                        }),
                        "plant.actuator".to_string(),
                    )
                }
            },
        };
        let actuator = raw.and_then(|raw| match serde_yaml::from_value(raw) {
            Ok(cfg) if quiet => crate::actuator::Actuator::check(&cfg, &at).ok(),
            Ok(cfg) => self.actuator(&cfg, &at),
            Err(_) if quiet => None,
            Err(e) => {
                self.problem(
                    "plant.actuator",
                    format!("{e} (fields: gain, offset, dead_zone, rate_limit, lag, filters_know_actuator)"),
                );
                None
            }
        });
        (f, actuator)
    }

    /// A checked actuator section at `at`.
    fn actuator(
        &mut self,
        cfg: &crate::actuator::ActuatorCfg,
        at: &str,
    ) -> Option<crate::actuator::Actuator> {
        match crate::actuator::Actuator::check(cfg, at) {
            Ok(a) => Some(a),
            Err(errors) => {
                for (path, msg) in errors {
                    self.problem(&path, msg);
                }
                None
            }
        }
    }

    /// The plant, from `plant.kind` and the plant's own sections.
    fn plant(&mut self, f: &ExperimentFile, dt: f64, base: &std::path::Path) -> PlantSpec {
        // `plant: { file: … }` naming a file of a built-in kind (what `estlab
        // identify` writes for one): the file is the `plant:` section.
        if let Some(file) = f
            .plant
            .as_ref()
            .and_then(|p| p.get("file"))
            .and_then(|p| p.as_str())
            && let Some(section) = builtin_plant_file(&base.join(file))
        {
            if let Some(map) = f.plant.as_ref().and_then(|p| p.as_mapping())
                && map.len() > 1
            {
                self.problem(
                    "plant",
                    format!("`file: {file}` is a `kind: {}` plant file: its values are set in the file, so nothing goes next to `file`", section.get("kind").and_then(|k| k.as_str()).unwrap_or("?")),
                );
            }
            let mut inner = f.clone();
            inner.plant = Some(section);
            return self.plant(&inner, dt, base);
        }
        if let Some(value) = f.plant.as_ref().filter(|p| {
            p.get("file").is_some() || p.get("kind").and_then(|k| k.as_str()) == Some("model")
        }) {
            for (section, what) in [(&f.noise, "noise"), (&f.controller, "controller")] {
                if section.is_some() {
                    self.problem(
                        what,
                        format!("a model file sets its own {what}: remove `{what}:` from the experiment (or edit the model file)"),
                    );
                }
            }
            let spec = match value.get("file") {
                Some(file) => self.model_file(value, file, base, dt),
                None => {
                    let text = self.text();
                    ModelSpec::check(self, text, "plant.", value, "inline", dt)
                }
            };
            return match spec {
                Some(spec) => self.model_plant(spec),
                None => {
                    // The rest of the experiment names the model's states and
                    // parameters: it is checked once the model file loads.
                    self.muted = true;
                    let (p, n, c) = Default::default();
                    PlantSpec::Pendulum(PendulumPlant::check(self, &p, &n, &c, dt))
                }
            };
        }
        let kind = f
            .plant
            .as_ref()
            .and_then(|p| p.get("kind"))
            .map(|k| k.as_str().unwrap_or("?").to_string())
            .unwrap_or_else(|| "pendulum".into());
        let kinds = crate::plants::kinds();
        match kinds.iter().find(|(k, _)| *k == kind) {
            Some((_, from_sections)) => from_sections(self, f, dt),
            None => {
                // `model` (a model file written inline) is a kind too: listed
                // in order with the built-in ones.
                let mut known: Vec<&str> = kinds.iter().map(|(k, _)| *k).collect();
                known.push("model");
                known.sort_unstable();
                known.dedup();
                self.problem(
                    "plant.kind",
                    format!(
                        "unknown plant `{kind}` (known: {}; or `file: <model file>`)",
                        known.join(", ")
                    ),
                );
                // Go on with the default pendulum so that the rest of the file
                // is still checked and every problem reported at once.
                let (p, n, c) = Default::default();
                PlantSpec::Pendulum(PendulumPlant::check(self, &p, &n, &c, dt))
            }
        }
    }

    /// `plant: { file: … }`: reads and checks the model file; its problems are
    /// reported at `plant.file`, each with the model file's own line and column.
    fn model_file(
        &mut self,
        value: &serde_yaml::Value,
        file: &serde_yaml::Value,
        base: &std::path::Path,
        dt: f64,
    ) -> Option<ModelSpec> {
        let mut overrides = Vec::new();
        if let Some(map) = value.as_mapping() {
            for (k, val) in map {
                let key = k.as_str().unwrap_or("?");
                if key == "parameters" {
                    match val.as_mapping() {
                        Some(m) => {
                            for (name, x) in m {
                                let name = name.as_str().unwrap_or("?").to_string();
                                match x.as_f64().filter(|x| x.is_finite()) {
                                    Some(x) => overrides.push((name, x)),
                                    None => self.problem(
                                        &format!("plant.parameters.{name}"),
                                        "is not a finite number",
                                    ),
                                }
                            }
                        }
                        None => self.problem(
                            "plant.parameters",
                            "is not a map `{ name: value }` of the model file's parameters",
                        ),
                    }
                } else if key != "file" {
                    self.problem(
                        &format!("plant.{key}"),
                        format!("`{key}` next to `file`: a model file's values are set in the file, its parameters' in `parameters: {{ name: value }}` (parameters in `model_mismatch` events change the truth's)"),
                    );
                }
            }
        }
        let Some(rel) = file.as_str() else {
            self.problem("plant.file", "is not a path to a model file");
            return None;
        };
        let path = base.join(rel);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) => {
                self.problem(
                    "plant.file",
                    format!("cannot read the model file {}: {e}", path.display()),
                );
                return None;
            }
        };
        let (spec, problems) =
            check_model_text_with(&text, &path.display().to_string(), dt, &overrides);
        for p in problems {
            let at = match (p.line, p.column) {
                (Some(l), Some(c)) => format!(":{l}:{c}"),
                (Some(l), None) => format!(":{l}"),
                _ => String::new(),
            };
            let field = if p.path.is_empty() {
                String::new()
            } else {
                format!(" {}:", p.path)
            };
            self.problem(
                "plant.file",
                format!("{}{at}:{field} {}", path.display(), p.message),
            );
        }
        spec
    }

    /// The plant of a checked model file, by its shape.
    fn model_plant(&mut self, spec: ModelSpec) -> PlantSpec {
        model_shape_table!(model_plant_arms!(self, spec))
    }

    /// A model file of a shape this build has no estimators for.
    fn unsupported_shape(
        &mut self,
        spec: &ModelSpec,
        (n, m, u): (usize, usize, usize),
    ) -> PlantSpec {
        // Reported before muting: a muted validator drops problems.
        self.problem(
            "plant",
            format!(
                "the model {} has {n} states, {m} readings and {u} inputs; this build of estlab compiles the estimators for the shapes {} only: add the row `Model{n}x{m}x{u}(ModelPlant<{n}, {m}, {u}>; {n}, {m}, {u}; model_{n}x{m}x{u}; \"\"; \"…\")` to the `plant_table_rows!` block of crates/sim/src/plants/model_file.rs, and rebuild",
                spec.name,
                crate::plants::MODEL_SHAPES
                    .iter()
                    .map(|s| format!("{s:?}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        );
        // The rest of the experiment is checked once the model has a shape
        // this build runs.
        self.muted = true;
        let (p, n, c) = Default::default();
        PlantSpec::Pendulum(PendulumPlant::check(self, &p, &n, &c, spec.dt))
    }

    /// The plant of a checked model file of the shape `variant` holds.
    fn model_of<const N: usize, const M: usize, const U: usize>(
        &mut self,
        spec: ModelSpec,
        variant: fn(ModelPlant<N, M, U>) -> PlantSpec,
    ) -> PlantSpec {
        let (origin, dt) = (spec.origin.clone(), spec.dt);
        match ModelPlant::new(spec) {
            Ok(p) => variant(p),
            Err(e) => {
                self.problem("plant.file", format!("{origin}: {e}"));
                // As for a model file that did not load: the rest is checked once it does.
                self.muted = true;
                let (p, n, c) = Default::default();
                PlantSpec::Pendulum(PendulumPlant::check(self, &p, &n, &c, dt))
            }
        }
    }

    pub(crate) fn experiment(
        &mut self,
        name: &str,
        f: ExperimentFile,
        registry: &Registry,
        base: &std::path::Path,
        raw_scenarios: &[serde_yaml::Value],
    ) -> Experiment {
        if !is_safe_name(name) {
            self.problem("", format!("the file name `{name}` is not a safe experiment name (it names the output folders): use {SAFE_NAME_RULE}"));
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
        let burn_in_steps = if f.burn_in_s == 0.0 {
            0
        } else if f.burn_in_s.is_finite() && f.burn_in_s > 0.0 && f.burn_in_s < f.duration_s {
            // The steps k with t_k = k·dt > burn_in_s are those past
            // ⌊burn_in_s/dt⌋ (a whole number of steps, up to round-off).
            (f.burn_in_s / dt + 1e-9).floor() as u64
        } else {
            self.problem(
                "burn_in_s",
                format!(
                    "{} s is not allowed: give 0 ≤ burn_in_s < duration_s = {} s",
                    f.burn_in_s, f.duration_s
                ),
            );
            0
        };
        let divergence_nees = match f.divergence_nees {
            None => crate::runner::NEES_DIVERGENCE,
            Some(v) if v > 0.0 && !v.is_nan() => v,
            Some(v) => {
                self.problem(
                    "divergence_nees",
                    format!(
                        "{v} is not allowed: give a NEES > 0 (or .inf: never end a run on NEES)"
                    ),
                );
                crate::runner::NEES_DIVERGENCE
            }
        };
        let (f, plant_actuator) = self.plant_actuator(f, base);
        let plant = self.plant(&f, dt, base);
        let layout = plant.layout();
        if plant_actuator.is_some() && layout.inputs.is_empty() {
            self.problem(
                "plant.actuator",
                "the plant has no inputs: an actuator acts on an input (remove the section)",
            );
        }
        let mut f = f;
        if let Some(q) = f.filter.q_scale {
            self.positive("filter.q_scale", q, "");
        }
        f.filter.q_scale = Some(
            f.filter
                .q_scale
                .unwrap_or_else(|| plant.model_spec().map_or(4.0, |m| m.q_scale)),
        );
        let (mean0, std0) = default_prior(&plant);
        let base_prior = Prior {
            mean: mean0,
            cov: diagonal(&std0),
        };
        let prior = self.prior("prior", layout.n(), &f.prior, &base_prior);
        let estimators = plant_table!(estimators_from_table!(self, &f, &plant, registry, layout));
        if f.scenarios.is_empty() {
            self.problem(
                "scenarios",
                "is empty: at least one scenario is required (a nominal one has no events)",
            );
        }
        let nominal = self.nominal_sensors(&f, &plant, every);
        let truth = plant.def().nominal_truth();
        let mut scenarios = Vec::new();
        let mut seen = Vec::<String>::new();
        let written: Vec<(usize, ScenarioCfg)> = f
            .scenarios
            .iter()
            .enumerate()
            .flat_map(|(i, s)| {
                super::sweep::expand(self, i, raw_scenarios.get(i), s)
                    .into_iter()
                    .map(move |c| (i, c))
            })
            .collect();
        for (i, s) in &written {
            let path = format!("scenarios[{i}]");
            if !is_safe_name(&s.name) {
                self.problem(
                    &format!("{path}.name"),
                    format!(
                        "`{}` is not allowed (it names files): use {SAFE_NAME_RULE}",
                        s.name
                    ),
                );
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
            let mut sc = Scenario {
                name: s.name.clone(),
                description: s.description.clone().unwrap_or_default(),
                truth: truth.clone(),
                prior: prior.clone(),
                sensors: nominal.clone(),
                kicks: Vec::new(),
                sensor_changes: Vec::new(),
                dropouts: Vec::new(),
                steps,
                log: None,
                actuator: match &s.actuator {
                    Some(_) if layout.inputs.is_empty() => {
                        self.problem(
                            &format!("{path}.actuator"),
                            "the plant has no inputs: an actuator acts on an input (remove the section)",
                        );
                        None
                    }
                    Some(cfg) => self.actuator(cfg, &format!("{path}.actuator")),
                    None => plant_actuator,
                },
            };
            if let Some(lc) = &s.log {
                let limits = plant.limits();
                self.log(
                    &format!("{path}.log"),
                    lc,
                    base,
                    layout,
                    &limits,
                    dt,
                    &mut sc,
                );
            }
            let sc_steps = sc.steps;
            self.events(&path, &s.events, &f, &plant, dt, sc_steps, &mut sc);
            scenarios.push(sc);
        }
        let logs = scenarios.iter().filter(|s| s.log.is_some()).count();
        if logs > 0 && logs < scenarios.len() {
            self.problem(
                "scenarios",
                "mixes replayed logs and simulated scenarios: put them in two experiments",
            );
        }
        let steps = scenarios.iter().map(|s| s.steps).max().unwrap_or(steps);
        let find = |label: &str| {
            estimators
                .iter()
                .position(|e: &EstimatorSpec| e.label == label)
        };
        let baseline = match &f.baseline {
            None => 0,
            Some(b) => find(b).unwrap_or_else(|| {
                self.problem(
                    "baseline",
                    format!(
                        "`{b}` is not an estimator label of this experiment (labels: {})",
                        labels(&estimators)
                    ),
                );
                0
            }),
        };
        let reference = match &f.reference {
            None => estimators.iter().position(|e| e.name == "naive-diff"),
            Some(r) => {
                let i = find(r);
                if i.is_none() {
                    self.problem(
                        "reference",
                        format!(
                            "`{r}` is not an estimator label of this experiment (labels: {})",
                            labels(&estimators)
                        ),
                    );
                }
                i
            }
        };
        if burn_in_steps > 0
            && let Some(every) = scenarios
                .iter()
                .flat_map(|s| s.sensors.iter().map(|x| x.every))
                .min()
            && every > 0
            && (steps.saturating_sub(1) / every) * every <= burn_in_steps
        {
            self.problem(
                "burn_in_s",
                format!(
                    "{} s leaves no reading after it in a run of {} s: the analysis averages would have no step; shorten it",
                    f.burn_in_s, f.duration_s
                ),
            );
        }
        if divergence_nees.is_finite() {
            for (i, e) in estimators.iter().enumerate() {
                let members = e
                    .params
                    .get::<estlab_estimators::EnkfParams>()
                    .map(|p| p.members)
                    .or_else(|| {
                        e.params
                            .get::<estlab_estimators::EtkfParams>()
                            .map(|p| p.members)
                    })
                    .or_else(|| {
                        e.params
                            .get::<estlab_estimators::LetkfParams>()
                            .map(|p| p.members)
                    });
                if let Some(m) = members
                    && m <= layout.n()
                {
                    self.problem(
                        &format!("estimators[{i}].members"),
                        format!(
                            "{m} members for {} states give a singular covariance, whose NEES is undefined, so every run would end at its first step: use more members than states, or set `divergence_nees: .inf` (the error alone judges it, as in experiments/lorenz96.yaml)",
                            layout.n()
                        ),
                    );
                }
            }
        }
        let published = f.published.as_ref().map(|pb| {
            let defs = estlab_metrics::run::metric_defs(layout);
            if !defs.iter().any(|d| d.name == pb.metric) {
                self.problem(
                    "published.metric",
                    format!(
                        "`{}` is not a metric of this plant (e.g. rmse_state_a, spread_a, rmse_{})",
                        pb.metric, layout.states[0].name
                    ),
                );
            }
            if pb.source.trim().is_empty() {
                self.problem(
                    "published.source",
                    "is empty: name the paper, table and tool the values come from",
                );
            }
            let mut values = Vec::new();
            for (k, v) in &pb.values {
                let label = k.as_str().map_or_else(
                    || {
                        serde_yaml::to_string(k)
                            .unwrap_or_default()
                            .trim()
                            .to_string()
                    },
                    str::to_string,
                );
                let path = format!("published.values.{label}");
                match (find(&label), v.as_f64()) {
                    (Some(i), Some(x)) if x.is_finite() && x > 0.0 => values.push((i, x)),
                    (None, _) => self.problem(
                        &path,
                        format!(
                            "`{label}` is not an estimator label of this experiment (labels: {})",
                            labels(&estimators)
                        ),
                    ),
                    _ => self.problem(&path, "is not a finite number > 0"),
                }
            }
            Published {
                source: pb.source.trim().to_string(),
                metric: pb.metric.clone(),
                values,
            }
        });
        let experiment = Experiment {
            name: name.to_string(),
            description: f.description.trim().to_string(),
            runs: f.runs,
            seed: f.seed,
            steps,
            dt,
            burn_in_steps,
            divergence_nees,
            timing: f.timing,
            published,
            plant,
            estimators,
            scenarios,
            baseline,
            reference,
            source: Default::default(),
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

    /// The nominal sensors: σ from the plant, rates from `rates`.
    fn nominal_sensors(
        &mut self,
        f: &ExperimentFile,
        plant: &PlantSpec,
        every: u64,
    ) -> Vec<Sensor> {
        let layout = plant.layout();
        let sigmas = sensor_sigmas(plant);
        let mut sensors: Vec<Sensor> = sigmas
            .iter()
            .map(|&sigma| Sensor {
                every,
                sigma,
                bias: 0.0,
                outlier_prob: 0.0,
                outlier_sigma: 0.0,
            })
            .collect();
        if let Some(spec) = plant.model_spec() {
            for (j, hz) in spec.rates.iter().enumerate() {
                if let Some(hz) = hz {
                    let path = format!(
                        "plant: the model's sensors.{}.rate_hz",
                        layout.sensors[j].name
                    );
                    sensors[j].every = self.sensor_every(&path, f.rates.filter_hz, *hz);
                }
            }
        }
        if let Some(map) = &f.rates.sensors {
            for (k, v) in map {
                let key = k.as_str().unwrap_or("?").to_string();
                let path = format!("rates.sensors.{key}");
                let Some(j) = layout.sensors.iter().position(|s| s.name == key) else {
                    self.problem(
                        &path,
                        format!("unknown sensor `{key}` (sensors: {})", sensor_names(layout)),
                    );
                    continue;
                };
                match v.as_f64() {
                    Some(hz) => sensors[j].every = self.sensor_every(&path, f.rates.filter_hz, hz),
                    None => self.problem(&path, "is not a number (Hz)"),
                }
            }
        }
        sensors
    }

    fn estimators<Mdl, const N: usize, const M: usize, const U: usize>(
        &mut self,
        f: &ExperimentFile,
        registry: &EstimatorRegistry<Mdl, N, M, U>,
        layout: &Layout,
    ) -> Vec<EstimatorSpec>
    where
        Mdl: Model<N, M, U> + Clone + 'static,
    {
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
        // The entry of the file each estimator of `out` comes from (a sweep
        // makes several of one entry).
        let mut origin = Vec::new();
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
            let q_scale = e.q_scale.unwrap_or(f.filter.q_scale.unwrap_or(4.0));
            if e.q_scale.is_some() {
                self.positive(&format!("{path}.q_scale"), q_scale, "");
            }
            let r_scale = e.r_scale.unwrap_or(1.0);
            if e.r_scale.is_some() {
                self.positive(&format!("{path}.r_scale"), r_scale, "");
            }
            if entry.needs_direct_readings
                && let Some(s) = layout.sensors.iter().find(|s| !s.direct)
            {
                self.problem(
                    &format!("{path}.name"),
                    format!(
                        "`{}` needs every reading to measure one state of a ring of states (a model file's family `x[i]` read as `measure: \"x[k]\"`, as plants/lorenz96.yaml): the {} plant's reading `{}` does not",
                        e.name, layout.plant, s.name
                    ),
                );
                continue;
            }
            let given = param_values(&e.params);
            match entry.parse(&given, layout.n()) {
                Ok(params) => {
                    let label = e.label.clone().unwrap_or_else(|| e.name.clone());
                    let spec = |label: String, q_scale: f64| EstimatorSpec {
                        label,
                        name: entry.name,
                        params: params.clone(),
                        model_based: entry.model_based,
                        adapts_noise: entry.adapts_noise,
                        smooths: entry.smooths,
                        q_scale,
                        r_scale,
                        entry: EntryHandle(Arc::new(*entry)),
                    };
                    match &f.sweep {
                        Some(sweep) if entry.model_based => {
                            for &qs in &sweep.q_scale {
                                out.push(spec(format!("{label}@q{qs}"), qs));
                                origin.push(i);
                            }
                        }
                        _ => {
                            out.push(spec(label, q_scale));
                            origin.push(i);
                        }
                    }
                }
                Err(err) => self.problem(&format!("{path}.{}", err.field), err.message),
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
        let mut unsafe_reported: Vec<usize> = Vec::new();
        for (e, &i) in out.iter().zip(&origin) {
            if !is_safe_name(&e.label) && !unsafe_reported.contains(&i) {
                unsafe_reported.push(i);
                self.problem(
                    &format!("estimators[{i}].label"),
                    format!(
                        "`{}` is not allowed (it names files): use {SAFE_NAME_RULE}",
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

    /// Reads and checks a scenario's log and sets its steps.
    #[allow(clippy::too_many_arguments)]
    fn log(
        &mut self,
        path: &str,
        cfg: &crate::log::LogCfg,
        base: &std::path::Path,
        layout: &estlab_model::Layout,
        limits: &[f64],
        dt: f64,
        sc: &mut Scenario,
    ) {
        if sc.sensors.iter().any(|s| s.every == 0) || dt.is_nan() || dt <= 0.0 {
            return;
        }
        let names: Vec<&str> = layout.states.iter().map(|s| s.name).collect();
        let period = sc.sensors.iter().map(|s| s.every).max().unwrap_or(1) as f64 * dt;
        let needs = crate::log::Needs {
            sensors: layout.m(),
            inputs: layout.inputs.len(),
            states: &names,
            sensor_period: period,
            limits,
        };
        match crate::log::load(cfg, base, &needs) {
            Ok(log) => {
                // With `start: first-reading` the measured states' prior means
                // are each run's first readings (`runner::prior_mean`), set when
                // its filters are built, not here from the raw log.
                sc.steps = log.steps(dt);
                sc.log = Some(std::sync::Arc::new(log));
            }
            Err(problems) => {
                for (field, message) in problems {
                    self.problem(&format!("{path}.{field}"), message);
                }
            }
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn events(
        &mut self,
        path: &str,
        events: &[EventCfg],
        f: &ExperimentFile,
        plant: &PlantSpec,
        dt: f64,
        steps: u64,
        sc: &mut Scenario,
    ) {
        let layout = plant.layout();
        let duration = steps as f64 * dt;
        let to_step = |t: f64| (t / dt - 1e-9).ceil().max(0.0) as u64;
        let mut dropout_times: Vec<(f64, f64, String)> = Vec::new();
        for (j, ev) in events.iter().enumerate() {
            let ep = format!("{path}.events[{j}]");
            match ev {
                EventCfg::Kick(map) => {
                    let p = format!("{ep}.kick");
                    let (mut t, mut t_given, mut delta_given) = (None, false, false);
                    let mut deltas = Vec::new();
                    for (k, v) in map {
                        let key = k.as_str().unwrap_or("?");
                        // The field's name first: an unknown one is reported
                        // as such, whatever its value.
                        let state = key
                            .strip_prefix("delta_")
                            .and_then(|s| layout.state_index(s));
                        if key != "t" && state.is_none() {
                            self.problem(
                                &format!("{p}.{key}"),
                                format!(
                                    "unknown field `{key}`: a kick has `t` and `delta_<state>` for states {}",
                                    layout.state_names()
                                ),
                            );
                            continue;
                        }
                        t_given |= key == "t";
                        delta_given |= state.is_some();
                        let Some(x) = v.as_f64() else {
                            self.problem(&format!("{p}.{key}"), "is not a number");
                            continue;
                        };
                        match state {
                            Some(state) => {
                                self.finite(&format!("{p}.{key}"), x);
                                deltas.push((state, x));
                            }
                            None => t = Some(x),
                        }
                    }
                    let Some(t) = t else {
                        if !t_given {
                            self.problem(&p, "missing field `t` (s)");
                        }
                        continue;
                    };
                    if deltas.is_empty() && !delta_given {
                        self.problem(
                            &p,
                            format!(
                                "names no state: add `delta_<state>` for one of {}",
                                layout.state_names()
                            ),
                        );
                    }
                    if !(t.is_finite() && t > 0.0 && t < duration) {
                        self.problem(&format!("{p}.t"), format!("{t} s is outside the run: allowed 0 < t < duration_s = {duration} s"));
                    } else {
                        for (state, delta) in deltas {
                            sc.kicks.push(Kick {
                                step: to_step(t),
                                state,
                                delta,
                            });
                        }
                    }
                }
                EventCfg::Dropout(d) => {
                    self.dropout(&ep, d, duration, &mut dropout_times, sc, &to_step)
                }
                EventCfg::ModelMismatch(value) => {
                    let p = format!("{ep}.model_mismatch");
                    plant.def().mismatch(self, &p, value, &mut sc.truth);
                }
                EventCfg::Initial(i) => {
                    let p = format!("{ep}.initial");
                    let base = sc.prior.clone();
                    sc.prior = self.prior(&p, layout.n(), i, &base);
                }
                EventCfg::Sensor(c) => self.sensor(
                    &format!("{ep}.sensor"),
                    c,
                    f,
                    layout,
                    duration,
                    &to_step,
                    sc,
                ),
            }
        }
        sc.kicks.sort_by_key(|k| k.step);
        sc.dropouts.sort();
    }

    fn dropout(
        &mut self,
        ep: &str,
        d: &DropoutCfg,
        duration: f64,
        dropout_times: &mut Vec<(f64, f64, String)>,
        sc: &mut Scenario,
        to_step: &dyn Fn(f64) -> u64,
    ) {
        let p = format!("{ep}.dropout");
        if !(d.start.is_finite()
            && d.end.is_finite()
            && 0.0 <= d.start
            && d.start < d.end
            && d.end <= duration)
        {
            self.problem(&p, format!("[{}, {}) s is not a window inside the run: allowed 0 ≤ start < end ≤ duration_s = {duration} s", d.start, d.end));
        } else {
            for (a, b, other) in dropout_times.iter() {
                if d.start < *b && *a < d.end {
                    self.problem(&p, format!("[{}, {}) s overlaps the dropout [{a}, {b}) s of {other}: merge them into one window", d.start, d.end));
                }
            }
            dropout_times.push((d.start, d.end, ep.to_string()));
            sc.dropouts.push((to_step(d.start), to_step(d.end)));
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn sensor(
        &mut self,
        p: &str,
        c: &SensorCfg,
        f: &ExperimentFile,
        layout: &Layout,
        duration: f64,
        to_step: &dyn Fn(f64) -> u64,
        sc: &mut Scenario,
    ) {
        let j = match &c.name {
            None if layout.m() == 1 => 0,
            None => {
                self.problem(
                    p,
                    format!(
                        "this plant has {} sensors: say which with `name` (one of {})",
                        layout.m(),
                        sensor_names(layout)
                    ),
                );
                return;
            }
            Some(n) => match layout.sensors.iter().position(|s| s.name == n) {
                Some(j) => j,
                None => {
                    self.problem(
                        &format!("{p}.name"),
                        format!("unknown sensor `{n}` (sensors: {})", sensor_names(layout)),
                    );
                    return;
                }
            },
        };
        let unit = format!(" {}", layout.sensors[j].unit);
        let mut s2 = match c.from_t {
            Some(_) => *sc.sensor_at(j, u64::MAX),
            None => sc.sensors[j],
        };
        if let Some(r) = c.rate_hz {
            s2.every = self.sensor_every(&format!("{p}.rate_hz"), f.rates.filter_hz, r);
        }
        if let Some(v) = c.sigma {
            self.positive(&format!("{p}.sigma"), v, &unit);
            s2.sigma = v;
        }
        if let Some(v) = c.bias {
            self.finite(&format!("{p}.bias"), v);
            s2.bias = v;
        }
        if let Some(v) = c.outlier_prob {
            if !(0.0..=1.0).contains(&v) {
                self.problem(
                    &format!("{p}.outlier_prob"),
                    format!("{v} is not a probability: allowed 0 ≤ p ≤ 1"),
                );
            }
            s2.outlier_prob = v;
        }
        if let Some(v) = c.outlier_sigma {
            self.non_negative(&format!("{p}.outlier_sigma"), v, &unit);
            s2.outlier_sigma = v;
        }
        if s2.outlier_prob > 0.0 && s2.outlier_sigma == 0.0 {
            self.problem(
                &format!("{p}.outlier_sigma"),
                "is required (> 0) when outlier_prob > 0",
            );
        }
        match c.from_t {
            None => sc.sensors[j] = s2,
            Some(t) => {
                if c.rate_hz.is_some() {
                    self.problem(
                        &format!("{p}.rate_hz"),
                        "cannot change during a run: give `rate_hz` in a sensor event without `from_t`",
                    );
                }
                if !(t.is_finite() && t > 0.0 && t < duration) {
                    self.problem(
                        &format!("{p}.from_t"),
                        format!(
                            "{t} s is outside the run: allowed 0 < t < duration_s = {duration} s"
                        ),
                    );
                } else {
                    sc.sensor_changes.push((to_step(t), j, s2));
                    sc.sensor_changes.sort_by_key(|c| c.0);
                }
            }
        }
    }
}

fn labels(estimators: &[EstimatorSpec]) -> String {
    estimators
        .iter()
        .map(|e| e.label.as_str())
        .collect::<Vec<_>>()
        .join(", ")
}

fn sensor_names(layout: &Layout) -> String {
    layout
        .sensors
        .iter()
        .map(|s| s.name)
        .collect::<Vec<_>>()
        .join(", ")
}

/// `diag(s²)`, row-major.
fn diagonal(s: &[f64]) -> Vec<f64> {
    let n = s.len();
    let mut m = vec![0.0; n * n];
    for (i, v) in s.iter().enumerate() {
        m[i * n + i] = v * v;
    }
    m
}

/// The plant's default prior: mean and standard deviations.
fn default_prior(plant: &PlantSpec) -> (Vec<f64>, Vec<f64>) {
    plant.def().default_prior()
}

/// The nominal σ of each sensor, which the filters assume.
pub(crate) fn sensor_sigmas(plant: &PlantSpec) -> Vec<f64> {
    plant.def().sensor_sigmas()
}

fn param_values(map: &serde_yaml::Mapping) -> Vec<(String, ParamValue)> {
    map.iter()
        .map(|(k, v)| {
            let key = k.as_str().map_or_else(|| format!("{k:?}"), str::to_string);
            (key, param_value(v))
        })
        .collect()
}

/// An estimator parameter's YAML value as the registry reads it: lists and
/// string-keyed maps stay structured (`imm`'s `modes` and `transition`).
fn param_value(v: &serde_yaml::Value) -> ParamValue {
    use serde_yaml::Value;
    match v {
        Value::Number(n) => n
            .as_f64()
            .map_or_else(|| ParamValue::Other(format!("{n}")), ParamValue::Number),
        Value::String(s) => ParamValue::Text(s.clone()),
        Value::Bool(b) => ParamValue::Bool(*b),
        Value::Sequence(items) => ParamValue::List(items.iter().map(param_value).collect()),
        Value::Mapping(m) if m.keys().all(|k| k.is_string()) => ParamValue::Map(param_values(m)),
        Value::Tagged(t) => {
            ParamValue::Other(format!("a value tagged !{} (tags are not read)", t.tag))
        }
        Value::Null => ParamValue::Other("null (no value)".into()),
        Value::Mapping(_) => ParamValue::Other("a map whose keys are not all strings".into()),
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
    if v.is_empty() {
        // A rate with no whole divisor (0.5 Hz): its first fractions.
        v = (1..=3u32)
            .map(|k| format!("{}", filter_hz / f64::from(k)))
            .collect();
    }
    v.join(", ")
}

/// Checks a model file's text alone (`estlab validate plants/x.yaml`, and
/// `plant: { file: … }`): the compiled model, or every problem with its line
/// and column in `text`. `dt` is the filter step the noise is discretised over.
pub fn check_model_text(text: &str, origin: &str, dt: f64) -> (Option<ModelSpec>, Vec<Problem>) {
    check_model_text_with(text, origin, dt, &[])
}

/// The `plant:` section a file of a built-in kind holds (`kind:` other than
/// `model`); `None` for a model file or a file that does not read as YAML (the
/// model-file check then reports it).
pub fn builtin_plant_file(path: &std::path::Path) -> Option<serde_yaml::Value> {
    let text = std::fs::read_to_string(path).ok()?;
    let value: serde_yaml::Value = serde_yaml::from_str(&text).ok()?;
    let kind = value.get("kind")?.as_str()?;
    (kind != "model" && value.get("file").is_none()).then_some(value)
}

/// [`check_model_text`] with some of the file's `parameters` given other
/// values (`plant: { file: …, parameters: { … } }`); a name the file does not
/// declare is a problem at `parameters.<name>`.
pub fn check_model_text_with(
    text: &str,
    origin: &str,
    dt: f64,
    overrides: &[(String, f64)],
) -> (Option<ModelSpec>, Vec<Problem>) {
    let mut value: serde_yaml::Value = match serde_yaml::from_str(text) {
        Ok(v) => v,
        Err(e) => return (None, vec![super::yaml_problem(&e)]),
    };
    let mut v = Validator::new(text);
    // A model file's own `actuator:` (docs/actuator.md) is the plant
    // section's, read by the experiment ([`Validator::plant_actuator`]);
    // checked here, it is no part of the model.
    if let Some(raw) = value.as_mapping_mut().and_then(|m| m.remove("actuator")) {
        match serde_yaml::from_value::<crate::actuator::ActuatorCfg>(raw) {
            Ok(cfg) => {
                v.actuator(&cfg, "actuator");
            }
            Err(e) => v.problem("actuator", e.to_string()),
        }
    }
    if !overrides.is_empty() {
        let declared: Vec<String> = value
            .get("parameters")
            .and_then(|p| p.as_mapping())
            .map(|m| {
                m.keys()
                    .filter_map(|k| k.as_str().map(String::from))
                    .collect()
            })
            .unwrap_or_default();
        for (name, x) in overrides {
            if !declared.contains(name) {
                v.problem(
                    &format!("parameters.{name}"),
                    format!(
                        "`{name}` is not a parameter of {origin} (parameters: {})",
                        if declared.is_empty() {
                            "none".to_string()
                        } else {
                            declared.join(", ")
                        }
                    ),
                );
            } else if let Some(m) = value.get_mut("parameters").and_then(|p| p.as_mapping_mut()) {
                m.insert(
                    serde_yaml::Value::from(name.as_str()),
                    serde_yaml::Value::from(*x),
                );
            }
        }
    }
    let spec = ModelSpec::check(&mut v, text, "", &value, origin, dt);
    v.problems.sort_by_key(|p| p.line.unwrap_or(usize::MAX));
    if v.problems.is_empty() {
        (spec, Vec::new())
    } else {
        (None, v.problems)
    }
}
