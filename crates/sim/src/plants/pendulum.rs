//! The inverted pendulum on a torque motor (`docs/plants/pendulum.md`).
//!
//! YAML (every field optional; defaults in brackets):
//!
//! ```yaml
//! plant: { kind: pendulum, g: 9.81, length: 1.0, mass: 1.0, damping: 0.1,
//!          substeps: 10,              # RK4 substeps of the truth per filter step
//!          filter_model: euler,       # or rk4 (the filters' discretisation)
//!          filter_substeps: 1 }       # RK4 substeps of the filters' model
//! noise: { q: 0.05, sigma_z: 0.06 }   # rad²/s³, rad
//! controller: { kp: 30, kd: 8, torque_limit: 15 }
//! ```

use super::{Plant, Truth};
use crate::problems::Validator;
use estlab_model::layout::{InputDef, SensorDef, StateDef};
use estlab_model::{Discretisation, Discretised, Layout, PendulumParams, white_accel_q};
use nalgebra::{Matrix1, Matrix2, SVector, Vector1, Vector2};
use serde::Deserialize;
use std::sync::LazyLock;

// This module's rows of the plant table (`plant_table!`, gathered by
// crates/sim/build.rs): its plant.
plant_table_rows! {
    Pendulum(PendulumPlant; 2, 1, 1; pendulum; "pendulum"; "The inverted pendulum."),
}

/// The filters' model of the pendulum.
pub type PendulumModel = Discretised<PendulumParams, 1>;

/// The pendulum's layout: `theta, omega`; one angle sensor; one torque. Its
/// columns keep their historical names (`z`, `p_tt`, `p_to`, `p_oo`).
pub static LAYOUT: LazyLock<Layout> = LazyLock::new(|| Layout {
    plant: "pendulum",
    states: vec![
        StateDef {
            name: "theta",
            symbol: "θ",
            unit: "rad",
            quantity: "angle",
            rate: Some(1),
        },
        StateDef {
            name: "omega",
            symbol: "ω",
            unit: "rad/s",
            quantity: "velocity",
            rate: None,
        },
    ],
    sensors: vec![SensorDef {
        name: "theta",
        state: 0,
        direct: true,
        unit: "rad",
    }],
    inputs: vec![InputDef {
        name: "torque",
        unit: "N·m",
    }],
    focus: 1,
    upright: 0,
    cov_names: Some(vec!["p_tt", "p_to", "p_oo"]),
    z_names: Some(vec!["z"]),
    cov_block: None,
    shown: None,
    phase: None,
    inputs_by_name: false,
});

/// `plant:` for the pendulum.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantCfg {
    /// `pendulum`.
    pub kind: String,
    /// g (m/s²).
    pub g: f64,
    /// L (m).
    pub length: f64,
    /// m (kg).
    pub mass: f64,
    /// b (1/s).
    pub damping: f64,
    /// RK4 substeps per filter step for the truth.
    pub substeps: u32,
    /// `euler` or `rk4`.
    pub filter_model: String,
    /// RK4 substeps of the filters' model.
    pub filter_substeps: u32,
}

impl Default for PlantCfg {
    fn default() -> Self {
        let p = PendulumParams::default();
        Self {
            kind: "pendulum".into(),
            g: p.g,
            length: p.length,
            mass: p.mass,
            damping: p.damping,
            substeps: 10,
            filter_model: "euler".into(),
            filter_substeps: 1,
        }
    }
}

/// `noise:` for the pendulum.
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

/// `controller:` for the pendulum: `u = clip(−kp·θ̂ − kd·ω̂, ±torque_limit)`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerCfg {
    /// N·m/rad.
    pub kp: f64,
    /// N·m·s/rad.
    pub kd: f64,
    /// N·m.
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

/// `model_mismatch:` for the pendulum: the truth's values.
#[derive(Debug, Clone, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct MismatchCfg {
    /// True L (m).
    pub length: Option<f64>,
    /// True m (kg).
    pub mass: Option<f64>,
    /// True b (1/s).
    pub damping: Option<f64>,
}

/// The checked pendulum.
#[derive(Debug, Clone, PartialEq)]
pub struct PendulumPlant {
    /// What the filters believe (and the nominal truth).
    pub params: PendulumParams,
    /// Filter step (s).
    pub dt: f64,
    /// The filters' discretisation.
    pub scheme: Discretisation,
    /// RK4 substeps of the truth.
    pub substeps: u32,
    /// Spectral density of the truth's process noise.
    pub q: f64,
    /// The nominal sensor standard deviation, which the filters assume (R = σ²).
    pub sigma_z: f64,
    /// Proportional gain.
    pub kp: f64,
    /// Derivative gain.
    pub kd: f64,
    /// Torque limit (N·m).
    pub torque_limit: f64,
}

impl PendulumPlant {
    /// Checks the pendulum's sections; returns the plant and the nominal sensor σ.
    pub(crate) fn check(
        v: &mut Validator<'_>,
        plant: &PlantCfg,
        noise: &NoiseCfg,
        ctl: &ControllerCfg,
        dt: f64,
    ) -> Self {
        v.positive("plant.g", plant.g, " m/s²");
        v.positive("plant.length", plant.length, " m");
        v.positive("plant.mass", plant.mass, " kg");
        v.non_negative("plant.damping", plant.damping, " 1/s");
        let scheme = super::integration(
            v,
            plant.substeps,
            &plant.filter_model,
            plant.filter_substeps,
        );
        v.non_negative("noise.q", noise.q, " rad²/s³");
        v.positive("noise.sigma_z", noise.sigma_z, " rad");
        v.finite("controller.kp", ctl.kp);
        v.finite("controller.kd", ctl.kd);
        v.positive("controller.torque_limit", ctl.torque_limit, " N·m");
        Self {
            params: PendulumParams {
                g: plant.g,
                length: plant.length,
                mass: plant.mass,
                damping: plant.damping,
            },
            dt,
            scheme,
            substeps: plant.substeps,
            q: noise.q,
            sigma_z: noise.sigma_z,
            kp: ctl.kp,
            kd: ctl.kd,
            torque_limit: ctl.torque_limit,
        }
    }

    /// The truth of a `model_mismatch` event.
    pub(crate) fn mismatch(
        &self,
        v: &mut Validator<'_>,
        path: &str,
        m: &MismatchCfg,
        truth: &mut Truth,
    ) {
        let Truth::Pendulum(t) = truth else {
            v.problem(path, truth.mismatched("pendulum"));
            return;
        };
        if let Some(x) = m.length {
            v.positive(&format!("{path}.length"), x, " m");
            t.length = x;
        }
        if let Some(x) = m.mass {
            v.positive(&format!("{path}.mass"), x, " kg");
            t.mass = x;
        }
        if let Some(x) = m.damping {
            v.non_negative(&format!("{path}.damping"), x, " 1/s");
            t.damping = x;
        }
    }

    /// The rod from the pivot to the bob, drawn upright.
    pub fn sketch(&self, x: &[f64]) -> Vec<Vec<[f32; 2]>> {
        let l = self.params.length;
        let theta = x.first().copied().unwrap_or(0.0);
        vec![vec![
            [0.0, 0.0],
            [(l * theta.sin()) as f32, (l * theta.cos()) as f32],
        ]]
    }

    /// One line for the summary.
    pub fn describe(&self) -> String {
        format!(
            "inverted pendulum (g = {} m/s², L = {} m, m = {} kg, b = {} 1/s), filters' model: {}",
            self.params.g, self.params.length, self.params.mass, self.params.damping, self.scheme
        )
    }
}

impl Plant<2, 1, 1> for PendulumPlant {
    type Model = PendulumModel;
    type Truth = PendulumParams;

    fn layout(&self) -> &'static Layout {
        &LAYOUT
    }

    fn model(&self) -> PendulumModel {
        Discretised::new(self.params, self.dt, self.scheme, [0])
    }

    fn truth(&self, truth: &Truth) -> Result<PendulumParams, String> {
        match *truth {
            Truth::Pendulum(p) => Ok(p),
            _ => Err(truth.mismatched("pendulum")),
        }
    }

    fn truth_substeps(&self) -> u32 {
        self.substeps
    }

    fn q_true(&self) -> Matrix2<f64> {
        white_accel_q(self.q, self.dt)
    }

    fn r(&self) -> Matrix1<f64> {
        Matrix1::new(self.sigma_z * self.sigma_z)
    }

    #[inline]
    fn control(&self, xh: &Vector2<f64>, _t: f64) -> Vector1<f64> {
        Vector1::new(-self.kp * xh[0] - self.kd * xh[1])
    }

    fn limits(&self) -> Vector1<f64> {
        Vector1::new(self.torque_limit)
    }

    fn failure(&self, x: &SVector<f64, 2>) -> Option<String> {
        (x[0].abs() > std::f64::consts::FRAC_PI_2)
            .then(|| format!("pendulum fell: |θ| = {:.3} rad > π/2", x[0].abs()))
    }
}

impl super::PlantDef for PendulumPlant {
    fn from_sections(
        v: &mut Validator<'_>,
        f: &crate::config::ExperimentFile,
        dt: f64,
    ) -> super::PlantSpec {
        let (p, n, c): (PlantCfg, NoiseCfg, ControllerCfg) = super::sections(v, f);
        super::PlantSpec::Pendulum(PendulumPlant::check(v, &p, &n, &c, dt))
    }
    fn layout_of(&self) -> &'static Layout {
        &LAYOUT
    }
    fn parameters(&self) -> Vec<super::PlantParameter> {
        use super::PlantParameter as P;
        let p = &self.params;
        vec![
            P::new("length", "m", p.length, true),
            P::new("mass", "kg", p.mass, true),
            P::new("damping", "1/s", p.damping, true),
        ]
    }
    fn limits_of(&self) -> Vec<f64> {
        super::limits_of(self)
    }
    fn nominal_truth(&self) -> Truth {
        Truth::Pendulum(self.params)
    }
    fn default_prior(&self) -> (Vec<f64>, Vec<f64>) {
        (vec![0.1, 0.0], vec![0.1, 0.5])
    }
    fn sensor_sigmas(&self) -> Vec<f64> {
        vec![self.sigma_z]
    }
    fn mismatch(
        &self,
        v: &mut Validator<'_>,
        path: &str,
        value: &serde_yaml::Value,
        truth: &mut Truth,
    ) {
        let m: MismatchCfg = v.section(path, Some(value));
        PendulumPlant::mismatch(self, v, path, &m, truth);
    }
    fn sketch(&self, x: &[f64]) -> Vec<Vec<[f32; 2]>> {
        PendulumPlant::sketch(self, x)
    }
    fn scenery(&self) -> Vec<Vec<[f32; 2]>> {
        // Below the pivot by 0.3·L, wide enough for the rod to swing.
        let l = self.params.length as f32;
        vec![vec![[-1.3 * l, -0.3 * l], [1.3 * l, -0.3 * l]]]
    }
    fn describe(&self) -> String {
        PendulumPlant::describe(self)
    }
}
