//! The DFKI torque-limited simple pendulum's identified model
//! (`docs/plants/dfki-pendulum.md`): real hardware whose logs estlab replays.

use crate::{Dynamics, DynamicsJacobian};
use nalgebra::{Matrix2, Vector1, Vector2};

/// `J·θ̈ = τ − m·c_x·g·sin θ − F_v·θ̇ − F_c·atan(s·θ̇) − offset`, θ = 0 hanging
/// down (the identification's `τ = J·θ̈ + m·c_x·g·sin θ + F_v·θ̇ + F_c·atan(100·θ̇)
/// + offset`, solved for θ̈). State `[θ, ω]`, input the motor torque τ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DfkiParams {
    /// Inertia J (kg·m²).
    pub inertia: f64,
    /// m·c_x (kg·m).
    pub mass_offset: f64,
    /// Viscous friction F_v (N·m·s).
    pub viscous: f64,
    /// Coulomb friction F_c (N·m).
    pub coulomb: f64,
    /// The slope s of the smoothed sign, `atan(s·θ̇)` (1/(rad/s)); 100 identified.
    pub coulomb_slope: f64,
    /// Torque offset (N·m).
    pub offset: f64,
    /// g (m/s²).
    pub g: f64,
}

impl Default for DfkiParams {
    /// The identified values (`system_identification.txt` of the DFKI logs).
    fn default() -> Self {
        Self {
            inertia: 6.259e-2,
            mass_offset: 1.022e-1,
            viscous: 4.707e-2,
            coulomb: 1.839e-1,
            coulomb_slope: 100.0,
            offset: -7.586e-2,
            g: 9.81,
        }
    }
}

impl DfkiParams {
    /// θ̈ at `(θ, ω)` under torque `tau`.
    #[inline]
    pub fn angular_acceleration(&self, theta: f64, omega: f64, tau: f64) -> f64 {
        (tau - self.mass_offset * self.g * theta.sin()
            - self.viscous * omega
            - self.coulomb * (self.coulomb_slope * omega).atan()
            - self.offset)
            / self.inertia
    }
}

impl Dynamics<2> for DfkiParams {
    #[inline]
    fn derivative(&self, x: &Vector2<f64>, u: &Vector1<f64>) -> Vector2<f64> {
        Vector2::new(x[1], self.angular_acceleration(x[0], x[1], u[0]))
    }
}

impl DynamicsJacobian<2> for DfkiParams {
    /// `A = [[0, 1], [−m·c_x·g·cos θ/J, −(F_v + F_c·s/(1 + (s·ω)²))/J]]`.
    #[inline]
    fn derivative_jacobian(&self, x: &Vector2<f64>, _u: &Vector1<f64>) -> Matrix2<f64> {
        let s = self.coulomb_slope;
        let so = s * x[1];
        Matrix2::new(
            0.0,
            1.0,
            -self.mass_offset * self.g * x[0].cos() / self.inertia,
            -(self.viscous + self.coulomb * s / (1.0 + so * so)) / self.inertia,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Discretisation, Discretised, Model};

    #[test]
    fn jacobians_equal_central_differences() {
        let p = DfkiParams::default();
        let rk4 = Discretised::new(p, 0.02, Discretisation::Rk4 { substeps: 4 }, [0]);
        let mut worst = (0.0_f64, 0.0_f64);
        for i in 0..500 {
            let t = f64::from(i);
            let x = Vector2::new((t * 0.37).sin() * 3.0, (t * 0.11).cos() * 8.0);
            let u = Vector1::new((t * 0.7).sin() * 1.5);
            let a = p.derivative_jacobian(&x, &u);
            let f = rk4.transition_jacobian(&x, &u);
            for c in 0..2 {
                let h = 1e-6 * x[c].abs().max(1.0);
                let (mut xp, mut xm) = (x, x);
                xp[c] += h;
                xm[c] -= h;
                let da = (p.derivative(&xp, &u) - p.derivative(&xm, &u)) / (2.0 * h);
                let df = (rk4.transition(&xp, &u) - rk4.transition(&xm, &u)) / (2.0 * h);
                for r in 0..2 {
                    worst.0 = worst.0.max((da[r] - a[(r, c)]).abs() / a.abs().max());
                    worst.1 = worst.1.max((df[r] - f[(r, c)]).abs() / f.abs().max());
                }
            }
        }
        assert!(worst.0 < 1e-6 && worst.1 < 1e-6, "{worst:?}");
    }

    #[test]
    fn at_rest_hanging_down_only_the_offset_and_the_torque_act() {
        let p = DfkiParams::default();
        let d = p.derivative(&Vector2::zeros(), &Vector1::new(0.5));
        assert!((d[1] - (0.5 + 7.586e-2) / 6.259e-2).abs() < 1e-12);
    }
}
