//! The cart-pole's analytical Jacobian against central differences, at 1,000
//! seeded states.

use estlab_model::{
    CartPole, CartPoleParams, Discretisation, Discretised, Dynamics, DynamicsJacobian, Model,
};
use nalgebra::{SMatrix, SVector, Vector1};

/// splitmix64: a seeded, dependency-free source of test states.
struct Seeded(u64);

impl Seeded {
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        lo + (hi - lo) * (z >> 11) as f64 / (1u64 << 53) as f64
    }

    fn state(&mut self) -> (SVector<f64, 4>, Vector1<f64>) {
        let x = SVector::<f64, 4>::new(
            self.uniform(-2.0, 2.0),
            self.uniform(-3.0, 3.0),
            self.uniform(-1.5, 1.5),
            self.uniform(-6.0, 6.0),
        );
        (x, Vector1::new(self.uniform(-20.0, 20.0)))
    }
}

/// Central differences of `g` at `x`, step ε^(1/3)·max(|x_i|, 1): written here, not
/// taken from the estimators crate, so that it is an independent computation.
fn central<const N: usize>(
    g: impl Fn(&SVector<f64, N>) -> SVector<f64, N>,
    x: &SVector<f64, N>,
) -> SMatrix<f64, N, N> {
    let mut jac = SMatrix::<f64, N, N>::zeros();
    for i in 0..N {
        let h = f64::EPSILON.cbrt() * x[i].abs().max(1.0);
        let (mut xp, mut xm) = (*x, *x);
        xp[i] += h;
        xm[i] -= h;
        jac.set_column(i, &((g(&xp) - g(&xm)) / (xp[i] - xm[i])));
    }
    jac
}

#[test]
fn dynamics_jacobian_equals_central_differences_at_1000_states() {
    let cp = CartPole::default();
    let mut rng = Seeded(11);
    let mut worst = 0.0_f64;
    for _ in 0..1000 {
        let (x, u) = rng.state();
        let analytic = cp.derivative_jacobian(&x, &u);
        let fd = central(|y| cp.derivative(y, &u), &x);
        worst = worst.max((fd - analytic).abs().max() / analytic.abs().max());
    }
    assert!(worst <= 1e-7, "worst relative difference {worst:e}");
}

#[test]
fn filter_jacobians_equal_central_differences_at_1000_states() {
    // Euler (F − I = dt·A, compared without the identity, which would hide the
    // errors) and RK4 with 4 substeps.
    let params = CartPoleParams::default();
    for scheme in [Discretisation::Euler, Discretisation::Rk4 { substeps: 4 }] {
        let model = Discretised::new(CartPole { params }, 0.02, scheme, [0, 2]);
        let mut rng = Seeded(12);
        let mut worst = 0.0_f64;
        for _ in 0..1000 {
            let (x, u) = rng.state();
            let id = SMatrix::<f64, 4, 4>::identity();
            let analytic = model.transition_jacobian(&x, &u) - id;
            let fd = central(|y| model.transition(y, &u), &x) - id;
            worst = worst.max((fd - analytic).abs().max() / analytic.abs().max());
        }
        assert!(
            worst <= 1e-7,
            "{scheme}: worst relative difference {worst:e}"
        );
    }
}

#[test]
fn the_measurement_picks_cart_position_and_pole_angle() {
    let model = Discretised::new(CartPole::default(), 0.02, Discretisation::Euler, [0, 2]);
    let x = SVector::<f64, 4>::new(0.3, -1.0, 0.05, 2.0);
    let z: SVector<f64, 2> = model.measure(&x);
    assert_eq!((z[0], z[1]), (0.3, 0.05));
    let h: SMatrix<f64, 2, 4> = model.measurement_jacobian(&x);
    assert_eq!(
        h,
        SMatrix::<f64, 2, 4>::new(1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0)
    );
}

#[test]
fn the_lqr_gain_stabilises_the_linearised_cart_pole() {
    let model = Discretised::new(CartPole::default(), 0.02, Discretisation::Euler, [0, 2]);
    let zero = SVector::<f64, 4>::zeros();
    let u0 = Vector1::new(0.0);
    let a = model.transition_jacobian(&zero, &u0);
    let b = model.transition(&zero, &Vector1::new(1.0)) - model.transition(&zero, &u0);
    let q = SMatrix::<f64, 4, 4>::from_diagonal(&SVector::from([10.0, 1.0, 100.0, 1.0]));
    let k = estlab_model::dlqr(&a, &b, &q, 1.0).expect("converges");
    // x ← (A − BK)·x must contract from a tilted, displaced start (the open loop
    // diverges: the pole's linearised eigenvalue is 1 + 0.08 per step).
    let closed = a - b * k;
    let mut x = SVector::<f64, 4>::new(0.1, 0.0, 0.1, 0.0);
    let start = x.norm();
    for _ in 0..5000 {
        x = closed * x;
    }
    assert!(
        x.norm() < 1e-6 * start,
        "closed loop does not contract: {}",
        x.norm()
    );
    // Pushing the pole's angle positive makes the controller push the cart the
    // same way (to get under the pole): K[2] < 0 because u = −K·x.
    assert!(k[2] < 0.0, "K = {k}");
}
