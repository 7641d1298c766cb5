//! Discretisations of continuous dynamics for the filters, each with the exact
//! Jacobian of the discrete map it produces (`docs/discretisation.md`).

use crate::{DynamicsJacobian, Model};
use nalgebra::{SMatrix, SVector};

/// How the filters turn `ẋ = g(x, u)` into `x_{k+1} = f(x_k, u_k)` over one step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Discretisation {
    /// `f(x, u) = x + dt·g(x, u)`; `F = I + dt·A(x, u)`, `A = ∂g/∂x`.
    Euler,
    /// Classic RK4 over `substeps` equal substeps (input held); `F` is the product
    /// over the substeps of `I + h/6·(J₁ + 2J₂ + 2J₃ + J₄)`, with the stage
    /// Jacobians `J₁ = A(x)`, `J₂ = A(x₂)(I + h/2·J₁)`, `J₃ = A(x₃)(I + h/2·J₂)`,
    /// `J₄ = A(x₄)(I + h·J₃)`: the exact derivative of the map computed.
    Rk4 {
        /// Substeps per filter step (≥ 1).
        substeps: u32,
    },
}

impl std::fmt::Display for Discretisation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Discretisation::Euler => f.write_str("explicit Euler"),
            Discretisation::Rk4 { substeps } => write!(f, "RK4, {substeps} substep(s)"),
        }
    }
}

/// The stage Jacobians of one RK4 substep, for tests and the docs.
#[derive(Debug, Clone, Copy)]
pub struct StageJacobian<const N: usize> {
    /// `J₁ … J₄`.
    pub stages: [SMatrix<f64, N, N>; 4],
}

/// Continuous dynamics `D` discretised over `dt` for the filters, with an
/// `M`-component measurement that picks states (`h(x) = x[sensors]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Discretised<D, const M: usize> {
    /// The continuous dynamics the filters believe.
    pub dynamics: D,
    /// Filter step (s).
    pub dt: f64,
    /// The scheme.
    pub scheme: Discretisation,
    /// `sensors[j]`: the state measured by component `j`.
    pub sensors: [usize; M],
}

impl<D, const M: usize> Discretised<D, M> {
    /// A discretisation of `dynamics` over `dt`.
    pub fn new(dynamics: D, dt: f64, scheme: Discretisation, sensors: [usize; M]) -> Self {
        Self {
            dynamics,
            dt,
            scheme,
            sensors,
        }
    }
}

impl<D, const N: usize, const M: usize, const U: usize> Model<N, M, U> for Discretised<D, M>
where
    D: DynamicsJacobian<N, U> + Send + Sync,
{
    #[inline]
    fn dt(&self) -> f64 {
        self.dt
    }

    #[inline]
    fn transition(&self, x: &SVector<f64, N>, u: &SVector<f64, U>) -> SVector<f64, N> {
        match self.scheme {
            Discretisation::Euler => x + self.dynamics.derivative(x, u) * self.dt,
            Discretisation::Rk4 { substeps } => crate::rk4(&self.dynamics, x, u, self.dt, substeps),
        }
    }

    #[inline]
    fn transition_jacobian(&self, x: &SVector<f64, N>, u: &SVector<f64, U>) -> SMatrix<f64, N, N> {
        let id = SMatrix::<f64, N, N>::identity();
        match self.scheme {
            Discretisation::Euler => id + self.dynamics.derivative_jacobian(x, u) * self.dt,
            Discretisation::Rk4 { .. } => self.transition_with_jacobian(x, u).1,
        }
    }

    /// `g` and `A` evaluated together at each point
    /// ([`DynamicsJacobian::derivative_with_jacobian`]), and RK4's state from
    /// the pass that differentiates it: the operations of
    /// [`transition`](Model::transition) and [`crate::rk4`], so both results
    /// are theirs to the bit (tested).
    #[inline]
    fn transition_with_jacobian(
        &self,
        x: &SVector<f64, N>,
        u: &SVector<f64, U>,
    ) -> (SVector<f64, N>, SMatrix<f64, N, N>) {
        let id = SMatrix::<f64, N, N>::identity();
        match self.scheme {
            Discretisation::Euler => {
                let (g, a) = self.dynamics.derivative_with_jacobian(x, u);
                (x + g * self.dt, id + a * self.dt)
            }
            Discretisation::Rk4 { substeps } => {
                let substeps = substeps.max(1);
                let h = self.dt / f64::from(substeps);
                let g = &self.dynamics;
                let mut x = *x;
                let mut phi = id;
                for step in 0..substeps {
                    let (k1, j1) = g.derivative_with_jacobian(&x, u);
                    let x2 = x + k1 * (h / 2.0);
                    let k2 = g.derivative(&x2, u);
                    let j2 = g.derivative_jacobian_times(&x2, u, &(id + j1 * (h / 2.0)));
                    let x3 = x + k2 * (h / 2.0);
                    let k3 = g.derivative(&x3, u);
                    let j3 = g.derivative_jacobian_times(&x3, u, &(id + j2 * (h / 2.0)));
                    let x4 = x + k3 * h;
                    let k4 = g.derivative(&x4, u);
                    let j4 = g.derivative_jacobian_times(&x4, u, &(id + j3 * h));
                    x += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
                    let this = id + (j1 + j2 * 2.0 + j3 * 2.0 + j4) * (h / 6.0);
                    // The first substep's product with `I` is itself.
                    phi = if step == 0 { this } else { this * phi };
                }
                (x, phi)
            }
        }
    }

    #[inline]
    fn measure(&self, x: &SVector<f64, N>) -> SVector<f64, M> {
        SVector::<f64, M>::from_fn(|j, _| x[self.sensors[j]])
    }

    #[inline]
    fn measurement_jacobian(&self, _x: &SVector<f64, N>) -> SMatrix<f64, M, N> {
        SMatrix::<f64, M, N>::from_fn(|j, i| if self.sensors[j] == i { 1.0 } else { 0.0 })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Pendulum, PendulumParams};
    use nalgebra::{Vector1, Vector2};

    fn pendulum(scheme: Discretisation) -> Discretised<PendulumParams, 1> {
        Discretised::new(PendulumParams::default(), 0.02, scheme, [0])
    }

    #[test]
    fn euler_is_the_pendulum_model_bit_for_bit() {
        // The generic Euler discretisation is what the kick experiment's filters
        // use; it must compute exactly what the hand-written `Pendulum` computes.
        let hand = Pendulum::new(PendulumParams::default(), 0.02);
        let generic = pendulum(Discretisation::Euler);
        for i in 0..1000 {
            let t = f64::from(i);
            let x = Vector2::new((t * 0.37).sin() * 1.5, (t * 0.11).cos() * 4.0);
            let u = Vector1::new((t * 0.7).sin() * 15.0);
            assert_eq!(generic.transition(&x, &u), hand.transition(&x, &u));
            assert_eq!(
                generic.transition_jacobian(&x, &u),
                hand.transition_jacobian(&x, &u)
            );
            assert_eq!(generic.measure(&x), hand.measure(&x));
        }
    }

    #[test]
    fn transition_with_jacobian_is_the_two_calls_bit_for_bit() {
        // The EKFs take `f` and `F` from one call; it must give what the two
        // separate calls give, to the bit, in every scheme (Euler's shared
        // `sincos`, RK4's state from the pass that differentiates it), also
        // away from the default parameters and at large angles and rates.
        let params = PendulumParams {
            g: 9.79,
            length: 0.7,
            mass: 1.3,
            damping: 0.37,
        };
        for scheme in [
            Discretisation::Euler,
            Discretisation::Rk4 { substeps: 1 },
            Discretisation::Rk4 { substeps: 3 },
        ] {
            for p in [PendulumParams::default(), params] {
                let m = Discretised::new(p, 0.02, scheme, [0]);
                for i in 0..2000 {
                    let t = f64::from(i);
                    let x = Vector2::new((t * 0.37).sin() * 1.5 * t, (t * 0.11).cos() * 40.0);
                    let u = Vector1::new((t * 0.7).sin() * 15.0);
                    let (f, jac) = m.transition_with_jacobian(&x, &u);
                    assert_eq!(f, m.transition(&x, &u), "{scheme} at {x}");
                    assert_eq!(jac, m.transition_jacobian(&x, &u), "{scheme} at {x}");
                    let (g, a) = p.derivative_with_jacobian(&x, &u);
                    assert_eq!(g, crate::Dynamics::derivative(&p, &x, &u));
                    assert_eq!(a, p.derivative_jacobian(&x, &u));
                }
            }
        }
    }

    #[test]
    fn rk4_jacobian_equals_central_differences() {
        for substeps in [1, 4] {
            let m = pendulum(Discretisation::Rk4 { substeps });
            for i in 0..200 {
                let t = f64::from(i);
                let x = Vector2::new((t * 0.37).sin() * 1.5, (t * 0.11).cos() * 4.0);
                let u = Vector1::new((t * 0.7).sin() * 15.0);
                let f = m.transition_jacobian(&x, &u);
                for c in 0..2 {
                    let h = 1e-5;
                    let (mut xp, mut xm) = (x, x);
                    xp[c] += h;
                    xm[c] -= h;
                    let col = (m.transition(&xp, &u) - m.transition(&xm, &u)) / (2.0 * h);
                    for r in 0..2 {
                        let scale = f[(r, c)].abs().max(1.0);
                        assert!(
                            (col[r] - f[(r, c)]).abs() / scale < 1e-8,
                            "substeps {substeps} F[{r},{c}] {} vs {}",
                            f[(r, c)],
                            col[r]
                        );
                    }
                }
            }
        }
    }
}
