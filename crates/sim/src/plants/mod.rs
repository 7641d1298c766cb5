//! The plants an experiment can name with `plant: { kind: … }`.
//!
//! A plant is one type that brings everything the runner needs and nothing the
//! runner has to know about: the truth dynamics and integrator, the filters'
//! model with its discretisation, the process and measurement noise, the
//! sensors, the controller, the disturbances it supports, the failure rule and
//! its state [`Layout`]. The runner is generic over [`Plant`]; tables and
//! recordings read the layout.
//!
//! Adding a plant: a module here (its YAML section, checked values, and the
//! [`Plant`] impl), one variant in [`PlantSpec`] (and its arm in each of its
//! methods and in [`with_plant!`]) and in [`Truth`], one field in
//! [`crate::Registry`], its arms in `config/validate.rs` (sections, default
//! prior, sensor σ), and its maths in `docs/plants/`.
//!
//! Modules depend one way: `config` → `plants` → `problems`; `registry` →
//! `plants`. A plant checks its own YAML sections with [`crate::problems`].

pub mod camera;
pub mod cart_pole;
pub mod chain;
pub mod dfki;
pub mod model_file;
pub mod pendulum;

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

/// The plant of an experiment.
#[derive(Debug, Clone, PartialEq)]
pub enum PlantSpec {
    /// The inverted pendulum.
    Pendulum(PendulumPlant),
    /// The cart-pole.
    CartPole(CartPolePlant),
    /// The chain of 10 pendulums (20 states).
    Chain10(ChainPlant<10>),
    /// The chain of 32 pendulums (64 states).
    Chain32(ChainPlant<32>),
    /// The DFKI rig's identified pendulum.
    Dfki(DfkiPlant),
    /// The pendulum read by a camera at its tip.
    Camera(CameraPlant),
    /// A model file with 2 states, 1 reading and 1 input.
    Model2x1x1(ModelPlant<2, 1, 1>),
    /// A model file with 3 states, 2 readings and 2 inputs.
    Model3x2x2(ModelPlant<3, 2, 2>),
    /// A model file with 4 states, 2 readings and 1 input.
    Model4x2x1(ModelPlant<4, 2, 1>),
}

/// The shapes `(states, readings, inputs)` a model file may have: every
/// estimator is compiled for each (`PlantSpec::Model<n>x<m>x<u>`), so a new
/// shape is one variant here, its arms, and one field in [`crate::Registry`].
pub const MODEL_SHAPES: &[(usize, usize, usize)] = &[(2, 1, 1), (3, 2, 2), (4, 2, 1)];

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
            Truth::Model(p) => format!("model file: parameters {p:?}"),
        }
    }

    /// The error of a plant handed another plant's truth.
    pub(crate) fn mismatched(&self, plant: &str) -> String {
        format!("the scenario's truth holds {self:?}, which is not the {plant}'s")
    }
}

/// Calls `$body` with `$p` bound to the concrete plant and `N`, `M`, `U` as
/// consts, for code generic over [`Plant`].
#[macro_export]
macro_rules! with_plant {
    ($spec:expr, $p:ident => $body:expr) => {
        match $spec {
            $crate::plants::PlantSpec::Pendulum($p) => $body,
            $crate::plants::PlantSpec::CartPole($p) => $body,
            $crate::plants::PlantSpec::Chain10($p) => $body,
            $crate::plants::PlantSpec::Chain32($p) => $body,
            $crate::plants::PlantSpec::Dfki($p) => $body,
            $crate::plants::PlantSpec::Camera($p) => $body,
            $crate::plants::PlantSpec::Model2x1x1($p) => $body,
            $crate::plants::PlantSpec::Model3x2x2($p) => $body,
            $crate::plants::PlantSpec::Model4x2x1($p) => $body,
        }
    };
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

impl PlantSpec {
    /// The truth's process noise `Q_true` (`n × n`) and the measurement noise
    /// the filters assume, `R` (`m × m`), each row-major: what an estimator
    /// with `q_scale` and `r_scale` 1 is told.
    pub fn nominal_noise(&self) -> (Vec<f64>, Vec<f64>) {
        crate::with_plant!(self, p => nominal_noise_of(p))
    }

    /// The layout.
    pub fn layout(&self) -> &'static Layout {
        match self {
            PlantSpec::Pendulum(p) => Plant::<2, 1, 1>::layout(p),
            PlantSpec::CartPole(p) => Plant::<4, 2, 1>::layout(p),
            PlantSpec::Chain10(p) => Plant::<20, 10, 10>::layout(p),
            PlantSpec::Chain32(p) => Plant::<64, 32, 32>::layout(p),
            PlantSpec::Dfki(p) => Plant::<2, 1, 1>::layout(p),
            PlantSpec::Camera(p) => Plant::<2, 2, 1>::layout(p),
            PlantSpec::Model2x1x1(p) => p.spec.layout,
            PlantSpec::Model3x2x2(p) => p.spec.layout,
            PlantSpec::Model4x2x1(p) => p.spec.layout,
        }
    }

    /// The actuator limits.
    pub fn limits(&self) -> Vec<f64> {
        match self {
            PlantSpec::Pendulum(p) => Plant::<2, 1, 1>::limits(p).as_slice().to_vec(),
            PlantSpec::CartPole(p) => Plant::<4, 2, 1>::limits(p).as_slice().to_vec(),
            PlantSpec::Chain10(p) => Plant::<20, 10, 10>::limits(p).as_slice().to_vec(),
            PlantSpec::Chain32(p) => Plant::<64, 32, 32>::limits(p).as_slice().to_vec(),
            PlantSpec::Dfki(p) => Plant::<2, 1, 1>::limits(p).as_slice().to_vec(),
            PlantSpec::Camera(p) => Plant::<2, 2, 1>::limits(p).as_slice().to_vec(),
            PlantSpec::Model2x1x1(p) => p.spec.limits.clone(),
            PlantSpec::Model3x2x2(p) => p.spec.limits.clone(),
            PlantSpec::Model4x2x1(p) => p.spec.limits.clone(),
        }
    }

    /// Line strips (in metres, y up) that draw the plant at state `x`, for the
    /// recordings.
    pub fn sketch(&self, x: &[f64]) -> Vec<Vec<[f32; 2]>> {
        match self {
            PlantSpec::Pendulum(p) => p.sketch(x),
            PlantSpec::CartPole(p) => p.sketch(x),
            PlantSpec::Chain10(p) => p.sketch(x),
            PlantSpec::Chain32(p) => p.sketch(x),
            PlantSpec::Dfki(p) => p.sketch(x),
            PlantSpec::Camera(p) => p.sketch(x),
            PlantSpec::Model2x1x1(p) => p.spec.sketch(x),
            PlantSpec::Model3x2x2(p) => p.spec.sketch(x),
            PlantSpec::Model4x2x1(p) => p.spec.sketch(x),
        }
    }

    /// Static line strips (in metres, y up) drawn under the plant: the ground.
    pub fn scenery(&self) -> Vec<Vec<[f32; 2]>> {
        match self {
            PlantSpec::Pendulum(p) | PlantSpec::Camera(CameraPlant { pendulum: p, .. }) => {
                // Below the pivot by 0.3·L, wide enough for the rod to swing.
                let l = p.params.length as f32;
                vec![vec![[-1.3 * l, -0.3 * l], [1.3 * l, -0.3 * l]]]
            }
            // The track the cart's wheels run on (y = 0), ±1.5 m.
            PlantSpec::CartPole(_) => vec![vec![[-1.5, 0.0], [1.5, 0.0]]],
            PlantSpec::Chain10(p) => p.scenery(),
            PlantSpec::Chain32(p) => p.scenery(),
            PlantSpec::Dfki(p) => p.scenery(),
            PlantSpec::Model2x1x1(_) | PlantSpec::Model3x2x2(_) | PlantSpec::Model4x2x1(_) => {
                Vec::new()
            }
        }
    }

    /// One line describing the plant and the filters' discretisation.
    pub fn describe(&self) -> String {
        match self {
            PlantSpec::Pendulum(p) => p.describe(),
            PlantSpec::CartPole(p) => p.describe(),
            PlantSpec::Chain10(p) => p.describe(),
            PlantSpec::Chain32(p) => p.describe(),
            PlantSpec::Dfki(p) => p.describe(),
            PlantSpec::Camera(p) => p.describe(),
            PlantSpec::Model2x1x1(p) => p.spec.describe(),
            PlantSpec::Model3x2x2(p) => p.spec.describe(),
            PlantSpec::Model4x2x1(p) => p.spec.describe(),
        }
    }

    /// The model file, for a plant written as one.
    pub fn model_spec(&self) -> Option<&ModelSpec> {
        match self {
            PlantSpec::Model2x1x1(p) => Some(&p.spec),
            PlantSpec::Model3x2x2(p) => Some(&p.spec),
            PlantSpec::Model4x2x1(p) => Some(&p.spec),
            _ => None,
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
