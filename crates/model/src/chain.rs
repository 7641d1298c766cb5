//! A chain of coupled inverted pendulums: the `N`-state plant for scaling studies.

use crate::{Dynamics, DynamicsJacobian, Model, PendulumParams};
use nalgebra::{SMatrix, SVector};

/// The spring torque per unit inertia on pendulum `i` of `pendulums`:
/// `k·Σ_{j neighbour of i} (θ_j − θ_i)`, with `x = [θ₀, ω₀, θ₁, ω₁, …]`.
#[inline]
fn spring(coupling: f64, x: &[f64], i: usize, pendulums: usize) -> f64 {
    let theta = x[2 * i];
    let left = if i > 0 { x[2 * (i - 1)] - theta } else { 0.0 };
    let right = if i + 1 < pendulums {
        x[2 * (i + 1)] - theta
    } else {
        0.0
    };
    coupling * (left + right)
}

/// The chain's continuous dynamics (`docs/plants/chain.md`), for the truth's RK4
/// and the filters' discretisations ([`crate::Discretised`]), with `U` motors:
/// motor `i` drives pendulum `i` (`U = 1`: the first one only, as in
/// [`ChainDynamics`]; `U = N/2`: every pendulum).
///
/// ```text
/// θ̇_i = ω_i
/// ω̇_i = (g/L)·sin θ_i − b·ω_i + k·Σ_{j neighbour of i} (θ_j − θ_i) + [i < U]·u_i/(m·L²)
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChainOde {
    /// Parameters of every pendulum.
    pub params: PendulumParams,
    /// Coupling stiffness k (1/s²).
    pub coupling: f64,
}

impl<const N: usize, const U: usize> Dynamics<N, U> for ChainOde {
    #[inline]
    fn derivative(&self, x: &SVector<f64, N>, u: &SVector<f64, U>) -> SVector<f64, N> {
        let pendulums = N / 2;
        let xs = x.as_slice();
        let mut d = SVector::<f64, N>::zeros();
        for i in 0..pendulums {
            let torque = if i < U { u[i] } else { 0.0 };
            d[2 * i] = x[2 * i + 1];
            d[2 * i + 1] = self
                .params
                .angular_acceleration(x[2 * i], x[2 * i + 1], torque)
                + spring(self.coupling, xs, i, pendulums);
        }
        d
    }
}

impl<const N: usize, const U: usize> DynamicsJacobian<N, U> for ChainOde {
    /// `A = ∂ẋ/∂x`: per pendulum `[[0, 1], [(g/L)·cos θ_i − k·c_i, −b]]` on the
    /// diagonal (`c_i` its number of neighbours) and `k` in the `(ω_i, θ_j)`
    /// entries of the neighbours.
    #[inline]
    fn derivative_jacobian(&self, x: &SVector<f64, N>, _u: &SVector<f64, U>) -> SMatrix<f64, N, N> {
        let p = &self.params;
        let pendulums = N / 2;
        let mut a = SMatrix::<f64, N, N>::zeros();
        for i in 0..pendulums {
            let (t, o) = (2 * i, 2 * i + 1);
            let neighbours = usize::from(i > 0) + usize::from(i + 1 < pendulums);
            a[(t, o)] = 1.0;
            a[(o, o)] = -p.damping;
            a[(o, t)] = (p.g / p.length) * x[t].cos() - self.coupling * neighbours as f64;
            if i > 0 {
                a[(o, 2 * (i - 1))] = self.coupling;
            }
            if i + 1 < pendulums {
                a[(o, 2 * (i + 1))] = self.coupling;
            }
        }
        a
    }
}

/// `P` inverted pendulums in a row, neighbours coupled by torsional springs of
/// stiffness `k` (1/s²), the torque applied to the first one, every angle measured.
///
/// State `x = [θ₀, ω₀, θ₁, ω₁, …]` (`N = 2P`), measurements `z_i = θ_i`.
///
/// ```text
/// θ̇_i = ω_i
/// ω̇_i = (g/L)·sin θ_i − b·ω_i + k·Σ_{j neighbour of i} (θ_j − θ_i) + [i = 0]·u/(m·L²)
/// ```
///
/// Filter model: explicit Euler over `dt`. Its Jacobian has the pendulum's 2×2
/// blocks on the diagonal with `(g/L)·cos θ_i·dt − k·c_i·dt` in the `(ω_i, θ_i)`
/// entry (`c_i` the number of neighbours) and `k·dt` in the `(ω_i, θ_j)` entries
/// of the neighbours.
///
/// This type works on slices of any even length, for dynamic-size backends;
/// [`PendulumChain`] is the same model with compile-time sizes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChainDynamics {
    /// Parameters of every pendulum.
    pub params: PendulumParams,
    /// Coupling stiffness k (1/s²).
    pub coupling: f64,
    /// Step (s).
    pub dt: f64,
}

impl ChainDynamics {
    /// `out = f(x, u)`; `x.len()` and `out.len()` must be equal and even.
    pub fn transition(&self, x: &[f64], u: f64, out: &mut [f64]) {
        let pendulums = x.len() / 2;
        for i in 0..pendulums {
            let (theta, omega) = (x[2 * i], x[2 * i + 1]);
            let torque = if i == 0 { u } else { 0.0 };
            let accel = self.params.angular_acceleration(theta, omega, torque)
                + spring(self.coupling, x, i, pendulums);
            out[2 * i] = theta + omega * self.dt;
            out[2 * i + 1] = omega + accel * self.dt;
        }
    }

    /// Writes `F = ∂f/∂x` at `x` through `set(row, col, value)` for every entry
    /// that is not zero (the caller starts from a zero matrix).
    pub fn jacobian(&self, x: &[f64], mut set: impl FnMut(usize, usize, f64)) {
        let p = &self.params;
        let pendulums = x.len() / 2;
        for i in 0..pendulums {
            let (t, o) = (2 * i, 2 * i + 1);
            let neighbours = usize::from(i > 0) + usize::from(i + 1 < pendulums);
            set(t, t, 1.0);
            set(t, o, self.dt);
            set(o, o, 1.0 - p.damping * self.dt);
            set(
                o,
                t,
                ((p.g / p.length) * x[t].cos() - self.coupling * neighbours as f64) * self.dt,
            );
            if i > 0 {
                set(o, 2 * (i - 1), self.coupling * self.dt);
            }
            if i + 1 < pendulums {
                set(o, 2 * (i + 1), self.coupling * self.dt);
            }
        }
    }
}

/// [`ChainDynamics`] with `N` states and `M = N/2` measurements known at compile
/// time, behind [`Model`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PendulumChain<const N: usize, const M: usize> {
    /// The dynamics.
    pub dynamics: ChainDynamics,
}

impl<const N: usize, const M: usize> PendulumChain<N, M> {
    /// A chain; `None` unless `N == 2·M` and `M ≥ 1`.
    pub fn new(params: PendulumParams, coupling: f64, dt: f64) -> Option<Self> {
        (M >= 1 && N == 2 * M).then_some(Self {
            dynamics: ChainDynamics {
                params,
                coupling,
                dt,
            },
        })
    }
}

impl<const N: usize, const M: usize> Model<N, M> for PendulumChain<N, M> {
    fn dt(&self) -> f64 {
        self.dynamics.dt
    }

    fn transition(&self, x: &SVector<f64, N>, u: &SVector<f64, 1>) -> SVector<f64, N> {
        let mut next = SVector::<f64, N>::zeros();
        self.dynamics
            .transition(x.as_slice(), u[0], next.as_mut_slice());
        next
    }

    fn transition_jacobian(&self, x: &SVector<f64, N>, _u: &SVector<f64, 1>) -> SMatrix<f64, N, N> {
        let mut f = SMatrix::<f64, N, N>::zeros();
        self.dynamics
            .jacobian(x.as_slice(), |r, c, v| f[(r, c)] = v);
        f
    }

    fn measure(&self, x: &SVector<f64, N>) -> SVector<f64, M> {
        SVector::<f64, M>::from_fn(|i, _| x[2 * i])
    }

    fn measurement_jacobian(&self, _x: &SVector<f64, N>) -> SMatrix<f64, M, N> {
        SMatrix::<f64, M, N>::from_fn(|i, j| if j == 2 * i { 1.0 } else { 0.0 })
    }
}
