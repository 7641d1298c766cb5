//! The chain of coupled pendulums (`docs/plants/chain.md`): its analytical
//! Jacobians against central differences, its Euler map against the
//! slice-based [`ChainDynamics`], and the spring law against a hand-computed case.

use estlab_model::{
    ChainDynamics, ChainOde, Discretisation, Discretised, Dynamics, DynamicsJacobian, Model,
    PendulumChain, PendulumParams,
};
use nalgebra::{SMatrix, SVector};

const P: usize = 10;
const N: usize = 20;

/// splitmix64: seeded test states without a dependency.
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

    fn state<const U: usize>(&mut self) -> (SVector<f64, N>, SVector<f64, U>) {
        let x = SVector::<f64, N>::from_fn(|i, _| {
            if i % 2 == 0 {
                self.uniform(-1.5, 1.5)
            } else {
                self.uniform(-5.0, 5.0)
            }
        });
        (
            x,
            SVector::<f64, U>::from_fn(|_, _| self.uniform(-15.0, 15.0)),
        )
    }
}

fn ode() -> ChainOde {
    ChainOde {
        params: PendulumParams::default(),
        coupling: 2.0,
    }
}

/// Central differences of `g` at `x` (written here, independent of the crates).
fn central(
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
fn dynamics_and_rk4_jacobians_equal_central_differences() {
    let mut rng = Seeded(21);
    let rk4 = Discretised::new(ode(), 0.02, Discretisation::Rk4 { substeps: 2 }, [0; P]);
    let mut worst = (0.0_f64, 0.0_f64);
    for _ in 0..300 {
        let (x, u) = rng.state::<P>();
        let a: SMatrix<f64, N, N> = ode().derivative_jacobian(&x, &u);
        let fd = central(|y| ode().derivative(y, &u), &x);
        worst.0 = worst.0.max((fd - a).abs().max() / a.abs().max());
        let id = SMatrix::<f64, N, N>::identity();
        let f = rk4.transition_jacobian(&x, &u) - id;
        let fd = central(|y| rk4.transition(y, &u), &x) - id;
        worst.1 = worst.1.max((fd - f).abs().max() / f.abs().max());
    }
    assert!(
        worst.0 <= 1e-7,
        "A: worst relative difference {:e}",
        worst.0
    );
    assert!(
        worst.1 <= 1e-7,
        "RK4 F: worst relative difference {:e}",
        worst.1
    );
}

#[test]
fn euler_with_one_motor_is_the_slice_chain_bit_for_bit() {
    let sensors: [usize; P] = std::array::from_fn(|i| 2 * i);
    let generic = Discretised::new(ode(), 0.02, Discretisation::Euler, sensors);
    let hand = PendulumChain::<N, P>::new(PendulumParams::default(), 2.0, 0.02).unwrap();
    let mut rng = Seeded(22);
    for _ in 0..300 {
        let (x, u) = rng.state::<1>();
        assert_eq!(generic.transition(&x, &u), hand.transition(&x, &u));
        assert_eq!(
            generic.transition_jacobian(&x, &u),
            hand.transition_jacobian(&x, &u)
        );
        let z = Model::<N, P, 1>::measure(&generic, &x);
        assert_eq!(z, hand.measure(&x));
    }
}

#[test]
fn springs_motors_and_gravity_by_hand() {
    // Three pendulums at rest at θ = (0.1, 0, −0.2), two motors with 1 and 2 N·m.
    let x = SVector::<f64, 6>::new(0.1, 0.0, 0.0, 0.0, -0.2, 0.0);
    let u = SVector::<f64, 2>::new(1.0, 2.0);
    let d = ode().derivative(&x, &u);
    let (g, k) = (9.81, 2.0);
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-15 * b.abs().max(1.0);
    // Pendulum 0: gravity, spring to pendulum 1 (0 − 0.1), motor 1 N·m on m·L² = 1.
    assert!(close(d[1], g * 0.1_f64.sin() - 0.2 + 1.0), "{}", d[1]);
    // Pendulum 1: springs to both sides (0.1 − 0, −0.2 − 0), motor 2 N·m.
    assert!(close(d[3], -0.2 + 2.0), "{}", d[3]);
    // Pendulum 2: no motor (U = 2), spring to pendulum 1 (0 − (−0.2)).
    assert!(close(d[5], g * (-0.2_f64).sin() + 0.4), "{}", d[5]);
    assert_eq!((d[0], d[2], d[4]), (0.0, 0.0, 0.0));
    // The slice-based chain (one motor) agrees on the first pendulum's torque.
    let mut out = [0.0; 6];
    ChainDynamics {
        params: PendulumParams::default(),
        coupling: k,
        dt: 1.0,
    }
    .transition(x.as_slice(), 1.0, &mut out);
    assert_eq!(out[1], d[1]);
}
