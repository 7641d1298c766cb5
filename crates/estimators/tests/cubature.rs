//! The CKF against the UKF it is a case of, and the IEKF against the EKF it
//! generalises, on the nonlinear pendulum. (Both equal a plain Kalman filter on
//! the linear-Gaussian model to 1e-12: `linear_equivalence.rs`.)

mod common;
use common::{DT, SIGMA_Z, assert_close, prior, rng};
use estlab_estimators::{Ckf, Ekf, Estimator, Iekf, IekfParams, JacobianSource, Ukf, UkfParams};
use estlab_model::{Model, Pendulum, PendulumParams, white_accel_q};
use nalgebra::{Matrix1, Matrix2, SMatrix, SVector, Vector1, Vector2};
use rand_distr::{Distribution, StandardNormal};

/// The pendulum seen by a camera at its tip: z = [L·sin θ, L·cos θ], a
/// measurement that is nonlinear in θ.
#[derive(Debug, Clone, Copy)]
struct TipCamera(Pendulum);

impl Model<2, 2> for TipCamera {
    fn dt(&self) -> f64 {
        self.0.dt()
    }
    fn transition(&self, x: &Vector2<f64>, u: &Vector1<f64>) -> Vector2<f64> {
        self.0.transition(x, u)
    }
    fn transition_jacobian(&self, x: &Vector2<f64>, u: &Vector1<f64>) -> Matrix2<f64> {
        self.0.transition_jacobian(x, u)
    }
    fn measure(&self, x: &Vector2<f64>) -> SVector<f64, 2> {
        SVector::<f64, 2>::new(x[0].sin(), x[0].cos())
    }
    fn measurement_jacobian(&self, x: &Vector2<f64>) -> SMatrix<f64, 2, 2> {
        SMatrix::<f64, 2, 2>::new(x[0].cos(), 0.0, -x[0].sin(), 0.0)
    }
}

/// Runs `a` and `b` on the same closed-loop kicked run and compares x and P
/// at every step to `tol`.
fn same_run<const M: usize>(
    a: &mut dyn Estimator<2, M>,
    b: &mut dyn Estimator<2, M>,
    h: impl Fn(&Vector2<f64>) -> SVector<f64, M>,
    tol: f64,
) {
    let model = Pendulum::new(PendulumParams::default(), DT);
    let mut noise = rng(42);
    let mut x = Vector2::new(0.15, -0.2);
    for k in 0..500 {
        if k % 5 == 0 {
            let z = h(&x)
                + SVector::<f64, M>::from_fn(|_, _| {
                    let v: f64 = StandardNormal.sample(&mut noise);
                    SIGMA_Z * v
                });
            a.update(&z).unwrap();
            b.update(&z).unwrap();
        }
        let what = format!("{} vs {} step {k}", a.name(), b.name());
        assert_close(
            a.state().as_slice(),
            b.state().as_slice(),
            tol,
            &format!("{what} x"),
        );
        assert_close(
            a.covariance().as_slice(),
            b.covariance().as_slice(),
            tol,
            &format!("{what} P"),
        );
        let e = a.state();
        let u = Vector1::new((-30.0 * e[0] - 8.0 * e[1]).clamp(-15.0, 15.0));
        x = model.transition(&x, &u);
        if k == 300 {
            x[1] += 2.2;
        }
        a.predict(&u).unwrap();
        b.predict(&u).unwrap();
    }
}

#[test]
fn ckf_equals_the_ukf_with_alpha_1_beta_0_kappa_0() {
    let model = Pendulum::new(PendulumParams::default(), DT);
    let (x0, p0) = prior();
    let (q, r) = (white_accel_q(0.2, DT), Matrix1::new(SIGMA_Z * SIGMA_Z));
    let mut ckf = Ckf::new(model, q, r, x0, p0).unwrap();
    let params = UkfParams {
        alpha: 1.0,
        beta: 0.0,
        kappa: Some(0.0),
    };
    let mut ukf = Ukf::new(model, params, q, r, x0, p0).unwrap();
    same_run(&mut ckf, &mut ukf, |x| Vector1::new(x[0]), 1e-12);
}

#[test]
fn iekf_with_one_iteration_is_the_ekf_on_the_tip_camera() {
    let cam = TipCamera(Pendulum::new(PendulumParams::default(), DT));
    let (x0, p0) = prior();
    let (q, r) = (
        white_accel_q(0.2, DT),
        SMatrix::<f64, 2, 2>::identity() * SIGMA_Z * SIGMA_Z,
    );
    let one = IekfParams {
        max_iterations: 1,
        tolerance: 0.0,
    };
    let mut iekf = Iekf::new(cam, one, q, r, x0, p0).unwrap();
    let mut ekf = Ekf::new("ekf-analytic", cam, JacobianSource::Analytic, q, r, x0, p0).unwrap();
    same_run(&mut iekf, &mut ekf, |x| cam.measure(x), 1e-12);
}

#[test]
fn the_iterated_update_reaches_the_gauss_newton_fixed_point() {
    // A wide prior far from the reading: the EKF's single linearisation is off,
    // the IEKF's iterate x satisfies x = x⁻ + K(x)·(z − h(x) − H(x)·(x⁻ − x)).
    let cam = TipCamera(Pendulum::new(PendulumParams::default(), DT));
    let x_prior = Vector2::new(0.6, 0.0);
    let p_prior = Matrix2::new(0.5, 0.0, 0.0, 1.0);
    let r = SMatrix::<f64, 2, 2>::identity() * 0.05_f64.powi(2);
    let q = white_accel_q(0.2, DT);
    let z = cam.measure(&Vector2::new(-0.2, 0.0));
    let mut iekf = Iekf::new(cam, IekfParams::default(), q, r, x_prior, p_prior).unwrap();
    let mut ekf = Ekf::new("ekf", cam, JacobianSource::Analytic, q, r, x_prior, p_prior).unwrap();
    iekf.update(&z).unwrap();
    ekf.update(&z).unwrap();
    let x = iekf.state();
    let h = cam.measurement_jacobian(&x);
    let s = h * p_prior * h.transpose() + r;
    let k = p_prior * h.transpose() * s.try_inverse().unwrap();
    let fixed = x_prior + k * (z - cam.measure(&x) - h * (x_prior - x));
    assert!(
        (fixed - x).norm() < 1e-9,
        "not a fixed point: {x} vs {fixed}"
    );
    // The iterations moved it: the EKF's answer is not the fixed point.
    assert!(
        (ekf.state() - x).norm() > 1e-3,
        "EKF {} IEKF {x}",
        ekf.state()
    );
    // θ moved towards the reading's −0.2 rad further than the EKF's step.
    assert!((x[0] + 0.2).abs() < (ekf.state()[0] + 0.2).abs());
}

#[test]
fn iekf_parameters_are_checked() {
    let model = Pendulum::new(PendulumParams::default(), DT);
    let (x0, p0) = prior();
    let bad = IekfParams {
        max_iterations: 0,
        tolerance: 1e-10,
    };
    let e = Iekf::new(
        model,
        bad,
        white_accel_q(0.2, DT),
        Matrix1::new(1e-3),
        x0,
        p0,
    );
    assert!(e.is_err());
}
