//! The plants an experiment can name with `plant: { kind: … }`.
//!
//! A plant is one type that brings everything the runner needs and nothing the
//! runner has to know about: the truth dynamics and integrator, the filters'
//! model with its discretisation, the process and measurement noise, the
//! sensors, the controller, the disturbances it supports, the failure rule and
//! its state [`Layout`]. The runner is generic over [`Plant`]; tables and
//! recordings read the layout.
//!
//! Adding a plant: one file here — its YAML sections and their checks, its
//! [`Layout`], its [`Plant`] impl (truth, filters' model, `Q_true`, `R`,
//! controller, limits, failure rule) and its `PlantDef` impl (how its kind
//! is read, its default prior and sensor σ, `model_mismatch`, sketch,
//! description) and its row of the plant table (a `plant_table_rows!` block) —
//! and its `pub mod` line below. A truth with parameters of a type of its own
//! carries them as numbers in [`Truth::Model`] (or brings a [`Truth`] variant). Its maths goes in
//! `docs/plants/`, its columns in `data/README.md`.
//!
//! Modules depend one way: `config` → `plants` → `problems`; `registry` →
//! `plants`. A plant checks its own YAML sections with [`crate::problems`]
//! (and reads them from [`crate::config::ExperimentFile`], plain data).

/// A plant module's rows of `plant_table!`, one per plant it defines, in the
/// table's row format: `Variant(Type; N, M, U; registry_field; "kind";
/// "description")`, the type a public item of the module, by its name there
/// (the table names it `$crate::plants::<module>::<type>`). `crates/sim/build.rs`
/// gathers the rows into the table; here each row is checked where it stands:
/// its type is a [`Plant`] of the dimensions it gives.
macro_rules! plant_table_rows {
    ($( $variant:ident($ty:ty; $n:literal, $m:literal, $u:literal; $field:ident; $kind:literal; $doc:literal) ),+ $(,)?) => {
        $(
            const _: fn() = || {
                fn is_plant<P: $crate::plants::Plant<$n, $m, $u>>() {}
                is_plant::<$ty>();
            };
        )+
    };
}

pub mod camera;
pub mod cart_pole;
pub mod chain;
pub mod dfki;
pub mod model_file;
pub mod pendulum;

use crate::config::ExperimentFile;
use crate::problems::Validator;
use estlab_estimators::registry::Entry;
use estlab_model::{Discretisation, Dynamics, Layout, Model};
use nalgebra::{SMatrix, SVector};

pub use camera::CameraPlant;
pub use cart_pole::CartPolePlant;
pub use chain::ChainPlant;
pub use dfki::DfkiPlant;
pub use model_file::{ModelPlant, ModelSpec};
pub use pendulum::PendulumPlant;

/// A plant as the runner drives it, with `N` states, `M` measurement components
/// and `U` inputs.
pub trait Plant<const N: usize, const M: usize, const U: usize>: Sync {
    /// The filters' model.
    type Model: Model<N, M, U> + Clone + 'static;
    /// The truth's continuous dynamics.
    type Truth: Dynamics<N, U>;
    /// The layout.
    fn layout(&self) -> &'static Layout;
    /// The filters' model (their belief about the plant).
    fn model(&self) -> Self::Model;
    /// The truth of a scenario (its model mismatch applied); an error when
    /// `truth` holds another plant's parameters (a checked experiment never
    /// does: the run then ends naming it, instead of silently simulating the
    /// nominal plant).
    fn truth(&self, truth: &Truth) -> Result<Self::Truth, String>;
    /// RK4 substeps of the truth per filter step.
    fn truth_substeps(&self) -> u32;
    /// Process noise of the truth over one filter step, `Q_true`.
    fn q_true(&self) -> SMatrix<f64, N, N>;
    /// The measurement noise the filters assume, `R`.
    fn r(&self) -> SMatrix<f64, M, M>;
    /// The commanded input for an estimate at time `t` (s).
    fn control(&self, x_hat: &SVector<f64, N>, t: f64) -> SVector<f64, U>;
    /// The actuator limits `|u_i| ≤ limit_i`.
    fn limits(&self) -> SVector<f64, U>;
    /// Why the truth `x` ends the run, if it does (the plant fell).
    fn failure(&self, x: &SVector<f64, N>) -> Option<String>;
    /// The noise-free reading of sensor `j` at the truth `x` (default: the
    /// state it measures, `x[layout.sensors[j].state]`).
    #[inline]
    fn reading(&self, x: &SVector<f64, N>, j: usize, _truth: &Self::Truth) -> f64 {
        x[self.layout().sensors[j].state]
    }
}

/// The entry type a plant's estimators are stored as in a checked experiment.
pub type PlantEntry<P, const N: usize, const M: usize, const U: usize> =
    Entry<<P as Plant<N, M, U>>::Model, N, M, U>;

// The table itself, `plant_table!` and `model_shape_table!`: the rows of
// every module's `plant_table_rows!` block, gathered by `crates/sim/build.rs`.
include!(concat!(env!("OUT_DIR"), "/plant_table.rs"));

/// [`PlantSpec`] and its dispatch, from `plant_table!`; internal: invoked
/// once, in `plants/mod.rs`.
#[doc(hidden)]
#[macro_export]
macro_rules! plant_spec_from_table {
    (() $( $variant:ident($ty:ty; $n:literal, $m:literal, $u:literal; $field:ident; $kind:literal; $doc:literal) ),+ $(,)?) => {
        /// The plant of an experiment.
        #[derive(Debug, Clone, PartialEq)]
        pub enum PlantSpec {
            $( #[doc = $doc] $variant($ty), )+
        }

        impl PlantSpec {
            /// The plant as its module describes it.
            pub(crate) fn def(&self) -> &dyn $crate::plants::PlantDef {
                match self {
                    $( PlantSpec::$variant(p) => p, )+
                }
            }
        }

        /// The kinds an experiment's `plant.kind` may name, each with what
        /// checks its sections and builds it.
        pub(crate) fn kinds() -> Vec<(&'static str, $crate::plants::Sections)> {
            let mut out: Vec<(&'static str, $crate::plants::Sections)> = Vec::new();
            $( if !$kind.is_empty() { out.push(($kind, <$ty as $crate::plants::PlantDef>::from_sections)); } )+
            out
        }
    };
}

plant_table!(plant_spec_from_table!());

/// What checks a plant kind's sections of an experiment and builds the plant.
pub(crate) type Sections = fn(&mut Validator<'_>, &ExperimentFile, f64) -> PlantSpec;

/// Everything the configuration, the tables and the recordings need of a
/// plant beyond [`Plant`], in the plant's own module.
pub(crate) trait PlantDef {
    /// Checks the plant's sections of an experiment (`plant`, `noise`,
    /// `controller`) and builds it; problems go to `v`.
    fn from_sections(v: &mut Validator<'_>, f: &ExperimentFile, dt: f64) -> PlantSpec
    where
        Self: Sized;
    /// The layout.
    fn layout_of(&self) -> &'static Layout;
    /// The actuator limits.
    fn limits_of(&self) -> Vec<f64>;
    /// The nominal scenario's truth (the filters' own parameters).
    fn nominal_truth(&self) -> Truth;
    /// The default prior: means and standard deviations.
    fn default_prior(&self) -> (Vec<f64>, Vec<f64>);
    /// The nominal σ of each sensor, which the filters assume.
    fn sensor_sigmas(&self) -> Vec<f64>;
    /// A `model_mismatch` event's truth (a problem where the plant takes none).
    fn mismatch(
        &self,
        v: &mut Validator<'_>,
        path: &str,
        value: &serde_yaml::Value,
        truth: &mut Truth,
    );
    /// Line strips (in metres, y up) that draw the plant at state `x`.
    fn sketch(&self, x: &[f64]) -> Vec<Vec<[f32; 2]>>;
    /// Static line strips drawn under the plant: the ground.
    fn scenery(&self) -> Vec<Vec<[f32; 2]>> {
        Vec::new()
    }
    /// The filters' model's parameters that `estlab identify` can fit, by
    /// their YAML keys (default: none).
    fn parameters(&self) -> Vec<PlantParameter> {
        Vec::new()
    }
    /// One line describing the plant and the filters' discretisation.
    fn describe(&self) -> String;
    /// The model file, for a plant written as one.
    fn model_spec(&self) -> Option<&ModelSpec> {
        None
    }
}

/// `MODEL_SHAPES`, from `model_shape_table!`; internal.
#[doc(hidden)]
#[macro_export]
macro_rules! model_shapes_from_table {
    (() $( $variant:ident($ty:ty; $n:literal, $m:literal, $u:literal; $field:ident; $kind:literal; $doc:literal) ),+ $(,)?) => {
        /// The shapes `(states, readings, inputs)` a model file may have: the
        /// rows of `plants/model_file.rs` (every estimator is compiled for each).
        pub const MODEL_SHAPES: &[(usize, usize, usize)] = &[ $( ($n, $m, $u), )+ ];
    };
}

model_shape_table!(model_shapes_from_table!());

/// The truth's parameters in one scenario (the filters keep the plant's).
#[derive(Debug, Clone, PartialEq)]
pub enum Truth {
    /// Pendulum parameters.
    Pendulum(estlab_model::PendulumParams),
    /// Cart-pole parameters.
    CartPole(estlab_model::CartPoleParams),
    /// The chain's dynamics.
    Chain(estlab_model::ChainOde),
    /// The DFKI rig's model.
    Dfki(estlab_model::DfkiParams),
    /// A model file's parameters, in its order.
    Model(std::sync::Arc<[f64]>),
}

impl Truth {
    /// The truth's parameters in one line (for the resolved configuration).
    pub fn describe(&self) -> String {
        match self {
            Truth::Pendulum(p) => format!(
                "pendulum: g = {}, length = {}, mass = {}, damping = {}",
                p.g, p.length, p.mass, p.damping
            ),
            Truth::CartPole(p) => format!(
                "cart-pole: g = {}, cart_mass = {}, pole_mass = {}, half_length = {}",
                p.g, p.cart_mass, p.pole_mass, p.half_length
            ),
            Truth::Chain(c) => format!(
                "chain: g = {}, length = {}, mass = {}, damping = {}, coupling = {}",
                c.params.g, c.params.length, c.params.mass, c.params.damping, c.coupling
            ),
            Truth::Dfki(p) => format!(
                "DFKI rig: inertia = {}, mass_offset = {}, viscous = {}, coulomb = {}, coulomb_slope = {}, offset = {}, g = {}",
                p.inertia, p.mass_offset, p.viscous, p.coulomb, p.coulomb_slope, p.offset, p.g
            ),
            Truth::Model(p) => format!("parameters {p:?}"),
        }
    }

    /// The error of a plant handed another plant's truth.
    pub(crate) fn mismatched(&self, plant: &str) -> String {
        format!("the scenario's truth holds {self:?}, which is not the {plant}'s")
    }
}

/// A plant's three sections of an experiment, each read with the plant's
/// own schema (its default where absent).
pub(crate) fn sections<P, N, C>(v: &mut Validator<'_>, f: &ExperimentFile) -> (P, N, C)
where
    P: serde::de::DeserializeOwned + Default,
    N: serde::de::DeserializeOwned + Default,
    C: serde::de::DeserializeOwned + Default,
{
    (
        v.section("plant", f.plant.as_ref()),
        v.section("noise", f.noise.as_ref()),
        v.section("controller", f.controller.as_ref()),
    )
}

/// `(Q_true, R)` of a plant, each row-major.
fn nominal_noise_of<P: Plant<N, M, U>, const N: usize, const M: usize, const U: usize>(
    p: &P,
) -> (Vec<f64>, Vec<f64>) {
    (
        p.q_true().transpose().as_slice().to_vec(),
        p.r().transpose().as_slice().to_vec(),
    )
}

/// The actuator limits of a plant.
pub(crate) fn limits_of<P: Plant<N, M, U>, const N: usize, const M: usize, const U: usize>(
    p: &P,
) -> Vec<f64> {
    p.limits().as_slice().to_vec()
}

impl PlantSpec {
    /// The truth's process noise `Q_true` (`n × n`) and the measurement noise
    /// the filters assume, `R` (`m × m`), each row-major: what an estimator
    /// with `q_scale` and `r_scale` 1 is told.
    pub fn nominal_noise(&self) -> (Vec<f64>, Vec<f64>) {
        with_plant!(self, p => nominal_noise_of(p))
    }

    /// The layout.
    pub fn layout(&self) -> &'static Layout {
        self.def().layout_of()
    }

    /// The actuator limits.
    pub fn limits(&self) -> Vec<f64> {
        self.def().limits_of()
    }

    /// Line strips (in metres, y up) that draw the plant at state `x`, for the
    /// recordings.
    pub fn sketch(&self, x: &[f64]) -> Vec<Vec<[f32; 2]>> {
        self.def().sketch(x)
    }

    /// Static line strips (in metres, y up) drawn under the plant: the ground.
    pub fn scenery(&self) -> Vec<Vec<[f32; 2]>> {
        self.def().scenery()
    }

    /// One line describing the plant and the filters' discretisation.
    pub fn describe(&self) -> String {
        self.def().describe()
    }

    /// The model file, for a plant written as one.
    pub fn model_spec(&self) -> Option<&ModelSpec> {
        self.def().model_spec()
    }

    /// The filters' model's parameters that `estlab identify` can fit.
    pub fn parameters(&self) -> Vec<PlantParameter> {
        self.def().parameters()
    }
}

/// A parameter of the filters' model, by its YAML key: a built-in plant's
/// `plant:` field, or a model file's `parameters:` entry.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantParameter {
    /// The YAML key.
    pub name: String,
    /// Its unit (empty for a model file's, which carry none).
    pub unit: String,
    /// Its value in the filters' model.
    pub value: f64,
    /// Its domain is `> 0` (fitted on a log scale); otherwise any real.
    pub positive: bool,
}

impl PlantParameter {
    /// A built-in plant's parameter.
    pub(crate) fn new(name: &str, unit: &str, value: f64, positive: bool) -> Self {
        Self {
            name: name.into(),
            unit: unit.into(),
            value,
            positive,
        }
    }
}

/// Checks the integration fields every plant's `plant:` section has — `substeps`
/// (the truth's RK4), `filter_model` and `filter_substeps` — and returns the
/// filters' discretisation (explicit Euler where the name is unknown, after
/// reporting it).
pub(crate) fn integration(
    v: &mut crate::problems::Validator<'_>,
    truth_substeps: u32,
    filter_model: &str,
    filter_substeps: u32,
) -> Discretisation {
    for (field, n) in [
        ("substeps", truth_substeps),
        ("filter_substeps", filter_substeps),
    ] {
        if n == 0 {
            v.problem(
                &format!("plant.{field}"),
                "0 is not allowed: at least 1 RK4 substep is required",
            );
        }
    }
    match filter_model {
        "euler" => Discretisation::Euler,
        "rk4" => Discretisation::Rk4 {
            substeps: filter_substeps.max(1),
        },
        other => {
            v.problem(
                "plant.filter_model",
                format!("unknown discretisation `{other}` (allowed: euler, rk4)"),
            );
            Discretisation::Euler
        }
    }
}

/// `Q` of white acceleration noise on independent (position, rate) pairs: a
/// `white_accel_q(q_i, dt)` block on each pair, zero elsewhere.
pub fn pairwise_q<const N: usize>(pairs: &[(usize, usize, f64)], dt: f64) -> SMatrix<f64, N, N> {
    let mut q = SMatrix::<f64, N, N>::zeros();
    for &(a, b, qi) in pairs {
        let blk = estlab_model::white_accel_q(qi, dt);
        q[(a, a)] = blk[(0, 0)];
        q[(a, b)] = blk[(0, 1)];
        q[(b, a)] = blk[(1, 0)];
        q[(b, b)] = blk[(1, 1)];
    }
    q
}
