//! The inverted pendulum seen by a camera at its tip (`docs/plants/pendulum.md`,
//! "Camera on the tip"): the pendulum's dynamics, controller and noise, but the
//! reading is the tip's position, a nonlinear function of θ.
//!
//! YAML: the pendulum's sections with `kind: pendulum-camera` and the camera's
//! σ instead of the angle sensor's:
//!
//! ```yaml
//! plant: { kind: pendulum-camera, length: 1.0, … }   # as for `pendulum`
//! noise: { q: 0.05, sigma_c: 0.06 }                   # rad²/s³, m
//! controller: { kp: 30, kd: 8, torque_limit: 15 }
//! ```
//!
//! z = [L·sin θ, L·cos θ] + v, v ~ N(0, σ_c²·I₂), and ∂h/∂θ = [L·cos θ, −L·sin θ]:
//! near upright the second component carries information only at second order,
//! which is where the EKF and the sigma-point filters part.

use super::pendulum::{self, PendulumModel, PendulumPlant};
use super::{Plant, Truth};
use crate::problems::Validator;
use estlab_model::layout::SensorDef;
use estlab_model::{Discretised, Layout, Model, PendulumParams};
use nalgebra::{Matrix2, SMatrix, SVector, Vector1, Vector2};
use serde::Deserialize;
use std::sync::LazyLock;

// This module's rows of the plant table (`plant_table!`, gathered by
// crates/sim/build.rs): its plant.
plant_table_rows! {
    Camera(CameraPlant; 2, 2, 1; camera; "pendulum-camera"; "The pendulum read by a camera at its tip."),
}

/// The pendulum's layout with the camera's two readings: `tip_x` (horizontal,
/// L·sin θ) and `tip_y` (vertical, L·cos θ), in metres. Both belong to θ (the
/// state they see); columns `z_tip_x`, `z_tip_y`.
pub static LAYOUT: LazyLock<Layout> = LazyLock::new(|| Layout {
    plant: "pendulum-camera",
    sensors: vec![
        SensorDef {
            name: "tip_x",
            state: 0,
            direct: true,
            unit: "m",
        },
        SensorDef {
            name: "tip_y",
            state: 0,
            direct: true,
            unit: "m",
        },
    ],
    z_names: None,
    ..pendulum::LAYOUT.clone()
});

/// The filters' model: the pendulum's discretised dynamics, the camera's `h`.
#[derive(Debug, Clone)]
pub struct CameraModel {
    /// The pendulum's model (its own measurement unused).
    pub dynamics: PendulumModel,
    /// L (m).
    pub length: f64,
}

impl Model<2, 2, 1> for CameraModel {
    fn dt(&self) -> f64 {
        Model::<2, 1, 1>::dt(&self.dynamics)
    }
    fn transition(&self, x: &SVector<f64, 2>, u: &SVector<f64, 1>) -> SVector<f64, 2> {
        Model::<2, 1, 1>::transition(&self.dynamics, x, u)
    }
    fn transition_jacobian(&self, x: &SVector<f64, 2>, u: &SVector<f64, 1>) -> Matrix2<f64> {
        Model::<2, 1, 1>::transition_jacobian(&self.dynamics, x, u)
    }
    fn transition_with_jacobian(
        &self,
        x: &SVector<f64, 2>,
        u: &SVector<f64, 1>,
    ) -> (SVector<f64, 2>, Matrix2<f64>) {
        Model::<2, 1, 1>::transition_with_jacobian(&self.dynamics, x, u)
    }
    fn measure(&self, x: &SVector<f64, 2>) -> SVector<f64, 2> {
        let (s, c) = x[0].sin_cos();
        Vector2::new(self.length * s, self.length * c)
    }
    fn measurement_jacobian(&self, x: &SVector<f64, 2>) -> SMatrix<f64, 2, 2> {
        let (s, c) = x[0].sin_cos();
        Matrix2::new(self.length * c, 0.0, -self.length * s, 0.0)
    }
}

/// `noise:` for the camera pendulum.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NoiseCfg {
    /// Spectral density q of the white angular-acceleration noise (rad²/s³).
    pub q: f64,
    /// σ of each of the camera's two coordinates (m).
    pub sigma_c: f64,
}

impl Default for NoiseCfg {
    fn default() -> Self {
        Self {
            q: 0.05,
            sigma_c: 0.06,
        }
    }
}

/// The checked camera pendulum.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraPlant {
    /// The pendulum (its `sigma_z` unused).
    pub pendulum: PendulumPlant,
    /// σ_c (m).
    pub sigma_c: f64,
}

impl CameraPlant {
    /// Checks the sections (`plant` and `controller` as the pendulum's).
    pub(crate) fn check(
        v: &mut Validator<'_>,
        plant: &pendulum::PlantCfg,
        noise: &NoiseCfg,
        ctl: &pendulum::ControllerCfg,
        dt: f64,
    ) -> Self {
        v.positive("noise.sigma_c", noise.sigma_c, " m");
        let angle = pendulum::NoiseCfg {
            q: noise.q,
            sigma_z: 1.0,
        };
        Self {
            pendulum: PendulumPlant::check(v, plant, &angle, ctl, dt),
            sigma_c: noise.sigma_c,
        }
    }

    /// The rod, as the pendulum's.
    pub fn sketch(&self, x: &[f64]) -> Vec<Vec<[f32; 2]>> {
        self.pendulum.sketch(x)
    }

    /// One line for the summary.
    pub fn describe(&self) -> String {
        format!(
            "{}; read by a camera at the tip, z = [L·sin θ, L·cos θ] ± {} m",
            self.pendulum.describe(),
            self.sigma_c
        )
    }
}

impl Plant<2, 2, 1> for CameraPlant {
    type Model = CameraModel;
    type Truth = PendulumParams;

    fn layout(&self) -> &'static Layout {
        &LAYOUT
    }

    fn model(&self) -> CameraModel {
        let p = &self.pendulum;
        CameraModel {
            dynamics: Discretised::new(p.params, p.dt, p.scheme, [0]),
            length: p.params.length,
        }
    }

    fn truth(&self, truth: &Truth) -> Result<PendulumParams, String> {
        Plant::<2, 1, 1>::truth(&self.pendulum, truth)
    }

    fn truth_substeps(&self) -> u32 {
        self.pendulum.substeps
    }

    fn q_true(&self) -> Matrix2<f64> {
        Plant::<2, 1, 1>::q_true(&self.pendulum)
    }

    fn r(&self) -> Matrix2<f64> {
        Matrix2::identity() * (self.sigma_c * self.sigma_c)
    }

    #[inline]
    fn control(&self, xh: &Vector2<f64>, t: f64) -> Vector1<f64> {
        Plant::<2, 1, 1>::control(&self.pendulum, xh, t)
    }

    fn limits(&self) -> Vector1<f64> {
        Plant::<2, 1, 1>::limits(&self.pendulum)
    }

    fn failure(&self, x: &SVector<f64, 2>) -> Option<String> {
        Plant::<2, 1, 1>::failure(&self.pendulum, x)
    }

    /// The true tip: the truth's L (a model mismatch moves it), not the filters'.
    fn reading(&self, x: &SVector<f64, 2>, j: usize, truth: &PendulumParams) -> f64 {
        let (s, c) = x[0].sin_cos();
        truth.length * if j == 0 { s } else { c }
    }
}

impl super::PlantDef for CameraPlant {
    fn from_sections(
        v: &mut Validator<'_>,
        f: &crate::config::ExperimentFile,
        dt: f64,
    ) -> super::PlantSpec {
        let (p, n, c): (pendulum::PlantCfg, NoiseCfg, pendulum::ControllerCfg) =
            super::sections(v, f);
        super::PlantSpec::Camera(CameraPlant::check(v, &p, &n, &c, dt))
    }
    fn layout_of(&self) -> &'static Layout {
        Plant::<2, 2, 1>::layout(self)
    }
    fn limits_of(&self) -> Vec<f64> {
        super::limits_of(self)
    }
    fn nominal_truth(&self) -> Truth {
        Truth::Pendulum(self.pendulum.params)
    }
    fn default_prior(&self) -> (Vec<f64>, Vec<f64>) {
        super::PlantDef::default_prior(&self.pendulum)
    }
    fn sensor_sigmas(&self) -> Vec<f64> {
        vec![self.sigma_c; 2]
    }
    fn mismatch(
        &self,
        v: &mut Validator<'_>,
        path: &str,
        value: &serde_yaml::Value,
        truth: &mut Truth,
    ) {
        super::PlantDef::mismatch(&self.pendulum, v, path, value, truth);
    }
    fn sketch(&self, x: &[f64]) -> Vec<Vec<[f32; 2]>> {
        CameraPlant::sketch(self, x)
    }
    fn scenery(&self) -> Vec<Vec<[f32; 2]>> {
        super::PlantDef::scenery(&self.pendulum)
    }
    fn describe(&self) -> String {
        CameraPlant::describe(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Registry;

    fn plant() -> CameraPlant {
        let exp = crate::config::parse(
            "camera",
            "description: a camera\nplant: { kind: pendulum-camera, length: 0.8 }\nscenarios: [{ name: a }]\n",
            &Registry::builtin(),
        )
        .unwrap_or_else(|p| panic!("{p:?}"));
        match exp.plant {
            crate::plants::PlantSpec::Camera(p) => p,
            other => panic!("not the camera plant: {other:?}"),
        }
    }

    #[test]
    fn the_jacobian_of_the_reading_is_its_derivative() {
        let m = plant().model();
        for theta in [-1.2, -0.3, 0.0, 0.05, 0.7] {
            let x = Vector2::new(theta, 0.4);
            let h = m.measurement_jacobian(&x);
            let step = 1e-6;
            let dp = m.measure(&Vector2::new(theta + step, 0.4));
            let dm = m.measure(&Vector2::new(theta - step, 0.4));
            let fd = (dp - dm) / (2.0 * step);
            assert!((h.column(0) - fd).abs().max() < 1e-9, "θ = {theta}");
            assert_eq!(h.column(1).abs().max(), 0.0);
            // The reading is the tip: L = 0.8 from the file.
            assert!(
                (m.measure(&x) - Vector2::new(0.8 * theta.sin(), 0.8 * theta.cos()))
                    .abs()
                    .max()
                    < 1e-15
            );
        }
    }

    #[test]
    fn iekf_with_one_iteration_is_the_ekf_on_this_plant() {
        use estlab_estimators::{Ekf, Estimator, Iekf, IekfParams, JacobianSource};
        let p = plant();
        let (q, r) = (Plant::<2, 2, 1>::q_true(&p) * 4.0, p.r());
        let (x0, p0) = (Vector2::new(0.1, 0.0), Matrix2::new(0.01, 0.0, 0.0, 0.25));
        let mut ekf = Ekf::new("ekf", p.model(), JacobianSource::Analytic, q, r, x0, p0).unwrap();
        let one = IekfParams {
            max_iterations: 1,
            ..IekfParams::default()
        };
        let mut iekf = Iekf::new(p.model(), one, q, r, x0, p0).unwrap();
        for k in 0..200 {
            let theta = 0.4 * (0.05 * k as f64).sin();
            let z = Vector2::new(0.8 * theta.sin() + 0.01, 0.8 * theta.cos() - 0.02);
            if k % 5 == 0 {
                let (a, b) = (ekf.update(&z).unwrap(), iekf.update(&z).unwrap());
                assert!((a.nu - b.nu).abs().max() <= 1e-12 && (a.s - b.s).abs().max() <= 1e-12);
            }
            let scale = |m: f64| m.abs().max(1.0);
            assert!(
                (ekf.state() - iekf.state()).abs().max() <= 1e-12 * scale(ekf.state().abs().max()),
                "step {k}"
            );
            assert!(
                (ekf.covariance() - iekf.covariance()).abs().max() <= 1e-12,
                "step {k}"
            );
            let u = Vector1::new(-3.0 * theta);
            ekf.predict(&u).unwrap();
            iekf.predict(&u).unwrap();
        }
    }

    #[test]
    fn the_truth_reading_uses_the_truths_length() {
        let p = plant();
        let x = Vector2::new(0.3, 0.0);
        let mut truth = p.pendulum.params;
        assert_eq!(p.reading(&x, 0, &truth), 0.8 * 0.3f64.sin());
        assert_eq!(p.reading(&x, 1, &truth), 0.8 * 0.3f64.cos());
        truth.length = 1.1;
        assert_eq!(p.reading(&x, 1, &truth), 1.1 * 0.3f64.cos());
        assert_eq!(p.r(), Matrix2::identity() * 0.0036);
    }
}
