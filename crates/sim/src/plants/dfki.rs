//! The DFKI torque-limited simple pendulum (`docs/plants/dfki-pendulum.md`): the
//! identified model of real hardware, for replaying its logs.
//!
//! YAML (every field optional; defaults in brackets, the identified values):
//!
//! ```yaml
//! plant: { kind: dfki-pendulum, inertia: 6.259e-2, mass_offset: 1.022e-1,
//!          viscous: 4.707e-2, coulomb: 1.839e-1, coulomb_slope: 100,
//!          offset: -7.586e-2, g: 9.81,
//!          substeps: 10, filter_model: rk4, filter_substeps: 4 }
//! noise: { q: 5, sigma_z: 0.06 }      # rad²/s³ (the filters' Q), rad
//! controller: { kp: 2, kd: 0.2, torque_limit: 1.5 }   # simulation only
//! ```
//!
//! θ = 0 hangs down. Explicit Euler at 50 Hz is unstable for the stiff friction
//! (1 − dt·(F_v + 100·F_c)/J ≈ −4.9), so the filters' default is RK4 with 4
//! substeps. A replayed log drives the filters open loop with its own torque;
//! the PD controller toward hanging still is for simulated runs only, and the
//! plant never "falls".

use super::{Plant, Truth};
use crate::problems::Validator;
use estlab_model::{DfkiParams, Discretisation, Discretised, Layout, white_accel_q};
use nalgebra::{Matrix1, Matrix2, SVector, Vector1, Vector2};
use serde::Deserialize;
use std::sync::LazyLock;

// This module's rows of the plant table (`plant_table!`, gathered by
// crates/sim/build.rs): its plant.
plant_table_rows! {
    Dfki(DfkiPlant; 2, 1, 1; dfki; "dfki-pendulum"; "The DFKI rig's identified pendulum."),
}

/// The filters' model of the rig.
pub type DfkiModel = Discretised<DfkiParams, 1>;

/// The rig's layout: the pendulum's (`theta, omega`, reading `z`, covariance
/// `p_tt, p_to, p_oo`, one torque), so that its `runs.parquet` reads like the
/// pendulum's.
pub static LAYOUT: LazyLock<Layout> = LazyLock::new(|| Layout {
    plant: "dfki-pendulum",
    ..super::pendulum::LAYOUT.clone()
});

/// `plant:` for the rig.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantCfg {
    /// `dfki-pendulum`.
    pub kind: String,
    /// J (kg·m²).
    pub inertia: f64,
    /// m·c_x (kg·m).
    pub mass_offset: f64,
    /// F_v (N·m·s).
    pub viscous: f64,
    /// F_c (N·m).
    pub coulomb: f64,
    /// s in atan(s·θ̇).
    pub coulomb_slope: f64,
    /// Torque offset (N·m).
    pub offset: f64,
    /// g (m/s²).
    pub g: f64,
    /// RK4 substeps of a simulated truth.
    pub substeps: u32,
    /// `rk4` (default) or `euler`.
    pub filter_model: String,
    /// RK4 substeps of the filters' model.
    pub filter_substeps: u32,
}

impl Default for PlantCfg {
    fn default() -> Self {
        let p = DfkiParams::default();
        Self {
            kind: "dfki-pendulum".into(),
            inertia: p.inertia,
            mass_offset: p.mass_offset,
            viscous: p.viscous,
            coulomb: p.coulomb,
            coulomb_slope: p.coulomb_slope,
            offset: p.offset,
            g: p.g,
            substeps: 10,
            filter_model: "rk4".into(),
            filter_substeps: 4,
        }
    }
}

/// `noise:` for the rig.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NoiseCfg {
    /// Spectral density of the white angular-acceleration noise (rad²/s³).
    pub q: f64,
    /// σ of the angle reading (rad).
    pub sigma_z: f64,
}

impl Default for NoiseCfg {
    fn default() -> Self {
        Self {
            q: 5.0,
            sigma_z: 0.06,
        }
    }
}

/// `controller:` for simulated runs of the rig.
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
            kp: 2.0,
            kd: 0.2,
            torque_limit: 1.5,
        }
    }
}

/// The checked rig.
#[derive(Debug, Clone, PartialEq)]
pub struct DfkiPlant {
    /// The identified model.
    pub params: DfkiParams,
    /// Filter step (s).
    pub dt: f64,
    /// The filters' discretisation.
    pub scheme: Discretisation,
    /// RK4 substeps of a simulated truth.
    pub substeps: u32,
    /// q (rad²/s³).
    pub q: f64,
    /// σ_z (rad).
    pub sigma_z: f64,
    /// PD gains and the torque limit.
    pub kp: f64,
    /// PD derivative gain.
    pub kd: f64,
    /// |τ| ≤ torque_limit.
    pub torque_limit: f64,
}

impl DfkiPlant {
    /// Checks the rig's sections.
    pub(crate) fn check(
        v: &mut Validator<'_>,
        plant: &PlantCfg,
        noise: &NoiseCfg,
        ctl: &ControllerCfg,
        dt: f64,
    ) -> Self {
        v.positive("plant.inertia", plant.inertia, " kg·m²");
        v.finite("plant.mass_offset", plant.mass_offset);
        v.non_negative("plant.viscous", plant.viscous, " N·m·s");
        v.non_negative("plant.coulomb", plant.coulomb, " N·m");
        v.non_negative("plant.coulomb_slope", plant.coulomb_slope, "");
        v.finite("plant.offset", plant.offset);
        v.positive("plant.g", plant.g, " m/s²");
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
            params: DfkiParams {
                inertia: plant.inertia,
                mass_offset: plant.mass_offset,
                viscous: plant.viscous,
                coulomb: plant.coulomb,
                coulomb_slope: plant.coulomb_slope,
                offset: plant.offset,
                g: plant.g,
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

    /// The rod, hanging from the pivot (θ = 0 down), drawn 0.3 m long.
    pub fn sketch(&self, x: &[f64]) -> Vec<Vec<[f32; 2]>> {
        let l = 0.3;
        let theta = x.first().copied().unwrap_or(0.0);
        vec![vec![
            [0.0, 0.0],
            [(l * theta.sin()) as f32, (-l * theta.cos()) as f32],
        ]]
    }

    /// The mount the rod hangs from.
    pub fn scenery(&self) -> Vec<Vec<[f32; 2]>> {
        vec![vec![[-0.1, 0.0], [0.1, 0.0]]]
    }

    /// One line for the summary.
    pub fn describe(&self) -> String {
        let p = &self.params;
        format!(
            "DFKI torque-limited pendulum, identified model (J = {} kg·m², m·c_x = {} kg·m, F_v = {} N·m·s, F_c = {} N·m, offset = {} N·m; θ = 0 hanging down), filters' model: {}",
            p.inertia, p.mass_offset, p.viscous, p.coulomb, p.offset, self.scheme
        )
    }
}

impl Plant<2, 1, 1> for DfkiPlant {
    type Model = DfkiModel;
    type Truth = DfkiParams;

    fn layout(&self) -> &'static Layout {
        &LAYOUT
    }

    fn model(&self) -> DfkiModel {
        Discretised::new(self.params, self.dt, self.scheme, [0])
    }

    fn truth(&self, truth: &Truth) -> Result<DfkiParams, String> {
        // The rig takes no model mismatch: its truth is its parameters.
        match *truth {
            Truth::Dfki(p) => Ok(p),
            _ => Err(truth.mismatched("DFKI rig")),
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

    fn failure(&self, _x: &SVector<f64, 2>) -> Option<String> {
        None
    }
}

impl super::PlantDef for DfkiPlant {
    fn from_sections(
        v: &mut Validator<'_>,
        f: &crate::config::ExperimentFile,
        dt: f64,
    ) -> super::PlantSpec {
        let (p, n, c): (PlantCfg, NoiseCfg, ControllerCfg) = super::sections(v, f);
        super::PlantSpec::Dfki(DfkiPlant::check(v, &p, &n, &c, dt))
    }
    fn layout_of(&self) -> &'static Layout {
        &LAYOUT
    }
    fn parameters(&self) -> Vec<super::PlantParameter> {
        use super::PlantParameter as P;
        let p = &self.params;
        vec![
            P::new("inertia", "kg·m²", p.inertia, true),
            P::new("mass_offset", "kg·m", p.mass_offset, true),
            P::new("viscous", "N·m·s", p.viscous, true),
            P::new("coulomb", "N·m", p.coulomb, true),
            P::new("coulomb_slope", "s/rad", p.coulomb_slope, true),
            P::new("offset", "N·m", p.offset, false),
        ]
    }
    fn limits_of(&self) -> Vec<f64> {
        super::limits_of(self)
    }
    fn nominal_truth(&self) -> Truth {
        Truth::Dfki(self.params)
    }
    fn default_prior(&self) -> (Vec<f64>, Vec<f64>) {
        // A replay starts at its first reading; ω unknown: 0 ± 1 rad/s.
        (vec![0.0, 0.0], vec![0.06, 1.0])
    }
    fn sensor_sigmas(&self) -> Vec<f64> {
        vec![self.sigma_z]
    }
    fn mismatch(
        &self,
        v: &mut Validator<'_>,
        path: &str,
        _value: &serde_yaml::Value,
        _truth: &mut Truth,
    ) {
        v.problem(
            path,
            "the DFKI rig has no model_mismatch: replay one of its logs instead",
        );
    }
    fn sketch(&self, x: &[f64]) -> Vec<Vec<[f32; 2]>> {
        DfkiPlant::sketch(self, x)
    }
    fn scenery(&self) -> Vec<Vec<[f32; 2]>> {
        DfkiPlant::scenery(self)
    }
    fn describe(&self) -> String {
        DfkiPlant::describe(self)
    }
}
