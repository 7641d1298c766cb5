//! The cart-pole (`docs/plants/cart-pole.md`).
//!
//! YAML (every field optional; defaults in brackets):
//!
//! ```yaml
//! plant: { kind: cart-pole, g: 9.81, cart_mass: 1.0, pole_mass: 0.1, half_length: 0.5,
//!          substeps: 10, filter_model: euler, filter_substeps: 1 }
//! noise: { q_pos: 0.05, q_theta: 0.05, sigma_pos: 0.005, sigma_theta: 0.06 }
//! controller: { force_limit: 20, lqr_q: [10, 1, 100, 1], lqr_r: 1 }
//! rates: { sensor_hz: 10 }            # both sensors; or per sensor:
//! # rates: { sensors: { pos: 10, theta: 5 } }
//! ```
//!
//! The controller is the discrete LQR of the filters' model linearised at the
//! upright equilibrium, `u = clip(−K·x̂, ±force_limit)`, `K` from the Riccati
//! iteration of [`estlab_model::dlqr`] at load time.

use super::{Plant, Truth, pairwise_q};
use crate::problems::Validator;
use estlab_model::layout::{InputDef, SensorDef, StateDef};
use estlab_model::{CartPole, CartPoleParams, Discretisation, Discretised, Layout, Model, dlqr};
use nalgebra::{SMatrix, SVector, Vector1};
use serde::Deserialize;
use std::sync::LazyLock;

// This module's rows of the plant table (`plant_table!`, gathered by
// crates/sim/build.rs): its plant.
plant_table_rows! {
    CartPole(CartPolePlant; 4, 2, 1; cart_pole; "cart-pole"; "The cart-pole."),
}

/// The filters' model of the cart-pole.
pub type CartPoleModel = Discretised<CartPole, 2>;

/// The cart-pole's layout: `pos, vel, theta, omega`; sensors `pos` and `theta`;
/// one force.
pub static LAYOUT: LazyLock<Layout> = LazyLock::new(|| Layout {
    plant: "cart-pole",
    states: vec![
        StateDef {
            name: "pos",
            symbol: "p",
            unit: "m",
            quantity: "cart position",
            rate: Some(1),
        },
        StateDef {
            name: "vel",
            symbol: "v",
            unit: "m/s",
            quantity: "cart velocity",
            rate: None,
        },
        StateDef {
            name: "theta",
            symbol: "θ",
            unit: "rad",
            quantity: "pole angle",
            rate: Some(3),
        },
        StateDef {
            name: "omega",
            symbol: "ω",
            unit: "rad/s",
            quantity: "pole rate",
            rate: None,
        },
    ],
    sensors: vec![
        SensorDef {
            name: "pos",
            state: 0,
            direct: true,
            unit: "m",
        },
        SensorDef {
            name: "theta",
            state: 2,
            direct: true,
            unit: "rad",
        },
    ],
    inputs: vec![InputDef {
        name: "force",
        unit: "N",
    }],
    focus: 3,
    upright: 2,
    cov_names: None,
    z_names: None,
    cov_block: None,
    shown: None,
    phase: None,
    inputs_by_name: false,
});

/// `plant:` for the cart-pole.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantCfg {
    /// `cart-pole`.
    pub kind: String,
    /// g (m/s²).
    pub g: f64,
    /// M (kg).
    pub cart_mass: f64,
    /// m (kg).
    pub pole_mass: f64,
    /// l (m), half the pole's length.
    pub half_length: f64,
    /// RK4 substeps per filter step for the truth.
    pub substeps: u32,
    /// `euler` or `rk4`.
    pub filter_model: String,
    /// RK4 substeps of the filters' model.
    pub filter_substeps: u32,
}

impl Default for PlantCfg {
    fn default() -> Self {
        let p = CartPoleParams::default();
        Self {
            kind: "cart-pole".into(),
            g: p.g,
            cart_mass: p.cart_mass,
            pole_mass: p.pole_mass,
            half_length: p.half_length,
            substeps: 10,
            filter_model: "euler".into(),
            filter_substeps: 1,
        }
    }
}

/// `noise:` for the cart-pole.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NoiseCfg {
    /// White acceleration noise on the cart (m²/s³).
    pub q_pos: f64,
    /// White angular-acceleration noise on the pole (rad²/s³).
    pub q_theta: f64,
    /// Cart position sensor σ (m).
    pub sigma_pos: f64,
    /// Pole angle sensor σ (rad).
    pub sigma_theta: f64,
}

impl Default for NoiseCfg {
    fn default() -> Self {
        Self {
            q_pos: 0.05,
            q_theta: 0.05,
            sigma_pos: 0.005,
            sigma_theta: 0.06,
        }
    }
}

/// `controller:` for the cart-pole.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerCfg {
    /// |F| ≤ force_limit (N).
    pub force_limit: f64,
    /// LQR state weights (diagonal of Q), `[p, v, θ, ω]`.
    pub lqr_q: [f64; 4],
    /// LQR input weight.
    pub lqr_r: f64,
}

impl Default for ControllerCfg {
    fn default() -> Self {
        Self {
            force_limit: 20.0,
            lqr_q: [10.0, 1.0, 100.0, 1.0],
            lqr_r: 1.0,
        }
    }
}

/// `model_mismatch:` for the cart-pole.
#[derive(Debug, Clone, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct MismatchCfg {
    /// True M (kg).
    pub cart_mass: Option<f64>,
    /// True m (kg).
    pub pole_mass: Option<f64>,
    /// True l (m).
    pub half_length: Option<f64>,
}

/// The checked cart-pole.
#[derive(Debug, Clone, PartialEq)]
pub struct CartPolePlant {
    /// What the filters believe (and the nominal truth).
    pub params: CartPoleParams,
    /// Filter step (s).
    pub dt: f64,
    /// The filters' discretisation.
    pub scheme: Discretisation,
    /// RK4 substeps of the truth.
    pub substeps: u32,
    /// Noise densities `(q_pos, q_theta)`.
    pub q: (f64, f64),
    /// Sensor σ `(pos, theta)`, which the filters assume.
    pub sigma: (f64, f64),
    /// Force limit (N).
    pub force_limit: f64,
    /// The LQR gain `u = −K·x̂`.
    pub gain: SMatrix<f64, 1, 4>,
}

impl CartPolePlant {
    /// Checks the cart-pole's sections.
    pub(crate) fn check(
        v: &mut Validator<'_>,
        plant: &PlantCfg,
        noise: &NoiseCfg,
        ctl: &ControllerCfg,
        dt: f64,
    ) -> Self {
        let ok = [
            v.positive("plant.g", plant.g, " m/s²"),
            v.positive("plant.cart_mass", plant.cart_mass, " kg"),
            v.positive("plant.pole_mass", plant.pole_mass, " kg"),
            v.positive("plant.half_length", plant.half_length, " m"),
        ];
        let scheme = super::integration(
            v,
            plant.substeps,
            &plant.filter_model,
            plant.filter_substeps,
        );
        v.non_negative("noise.q_pos", noise.q_pos, " m²/s³");
        v.non_negative("noise.q_theta", noise.q_theta, " rad²/s³");
        v.positive("noise.sigma_pos", noise.sigma_pos, " m");
        v.positive("noise.sigma_theta", noise.sigma_theta, " rad");
        v.positive("controller.force_limit", ctl.force_limit, " N");
        let mut weights_ok = v.positive("controller.lqr_r", ctl.lqr_r, "");
        for (i, w) in ctl.lqr_q.iter().enumerate() {
            weights_ok &= v.non_negative(&format!("controller.lqr_q[{i}]"), *w, "");
        }
        let params = CartPoleParams {
            g: plant.g,
            cart_mass: plant.cart_mass,
            pole_mass: plant.pole_mass,
            half_length: plant.half_length,
        };
        let mut plant_out = Self {
            params,
            dt,
            scheme,
            substeps: plant.substeps,
            q: (noise.q_pos, noise.q_theta),
            sigma: (noise.sigma_pos, noise.sigma_theta),
            force_limit: ctl.force_limit,
            gain: SMatrix::<f64, 1, 4>::zeros(),
        };
        if ok.iter().all(|b| *b) && weights_ok && dt.is_finite() && dt > 0.0 {
            match plant_out.lqr(&ctl.lqr_q, ctl.lqr_r) {
                Some(k) => plant_out.gain = k,
                None => v.problem(
                    "controller",
                    "the LQR Riccati iteration reached no gain that keeps the cart-pole linearised upright from growing with these weights (with every lqr_q 0, nothing holds the cart from drifting): give at least one state a weight > 0",
                ),
            }
        }
        plant_out
    }

    /// The LQR gain of the filters' model linearised at the upright equilibrium.
    fn lqr(&self, q: &[f64; 4], r: f64) -> Option<SMatrix<f64, 1, 4>> {
        let model = self.model_of();
        let zero = SVector::<f64, 4>::zeros();
        let u0 = Vector1::new(0.0);
        let a = model.transition_jacobian(&zero, &u0);
        // B = ∂f/∂F at the equilibrium, by the exactness of f in F (affine).
        let b = model.transition(&zero, &Vector1::new(1.0)) - model.transition(&zero, &u0);
        dlqr(
            &a,
            &b,
            &SMatrix::<f64, 4, 4>::from_diagonal(&SVector::from(*q)),
            r,
        )
    }

    fn model_of(&self) -> CartPoleModel {
        Discretised::new(
            CartPole {
                params: self.params,
            },
            self.dt,
            self.scheme,
            [0, 2],
        )
    }

    /// The truth of a `model_mismatch` event.
    pub(crate) fn mismatch(
        &self,
        v: &mut Validator<'_>,
        path: &str,
        m: &MismatchCfg,
        truth: &mut Truth,
    ) {
        let Truth::CartPole(t) = truth else {
            v.problem(path, truth.mismatched("cart-pole"));
            return;
        };
        if let Some(x) = m.cart_mass {
            v.positive(&format!("{path}.cart_mass"), x, " kg");
            t.cart_mass = x;
        }
        if let Some(x) = m.pole_mass {
            v.positive(&format!("{path}.pole_mass"), x, " kg");
            t.pole_mass = x;
        }
        if let Some(x) = m.half_length {
            v.positive(&format!("{path}.half_length"), x, " m");
            t.half_length = x;
        }
    }

    /// The cart (a box) and the pole (a line of length 2l from the hinge).
    pub fn sketch(&self, x: &[f64]) -> Vec<Vec<[f32; 2]>> {
        let (p, theta) = (
            x.first().copied().unwrap_or(0.0),
            x.get(2).copied().unwrap_or(0.0),
        );
        let (w, h) = (0.3, 0.15);
        let l = 2.0 * self.params.half_length;
        let cart = vec![
            [(p - w / 2.0) as f32, 0.0],
            [(p + w / 2.0) as f32, 0.0],
            [(p + w / 2.0) as f32, h as f32],
            [(p - w / 2.0) as f32, h as f32],
            [(p - w / 2.0) as f32, 0.0],
        ];
        let pole = vec![
            [p as f32, h as f32],
            [(p + l * theta.sin()) as f32, (h + l * theta.cos()) as f32],
        ];
        vec![cart, pole]
    }

    /// One line for the summary.
    pub fn describe(&self) -> String {
        let k = self.gain;
        format!(
            "cart-pole (M = {} kg, m = {} kg, l = {} m, g = {} m/s²), LQR K = [{:.3}, {:.3}, {:.3}, {:.3}], filters' model: {}",
            self.params.cart_mass,
            self.params.pole_mass,
            self.params.half_length,
            self.params.g,
            k[0],
            k[1],
            k[2],
            k[3],
            self.scheme
        )
    }
}

impl Plant<4, 2, 1> for CartPolePlant {
    type Model = CartPoleModel;
    type Truth = CartPole;

    fn layout(&self) -> &'static Layout {
        &LAYOUT
    }

    fn model(&self) -> CartPoleModel {
        self.model_of()
    }

    fn truth(&self, truth: &Truth) -> Result<CartPole, String> {
        match *truth {
            Truth::CartPole(p) => Ok(CartPole { params: p }),
            _ => Err(truth.mismatched("cart-pole")),
        }
    }

    fn truth_substeps(&self) -> u32 {
        self.substeps
    }

    fn q_true(&self) -> SMatrix<f64, 4, 4> {
        pairwise_q(&[(0, 1, self.q.0), (2, 3, self.q.1)], self.dt)
    }

    fn r(&self) -> SMatrix<f64, 2, 2> {
        SMatrix::<f64, 2, 2>::new(
            self.sigma.0 * self.sigma.0,
            0.0,
            0.0,
            self.sigma.1 * self.sigma.1,
        )
    }

    #[inline]
    fn control(&self, xh: &SVector<f64, 4>, _t: f64) -> Vector1<f64> {
        -(self.gain * xh)
    }

    fn limits(&self) -> Vector1<f64> {
        Vector1::new(self.force_limit)
    }

    fn failure(&self, x: &SVector<f64, 4>) -> Option<String> {
        (x[2].abs() > std::f64::consts::FRAC_PI_2)
            .then(|| format!("pole fell: |θ| = {:.3} rad > π/2", x[2].abs()))
    }
}

impl super::PlantDef for CartPolePlant {
    fn from_sections(
        v: &mut Validator<'_>,
        f: &crate::config::ExperimentFile,
        dt: f64,
    ) -> super::PlantSpec {
        let (p, n, c): (PlantCfg, NoiseCfg, ControllerCfg) = super::sections(v, f);
        super::PlantSpec::CartPole(CartPolePlant::check(v, &p, &n, &c, dt))
    }
    fn layout_of(&self) -> &'static Layout {
        &LAYOUT
    }
    fn limits_of(&self) -> Vec<f64> {
        super::limits_of(self)
    }
    fn nominal_truth(&self) -> Truth {
        Truth::CartPole(self.params)
    }
    fn default_prior(&self) -> (Vec<f64>, Vec<f64>) {
        (vec![0.0, 0.0, 0.05, 0.0], vec![0.01, 0.1, 0.05, 0.2])
    }
    fn sensor_sigmas(&self) -> Vec<f64> {
        vec![self.sigma.0, self.sigma.1]
    }
    fn mismatch(
        &self,
        v: &mut Validator<'_>,
        path: &str,
        value: &serde_yaml::Value,
        truth: &mut Truth,
    ) {
        let m: MismatchCfg = v.section(path, Some(value));
        CartPolePlant::mismatch(self, v, path, &m, truth);
    }
    fn sketch(&self, x: &[f64]) -> Vec<Vec<[f32; 2]>> {
        CartPolePlant::sketch(self, x)
    }
    fn scenery(&self) -> Vec<Vec<[f32; 2]>> {
        // The track the cart's wheels run on (y = 0), ±1.5 m.
        vec![vec![[-1.5, 0.0], [1.5, 0.0]]]
    }
    fn describe(&self) -> String {
        CartPolePlant::describe(self)
    }
}
