//! A plant written as equations in YAML: a *model file*
//! (`docs/plants/model-files.md`), `plants/<name>.yaml` or the same mapping
//! inline under an experiment's `plant:`.
//!
//! [`ModelSpec::check`] reads and checks the file (every problem reported at
//! once, an expression's with a caret under the bad token), resolves its
//! names, builds every expression and its symbolic derivatives into one
//! shared graph and compiles the flat programs of
//! [`estlab_model::compiled`]. [`ModelPlant`] is the checked file as a
//! [`Plant`](super::Plant) of one shape `(N, M, U)`.

use super::Truth;
use crate::problems::{Problem, Validator, locate};
use estlab_model::compiled::{Bound, CompiledModel, Programs, TruthDynamics};
use estlab_model::expr::{self, Ast, Graph, Id, Program, Scope, Symbol};
use estlab_model::layout::{InputDef, SensorDef, StateDef};
use estlab_model::{Discretisation, Layout};
use nalgebra::{SMatrix, SVector};
use serde::Deserialize;
use serde_yaml::{Mapping, Value};
use std::sync::Arc;

// This module's rows of the plant table (`plant_table!`, gathered by
// crates/sim/build.rs): its plants. A model file of another shape needs a row here
// (and a rebuild): every estimator is compiled for each shape.
plant_table_rows! {
    Model2x1x1(ModelPlant<2, 1, 1>; 2, 1, 1; model_2x1x1; ""; "A model file with 2 states, 1 reading and 1 input."),
    Model3x1x1(ModelPlant<3, 1, 1>; 3, 1, 1; model_3x1x1; ""; "A model file with 3 states, 1 reading and 1 input (plants/pendulum-motor-lag.yaml: an actuator's state)."),
    Model3x2x2(ModelPlant<3, 2, 2>; 3, 2, 2; model_3x2x2; ""; "A model file with 3 states, 2 readings and 2 inputs."),
    Model4x2x1(ModelPlant<4, 2, 1>; 4, 2, 1; model_4x2x1; ""; "A model file with 4 states, 2 readings and 1 input."),
    Model3x3x0(ModelPlant<3, 3, 0>; 3, 3, 0; model_3x3x0; ""; "A model file with 3 states, 3 readings and no input (Lorenz-63)."),
    Model40x40x0(ModelPlant<40, 40, 0>; 40, 40, 0; model_40x40x0; ""; "A model file with 40 states, 40 readings and no input (Lorenz-96)."),
}

/// `discretisation:` of a model file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DiscretisationCfg {
    /// The truth's integrator: `rk4`.
    pub truth: String,
    /// RK4 substeps of the truth per filter step.
    pub truth_substeps: u32,
    /// The filters' discretisation: `euler` or `rk4`.
    pub filter: String,
    /// RK4 substeps of the filters' model.
    pub filter_substeps: u32,
}

impl Default for DiscretisationCfg {
    fn default() -> Self {
        Self {
            truth: "rk4".into(),
            truth_substeps: 10,
            filter: "euler".into(),
            filter_substeps: 1,
        }
    }
}

/// One sensor of a model file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorCfg {
    /// `h_j(x)`.
    pub measure: Value,
    /// Noise standard deviation.
    pub sigma: f64,
    /// Readings per second (default: the experiment's `rates.sensor_hz`).
    #[serde(default)]
    pub rate_hz: Option<f64>,
    /// Unit of a reading (default: the measured state's, else none).
    #[serde(default)]
    pub unit: Option<String>,
}

/// One input of a model file.
#[derive(Debug, Clone, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct InputCfg {
    /// Lower limit (clip).
    #[serde(default)]
    pub min: Option<f64>,
    /// Upper limit (clip).
    #[serde(default)]
    pub max: Option<f64>,
    /// Unit.
    #[serde(default)]
    pub unit: Option<String>,
}

/// `prior:` of a model file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PriorCfg {
    /// Mean, one entry per state.
    pub mean: Vec<f64>,
    /// Standard deviations, one per state.
    pub std: Vec<f64>,
}

/// `failure:` of a model file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FailureCfg {
    /// Ends the run where non-zero (`abs(theta) > pi/2`).
    pub when: Value,
    /// In words (`fell`).
    #[serde(default = "fell")]
    pub reason: String,
}

fn fell() -> String {
    "fell".into()
}

/// `sketch:` of a model file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SketchCfg {
    /// Polylines of `[x, y]` points, each coordinate an expression of the states.
    pub segments: Vec<Vec<[Value; 2]>>,
}

/// A model file as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelFileCfg {
    /// `model`.
    pub kind: String,
    /// The plant's name (tables, recordings).
    pub name: String,
    /// One sentence.
    #[serde(default)]
    pub description: String,
    /// A list of names, or a map `name: { unit, count }`.
    pub states: Value,
    /// `name: { min, max, unit }`; absent: an autonomous system.
    #[serde(default)]
    pub inputs: Option<Mapping>,
    /// `name: value`.
    #[serde(default)]
    pub parameters: Option<Mapping>,
    /// `name: expression`, in order: subexpressions the later definitions and
    /// every other expression may use (`mu: cart_mass + pole_mass`).
    #[serde(default)]
    pub definitions: Option<Mapping>,
    /// `state: d(state)/dt`.
    pub dynamics: Mapping,
    /// The integrators.
    #[serde(default)]
    pub discretisation: DiscretisationCfg,
    /// `name: { measure, sigma, rate_hz, unit }`.
    pub sensors: Mapping,
    /// `diagonal`, `white_acceleration`, `matrix` or `none`.
    pub process_noise: Option<Value>,
    /// The prior, from which the initial truth is drawn.
    pub prior: PriorCfg,
    /// `open_loop`, `state_feedback` or `law`; absent: zero inputs.
    #[serde(default)]
    pub controller: Option<Value>,
    /// When a run ends as the plant's failure.
    #[serde(default)]
    pub failure: Option<FailureCfg>,
    /// A 2D drawing for the recordings.
    #[serde(default)]
    pub sketch: Option<SketchCfg>,
    /// The filters' `Q = q_scale · Q_true` unless the experiment sets one (default 1).
    #[serde(default)]
    pub q_scale: Option<f64>,
    /// The state the verdict leads with (default: the first no sensor measures).
    #[serde(default)]
    pub focus: Option<String>,
    /// Two states the recordings plot against each other.
    #[serde(default)]
    pub phase: Option<[String; 2]>,
    /// The states the Markdown tables and the recordings' time series show
    /// (default: all; Parquet files always have every state).
    #[serde(default)]
    pub shown: Option<Vec<String>>,
}

/// The most states a model file may have: its Jacobian's n² entries are
/// derived symbolically and checked at the prior mean when it loads.
pub const MAX_STATES: usize = 200;

/// The controller of a checked model file.
#[derive(Debug, Clone, PartialEq)]
pub enum Controller {
    /// Zero inputs.
    None,
    /// The discrete LQR of the filters' model linearised at the origin,
    /// `u = −K·x̂`, `K` computed when the plant is built (one input).
    Lqr {
        /// State weights (the diagonal of Q).
        q: Vec<f64>,
        /// Input weight.
        r: f64,
    },
    /// `u = −K·(x̂ − r)`, `K` row-major `U × N`.
    StateFeedback {
        /// The gain.
        gain: Vec<f64>,
        /// The reference.
        reference: Vec<f64>,
    },
    /// `u = law(x̂, t)` (or `u(t)` for an open loop): one output per input,
    /// with its register template bound to the nominal parameters.
    Program(Program, Vec<f64>),
}

/// A checked, compiled model file.
#[derive(Debug, Clone)]
pub struct ModelSpec {
    /// The plant's name.
    pub name: String,
    /// Its description.
    pub description: String,
    /// Where it came from (a file path, or `inline`), for messages.
    pub origin: String,
    /// The layout (leaked once per load: `Layout` holds `&'static str`).
    pub layout: &'static Layout,
    /// The compiled dynamics and measurement.
    pub programs: Arc<Programs>,
    /// Parameter names, in slot order.
    pub parameter_names: Vec<String>,
    /// The nominal parameters, which the filters believe.
    pub parameters: Vec<f64>,
    /// The programs bound to the nominal parameters.
    pub nominal: Arc<Bound>,
    /// Filter step (s).
    pub dt: f64,
    /// The filters' discretisation.
    pub scheme: Discretisation,
    /// RK4 substeps of the truth.
    pub truth_substeps: u32,
    /// `Q_true` per filter step, row-major `n × n`.
    pub q_true: Vec<f64>,
    /// Sensor σ.
    pub sigmas: Vec<f64>,
    /// Sensor rates (Hz), where the file gives them.
    pub rates: Vec<Option<f64>>,
    /// Prior mean.
    pub prior_mean: Vec<f64>,
    /// Prior standard deviations.
    pub prior_std: Vec<f64>,
    /// `|u_i| ≤ limits[i]` (infinite: no limit).
    pub limits: Vec<f64>,
    /// The controller.
    pub controller: Controller,
    /// `failure.when` compiled (slots: states and parameters) with its
    /// template, its text and reason.
    pub failure: Option<(Program, Vec<f64>, String, String)>,
    /// The sketch's coordinates compiled, with its template, and each
    /// polyline's point count.
    pub sketch: Option<(Program, Vec<f64>, Vec<usize>)>,
    /// The file's `q_scale` (default 1).
    pub q_scale: f64,
    /// The phase view's states.
    pub phase: Option<(usize, usize)>,
    /// The symbolic `g`, `A`, `h`, `H` for `estlab plant`: `(what, expression)`.
    pub symbolic: Vec<(String, String)>,
}

impl PartialEq for ModelSpec {
    fn eq(&self, other: &Self) -> bool {
        self.name == other.name
            && self.programs == other.programs
            && self.parameters == other.parameters
            && self.q_true == other.q_true
            && self.sigmas == other.sigmas
            && self.dt == other.dt
            && self.scheme == other.scheme
    }
}

/// The slot layout: states, inputs, parameters, `t`, estimates.
struct Slots {
    n: usize,
    u: usize,
    p: usize,
}

impl Slots {
    fn input(&self, i: usize) -> u32 {
        (self.n + i) as u32
    }
    fn param(&self, i: usize) -> u32 {
        (self.n + self.u + i) as u32
    }
    fn t(&self) -> u32 {
        (self.n + self.u + self.p) as u32
    }
    fn hat(&self, i: usize) -> u32 {
        (self.n + self.u + self.p + 1 + i) as u32
    }
    fn total(&self) -> usize {
        2 * self.n + self.u + self.p + 1
    }
}

/// Checking state: the validator, the file's text (for carets) and the path prefix.
struct Ctx<'v, 'a, 't> {
    v: &'v mut Validator<'a>,
    text: &'t str,
    prefix: &'t str,
}

impl Ctx<'_, '_, '_> {
    fn path(&self, p: &str) -> String {
        format!("{}{p}", self.prefix)
    }
    fn problem(&mut self, p: &str, msg: impl Into<String>) {
        let path = self.path(p);
        self.v.problem(&path, msg);
    }

    /// A problem in the expression `src` at `p`: its line, the column of the
    /// bad token, and a caret under it.
    fn expr_problem(&mut self, p: &str, src: &str, e: &expr::ExprError) {
        let path = self.path(p);
        let at = locate(self.text, &path);
        let (line, column) = match at {
            Some((l, c)) => {
                let line_text = self.text.lines().nth(l - 1).unwrap_or("");
                let from = (c - 1).min(line_text.len());
                let col = line_text[from..]
                    .find(src)
                    .map(|off| line_text[..from + off + e.span.start].chars().count() + 1);
                (Some(l), col.or(Some(c)))
            }
            None => (None, None),
        };
        self.v.problems.push(Problem {
            line,
            column,
            path,
            message: format!("{}\n{}", e.message, expr::caret(src, e.span)),
        });
    }

    /// Parses and builds the expression at `p`.
    fn build(&mut self, g: &mut Graph, scope: &Scope, p: &str, value: &Value) -> Option<Id> {
        let src = match value {
            Value::String(s) => s.clone(),
            Value::Number(n) => n.to_string(),
            other => {
                self.problem(
                    p,
                    format!(
                        "{} is not an expression: write a number or a formula such as `v*cos(heading)`",
                        describe(other)
                    ),
                );
                return None;
            }
        };
        let ast: Ast = match expr::parse(&src) {
            Ok(a) => a,
            Err(e) => {
                self.expr_problem(p, &src, &e.into());
                return None;
            }
        };
        match scope.build(g, &ast) {
            Ok(id) => Some(id),
            Err(e) => {
                self.expr_problem(p, &src, &e);
                None
            }
        }
    }
}

fn describe(v: &Value) -> String {
    match v {
        Value::Null => "an empty value".into(),
        Value::Bool(b) => format!("`{b}`"),
        Value::Sequence(_) => "a list".into(),
        Value::Mapping(_) => "a map".into(),
        _ => "this value".into(),
    }
}

fn key_str(k: &Value) -> String {
    k.as_str().map_or_else(|| format!("{k:?}"), str::to_string)
}

fn leak(s: &str) -> &'static str {
    Box::leak(s.to_string().into_boxed_str())
}

/// A state as declared: its name, unit and family size (`None`: one state).
struct Declared {
    name: String,
    unit: String,
    count: Option<u32>,
}

impl ModelSpec {
    /// Reads and checks a model file; `text` is the YAML the problems' lines
    /// refer to, `prefix` the path of `value` in it (`""` for a file,
    /// `"plant."` inline). `None` when there were problems (all reported).
    pub(crate) fn check(
        v: &mut Validator<'_>,
        text: &str,
        prefix: &str,
        value: &Value,
        origin: &str,
        dt: f64,
    ) -> Option<ModelSpec> {
        let section = prefix.trim_end_matches('.');
        let cfg: ModelFileCfg = match serde_yaml::from_value::<ModelFileCfg>(value.clone()) {
            Ok(c) => c,
            Err(e) => {
                let msg = e.to_string().replace("expected one of", "allowed:");
                let field = msg
                    .strip_prefix("unknown field `")
                    .and_then(|r| r.split('`').next())
                    .map(|f| format!("{prefix}{f}"));
                let missing = msg
                    .strip_prefix("missing field `")
                    .and_then(|r| r.split('`').next())
                    .map(|f| {
                        format!("{msg}: a model file needs kind, name, states, dynamics, sensors, process_noise and prior (docs/plants/model-files.md); `{f}` is absent")
                    });
                v.problem(field.as_deref().unwrap_or(section), missing.unwrap_or(msg));
                return None;
            }
        };
        let before = v.problems.len();
        let mut cx = Ctx { v, text, prefix };
        let spec = Self::check_cfg(&mut cx, &cfg, origin, dt);
        if cx.v.problems.len() > before {
            None
        } else {
            spec
        }
    }

    #[allow(clippy::too_many_lines)]
    fn check_cfg(
        cx: &mut Ctx<'_, '_, '_>,
        cfg: &ModelFileCfg,
        origin: &str,
        dt: f64,
    ) -> Option<Self> {
        if cfg.kind != "model" {
            cx.problem(
                "kind",
                format!("`{}`: a model file has `kind: model`", cfg.kind),
            );
        }
        if !crate::config::is_safe_name(&cfg.name) {
            cx.problem(
                "name",
                format!(
                    "`{}` is not a safe plant name (lower-case letters, digits, `-`, `_`)",
                    cfg.name
                ),
            );
        }
        // States, in declaration order, families expanded.
        let declared = Self::states(cx, &cfg.states);
        let mut scope = Scope::new();
        let mut names: Vec<String> = Vec::new();
        let mut units: Vec<String> = Vec::new();
        let mut family_of: Vec<Option<(String, u32)>> = Vec::new();
        for d in &declared {
            match d.count {
                None => {
                    scope.define(&d.name, Symbol::Slot(names.len() as u32));
                    names.push(d.name.clone());
                    units.push(d.unit.clone());
                    family_of.push(None);
                }
                Some(c) => {
                    scope.define(
                        &d.name,
                        Symbol::Family {
                            first: names.len() as u32,
                            count: c,
                        },
                    );
                    for k in 0..c {
                        names.push(format!("{}_{k}", d.name));
                        units.push(d.unit.clone());
                        family_of.push(Some((d.name.clone(), k)));
                    }
                }
            }
        }
        let n = names.len();
        // Inputs.
        let mut input_names = Vec::new();
        let mut input_units = Vec::new();
        let mut limits = Vec::new();
        for (k, val) in cfg.inputs.iter().flatten() {
            let name = key_str(k);
            let path = format!("inputs.{name}");
            let ic: InputCfg = match val {
                Value::Null => InputCfg::default(),
                other => match serde_yaml::from_value(other.clone()) {
                    Ok(c) => c,
                    Err(e) => {
                        cx.problem(&path, e.to_string());
                        InputCfg::default()
                    }
                },
            };
            let limit = match (ic.min, ic.max) {
                (None, None) => f64::INFINITY,
                (Some(lo), Some(hi))
                    if lo.is_finite() && hi.is_finite() && lo == -hi && hi > 0.0 =>
                {
                    hi
                }
                (lo, hi) => {
                    cx.problem(
                        &path,
                        format!(
                            "limits min = {lo:?}, max = {hi:?}: give both, symmetric about 0 (min = −max, max > 0), or neither; the runner clips |u| ≤ max (asymmetric limits are not supported yet)"
                        ),
                    );
                    f64::INFINITY
                }
            };
            input_names.push(name);
            input_units.push(ic.unit.unwrap_or_default());
            limits.push(limit);
        }
        let u = input_names.len();
        // Parameters.
        let mut parameter_names = Vec::new();
        let mut parameters = Vec::new();
        for (k, val) in cfg.parameters.iter().flatten() {
            let name = key_str(k);
            match val.as_f64() {
                Some(x) if x.is_finite() => {
                    parameter_names.push(name);
                    parameters.push(x);
                }
                _ => cx.problem(
                    &format!("parameters.{name}"),
                    format!("{} is not a finite number", describe(val)),
                ),
            }
        }
        let p = parameters.len();
        let slots = Slots { n, u, p };
        // Every name once: the declared ones, a family's members (`x_0`, …),
        // the estimates a law reads (`<state>_hat`) and the sensors.
        let mut seen = std::collections::BTreeMap::<String, &str>::new();
        let members: Vec<String> = names
            .iter()
            .zip(&family_of)
            .filter(|(_, f)| f.is_some())
            .map(|(n, _)| n.clone())
            .collect();
        let hats: Vec<String> = names
            .iter()
            .map(|n| format!("{n}_hat"))
            .chain(
                declared
                    .iter()
                    .filter(|d| d.count.is_some())
                    .map(|d| format!("{}_hat", d.name)),
            )
            .collect();
        let sensor_keys: Vec<String> = cfg.sensors.keys().map(key_str).collect();
        for (list, what) in [
            (
                declared.iter().map(|d| d.name.clone()).collect::<Vec<_>>(),
                "states",
            ),
            (members, "states (a family's members)"),
            (input_names.clone(), "inputs"),
            (parameter_names.clone(), "parameters"),
            (
                cfg.definitions
                    .iter()
                    .flatten()
                    .map(|(k, _)| key_str(k))
                    .collect(),
                "definitions",
            ),
            (hats, "the estimates `<state>_hat` a controller law reads"),
        ] {
            for name in list {
                if ["t", "pi", "i"].contains(&name.as_str())
                    || expr::FUNCTIONS.iter().any(|(f, _)| *f == name)
                {
                    cx.problem(
                        &format!("{what}.{name}"),
                        format!("`{name}` is reserved (t, pi, i and the function names): choose another name"),
                    );
                }
                if !name
                    .chars()
                    .next()
                    .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
                    || !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
                {
                    cx.problem(
                        &format!("{what}.{name}"),
                        format!("`{name}` is not a name: letters, digits and `_`, starting with a letter"),
                    );
                }
                if let Some(other) = seen.insert(name.clone(), what) {
                    let at = match what {
                        "inputs" | "parameters" | "definitions" => format!("{what}.{name}"),
                        _ => "states".to_string(),
                    };
                    cx.problem(
                        &at,
                        format!("`{name}` is defined twice (in {other} and in {what}): rename one"),
                    );
                }
            }
        }
        if u > 1 {
            for name in input_names.iter().filter(|n| n.starts_with("cmd_")) {
                cx.problem(
                    &format!("inputs.{name}"),
                    format!("`{name}`: with several inputs the columns are `u_<input>` and `u_cmd_<input>`, so an input called `cmd_…` could share a column with another's command: rename it"),
                );
            }
        }
        for name in &sensor_keys {
            if !name.chars().next().is_some_and(|c| c.is_ascii_alphabetic())
                || !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
            {
                cx.problem(
                    &format!("sensors.{name}"),
                    format!("`{name}` is not a sensor name: letters, digits and `_`, starting with a letter (it names the column z_<name>)"),
                );
            }
        }
        if n > MAX_STATES {
            cx.problem(
                "states",
                format!("{n} states: a model file has at most {MAX_STATES} (its Jacobian has n² entries, derived symbolically)"),
            );
            return None;
        }
        for (i, name) in input_names.iter().enumerate() {
            scope.define(name, Symbol::Slot(slots.input(i)));
        }
        for (i, name) in parameter_names.iter().enumerate() {
            scope.define(name, Symbol::Slot(slots.param(i)));
        }
        let mut g = Graph::new();
        // Definitions, in order; each may use the ones before it.
        let mut definitions: Vec<(String, Id)> = Vec::new();
        {
            let mut def_scope = scope.clone();
            def_scope.refuse(
                "t",
                "the dynamics and the sensors are time-invariant here; time enters through the controller (`open_loop`, `law`)",
            );
            for (k, val) in cfg.definitions.iter().flatten() {
                let name = key_str(k);
                if let Some(id) = cx.build(&mut g, &def_scope, &format!("definitions.{name}"), val)
                {
                    def_scope.define(&name, Symbol::Node(id));
                    scope.define(&name, Symbol::Node(id));
                    definitions.push((name, id));
                }
            }
        }
        // Dynamics: every state exactly once.
        let mut dyn_scope = scope.clone();
        dyn_scope.refuse(
            "t",
            "the dynamics and the sensors are time-invariant here; time enters through the controller (`open_loop`, `law`)",
        );
        let mut equations: Vec<Option<Id>> = vec![None; n];
        let mut written = vec![false; n];
        for (k, val) in &cfg.dynamics {
            let key = key_str(k);
            let path = format!("dynamics.{key}");
            let (base, index) = match key.split_once('[') {
                Some((b, rest)) => (
                    b.to_string(),
                    Some(rest.trim_end_matches(']').trim().to_string()),
                ),
                None => (key.clone(), None),
            };
            let Some(sym) = scope.get(&base).filter(|s| {
                matches!(s, Symbol::Slot(x) if (*x as usize) < n)
                    || matches!(s, Symbol::Family { .. })
            }) else {
                let near = expr::nearest(
                    &base,
                    names
                        .iter()
                        .map(String::as_str)
                        .chain(declared.iter().map(|d| d.name.as_str())),
                );
                cx.problem(
                    &path,
                    format!(
                        "an equation for `{key}`, which is not a state{} (states: {})",
                        near.map_or(String::new(), |x| format!(": did you mean `{x}`?")),
                        declared
                            .iter()
                            .map(|d| d.name.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                );
                continue;
            };
            let members: Vec<(usize, Option<i64>)> = match (sym, index.as_deref()) {
                (Symbol::Slot(s), None) => vec![(s as usize, None)],
                (Symbol::Family { first, count }, Some("i")) => (0..count)
                    .map(|k| ((first + k) as usize, Some(i64::from(k))))
                    .collect(),
                (Symbol::Family { first, count }, Some(idx)) => match idx.parse::<u32>() {
                    Ok(k) if k < count => vec![((first + k) as usize, Some(i64::from(k)))],
                    _ => {
                        cx.problem(
                            &path,
                            format!(
                                "`{key}`: a family's equation is `{base}[i]` (every member) or `{base}[k]` for one member, 0 ≤ k < {count}"
                            ),
                        );
                        continue;
                    }
                },
                (Symbol::Family { count, .. }, None) => {
                    cx.problem(
                        &path,
                        format!(
                            "`{base}` is a family of {count}: write its equation as `{base}[i]`"
                        ),
                    );
                    continue;
                }
                _ => {
                    cx.problem(
                        &path,
                        format!("`{base}` is not an indexed family: write `{base}`"),
                    );
                    continue;
                }
            };
            for (state, i) in members {
                if written[state] {
                    cx.problem(
                        &path,
                        format!(
                            "a second equation for `{}`: every state has exactly one",
                            names[state]
                        ),
                    );
                    continue;
                }
                written[state] = true;
                dyn_scope.index = i;
                let before = cx.v.problems.len();
                equations[state] = cx.build(&mut g, &dyn_scope, &path, val);
                if cx.v.problems.len() > before {
                    // One report per equation, not one per member of its family.
                    break;
                }
            }
        }
        dyn_scope.index = None;
        // Sensors, the failure rule and the sketch are functions of the
        // states and parameters: `Model::measure` has no input.
        let mut state_scope = dyn_scope.clone();
        for name in &input_names {
            state_scope.refuse(
                name,
                "readings, the failure rule and the sketch depend on the states and parameters only",
            );
        }
        let first_input = slots.input(0);
        let after_inputs = slots.input(u);
        for (name, id) in &definitions {
            if g.depends_on(*id, &|s| (first_input..after_inputs).contains(&s)) {
                state_scope.refuse(
                    name,
                    "this definition reads an input; readings, the failure rule and the sketch depend on the states and parameters only",
                );
            }
        }
        for (i, w) in written.iter().enumerate() {
            if !w {
                let at = match &family_of[i] {
                    Some((f, _)) => {
                        format!("`{}` (a member of `{f}`; write `{f}[i]: …`)", names[i])
                    }
                    None => format!("`{}`", names[i]),
                };
                cx.problem(
                    "dynamics",
                    format!("the state {at} has no equation: add `{}: <d/dt>`", names[i]),
                );
            }
        }
        // Sensors.
        let mut sensor_names = Vec::new();
        let mut sensor_units = Vec::new();
        let mut measures: Vec<Option<Id>> = Vec::new();
        let mut sigmas = Vec::new();
        let mut rates = Vec::new();
        let mut sensor_paths = Vec::new();
        for (k, val) in &cfg.sensors {
            let name = key_str(k);
            let path = format!("sensors.{name}");
            let sc: SensorCfg = match serde_yaml::from_value(val.clone()) {
                Ok(c) => c,
                Err(e) => {
                    let msg = e.to_string().replace("expected one of", "allowed:");
                    cx.problem(&path, format!("{msg}{}", comma_hint(&msg)));
                    continue;
                }
            };
            if !(sc.sigma.is_finite() && sc.sigma > 0.0) {
                cx.problem(
                    &format!("{path}.sigma"),
                    format!(
                        "{} is not allowed: a positive finite standard deviation is required",
                        sc.sigma
                    ),
                );
            }
            if let Some(r) = sc.rate_hz
                && !(r.is_finite() && r > 0.0)
            {
                cx.problem(
                    &format!("{path}.rate_hz"),
                    format!("{r} Hz is not allowed: a positive finite rate is required"),
                );
            }
            let id = cx.build(
                &mut g,
                &state_scope,
                &format!("{path}.measure"),
                &sc.measure,
            );
            sensor_names.push(name);
            sensor_units.push(sc.unit);
            measures.push(id);
            sigmas.push(sc.sigma);
            rates.push(sc.rate_hz);
            sensor_paths.push(format!("{path}.measure"));
        }
        if sensor_names.is_empty() {
            cx.problem("sensors", "is empty: at least one sensor is required");
        }
        let m = sensor_names.len();
        // Process noise.
        let q_true = Self::process_noise(cx, cfg.process_noise.as_ref(), &scope, &names, n, dt);
        // Prior.
        for (what, list) in [("mean", &cfg.prior.mean), ("std", &cfg.prior.std)] {
            if list.len() != n {
                cx.problem(
                    &format!("prior.{what}"),
                    format!(
                        "has {} entries: the model has {n} states ({})",
                        list.len(),
                        names.join(", ")
                    ),
                );
            }
        }
        for (i, s) in cfg.prior.mean.iter().enumerate() {
            if !s.is_finite() {
                cx.problem(
                    &format!("prior.mean[{i}]"),
                    format!("{s} is not a finite number"),
                );
            }
        }
        for (i, s) in cfg.prior.std.iter().enumerate() {
            if !(s.is_finite() && *s > 0.0) {
                cx.problem(
                    &format!("prior.std[{i}]"),
                    format!("{s} is not allowed: a positive finite standard deviation is required"),
                );
            }
        }
        // Discretisation.
        let d = &cfg.discretisation;
        if d.truth != "rk4" {
            cx.problem(
                "discretisation.truth",
                format!("unknown integrator `{}` (allowed: rk4)", d.truth),
            );
        }
        for (field, k) in [
            ("truth_substeps", d.truth_substeps),
            ("filter_substeps", d.filter_substeps),
        ] {
            if k == 0 {
                cx.problem(
                    &format!("discretisation.{field}"),
                    "0 is not allowed: at least 1 substep is required",
                );
            }
        }
        let scheme = match d.filter.as_str() {
            "euler" => Discretisation::Euler,
            "rk4" => Discretisation::Rk4 {
                substeps: d.filter_substeps.max(1),
            },
            other => {
                cx.problem(
                    "discretisation.filter",
                    format!("unknown discretisation `{other}` (allowed: euler, rk4)"),
                );
                Discretisation::Euler
            }
        };
        // Controller.
        let mut law_scope = scope.clone();
        for (i, name) in names.iter().enumerate() {
            law_scope.define(&format!("{name}_hat"), Symbol::Slot(slots.hat(i)));
            law_scope.refuse(
                name,
                &format!("the controller sees the estimate only: write `{name}_hat`"),
            );
        }
        for d in &declared {
            if let Some(c) = d.count {
                law_scope.define(
                    &format!("{}_hat", d.name),
                    Symbol::Family {
                        first: match scope.get(&d.name) {
                            Some(Symbol::Family { first, .. }) => slots.hat(first as usize),
                            _ => slots.hat(0),
                        },
                        count: c,
                    },
                );
                law_scope.refuse(
                    &d.name,
                    &format!(
                        "the controller sees the estimate only: write `{}_hat[k]`",
                        d.name
                    ),
                );
            }
        }
        law_scope.define("t", Symbol::Slot(slots.t()));
        for (name, id) in &definitions {
            if g.depends_on(*id, &|s| {
                (s as usize) < n || (first_input..after_inputs).contains(&s)
            }) {
                law_scope.refuse(
                    name,
                    "this definition reads the true state or an input; a controller sees the estimates `<state>_hat` only",
                );
            }
        }
        for name in &input_names {
            law_scope.refuse(
                name,
                "a controller computes the inputs; it cannot read them",
            );
        }
        let mut open_scope = scope.clone();
        open_scope.define("t", Symbol::Slot(slots.t()));
        for name in &names {
            open_scope.refuse(name, "an open loop is a function of t and the parameters; use `law:` to feed back `<state>_hat`");
        }
        for d in &declared {
            open_scope.refuse(&d.name, "an open loop is a function of t and the parameters; use `law:` to feed back `<state>_hat`");
        }
        for name in &input_names {
            open_scope.refuse(
                name,
                "a controller computes the inputs; it cannot read them",
            );
        }
        for (name, id) in &definitions {
            if g.depends_on(*id, &|s| {
                (s as usize) < n || (first_input..after_inputs).contains(&s)
            }) {
                open_scope.refuse(
                    name,
                    "this definition reads the state or an input; an open loop is a function of t and the parameters",
                );
            }
        }
        let mut control_ids: Vec<Option<Id>> = Vec::new();
        let mut control_kind = String::new();
        let controller = match &cfg.controller {
            None | Some(Value::Null) => Controller::None,
            Some(Value::Mapping(map)) if map.len() == 1 => {
                let (k, body) = map
                    .iter()
                    .next()
                    .map(|(k, b)| (key_str(k), b))
                    .unwrap_or((String::new(), &Value::Null));
                match k.as_str() {
                    "open_loop" | "law" => {
                        control_kind.clone_from(&k);
                        let sc = if k == "law" { &law_scope } else { &open_scope };
                        match body.as_mapping() {
                            Some(exprs) => {
                                let mut by_input: Vec<Option<&Value>> = vec![None; u];
                                for (ik, e) in exprs {
                                    let iname = key_str(ik);
                                    match input_names.iter().position(|x| *x == iname) {
                                        Some(i) => by_input[i] = Some(e),
                                        None => cx.problem(
                                            &format!("controller.{k}.{iname}"),
                                            format!(
                                                "`{iname}` is not an input (inputs: {})",
                                                input_names.join(", ")
                                            ),
                                        ),
                                    }
                                }
                                for (i, e) in by_input.iter().enumerate() {
                                    match e {
                                        Some(e) => {
                                            let path = format!("controller.{k}.{}", input_names[i]);
                                            control_ids.push(cx.build(&mut g, sc, &path, e));
                                        }
                                        None => {
                                            cx.problem(
                                                &format!("controller.{k}"),
                                                format!("no expression for the input `{}`: give one per input", input_names[i]),
                                            );
                                        }
                                    }
                                }
                            }
                            None => cx.problem(
                                &format!("controller.{k}"),
                                "is not a map `input: expression`",
                            ),
                        }
                        Controller::None
                    }
                    "state_feedback" => Self::state_feedback(cx, body, n, u),
                    "lqr" => Self::lqr(cx, body, n, u),
                    other => {
                        cx.problem(
                            "controller",
                            format!("unknown controller `{other}` (allowed: open_loop, state_feedback, lqr, law)"),
                        );
                        Controller::None
                    }
                }
            }
            Some(_) => {
                cx.problem(
                    "controller",
                    "is not one of `open_loop: {…}`, `state_feedback: {gain, reference}`, `law: {…}`",
                );
                Controller::None
            }
        };
        if u == 0 && !matches!(controller, Controller::None) {
            cx.problem(
                "controller",
                "the model has no inputs: remove the controller",
            );
        }
        // Failure.
        let failure_id = cfg
            .failure
            .as_ref()
            .map(|f| cx.build(&mut g, &state_scope, "failure.when", &f.when));
        // Sketch.
        let mut sketch_ids: Vec<Option<Id>> = Vec::new();
        let mut sketch_lens = Vec::new();
        if let Some(s) = &cfg.sketch {
            for (si, seg) in s.segments.iter().enumerate() {
                sketch_lens.push(seg.len());
                for (pi, pt) in seg.iter().enumerate() {
                    for (ci, c) in pt.iter().enumerate() {
                        let path = format!("sketch.segments[{si}][{pi}][{ci}]");
                        sketch_ids.push(cx.build(&mut g, &state_scope, &path, c));
                    }
                }
            }
        }
        // Layout extras.
        let focus_name = cfg.focus.clone();
        let phase = cfg.phase.as_ref().and_then(|[a, b]| {
            let ia = names.iter().position(|x| x == a);
            let ib = names.iter().position(|x| x == b);
            match (ia, ib) {
                (Some(a), Some(b)) => Some((a, b)),
                _ => {
                    cx.problem(
                        "phase",
                        format!("[{a}, {b}]: both must be states ({})", names.join(", ")),
                    );
                    None
                }
            }
        });
        let shown = cfg.shown.as_ref().map(|list| {
            let mut idx = Vec::new();
            for (k, name) in list.iter().enumerate() {
                match names.iter().position(|x| x == name) {
                    Some(i) if !idx.contains(&i) => idx.push(i),
                    Some(_) => {
                        cx.problem(&format!("shown[{k}]"), format!("`{name}` is listed twice"))
                    }
                    None => cx.problem(
                        &format!("shown[{k}]"),
                        format!("`{name}` is not a state ({})", names.join(", ")),
                    ),
                }
            }
            if list.is_empty() {
                cx.problem(
                    "shown",
                    "is empty: list at least one state, or leave it out to show all",
                );
            }
            idx
        });
        if let Some(q) = cfg.q_scale
            && !(q.is_finite() && q > 0.0)
        {
            cx.problem(
                "q_scale",
                format!("{q} is not allowed: a positive finite number is required"),
            );
        }
        let (Some(equations), Some(measures)) = (
            equations.into_iter().collect::<Option<Vec<Id>>>(),
            measures.into_iter().collect::<Option<Vec<Id>>>(),
        ) else {
            return None;
        };
        let control_ids: Option<Vec<Id>> = control_ids.into_iter().collect();
        let sketch_ids: Option<Vec<Id>> = sketch_ids.into_iter().collect();
        let failure_id = match failure_id {
            Some(None) => return None,
            Some(Some(id)) => Some(id),
            None => None,
        };
        // Jacobians: A = ∂g/∂x, H = ∂h/∂x, symbolically in the same graph.
        let mut a = Vec::with_capacity(n * n);
        for &e in &equations {
            for j in 0..n {
                a.push(g.derivative(e, j as u32));
            }
        }
        let mut hj = Vec::with_capacity(m * n);
        for &e in &measures {
            for j in 0..n {
                hj.push(g.derivative(e, j as u32));
            }
        }
        let total = slots.total();
        let is_param = |s: u32| (slots.param(0)..slots.param(p)).contains(&s);
        let hh_out: Vec<Id> = measures.iter().chain(&hj).copied().collect();
        let programs = Arc::new(Programs {
            n,
            u,
            p,
            m,
            // The model's programs read no `t` and no estimates (their scopes
            // refuse them): their register files end at the parameters.
            g: Program::compile(&g, &equations, n + u + p, &is_param),
            a: Program::compile(&g, &a, n + u + p, &is_param),
            h: Program::compile(&g, &measures, n + u + p, &is_param),
            hh: Program::compile(&g, &hh_out, n + u + p, &is_param),
            direct: measures
                .iter()
                .map(|&e| match g.node(e) {
                    estlab_model::expr::Node::Var(s) if (s as usize) < n => Some(s as usize),
                    _ => None,
                })
                .collect(),
        });
        let mut param_slots = vec![0.0; total];
        param_slots[n + u..n + u + p].copy_from_slice(&parameters);
        let bind = |ids: &[Id]| {
            let prog = Program::compile(&g, ids, total, &is_param);
            let template = prog.bind(&param_slots);
            (prog, template)
        };
        let controller = match (&control_ids, controller) {
            (Some(ids), Controller::None) if !ids.is_empty() => {
                let (prog, template) = bind(ids);
                Controller::Program(prog, template)
            }
            (_, c) => c,
        };
        let failure = match (failure_id, &cfg.failure) {
            (Some(id), Some(f)) => {
                let (prog, template) = bind(&[id]);
                Some((prog, template, value_text(&f.when), f.reason.clone()))
            }
            _ => None,
        };
        let sketch = sketch_ids.filter(|ids| !ids.is_empty()).map(|ids| {
            let (prog, template) = bind(&ids);
            (prog, template, sketch_lens)
        });
        // The symbolic maps, for `estlab plant`.
        let slot_name = |s: u32| -> String {
            let s = s as usize;
            if s < n {
                names[s].clone()
            } else if s < n + u {
                input_names[s - n].clone()
            } else if s < n + u + p {
                parameter_names[s - n - u].clone()
            } else if s == n + u + p {
                "t".into()
            } else {
                format!("{}_hat", names[s - n - u - p - 1])
            }
        };
        let mut symbolic = Vec::new();
        for (i, &e) in equations.iter().enumerate() {
            symbolic.push((format!("d{}/dt", names[i]), g.display(e, &slot_name)));
        }
        for (i, row) in a.chunks(n.max(1)).enumerate() {
            for (j, &e) in row.iter().enumerate() {
                if g.constant(e) != Some(0.0) {
                    symbolic.push((
                        format!("A[{}, {}]", names[i], names[j]),
                        g.display(e, &slot_name),
                    ));
                }
            }
        }
        for (j, &e) in measures.iter().enumerate() {
            symbolic.push((format!("h {}", sensor_names[j]), g.display(e, &slot_name)));
        }
        for (j, row) in hj.chunks(n.max(1)).enumerate() {
            for (i, &e) in row.iter().enumerate() {
                if g.constant(e) != Some(0.0) {
                    symbolic.push((
                        format!("H[{}, {}]", sensor_names[j], names[i]),
                        g.display(e, &slot_name),
                    ));
                }
            }
        }
        // Rates: a state whose equation is another bare state has that state as its rate.
        let rate_of: Vec<Option<usize>> = equations
            .iter()
            .map(|&e| match g.node(e) {
                estlab_model::expr::Node::Var(s) if (s as usize) < n => Some(s as usize),
                _ => None,
            })
            .collect();
        let direct_of: Vec<Option<usize>> = measures
            .iter()
            .map(|&e| match g.node(e) {
                estlab_model::expr::Node::Var(s) if (s as usize) < n => Some(s as usize),
                _ => None,
            })
            .collect();
        let measured: Vec<bool> = (0..n).map(|i| direct_of.contains(&Some(i))).collect();
        let focus = match focus_name {
            Some(f) => match names.iter().position(|x| *x == f) {
                Some(i) => i,
                None => {
                    cx.problem(
                        "focus",
                        format!("`{f}` is not a state ({})", names.join(", ")),
                    );
                    return None;
                }
            },
            None => (0..n).find(|&i| !measured[i]).unwrap_or(0),
        };
        // The state the settling time and the verdict's second line watch:
        // the first measured one, else the first that is not the focus (the
        // tables and recordings show the two apart).
        let upright = (0..n)
            .find(|&i| measured[i] && i != focus)
            .or_else(|| (0..n).find(|&i| i != focus))
            .unwrap_or(0);
        let states: Vec<StateDef> = (0..n)
            .map(|i| StateDef {
                name: leak(&names[i]),
                symbol: leak(&names[i]),
                unit: leak(&units[i]),
                quantity: leak(&names[i]),
                rate: rate_of[i],
            })
            .collect();
        let sensors: Vec<SensorDef> = (0..m)
            .map(|j| {
                let state = direct_of[j].unwrap_or_else(|| {
                    (0..n)
                        .find(|&i| g.constant(hj[j * n + i]) != Some(0.0))
                        .unwrap_or(0)
                });
                let unit = sensor_units[j].clone().unwrap_or_else(|| {
                    if direct_of[j].is_some() {
                        units[state].clone()
                    } else {
                        String::new()
                    }
                });
                SensorDef {
                    name: leak(&sensor_names[j]),
                    state,
                    direct: direct_of[j].is_some(),
                    unit: leak(&unit),
                }
            })
            .collect();
        let layout: &'static Layout = Box::leak(Box::new(Layout {
            plant: leak(&cfg.name),
            states,
            sensors,
            inputs: (0..u)
                .map(|i| InputDef {
                    name: leak(&input_names[i]),
                    unit: leak(&input_units[i]),
                })
                .collect(),
            focus,
            upright,
            cov_names: None,
            z_names: None,
            cov_block: None,
            shown,
            phase,
            inputs_by_name: true,
        }));
        let nominal = Arc::new(programs.bind(&parameters));
        let spec = ModelSpec {
            name: cfg.name.clone(),
            description: cfg.description.clone(),
            origin: origin.to_string(),
            layout,
            programs,
            parameter_names: parameter_names.clone(),
            parameters,
            nominal,
            dt,
            scheme,
            truth_substeps: d.truth_substeps.max(1),
            q_true,
            sigmas,
            rates,
            prior_mean: cfg.prior.mean.clone(),
            prior_std: cfg.prior.std.clone(),
            limits,
            controller,
            failure,
            sketch,
            q_scale: cfg.q_scale.unwrap_or(1.0),
            phase,
            symbolic,
        };
        let mut extra: Vec<(String, String, Id)> = Vec::new();
        for (i, id) in control_ids.iter().flatten().enumerate() {
            let path = format!("controller.{control_kind}.{}", input_names[i]);
            extra.push((path, format!("the command `{}`", input_names[i]), *id));
        }
        if let Some(id) = failure_id {
            extra.push(("failure.when".into(), "the failure rule".into(), id));
        }
        spec.check_finite(
            cx,
            &g,
            &equations,
            &a,
            &measures,
            &hj,
            &sensor_paths,
            &extra,
            &slot_name,
        );
        Some(spec)
    }

    fn states(cx: &mut Ctx<'_, '_, '_>, v: &Value) -> Vec<Declared> {
        let mut out = Vec::new();
        match v {
            Value::Sequence(items) => {
                for (i, it) in items.iter().enumerate() {
                    match it.as_str() {
                        Some(s) => out.push(Declared {
                            name: s.to_string(),
                            unit: String::new(),
                            count: None,
                        }),
                        None => cx.problem(&format!("states[{i}]"), "is not a name"),
                    }
                }
            }
            Value::Mapping(map) => {
                for (k, val) in map {
                    let name = key_str(k);
                    let path = format!("states.{name}");
                    let (mut unit, mut count) = (String::new(), None);
                    match val {
                        Value::Null => {}
                        Value::Mapping(props) => {
                            for (pk, pv) in props {
                                match (key_str(pk).as_str(), pv) {
                                    ("unit", Value::String(s)) => unit = s.clone(),
                                    ("count", c) => match c.as_u64() {
                                        Some(c) if (1..=10_000).contains(&c) => count = Some(c as u32),
                                        _ => cx.problem(
                                            &format!("{path}.count"),
                                            format!("{} is not allowed: a family has 1 to 10000 members", value_text(c)),
                                        ),
                                    },
                                    (other, _) => cx.problem(
                                        &format!("{path}.{other}"),
                                        format!("unknown field `{other}` (allowed: unit, count)"),
                                    ),
                                }
                            }
                        }
                        _ => cx.problem(&path, "is not a map `{ unit: …, count: … }`"),
                    }
                    out.push(Declared { name, unit, count });
                }
            }
            _ => cx.problem(
                "states",
                "is not a list of names or a map `name: { unit, count }`",
            ),
        }
        if out.is_empty() {
            cx.problem("states", "is empty: at least one state is required");
        }
        out
    }

    fn process_noise(
        cx: &mut Ctx<'_, '_, '_>,
        v: Option<&Value>,
        scope: &Scope,
        names: &[String],
        n: usize,
        dt: f64,
    ) -> Vec<f64> {
        let mut q = vec![0.0; n * n];
        let state_slots = |name: &str| -> Vec<usize> {
            match scope.get(name) {
                Some(Symbol::Slot(s)) if (s as usize) < n => vec![s as usize],
                Some(Symbol::Family { first, count }) => {
                    (first..first + count).map(|s| s as usize).collect()
                }
                _ => Vec::new(),
            }
        };
        let Some(v) = v else {
            cx.problem(
                "process_noise",
                "is missing: give `diagonal: {state: intensity}`, `white_acceleration: [...]`, `matrix: [[...]]` or `none`",
            );
            return q;
        };
        match v {
            Value::String(s) if s == "none" => {}
            Value::Mapping(map) if map.len() == 1 => {
                let (k, body) = map.iter().next().map(|(k, b)| (key_str(k), b)).unwrap_or((String::new(), &Value::Null));
                match (k.as_str(), body) {
                    ("diagonal", Value::Mapping(d)) => {
                        for (sk, sv) in d {
                            let s = key_str(sk);
                            let path = format!("process_noise.diagonal.{s}");
                            let idx = state_slots(&s);
                            if idx.is_empty() {
                                cx.problem(&path, format!("`{s}` is not a state ({})", names.join(", ")));
                                continue;
                            }
                            match sv.as_f64() {
                                Some(x) if x.is_finite() && x >= 0.0 => {
                                    for i in idx {
                                        q[i * n + i] = x * dt;
                                    }
                                }
                                _ => cx.problem(&path, format!("{} is not allowed: a finite intensity ≥ 0 is required", value_text(sv))),
                            }
                        }
                    }
                    ("white_acceleration", Value::Sequence(items)) => {
                        for (i, it) in items.iter().enumerate() {
                            let path = format!("process_noise.white_acceleration[{i}]");
                            let get = |f: &str| it.get(f);
                            let pos = get("position").and_then(Value::as_str).map(state_slots).unwrap_or_default();
                            let vel = get("velocity").and_then(Value::as_str).map(state_slots).unwrap_or_default();
                            let qv = get("q").and_then(Value::as_f64);
                            match (pos.len() == vel.len() && !pos.is_empty(), qv) {
                                (true, Some(qi)) if qi.is_finite() && qi >= 0.0 => {
                                    for (a, b) in pos.into_iter().zip(vel) {
                                        let blk = estlab_model::white_accel_q(qi, dt);
                                        q[a * n + a] = blk[(0, 0)];
                                        q[a * n + b] = blk[(0, 1)];
                                        q[b * n + a] = blk[(1, 0)];
                                        q[b * n + b] = blk[(1, 1)];
                                    }
                                }
                                _ => cx.problem(
                                    &path,
                                    format!("needs `position` and `velocity` (states of {}) and `q` ≥ 0", names.join(", ")),
                                ),
                            }
                        }
                    }
                    ("matrix", Value::Sequence(rows)) => {
                        let ok = rows.len() == n
                            && rows.iter().all(|r| r.as_sequence().is_some_and(|r| r.len() == n));
                        if !ok {
                            cx.problem("process_noise.matrix", format!("is not a {n} × {n} matrix (one row per state)"));
                        } else {
                            for (i, r) in rows.iter().enumerate() {
                                for (j, x) in r.as_sequence().into_iter().flatten().enumerate() {
                                    q[i * n + j] = x.as_f64().unwrap_or(f64::NAN);
                                }
                            }
                            let mq = nalgebra::DMatrix::from_row_slice(n, n, &q);
                            let sym = (0..n).all(|i| (0..n).all(|j| q[i * n + j] == q[j * n + i]));
                            let psd = q.iter().all(|x| x.is_finite())
                                && sym
                                && mq.symmetric_eigenvalues().iter().all(|e| *e >= -1e-12 * mq.norm());
                            if !psd {
                                cx.problem(
                                    "process_noise.matrix",
                                    "is not a finite symmetric positive-semidefinite matrix",
                                );
                            }
                        }
                    }
                    (other, _) => cx.problem(
                        "process_noise",
                        format!("`{other}` with this value is not a process noise (allowed: diagonal: {{state: q}}, white_acceleration: [{{position, velocity, q}}], matrix: [[…]], none)"),
                    ),
                }
            }
            _ => cx.problem(
                "process_noise",
                "is not one of `diagonal: {…}`, `white_acceleration: [...]`, `matrix: [[...]]`, `none`",
            ),
        }
        q
    }

    fn lqr(cx: &mut Ctx<'_, '_, '_>, body: &Value, n: usize, u: usize) -> Controller {
        if u != 1 {
            cx.problem(
                "controller.lqr",
                format!("the LQR controller takes one input; the model has {u}: use `state_feedback` with your gain"),
            );
        }
        for k in body
            .as_mapping()
            .into_iter()
            .flatten()
            .map(|(k, _)| key_str(k))
        {
            if k != "q" && k != "r" {
                cx.problem(
                    &format!("controller.lqr.{k}"),
                    format!("unknown field `{k}` (allowed: q, r)"),
                );
            }
        }
        let q: Vec<f64> = body
            .get("q")
            .and_then(Value::as_sequence)
            .map(|s| s.iter().map(|x| x.as_f64().unwrap_or(f64::NAN)).collect())
            .unwrap_or_default();
        if q.len() != n || !q.iter().all(|x| x.is_finite() && *x > 0.0) {
            cx.problem(
                "controller.lqr.q",
                format!(
                    "is not a list of {n} positive state weights (the diagonal of Q, one per state)"
                ),
            );
        }
        let r = body.get("r").and_then(Value::as_f64).unwrap_or(f64::NAN);
        if !(r.is_finite() && r > 0.0) {
            cx.problem("controller.lqr.r", "is not a positive input weight");
        }
        Controller::Lqr { q, r }
    }

    /// The `lqr` controller's gain (checked to have one input): the discrete
    /// LQR of the filters' model linearised at the origin (`A = F(0, 0)`,
    /// `B = f(0, 1) − f(0, 0)`, exact for dynamics affine in the input), as
    /// the built-in cart-pole computes it. An error when the iteration does
    /// not converge. Nothing for another controller.
    fn resolve_lqr<const N: usize, const M: usize, const U: usize>(
        &mut self,
    ) -> Result<(), String> {
        use estlab_model::Model;
        let Controller::Lqr { q, r } = &self.controller else {
            return Ok(());
        };
        let model: CompiledModel<N, M, U> =
            CompiledModel::new(Arc::clone(&self.nominal), self.dt, self.scheme);
        let zero = SVector::<f64, N>::zeros();
        let u0 = SVector::<f64, U>::zeros();
        let mut u1 = u0;
        u1[0] = 1.0;
        let a = model.transition_jacobian(&zero, &u0);
        let b = model.transition(&zero, &u1) - model.transition(&zero, &u0);
        let weights = SMatrix::<f64, N, N>::from_diagonal(&SVector::<f64, N>::from_column_slice(q));
        match estlab_model::dlqr(&a, &b, &weights, *r) {
            Some(k) => {
                self.controller = Controller::StateFeedback {
                    gain: k.iter().copied().collect(),
                    reference: vec![0.0; N],
                };
                Ok(())
            }
            None => Err(format!(
                "controller.lqr: the Riccati iteration reached no stabilising gain for the model linearised at the origin (A = F(0, 0) = {a:?}, B = {b:?}): check that the origin is an equilibrium the input can stabilise"
            )),
        }
    }

    fn state_feedback(cx: &mut Ctx<'_, '_, '_>, body: &Value, n: usize, u: usize) -> Controller {
        match body.as_mapping() {
            Some(map) => {
                for k in map.keys() {
                    let key = key_str(k);
                    if key != "gain" && key != "reference" {
                        cx.problem(
                            &format!("controller.state_feedback.{key}"),
                            format!("unknown field `{key}` (allowed: gain, reference)"),
                        );
                    }
                }
            }
            None => cx.problem(
                "controller.state_feedback",
                "is not a map `{ gain: [[…]], reference: […] }`",
            ),
        }
        let rows: Option<Vec<Vec<f64>>> = body.get("gain").and_then(Value::as_sequence).map(|r| {
            r.iter()
                .map(|row| {
                    row.as_sequence()
                        .map(|c| c.iter().map(|x| x.as_f64().unwrap_or(f64::NAN)).collect())
                        .unwrap_or_default()
                })
                .collect()
        });
        let gain = match rows {
            Some(r)
                if r.len() == u
                    && r.iter()
                        .all(|row| row.len() == n && row.iter().all(|x| x.is_finite())) =>
            {
                r.into_iter().flatten().collect()
            }
            _ => {
                cx.problem(
                    "controller.state_feedback.gain",
                    format!("is not a {u} × {n} matrix of finite numbers (one row per input, one column per state)"),
                );
                vec![0.0; u * n]
            }
        };
        let reference = match body.get("reference") {
            None => vec![0.0; n],
            Some(r) => {
                let v: Vec<f64> = r
                    .as_sequence()
                    .map(|s| s.iter().map(|x| x.as_f64().unwrap_or(f64::NAN)).collect())
                    .unwrap_or_default();
                if v.len() != n || !v.iter().all(|x| x.is_finite()) {
                    cx.problem(
                        "controller.state_feedback.reference",
                        format!("is not a list of {n} finite numbers (one per state)"),
                    );
                    vec![0.0; n]
                } else {
                    v
                }
            }
        };
        Controller::StateFeedback { gain, reference }
    }

    /// Every expression and Jacobian entry at the prior mean (inputs 0, `t = 0`,
    /// estimates at the prior mean, nominal parameters) must be finite: the
    /// dynamics, the readings, their Jacobians, the controller and the failure
    /// rule; a problem names the expression and the value of every name in it.
    #[allow(clippy::too_many_arguments)]
    fn check_finite(
        &self,
        cx: &mut Ctx<'_, '_, '_>,
        g: &Graph,
        equations: &[Id],
        a: &[Id],
        measures: &[Id],
        hj: &[Id],
        sensor_paths: &[String],
        extra: &[(String, String, Id)],
        slot_name: &dyn Fn(u32) -> String,
    ) {
        let (n, u, p) = (self.programs.n, self.programs.u, self.programs.p);
        if self.prior_mean.len() != n {
            return;
        }
        let slots_total = self.programs.slots();
        let mut slots = vec![0.0; slots_total];
        slots[..n].copy_from_slice(&self.prior_mean);
        slots[n + u..n + u + p].copy_from_slice(&self.parameters);
        slots[n + u + p + 1..].copy_from_slice(&self.prior_mean);
        let names = &self.layout.states;
        // Every expression and Jacobian entry, evaluated by one program.
        let mut items: Vec<(String, String, Id)> = Vec::new();
        for (i, &e) in equations.iter().enumerate() {
            let path = format!("dynamics.{}", names[i].name);
            items.push((path.clone(), format!("d{}/dt", names[i].name), e));
            for j in 0..n {
                let what = format!("∂(d{}/dt)/∂{}", names[i].name, names[j].name);
                items.push((path.clone(), what, a[i * n + j]));
            }
        }
        for (j, &e) in measures.iter().enumerate() {
            let s = self.layout.sensors[j].name;
            items.push((sensor_paths[j].clone(), format!("the reading `{s}`"), e));
            for i in 0..n {
                let what = format!("∂{s}/∂{}", names[i].name);
                items.push((sensor_paths[j].clone(), what, hj[j * n + i]));
            }
        }
        items.extend(extra.iter().cloned());
        let ids: Vec<Id> = items.iter().map(|i| i.2).collect();
        let prog = Program::compile(g, &ids, slots_total, &|_| false);
        let mut regs = prog.bind(&slots);
        prog.run(&mut regs);
        for (k, (path, what, id)) in items.iter().enumerate() {
            let v = prog.output(&regs, k);
            if v.is_finite() {
                continue;
            }
            let used: Vec<String> = (0..slots_total as u32)
                .filter(|&s| g.depends_on(*id, &|x| x == s))
                .map(|s| format!("{} = {}", slot_name(s), slots[s as usize]))
                .collect();
            cx.problem(
                path,
                format!(
                    "{what} is {v} at the prior mean ({}; inputs 0, t = 0): change the prior or the expression",
                    if used.is_empty() {
                        "no names".to_string()
                    } else {
                        used.join(", ")
                    }
                ),
            );
        }
    }

    /// The states' values of a family member `i` written as `x_i`.
    pub fn state_names(&self) -> Vec<&'static str> {
        self.layout.states.iter().map(|s| s.name).collect()
    }

    /// The shape `(n, m, u)`.
    pub fn shape(&self) -> (usize, usize, usize) {
        (self.programs.n, self.programs.m, self.programs.u)
    }

    /// The controller's command at the estimate `xh` and time `t` (before clipping).
    pub fn control(&self, xh: &[f64], t: f64, out: &mut [f64]) {
        match &self.controller {
            Controller::None | Controller::Lqr { .. } => out.iter_mut().for_each(|v| *v = 0.0),
            Controller::StateFeedback { gain, reference } => {
                let n = xh.len();
                for (r, o) in out.iter_mut().enumerate() {
                    let mut acc = 0.0;
                    for c in 0..n {
                        acc += gain[r * n + c] * (xh[c] - reference[c]);
                    }
                    *o = -acc;
                }
            }
            Controller::Program(prog, template) => {
                let (n, u, p) = (self.programs.n, self.programs.u, self.programs.p);
                estlab_model::compiled::eval_with(
                    prog,
                    template,
                    |regs| {
                        regs[n + u + p] = t;
                        regs[n + u + p + 1..n + u + p + 1 + n].copy_from_slice(xh);
                    },
                    |prog, regs| {
                        for (i, o) in out.iter_mut().enumerate() {
                            *o = prog.output(regs, i);
                        }
                    },
                );
            }
        }
    }

    /// Why the truth `x` ends the run, if it does.
    pub fn failure(&self, x: &[f64]) -> Option<String> {
        if let Some(i) = x.iter().position(|v| !v.is_finite()) {
            return Some(format!(
                "{} fell: its state `{}` is {} (the dynamics `dynamics.{}` or its inputs are not finite there)",
                self.name, self.layout.states[i].name, x[i], self.layout.states[i].name
            ));
        }
        let (prog, template, when, reason) = self.failure.as_ref()?;
        let n = self.programs.n;
        let v = estlab_model::compiled::eval_with(
            prog,
            template,
            |regs| regs[..n].copy_from_slice(&x[..n]),
            |prog, regs| prog.output(regs, 0),
        );
        if v.is_nan() {
            return Some(format!(
                "{} fell: its failure rule `{when}` is not a number here (an expression in it is not finite)",
                self.name
            ));
        }
        (v != 0.0).then(|| format!("{} fell: {reason} (`{when}` holds)", self.name))
    }

    /// The sketch at `x`.
    pub fn sketch(&self, x: &[f64]) -> Vec<Vec<[f32; 2]>> {
        let Some((prog, template, lens)) = &self.sketch else {
            return Vec::new();
        };
        let n = self.programs.n;
        if x.len() < n {
            return Vec::new();
        }
        let v: Vec<f64> = estlab_model::compiled::eval_with(
            prog,
            template,
            |regs| regs[..n].copy_from_slice(&x[..n]),
            |prog, regs| (0..prog.outputs()).map(|k| prog.output(regs, k)).collect(),
        );
        let mut out = Vec::new();
        let mut k = 0;
        for &len in lens {
            let mut seg = Vec::with_capacity(len);
            for _ in 0..len {
                seg.push([v[k] as f32, v[k + 1] as f32]);
                k += 2;
            }
            out.push(seg);
        }
        out
    }

    /// One line for the summary.
    pub fn describe(&self) -> String {
        let params: Vec<String> = self
            .parameter_names
            .iter()
            .zip(&self.parameters)
            .map(|(n, v)| format!("{n} = {v}"))
            .collect();
        format!(
            "{} (model file {}{}), filters' model: {}",
            self.name,
            self.origin,
            if params.is_empty() {
                String::new()
            } else {
                format!("; {}", params.join(", "))
            },
            self.scheme
        )
    }

    /// The truth of a `model_mismatch: { parameters: { … } }` event.
    pub(crate) fn mismatch(
        &self,
        v: &mut Validator<'_>,
        path: &str,
        value: &Value,
        truth: &mut Truth,
    ) {
        let Truth::Model(params) = truth else {
            v.problem(path, truth.mismatched(&self.name));
            return;
        };
        let mut new: Vec<f64> = params.to_vec();
        let Some(map) = value.as_mapping() else {
            v.problem(path, "is not a map `parameters: { name: value }`");
            return;
        };
        for (k, val) in map {
            let key = key_str(k);
            if key != "parameters" {
                v.problem(
                    &format!("{path}.{key}"),
                    format!("unknown field `{key}` (allowed: parameters)"),
                );
                continue;
            }
            let Some(given) = val.as_mapping() else {
                v.problem(
                    &format!("{path}.parameters"),
                    "is not a map `{ name: value }`",
                );
                continue;
            };
            for (pk, pv) in given {
                let name = key_str(pk);
                let p = format!("{path}.parameters.{name}");
                match (
                    self.parameter_names.iter().position(|x| *x == name),
                    pv.as_f64(),
                ) {
                    (Some(i), Some(x)) if x.is_finite() => new[i] = x,
                    (Some(_), _) => {
                        v.problem(&p, format!("{} is not a finite number", value_text(pv)))
                    }
                    (None, _) => v.problem(
                        &p,
                        format!(
                            "`{name}` is not a parameter of {}{} (parameters: {})",
                            self.name,
                            expr::nearest(&name, self.parameter_names.iter().map(String::as_str))
                                .map_or(String::new(), |x| format!(": did you mean `{x}`?")),
                            self.parameter_names.join(", ")
                        ),
                    ),
                }
            }
        }
        *params = new.into();
    }
}

/// A hint for an "unknown field" that is the tail of an expression: a comma
/// inside `{ … }` ends the value in YAML's flow style.
fn comma_hint(msg: &str) -> &'static str {
    let field = msg
        .strip_prefix("unknown field `")
        .and_then(|r| r.split('`').next())
        .unwrap_or("");
    if field.contains(|c: char| "()+-*/^ ".contains(c)) {
        " — an expression with a comma inside `{ … }` must be quoted, e.g. `measure: \"atan2(ly - y, lx - x)\"`"
    } else {
        ""
    }
}

fn value_text(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        other => serde_yaml::to_string(other)
            .unwrap_or_default()
            .trim()
            .to_string(),
    }
}

/// A checked model file as a plant with `N` states, `M` readings and `U` inputs.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelPlant<const N: usize, const M: usize, const U: usize> {
    /// The checked file.
    pub spec: Arc<ModelSpec>,
}

impl<const N: usize, const M: usize, const U: usize> ModelPlant<N, M, U> {
    /// The plant of a checked file of this shape, its `lqr` gain computed
    /// from its own compiled model; an error when that fails.
    pub(crate) fn new(mut spec: ModelSpec) -> Result<Self, String> {
        debug_assert_eq!(spec.shape(), (N, M, U));
        spec.resolve_lqr::<N, M, U>()?;
        Ok(Self {
            spec: Arc::new(spec),
        })
    }
}

impl<const N: usize, const M: usize, const U: usize> super::Plant<N, M, U> for ModelPlant<N, M, U> {
    type Model = CompiledModel<N, M, U>;
    type Truth = TruthDynamics<N, U>;

    fn layout(&self) -> &'static Layout {
        self.spec.layout
    }

    fn model(&self) -> CompiledModel<N, M, U> {
        CompiledModel::new(
            Arc::clone(&self.spec.nominal),
            self.spec.dt,
            self.spec.scheme,
        )
    }

    fn truth(&self, truth: &Truth) -> Result<TruthDynamics<N, U>, String> {
        match truth {
            Truth::Model(p) if p.len() == self.spec.parameters.len() => {
                let bound = if p[..] == self.spec.parameters[..] {
                    Arc::clone(&self.spec.nominal)
                } else {
                    Arc::new(self.spec.programs.bind(p))
                };
                Ok(TruthDynamics::new(bound))
            }
            other => Err(other.mismatched(&self.spec.name)),
        }
    }

    fn truth_substeps(&self) -> u32 {
        self.spec.truth_substeps
    }

    fn q_true(&self) -> SMatrix<f64, N, N> {
        SMatrix::<f64, N, N>::from_row_slice(&self.spec.q_true)
    }

    fn r(&self) -> SMatrix<f64, M, M> {
        SMatrix::<f64, M, M>::from_diagonal(&SVector::<f64, M>::from_fn(|j, _| {
            self.spec.sigmas[j] * self.spec.sigmas[j]
        }))
    }

    fn control(&self, xh: &SVector<f64, N>, t: f64) -> SVector<f64, U> {
        let mut out = SVector::<f64, U>::zeros();
        self.spec.control(xh.as_slice(), t, out.as_mut_slice());
        out
    }

    fn limits(&self) -> SVector<f64, U> {
        SVector::<f64, U>::from_column_slice(&self.spec.limits)
    }

    fn failure(&self, x: &SVector<f64, N>) -> Option<String> {
        self.spec.failure(x.as_slice())
    }

    #[inline]
    fn reading(&self, x: &SVector<f64, N>, j: usize, truth: &Self::Truth) -> f64 {
        truth.reading(x, j)
    }
}

impl<const N: usize, const M: usize, const U: usize> super::PlantDef for ModelPlant<N, M, U> {
    /// A model file is named by `plant: { file: … }` or `kind: model`, never
    /// by a built-in kind: `config` reads it with [`ModelSpec::check`].
    fn from_sections(
        v: &mut Validator<'_>,
        _f: &crate::config::ExperimentFile,
        dt: f64,
    ) -> super::PlantSpec {
        v.problem(
            "plant",
            "a model file is named by `plant: { file: … }` or `kind: model`",
        );
        let (p, n, c) = Default::default();
        super::PlantSpec::Pendulum(super::PendulumPlant::check(v, &p, &n, &c, dt))
    }
    fn layout_of(&self) -> &'static Layout {
        self.spec.layout
    }
    fn limits_of(&self) -> Vec<f64> {
        self.spec.limits.clone()
    }
    fn nominal_truth(&self) -> Truth {
        Truth::Model(self.spec.parameters.clone().into())
    }
    fn default_prior(&self) -> (Vec<f64>, Vec<f64>) {
        (self.spec.prior_mean.clone(), self.spec.prior_std.clone())
    }
    fn sensor_sigmas(&self) -> Vec<f64> {
        self.spec.sigmas.clone()
    }
    fn mismatch(&self, v: &mut Validator<'_>, path: &str, value: &Value, truth: &mut Truth) {
        self.spec.mismatch(v, path, value, truth);
    }
    fn sketch(&self, x: &[f64]) -> Vec<Vec<[f32; 2]>> {
        self.spec.sketch(x)
    }
    fn describe(&self) -> String {
        self.spec.describe()
    }
    fn model_spec(&self) -> Option<&ModelSpec> {
        Some(&self.spec)
    }
    /// Every parameter of the file; one whose value is positive is taken to be
    /// positive (fitted on a log scale), any other may take any sign.
    fn parameters(&self) -> Vec<super::PlantParameter> {
        self.spec
            .parameter_names
            .iter()
            .zip(&self.spec.parameters)
            .map(|(n, &v)| super::PlantParameter {
                name: n.clone(),
                unit: String::new(),
                value: v,
                positive: v > 0.0,
            })
            .collect()
    }
}
