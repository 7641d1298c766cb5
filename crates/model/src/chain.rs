//! A chain of coupled inverted pendulums: the `N`-state plant for scaling studies.

use crate::{Model, PendulumParams};
use nalgebra::{SMatrix, SVector};

/// `P = N/2` inverted pendulums in a row, neighbours coupled by torsional springs of
/// stiffness `k` (1/s²), the torque applied to the first one, every angle measured.
///
/// State `x = [θ₀, ω₀, θ₁, ω₁, …]`, `M = N/2` measurements `z_i = θ_i`.
///
/// ```text
/// θ̇_i = ω_i
/// ω̇_i = (g/L)·sin θ_i − b·ω_i + k·(θ_{i−1} − 2θ_i + θ_{i+1}) + [i = 0]·u/(m·L²)
/// ```
///
/// (free ends: a missing neighbour contributes nothing, i.e. `θ_{−1} = θ₀` and
/// `θ_P = θ_{P−1}`). Filter model: explicit Euler over `dt`; its Jacobian has the
/// pendulum's 2×2 blocks on the diagonal, `(g/L)·cos θ_i·dt − k·c_i·dt` in the
/// `(ω_i, θ_i)` entry (`c_i` the number of neighbours) and `k·dt` in the
/// `(ω_i, θ_j)` entries of neighbours.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PendulumChain<const N: usize, const M: usize> {
    /// Parameters of every pendulum.
    pub params: PendulumParams,
    /// Coupling stiffness k (1/s²).
    pub coupling: f64,
    /// Step (s).
    pub dt: f64,
}

impl<const N: usize, const M: usize> PendulumChain<N, M> {
    /// A chain; `None` unless `N == 2·M` and `M ≥ 1`.
    pub fn new(params: PendulumParams, coupling: f64, dt: f64) -> Option<Self> {
        (M >= 1 && N == 2 * M).then_some(Self { params, coupling, dt })
    }

    fn spring(&self, x: &SVector<f64, N>, i: usize) -> f64 {
        let theta = x[2 * i];
        let left = if i > 0 { x[2 * (i - 1)] - theta } else { 0.0 };
        let right = if i + 1 < M { x[2 * (i + 1)] - theta } else { 0.0 };
        self.coupling * (left + right)
    }
}

impl<const N: usize, const M: usize> Model<N, M> for PendulumChain<N, M> {
    fn dt(&self) -> f64 {
        self.dt
    }

    fn transition(&self, x: &SVector<f64, N>, u: f64) -> SVector<f64, N> {
        let mut next = *x;
        for i in 0..M {
            let (theta, omega) = (x[2 * i], x[2 * i + 1]);
            let torque = if i == 0 { u } else { 0.0 };
            let accel = self.params.angular_acceleration(theta, omega, torque) + self.spring(x, i);
            next[2 * i] = theta + omega * self.dt;
            next[2 * i + 1] = omega + accel * self.dt;
        }
        next
    }

    fn transition_jacobian(&self, x: &SVector<f64, N>, _u: f64) -> SMatrix<f64, N, N> {
        let p = &self.params;
        let mut f = SMatrix::<f64, N, N>::identity();
        for i in 0..M {
            let (t, o) = (2 * i, 2 * i + 1);
            let neighbours = usize::from(i > 0) + usize::from(i + 1 < M);
            f[(t, o)] = self.dt;
            f[(o, o)] = 1.0 - p.damping * self.dt;
            f[(o, t)] = ((p.g / p.length) * x[t].cos() - self.coupling * neighbours as f64) * self.dt;
            if i > 0 {
                f[(o, 2 * (i - 1))] = self.coupling * self.dt;
            }
            if i + 1 < M {
                f[(o, 2 * (i + 1))] = self.coupling * self.dt;
            }
        }
        f
    }

    fn measure(&self, x: &SVector<f64, N>) -> SVector<f64, M> {
        SVector::<f64, M>::from_fn(|i, _| x[2 * i])
    }

    fn measurement_jacobian(&self, _x: &SVector<f64, N>) -> SMatrix<f64, M, N> {
        SMatrix::<f64, M, N>::from_fn(|i, j| if j == 2 * i { 1.0 } else { 0.0 })
    }
}
