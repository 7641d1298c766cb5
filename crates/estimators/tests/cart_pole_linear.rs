//! On the cart-pole's linearised, linear-Gaussian version (4 states, 2 sensors),
//! `ekf-analytic` and `ukf` must *be* the Kalman filter — including on steps where
//! only one of the two sensors delivers (sensors at different rates).

mod common;
use common::{assert_close, rng};
use estlab_estimators::{Ekf, Estimator, JacobianSource, Ukf, UkfParams};
use estlab_model::{CartPole, Discretisation, Discretised, LinearModel, Model, dlqr};
use nalgebra::{SMatrix, SVector, Vector1};
use rand_distr::{Distribution, StandardNormal};

const DT: f64 = 0.02;

/// A plain Kalman filter written out with the textbook (non-Joseph) covariance
/// update and an explicit inverse of S, over the rows of `C` that are present.
struct PlainKf {
    a: SMatrix<f64, 4, 4>,
    b: SVector<f64, 4>,
    c: SMatrix<f64, 2, 4>,
    q: SMatrix<f64, 4, 4>,
    r: [f64; 2],
    x: SVector<f64, 4>,
    p: SMatrix<f64, 4, 4>,
}

impl PlainKf {
    fn predict(&mut self, u: f64) {
        self.x = self.a * self.x + self.b * u;
        self.p = self.a * self.p * self.a.transpose() + self.q;
    }
    fn update(&mut self, z: &[Option<f64>; 2]) {
        match z {
            [Some(z0), Some(z1)] => {
                let s = self.c * self.p * self.c.transpose()
                    + SMatrix::<f64, 2, 2>::new(self.r[0], 0.0, 0.0, self.r[1]);
                let k = self.p * self.c.transpose() * s.try_inverse().unwrap();
                self.x += k * (SVector::<f64, 2>::new(*z0, *z1) - self.c * self.x);
                self.p = (SMatrix::<f64, 4, 4>::identity() - k * self.c) * self.p;
            }
            [only0, only1] => {
                let (row, z, r) = match (only0, only1) {
                    (Some(z), None) => (0, *z, self.r[0]),
                    (None, Some(z)) => (1, *z, self.r[1]),
                    _ => return,
                };
                let c = self.c.row(row).into_owned();
                let s = (c * self.p * c.transpose())[0] + r;
                let k = self.p * c.transpose() / s;
                self.x += k * (z - (c * self.x)[0]);
                self.p = (SMatrix::<f64, 4, 4>::identity() - k * c) * self.p;
            }
        }
    }
}

#[test]
fn ekf_and_ukf_equal_the_kalman_filter_on_the_linearised_cart_pole() {
    // The linearisation of the filters' Euler model at the upright equilibrium.
    let cp = Discretised::new(CartPole::default(), DT, Discretisation::Euler, [0, 2]);
    let zero = SVector::<f64, 4>::zeros();
    let u0 = Vector1::new(0.0);
    let a = cp.transition_jacobian(&zero, &u0);
    let b = cp.transition(&zero, &Vector1::new(1.0)) - cp.transition(&zero, &u0);
    let c = cp.measurement_jacobian(&zero);
    let model: LinearModel<4, 2> = LinearModel { a, b, c, dt: DT };
    let k_lqr = dlqr(
        &a,
        &b,
        &SMatrix::<f64, 4, 4>::from_diagonal(&SVector::from([10.0, 1.0, 100.0, 1.0])),
        1.0,
    )
    .unwrap();
    let q = SMatrix::<f64, 4, 4>::from_diagonal(&SVector::from([1e-6, 1e-3, 1e-6, 1e-3]));
    let sig = [0.005, 0.06];
    let r = SMatrix::<f64, 2, 2>::new(sig[0] * sig[0], 0.0, 0.0, sig[1] * sig[1]);
    let x0 = SVector::<f64, 4>::new(0.0, 0.0, 0.05, 0.0);
    let p0 = SMatrix::<f64, 4, 4>::from_diagonal(&SVector::from([1e-4, 1e-2, 2.5e-3, 4e-2]));
    let mut kf = PlainKf {
        a,
        b,
        c,
        q,
        r: [r[(0, 0)], r[(1, 1)]],
        x: x0,
        p: p0,
    };
    let mut filters: Vec<Box<dyn Estimator<4, 2>>> = vec![
        Box::new(
            Ekf::new(
                "ekf-analytic",
                model,
                JacobianSource::Analytic,
                q,
                r,
                x0,
                p0,
            )
            .unwrap(),
        ),
        Box::new(Ukf::new(model, UkfParams::default(), q, r, x0, p0).unwrap()),
    ];
    let mut rng = rng(21);
    let mut truth = SVector::<f64, 4>::new(0.01, 0.0, 0.08, -0.1);
    let (mut full, mut partial) = (0, 0);
    for k in 0..500 {
        // Position every 5 steps, angle every 10 (offset by 5): steps with both,
        // with only the position, and with nothing.
        let pos = k % 5 == 0;
        let ang = k % 10 == 0 || k % 10 == 7;
        if pos || ang {
            let n0: f64 = StandardNormal.sample(&mut rng);
            let n1: f64 = StandardNormal.sample(&mut rng);
            let z = [
                pos.then(|| truth[0] + sig[0] * n0),
                ang.then(|| truth[2] + sig[1] * n1),
            ];
            kf.update(&z);
            let zv = SVector::<f64, 2>::new(z[0].unwrap_or(f64::NAN), z[1].unwrap_or(f64::NAN));
            for f in filters.iter_mut() {
                let innov = f.update_masked(&zv, &[pos, ang]).unwrap();
                assert_eq!(innov.dof(), usize::from(pos) + usize::from(ang));
            }
            if pos && ang {
                full += 1;
            } else {
                partial += 1;
            }
        }
        for f in &filters {
            let what = format!("{} step {k}", f.name());
            assert_close(
                f.state().as_slice(),
                kf.x.as_slice(),
                1e-12,
                &format!("{what} x"),
            );
            assert_close(
                f.covariance().as_slice(),
                kf.p.as_slice(),
                1e-12,
                &format!("{what} P"),
            );
        }
        let u = (-(k_lqr * kf.x)[0]).clamp(-20.0, 20.0);
        truth = model.transition(&truth, &Vector1::new(u));
        kf.predict(u);
        for f in filters.iter_mut() {
            f.predict(&Vector1::new(u)).unwrap();
        }
    }
    assert!(
        full > 0 && partial > 0,
        "both kinds of update were exercised"
    );
}
