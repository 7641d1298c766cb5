//! On a linear model every model-based estimator must *be* the Kalman filter:
//! its state, covariance, innovation, innovation covariance S and NIS.

mod common;
use common::{DT, SIGMA_Z, assert_close, model_based, prior, rng};
use estlab_model::{LinearModel, Model, PendulumParams, white_accel_q};
use nalgebra::{Matrix2, RowVector2, Vector1, Vector2};
use rand_distr::{Distribution, StandardNormal};

/// A plain linear Kalman filter, written out with the textbook (non-Joseph)
/// covariance update so that it is an independent computation.
struct PlainKf {
    a: Matrix2<f64>,
    b: Vector2<f64>,
    c: RowVector2<f64>,
    q: Matrix2<f64>,
    r: f64,
    x: Vector2<f64>,
    p: Matrix2<f64>,
}

impl PlainKf {
    fn predict(&mut self, u: f64) {
        self.x = self.a * self.x + self.b * u;
        self.p = self.a * self.p * self.a.transpose() + self.q;
    }
    /// Returns the innovation `ν = z − C·x⁻` and its covariance `S = C·P⁻·Cᵀ + R`.
    fn update(&mut self, z: f64) -> (f64, f64) {
        let s = (self.c * self.p * self.c.transpose())[0] + self.r;
        let k = self.p * self.c.transpose() / s;
        let nu = z - (self.c * self.x)[0];
        self.x += k * nu;
        self.p = (Matrix2::identity() - k * self.c) * self.p;
        (nu, s)
    }
}

#[test]
fn ekf_and_ukf_equal_the_linear_kalman_filter_over_500_steps() {
    let params = PendulumParams::default();
    let model = LinearModel::small_angle_pendulum(&params, DT);
    let q = white_accel_q(0.2, DT);
    let r = SIGMA_Z * SIGMA_Z;
    let (x0, p0) = prior();
    let mut kf = PlainKf {
        a: model.a,
        b: model.b,
        c: model.c,
        q,
        r,
        x: x0,
        p: p0,
    };
    let mut filters = model_based(model, q, r);
    // ekf-analytic, ekf-fd (its round-off), ukf, ekf-faer, ukf-faer, ckf, iekf
    let tolerances = [1e-12, 1e-6, 1e-12, 1e-12, 1e-12, 1e-12, 1e-12];
    assert_eq!(filters.len(), tolerances.len());
    let mut rng = rng(7);
    let mut truth = Vector2::new(0.15, -0.2);
    for k in 0..500 {
        if k % 5 == 0 {
            let noise: f64 = StandardNormal.sample(&mut rng);
            let z = truth[0] + SIGMA_Z * noise;
            let (nu, s) = kf.update(z);
            // Each filter's innovation, its S and its NIS are the Kalman
            // filter's: ν, C·P⁻·Cᵀ + R and ν²/S.
            for (f, tol) in filters.iter_mut().zip(tolerances) {
                let innov = f.update(&Vector1::new(z)).unwrap();
                let what = format!("{} step {k}", f.name());
                assert_close(&[innov.nu[0]], &[nu], tol, &format!("{what} ν"));
                assert_close(&[innov.s[(0, 0)]], &[s], tol, &format!("{what} S"));
                let nis = innov.nis().unwrap();
                assert_close(&[nis], &[nu * nu / s], tol, &format!("{what} NIS"));
            }
        }
        for (f, tol) in filters.iter().zip(tolerances) {
            let what = format!("{} step {k}", f.name());
            assert_close(
                f.state().as_slice(),
                kf.x.as_slice(),
                tol,
                &format!("{what} x"),
            );
            assert_close(
                f.covariance().as_slice(),
                kf.p.as_slice(),
                tol,
                &format!("{what} P"),
            );
        }
        // Closed loop on the reference estimate, so the unstable model stays bounded.
        let u = (-30.0 * kf.x[0] - 8.0 * kf.x[1]).clamp(-15.0, 15.0);
        truth = model.transition(&truth, &nalgebra::Vector1::new(u));
        kf.predict(u);
        for f in filters.iter_mut() {
            f.predict(&nalgebra::Vector1::new(u)).unwrap();
        }
    }
}
