//! A linear time-invariant model, the test bed where the Kalman filter is exact.

use crate::{Dynamics, Model};
use nalgebra::{SMatrix, SVector};

/// `x_{k+1} = A·x_k + B·u_k`, `z_k = C·x_k`.
///
/// Every estimator must reduce to the plain Kalman filter on it, which is how
/// estlab's tests check them. [`LinearModel::small_angle_pendulum`] is the
/// pendulum's filter model with `sin θ ≈ θ`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinearModel<const N: usize, const M: usize> {
    /// State transition matrix `A`.
    pub a: SMatrix<f64, N, N>,
    /// Input vector `B`.
    pub b: SVector<f64, N>,
    /// Measurement matrix `C`.
    pub c: SMatrix<f64, M, N>,
    /// Step (s).
    pub dt: f64,
}

impl LinearModel<2, 1> {
    /// Explicit Euler of the pendulum with `sin θ` replaced by `θ`:
    /// `A = [[1, dt], [(g/L)·dt, 1 − b·dt]]`, `B = [0, dt/(m·L²)]`, `C = [1, 0]`.
    pub fn small_angle_pendulum(p: &crate::PendulumParams, dt: f64) -> Self {
        Self {
            a: SMatrix::<f64, 2, 2>::new(1.0, dt, p.g / p.length * dt, 1.0 - p.damping * dt),
            b: SVector::<f64, 2>::new(0.0, dt / (p.mass * p.length * p.length)),
            c: SMatrix::<f64, 1, 2>::new(1.0, 0.0),
            dt,
        }
    }
}

impl<const N: usize, const M: usize> Model<N, M> for LinearModel<N, M> {
    fn dt(&self) -> f64 {
        self.dt
    }
    fn transition(&self, x: &SVector<f64, N>, u: &SVector<f64, 1>) -> SVector<f64, N> {
        self.a * x + self.b * u[0]
    }
    fn transition_jacobian(
        &self,
        _x: &SVector<f64, N>,
        _u: &SVector<f64, 1>,
    ) -> SMatrix<f64, N, N> {
        self.a
    }
    fn measure(&self, x: &SVector<f64, N>) -> SVector<f64, M> {
        self.c * x
    }
    fn measurement_jacobian(&self, _x: &SVector<f64, N>) -> SMatrix<f64, M, N> {
        self.c
    }
}

/// As continuous dynamics, the linear model is read as `ẋ = (A − I)/dt·x + B/dt·u`,
/// whose Euler step is exactly the discrete model; handy for driving a truth.
impl<const N: usize, const M: usize> Dynamics<N> for LinearModel<N, M> {
    fn derivative(&self, x: &SVector<f64, N>, u: &SVector<f64, 1>) -> SVector<f64, N> {
        ((self.a - SMatrix::<f64, N, N>::identity()) * x + self.b * u[0]) / self.dt
    }
}
