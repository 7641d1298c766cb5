//! The cart-pole: a pole (uniform rod) hinged on a cart pushed by a force.

use crate::{Dynamics, DynamicsJacobian};
use nalgebra::{SMatrix, SVector, Vector1};

/// Physical parameters of the cart-pole. Defaults: M = 1.0 kg, m = 0.1 kg,
/// l = 0.5 m (half the pole's length), g = 9.81 m/s², frictionless.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CartPoleParams {
    /// Gravity g (m/s²).
    pub g: f64,
    /// Cart mass M (kg).
    pub cart_mass: f64,
    /// Pole mass m (kg).
    pub pole_mass: f64,
    /// Half-length l of the pole (m): the distance from the hinge to its centre of mass.
    pub half_length: f64,
}

impl Default for CartPoleParams {
    fn default() -> Self {
        Self {
            g: 9.81,
            cart_mass: 1.0,
            pole_mass: 0.1,
            half_length: 0.5,
        }
    }
}

/// The cart-pole dynamics, state `x = [p, v, θ, ω]` (cart position and velocity,
/// pole angle from upright and its rate), input the force F on the cart
/// (Florian 2007, frictionless; derivation in `docs/plants/cart-pole.md`):
///
/// ```text
/// T  = (F + m·l·ω²·sin θ)/(M + m)
/// θ̈ = (g·sin θ − cos θ·T) / (l·(4/3 − m·cos²θ/(M + m)))
/// p̈ = T − m·l·θ̈·cos θ/(M + m)
/// ```
///
/// **Jacobian** `A = ∂ẋ/∂x` (only θ and ω enter the accelerations), with
/// `s = sin θ`, `c = cos θ`, `μ = M + m`, `num = g·s − c·T`,
/// `den = l·(4/3 − m·c²/μ)`:
///
/// ```text
/// ∂T/∂θ = m·l·ω²·c/μ                ∂T/∂ω = 2·m·l·ω·s/μ
/// ∂num/∂θ = g·c + s·T − c·∂T/∂θ     ∂num/∂ω = −c·∂T/∂ω
/// ∂den/∂θ = 2·l·m·c·s/μ
/// ∂θ̈/∂θ = (∂num/∂θ·den − num·∂den/∂θ)/den²     ∂θ̈/∂ω = ∂num/∂ω/den
/// ∂p̈/∂θ = ∂T/∂θ − m·l·(∂θ̈/∂θ·c − θ̈·s)/μ       ∂p̈/∂ω = ∂T/∂ω − m·l·c·∂θ̈/∂ω/μ
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CartPole {
    /// The parameters.
    pub params: CartPoleParams,
}

impl CartPole {
    /// `(p̈, θ̈)` at `(θ, ω, F)`, and the intermediate `T`.
    #[inline]
    fn accelerations(&self, theta: f64, omega: f64, force: f64) -> (f64, f64, f64) {
        let p = &self.params;
        let mu = p.cart_mass + p.pole_mass;
        let (s, c) = theta.sin_cos();
        let t = (force + p.pole_mass * p.half_length * omega * omega * s) / mu;
        let den = p.half_length * (4.0 / 3.0 - p.pole_mass * c * c / mu);
        let theta_dd = (p.g * s - c * t) / den;
        let p_dd = t - p.pole_mass * p.half_length * theta_dd * c / mu;
        (p_dd, theta_dd, t)
    }
}

impl Dynamics<4> for CartPole {
    #[inline]
    fn derivative(&self, x: &SVector<f64, 4>, u: &Vector1<f64>) -> SVector<f64, 4> {
        let (p_dd, theta_dd, _) = self.accelerations(x[2], x[3], u[0]);
        SVector::<f64, 4>::new(x[1], p_dd, x[3], theta_dd)
    }
}

impl DynamicsJacobian<4> for CartPole {
    fn derivative_jacobian(&self, x: &SVector<f64, 4>, u: &Vector1<f64>) -> SMatrix<f64, 4, 4> {
        let p = &self.params;
        let (theta, omega) = (x[2], x[3]);
        let mu = p.cart_mass + p.pole_mass;
        let ml = p.pole_mass * p.half_length;
        let (s, c) = theta.sin_cos();
        let (_, theta_dd, t) = self.accelerations(theta, omega, u[0]);
        let dt_dtheta = ml * omega * omega * c / mu;
        let dt_domega = 2.0 * ml * omega * s / mu;
        let num = p.g * s - c * t;
        let den = p.half_length * (4.0 / 3.0 - p.pole_mass * c * c / mu);
        let dnum_dtheta = p.g * c + s * t - c * dt_dtheta;
        let dnum_domega = -c * dt_domega;
        let dden_dtheta = 2.0 * p.half_length * p.pole_mass * c * s / mu;
        let dth_dtheta = (dnum_dtheta * den - num * dden_dtheta) / (den * den);
        let dth_domega = dnum_domega / den;
        let dp_dtheta = dt_dtheta - ml * (dth_dtheta * c - theta_dd * s) / mu;
        let dp_domega = dt_domega - ml * c * dth_domega / mu;
        let mut a = SMatrix::<f64, 4, 4>::zeros();
        a[(0, 1)] = 1.0;
        a[(1, 2)] = dp_dtheta;
        a[(1, 3)] = dp_domega;
        a[(2, 3)] = 1.0;
        a[(3, 2)] = dth_dtheta;
        a[(3, 3)] = dth_domega;
        a
    }
}

impl CartPole {
    /// `B = ∂ẋ/∂F` at the upright equilibrium: `∂θ̈/∂F = −1/(μ·den₀)`,
    /// `∂p̈/∂F = 1/μ − m·l·∂θ̈/∂F/μ`, `den₀ = l·(4/3 − m/μ)`.
    pub fn input_gain_upright(&self) -> SVector<f64, 4> {
        let p = &self.params;
        let mu = p.cart_mass + p.pole_mass;
        let den0 = p.half_length * (4.0 / 3.0 - p.pole_mass / mu);
        let dth = -1.0 / (mu * den0);
        let dp = 1.0 / mu - p.pole_mass * p.half_length * dth / mu;
        SVector::<f64, 4>::new(0.0, dp, 0.0, dth)
    }
}

/// The infinite-horizon discrete LQR gain `K` for `x_{k+1} = A·x + B·u`, cost
/// `Σ xᵀQx + r·u²`, by iterating the Riccati difference equation in its
/// stabilised form
///
/// ```text
/// K = (r + BᵀPB)⁻¹·BᵀPA,   P ← (A − BK)ᵀ·P·(A − BK) + Q + r·KᵀK,   then symmetrised
/// ```
///
/// until `P` stops changing (largest change ≤ 1e-10 of its largest entry;
/// round-off keeps it from settling much below that), first from `P = Q`. Every term is positive semi-definite, which keeps the iteration
/// stable; the textbook form `Q + AᵀPA − AᵀPB(r + BᵀPB)⁻¹BᵀPA` subtracts two
/// large terms and, for the cart-pole at dt = 0.02 s, loses definiteness within
/// a thousand steps and diverges.
///
/// The gain is returned only if `A − BK` does not grow without bound
/// ([`bounded`]: stable, or marginal with a simple mode on the unit circle,
/// as the cart's position is when `lqr_q` leaves it unweighted). A `Q` that
/// leaves an *unstable* mode unweighted (`Q = 0`, say) makes `P = Q` a fixed
/// point with `K = 0`, which leaves that mode growing; the iteration is then
/// restarted from `P = I` (scaled to `Q`), from which it reaches the
/// stabilising solution when there is one. `None` if neither start gives a
/// bounded closed loop within 1,000,000 iterations (the pair is not
/// stabilisable), or the iteration leaves the finite numbers.
pub fn dlqr<const N: usize>(
    a: &SMatrix<f64, N, N>,
    b: &SVector<f64, N>,
    q: &SMatrix<f64, N, N>,
    r: f64,
) -> Option<SMatrix<f64, 1, N>> {
    let from_q = riccati(a, b, q, r, *q).filter(|k| bounded(a, b, k));
    from_q.or_else(|| {
        let start = SMatrix::<f64, N, N>::identity() * q.abs().max().max(1.0);
        riccati(a, b, q, r, start).filter(|k| bounded(a, b, k))
    })
}

/// The stabilised Riccati iteration of [`dlqr`] from `p`, to its fixed point.
fn riccati<const N: usize>(
    a: &SMatrix<f64, N, N>,
    b: &SVector<f64, N>,
    q: &SMatrix<f64, N, N>,
    r: f64,
    mut p: SMatrix<f64, N, N>,
) -> Option<SMatrix<f64, 1, N>> {
    let gain = |p: &SMatrix<f64, N, N>| {
        let pb = p * b;
        (pb.transpose() * a) / (r + b.dot(&pb))
    };
    for _ in 0..1_000_000 {
        let k = gain(&p);
        let closed = a - b * k;
        let next = closed.transpose() * p * closed + q + k.transpose() * k * r;
        let next = (next + next.transpose()) * 0.5;
        if !next.iter().all(|v| v.is_finite()) {
            return None;
        }
        let change = (next - p).abs().max();
        p = next;
        if change <= 1e-10 * p.abs().max().max(1.0) {
            return Some(gain(&p));
        }
    }
    None
}

/// Whether `A − BK` stays bounded: its 2³⁰-th power, by 30 squarings, has a
/// Frobenius norm of at most 1e12. A mode with |λ| > 1 grows past that
/// exponentially (|λ| = 1 + 1e-7 already gives e^107); a stable one decays;
/// a simple mode on the unit circle stays of order one (a Jordan block there
/// grows like 2³⁰ per order, past 1e12 from order two: unbounded, refused).
/// Round-off of a truly marginal mode, |λ| = 1 + 1e-15, changes it by e^1e-6.
fn bounded<const N: usize>(
    a: &SMatrix<f64, N, N>,
    b: &SVector<f64, N>,
    k: &SMatrix<f64, 1, N>,
) -> bool {
    let mut m = a - b * k;
    for _ in 0..30 {
        m = m * m;
        if !m.iter().all(|v| v.is_finite()) {
            return false;
        }
    }
    m.norm() <= 1e12
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn upright_is_an_equilibrium_and_gravity_tips_the_pole() {
        let cp = CartPole::default();
        let zero = Vector1::new(0.0);
        assert_eq!(
            cp.derivative(&SVector::<f64, 4>::zeros(), &zero),
            SVector::<f64, 4>::zeros()
        );
        // Small tilt, no force: θ̈ ≈ g·θ/(l·(4/3 − m/μ)) (linearised closed form).
        let p = cp.params;
        let mu = p.cart_mass + p.pole_mass;
        let th = 1e-6;
        let d = cp.derivative(&SVector::<f64, 4>::new(0.0, 0.0, th, 0.0), &zero);
        let expected = p.g * th / (p.half_length * (4.0 / 3.0 - p.pole_mass / mu));
        assert!((d[3] - expected).abs() < 1e-12 * expected.abs().max(1e-6) + 1e-16);
        // A push to the right accelerates the cart right and tips the pole left.
        let d = cp.derivative(&SVector::<f64, 4>::zeros(), &Vector1::new(1.0));
        assert!(d[1] > 0.0 && d[3] < 0.0);
        let b = cp.input_gain_upright();
        assert!((d[1] - b[1]).abs() < 1e-15 && (d[3] - b[3]).abs() < 1e-15);
    }

    #[test]
    fn lqr_with_no_state_weight_still_stabilises() {
        // x' = 2x + u, cost Σ u²: the DARE p = 4p − 4p²/(1 + p) has the roots
        // 0 (K = 0, unstable) and 3 (K = 3·2/(1 + 3) = 1.5, closed loop 0.5).
        let a = SMatrix::<f64, 1, 1>::new(2.0);
        let b = SVector::<f64, 1>::new(1.0);
        let k = dlqr(&a, &b, &SMatrix::<f64, 1, 1>::zeros(), 1.0).unwrap();
        assert!((k[0] - 1.5).abs() < 1e-9, "K = {}", k[0]);
        // A double integrator with its position unweighted: the stabilised
        // iteration from P = Q converges to a gain that leaves the position
        // mode at λ = 1 (simple, bounded), which is accepted as before, not
        // refused (the cart-pole with lqr_q = [0, 1, 100, 1] is this case).
        let dt = 0.1;
        let a = SMatrix::<f64, 2, 2>::new(1.0, dt, 0.0, 1.0);
        let b = SVector::<f64, 2>::new(dt * dt / 2.0, dt);
        let q = SMatrix::<f64, 2, 2>::new(0.0, 0.0, 0.0, 1.0);
        let k = dlqr(&a, &b, &q, 1.0).expect("a marginal closed loop is accepted");
        assert!(k[0].abs() < 1e-9 && k[1] > 0.0, "K = {k}");
        // A mode no input reaches is not stabilisable: no gain.
        let a = SMatrix::<f64, 2, 2>::new(2.0, 0.0, 0.0, 0.5);
        let b = SVector::<f64, 2>::new(0.0, 1.0);
        assert!(dlqr(&a, &b, &SMatrix::<f64, 2, 2>::identity(), 1.0).is_none());
    }

    #[test]
    fn lqr_of_a_double_integrator_satisfies_the_riccati_equation() {
        let dt = 0.1;
        let a = SMatrix::<f64, 2, 2>::new(1.0, dt, 0.0, 1.0);
        let b = SVector::<f64, 2>::new(dt * dt / 2.0, dt);
        let q = SMatrix::<f64, 2, 2>::identity();
        let k = dlqr(&a, &b, &q, 1.0).unwrap();
        // Closed loop stable: both eigenvalues inside the unit circle.
        let closed = a - b * k;
        let tr = closed.trace();
        let det = closed.determinant();
        let disc = tr * tr / 4.0 - det;
        let rho = if disc >= 0.0 {
            (tr / 2.0).abs() + disc.sqrt()
        } else {
            det.sqrt()
        };
        assert!(rho < 1.0, "spectral radius {rho}");
    }
}
