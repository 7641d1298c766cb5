//! # estlab-model — the plants estlab simulates and the models its filters use
//!
//! This crate holds the *physics* and nothing else: no noise generation, no
//! filtering, no I/O. It is what an estimator is written against.
//!
//! * [`Model`] — the discrete-time model a filter uses: transition `f(x, u)`, its
//!   Jacobian `F = ∂f/∂x`, measurement `h(x)` and `H = ∂h/∂x`. Estimators are
//!   generic over it, so a new plant (a cart-pole, a chain of pendulums) needs no
//!   change to any estimator.
//! * [`Dynamics`] — continuous-time dynamics `ẋ = g(x, u)`, integrated by [`rk4`]
//!   to produce the truth.
//! * [`Pendulum`] — the inverted pendulum ([docs/plants/pendulum.md]);
//!   [`CartPole`] — the cart-pole ([docs/plants/cart-pole.md]); [`LinearModel`] —
//!   a linear-Gaussian test model; [`PendulumChain`] — `N/2` coupled pendulums,
//!   the scaling benchmark's `N`-state plant.
//! * [`Discretisation`] — explicit Euler or RK4 with substeps, each with the
//!   Jacobian of the map actually used ([docs/discretisation.md]).
//! * [`layout`] — what a plant's states, sensors and inputs are called, so that
//!   tables and recordings can name them without knowing the plant.
//! * [`white_accel_q`] — the exact discretisation of white angular-acceleration
//!   noise.
//!
//! Not here: the noise draws (`estlab-sim`), the filters (`estlab-estimators`).
//!
//! Inputs are vectors of `U` entries: one torque or force (`U = 1`) for the
//! pendulum, the cart-pole and the rig; one motor per pendulum for the chain
//! (`U = 10` or `32`), or its first pendulum's only (`U = 1`).
//!
//! [docs/plants/pendulum.md]: ../../../docs/plants/pendulum.md
//! [docs/plants/cart-pole.md]: ../../../docs/plants/cart-pole.md
//! [docs/discretisation.md]: ../../../docs/discretisation.md

use nalgebra::{Matrix2, SMatrix, SVector, Vector1, Vector2};

mod cart_pole;
mod chain;
pub mod compiled;
mod dfki;
mod discretise;
pub mod expr;
pub mod layout;
mod linear;
pub use cart_pole::{CartPole, CartPoleParams, dlqr};
pub use chain::{ChainDynamics, ChainOde, PendulumChain};
pub use dfki::DfkiParams;
pub use discretise::{Discretisation, Discretised, StageJacobian};
pub use layout::Layout;
pub use linear::LinearModel;

/// A discrete-time state-space model as a filter sees it.
///
/// `N` is the state dimension, `M` the measurement dimension.
///
/// ```text
/// x_{k+1} = f(x_k, u_k)          F = ∂f/∂x  (N × N)
/// z_k     = h(x_k)               H = ∂h/∂x  (M × N)
/// ```
pub trait Model<const N: usize, const M: usize, const U: usize = 1>: Send + Sync {
    /// The filter step `dt` in seconds.
    fn dt(&self) -> f64;
    /// Transition `f(x, u)` over one filter step.
    fn transition(&self, x: &SVector<f64, N>, u: &SVector<f64, U>) -> SVector<f64, N>;
    /// [`transition`](Self::transition) of every member of an ensemble, in
    /// place, all with the same `u`: bit for bit what it gives member by
    /// member, which is what the default does. A model whose cost per call
    /// is mostly dispatch (a model file's interpreter, [`compiled`]) runs
    /// the members side by side instead.
    fn transition_all(&self, xs: &mut [SVector<f64, N>], u: &SVector<f64, U>) {
        for x in xs {
            *x = self.transition(x, u);
        }
    }
    /// Analytical Jacobian `F = ∂f/∂x` evaluated at `(x, u)`.
    fn transition_jacobian(&self, x: &SVector<f64, N>, u: &SVector<f64, U>) -> SMatrix<f64, N, N>;
    /// `(f(x, u), F(x, u))` in one call, bit for bit what
    /// [`transition`](Self::transition) and
    /// [`transition_jacobian`](Self::transition_jacobian) return, which is what
    /// the default does. A model whose two share work overrides it: the
    /// discretisations ([`Discretised`]) evaluate `g` and `A` at the same
    /// points once (one `sincos` for the pendulum, one RK4 pass).
    #[inline]
    fn transition_with_jacobian(
        &self,
        x: &SVector<f64, N>,
        u: &SVector<f64, U>,
    ) -> (SVector<f64, N>, SMatrix<f64, N, N>) {
        (self.transition(x, u), self.transition_jacobian(x, u))
    }
    /// Measurement `h(x)`.
    fn measure(&self, x: &SVector<f64, N>) -> SVector<f64, M>;
    /// Measurement Jacobian `H = ∂h/∂x` evaluated at `x`.
    fn measurement_jacobian(&self, x: &SVector<f64, N>) -> SMatrix<f64, M, N>;
}

/// Continuous-time dynamics `ẋ = g(x, u)`, the input to [`rk4`].
pub trait Dynamics<const N: usize, const U: usize = 1> {
    /// The state derivative at `(x, u)`.
    fn derivative(&self, x: &SVector<f64, N>, u: &SVector<f64, U>) -> SVector<f64, N>;
}

/// Continuous-time dynamics with their Jacobian `A = ∂g/∂x`, which the
/// discretisations need for the Jacobian of the map they produce.
pub trait DynamicsJacobian<const N: usize, const U: usize = 1>: Dynamics<N, U> {
    /// `A = ∂g/∂x` at `(x, u)`.
    fn derivative_jacobian(&self, x: &SVector<f64, N>, u: &SVector<f64, U>) -> SMatrix<f64, N, N>;
    /// `(g(x, u), A(x, u))` in one call, bit for bit what
    /// [`Dynamics::derivative`] and [`derivative_jacobian`](Self::derivative_jacobian)
    /// return (the default calls both); dynamics whose two share work (a
    /// `sin` and a `cos` of one angle) override it.
    #[inline]
    fn derivative_with_jacobian(
        &self,
        x: &SVector<f64, N>,
        u: &SVector<f64, U>,
    ) -> (SVector<f64, N>, SMatrix<f64, N, N>) {
        (self.derivative(x, u), self.derivative_jacobian(x, u))
    }
    /// `A(x, u)·B`, the product RK4's chain rule takes at each stage
    /// ([`Discretisation::Rk4`]). The default multiplies the dense `A`; dynamics
    /// whose `A` has entries that are zero at every `(x, u)` may skip them,
    /// summing the same products in the same order without the zero terms.
    fn derivative_jacobian_times(
        &self,
        x: &SVector<f64, N>,
        u: &SVector<f64, U>,
        b: &SMatrix<f64, N, N>,
    ) -> SMatrix<f64, N, N> {
        self.derivative_jacobian(x, u) * b
    }
}

/// Classic fourth-order Runge–Kutta over `dt`, split into `substeps` equal steps,
/// with the input `u` held constant (zero-order hold).
///
/// ```text
/// k1 = g(x, u), k2 = g(x + h/2·k1, u), k3 = g(x + h/2·k2, u), k4 = g(x + h·k3, u)
/// x ← x + h/6·(k1 + 2k2 + 2k3 + k4),   h = dt / substeps
/// ```
///
/// `substeps = 0` is treated as 1.
pub fn rk4<const N: usize, const U: usize, D: Dynamics<N, U> + ?Sized>(
    dynamics: &D,
    x: &SVector<f64, N>,
    u: &SVector<f64, U>,
    dt: f64,
    substeps: u32,
) -> SVector<f64, N> {
    let substeps = substeps.max(1);
    let h = dt / f64::from(substeps);
    let mut x = *x;
    for _ in 0..substeps {
        let k1 = dynamics.derivative(&x, u);
        let k2 = dynamics.derivative(&(x + k1 * (h / 2.0)), u);
        let k3 = dynamics.derivative(&(x + k2 * (h / 2.0)), u);
        let k4 = dynamics.derivative(&(x + k3 * h), u);
        x += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
    }
    x
}

/// [`rk4`] with an input that varies over the step: `u(s)` at `s` seconds
/// into it, taken at each stage's time (`s`, `s + h/2`, `s + h`). With a
/// constant `u` it is [`rk4`]; with `u(s)` the exact solution of a linear
/// input filter it is the Runge–Kutta method of the system with the filter's
/// state appended (that state integrated exactly).
pub fn rk4_varying<const N: usize, const U: usize, D: Dynamics<N, U> + ?Sized>(
    dynamics: &D,
    x: &SVector<f64, N>,
    u: impl Fn(f64) -> SVector<f64, U>,
    dt: f64,
    substeps: u32,
) -> SVector<f64, N> {
    let substeps = substeps.max(1);
    let h = dt / f64::from(substeps);
    let mut x = *x;
    for i in 0..substeps {
        let s = f64::from(i) * h;
        let (ua, um, ub) = (u(s), u(s + h / 2.0), u(s + h));
        let k1 = dynamics.derivative(&x, &ua);
        let k2 = dynamics.derivative(&(x + k1 * (h / 2.0)), &um);
        let k3 = dynamics.derivative(&(x + k2 * (h / 2.0)), &um);
        let k4 = dynamics.derivative(&(x + k3 * h), &ub);
        x += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
    }
    x
}

/// Exact discretisation over `dt` of white angular-acceleration noise with
/// spectral density `q` (rad²/s³) acting on a `[θ, ω]` pair:
///
/// ```text
/// Q = q · [[dt³/3, dt²/2],
///          [dt²/2, dt   ]]
/// ```
///
/// (From `Q = ∫₀^dt e^{Aτ} G q Gᵀ e^{Aᵀτ} dτ` with `A = [[0,1],[0,0]]`, `G = [0,1]ᵀ`:
/// `e^{Aτ}G = [τ, 1]ᵀ`, whose outer product integrates to the matrix above.)
pub fn white_accel_q(q: f64, dt: f64) -> Matrix2<f64> {
    let dt2 = dt * dt;
    Matrix2::new(dt2 * dt / 3.0, dt2 / 2.0, dt2 / 2.0, dt) * q
}

/// Physical parameters of the pendulum. Defaults in `docs/plants/pendulum.md`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PendulumParams {
    /// Gravity g (m/s²).
    pub g: f64,
    /// Rod length L (m).
    pub length: f64,
    /// Bob mass m (kg).
    pub mass: f64,
    /// Viscous damping b (1/s).
    pub damping: f64,
}

impl Default for PendulumParams {
    fn default() -> Self {
        Self {
            g: 9.81,
            length: 1.0,
            mass: 1.0,
            damping: 0.1,
        }
    }
}

impl PendulumParams {
    /// Angular acceleration `ω̇ = (g/L)·sin θ − b·ω + u/(m·L²)`.
    #[inline]
    pub fn angular_acceleration(&self, theta: f64, omega: f64, u: f64) -> f64 {
        (self.g / self.length) * theta.sin() - self.damping * omega
            + u / (self.mass * self.length * self.length)
    }
}

impl Dynamics<2> for PendulumParams {
    /// `ẋ = [ω, (g/L)·sin θ − b·ω + u/(m·L²)]`, θ measured from upright.
    #[inline]
    fn derivative(&self, x: &Vector2<f64>, u: &Vector1<f64>) -> Vector2<f64> {
        Vector2::new(x[1], self.angular_acceleration(x[0], x[1], u[0]))
    }
}

impl DynamicsJacobian<2> for PendulumParams {
    /// `A = [[0, 1], [(g/L)·cos θ, −b]]`.
    #[inline]
    fn derivative_jacobian(&self, x: &Vector2<f64>, _u: &Vector1<f64>) -> Matrix2<f64> {
        Matrix2::new(0.0, 1.0, (self.g / self.length) * x[0].cos(), -self.damping)
    }

    /// One `sin_cos` of θ and one `g/L` for both, in the same operations as
    /// [`Dynamics::derivative`] and [`Self::derivative_jacobian`] (glibc's
    /// `sincos` returns `sin`'s and `cos`'s results to the bit).
    #[inline]
    fn derivative_with_jacobian(
        &self,
        x: &Vector2<f64>,
        u: &Vector1<f64>,
    ) -> (Vector2<f64>, Matrix2<f64>) {
        let (theta, omega) = (x[0], x[1]);
        let (sin, cos) = theta.sin_cos();
        let g_l = self.g / self.length;
        let accel =
            g_l * sin - self.damping * omega + u[0] / (self.mass * self.length * self.length);
        (
            Vector2::new(omega, accel),
            Matrix2::new(0.0, 1.0, g_l * cos, -self.damping),
        )
    }
}

/// The inverted pendulum as the filters model it: explicit Euler of the ODE over
/// one filter step, with an angle-only measurement.
///
/// ```text
/// f(x, u) = [θ + ω·dt,
///            ω + ((g/L)·sin θ − b·ω + u/(m·L²))·dt]
/// h(x)    = θ
/// ```
///
/// **Jacobian.** Differentiating each component of `f`:
///
/// ```text
/// ∂f₁/∂θ = 1                 ∂f₁/∂ω = dt
/// ∂f₂/∂θ = (g/L)·cos θ · dt  ∂f₂/∂ω = 1 − b·dt
/// ```
///
/// so `F = [[1, dt], [(g/L)·cos θ·dt, 1 − b·dt]]` — the `g/L` factor comes from the
/// chain rule on `(g/L)·sin θ`; it is 9.81 at the defaults and dropping it (as one
/// well-known write-up does) makes the filter's covariance wrong by that factor.
/// `u` enters additively and does not appear in `F`. `H = [1, 0]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pendulum {
    /// Physical parameters the filter believes.
    pub params: PendulumParams,
    /// Filter step (s).
    pub dt: f64,
}

impl Pendulum {
    /// A pendulum model with the given parameters and filter step.
    pub fn new(params: PendulumParams, dt: f64) -> Self {
        Self { params, dt }
    }
}

impl Model<2, 1> for Pendulum {
    #[inline]
    fn dt(&self) -> f64 {
        self.dt
    }

    #[inline]
    fn transition(&self, x: &Vector2<f64>, u: &Vector1<f64>) -> Vector2<f64> {
        let (theta, omega) = (x[0], x[1]);
        Vector2::new(
            theta + omega * self.dt,
            omega + self.params.angular_acceleration(theta, omega, u[0]) * self.dt,
        )
    }

    #[inline]
    fn transition_jacobian(&self, x: &Vector2<f64>, _u: &Vector1<f64>) -> Matrix2<f64> {
        let p = &self.params;
        Matrix2::new(
            1.0,
            self.dt,
            (p.g / p.length) * x[0].cos() * self.dt,
            1.0 - p.damping * self.dt,
        )
    }

    #[inline]
    fn measure(&self, x: &Vector2<f64>) -> SVector<f64, 1> {
        SVector::<f64, 1>::new(x[0])
    }

    #[inline]
    fn measurement_jacobian(&self, _x: &Vector2<f64>) -> SMatrix<f64, 1, 2> {
        SMatrix::<f64, 1, 2>::new(1.0, 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn q_matches_closed_form_integral() {
        // Independent check: integrate [τ,1]ᵀ[τ,1] q dτ numerically (midpoint rule).
        let (q, dt) = (0.05, 0.02);
        let n = 20_000;
        let mut acc = Matrix2::zeros();
        for i in 0..n {
            let tau = (f64::from(i) + 0.5) * dt / f64::from(n);
            acc += Matrix2::new(tau * tau, tau, tau, 1.0) * (q * dt / f64::from(n));
        }
        let exact = white_accel_q(q, dt);
        assert!((acc - exact).abs().max() < 1e-12, "{acc} vs {exact}");
        assert!((exact[(0, 0)] - q * dt.powi(3) / 3.0).abs() < 1e-20);
    }

    #[test]
    fn rk4_matches_small_angle_closed_form() {
        // Linearised undamped, unforced pendulum: θ̈ = (g/L)θ has θ(t) = θ0·cosh(√(g/L)·t).
        // With θ0 = 1e-6 the sin θ ≈ θ error is ~1e-19, far below the tolerance.
        let p = PendulumParams {
            damping: 0.0,
            ..PendulumParams::default()
        };
        let theta0 = 1e-6;
        let mut x = Vector2::new(theta0, 0.0);
        for _ in 0..50 {
            x = rk4(&p, &x, &Vector1::new(0.0), 0.02, 10);
        }
        let a = (p.g / p.length).sqrt();
        let exact = theta0 * (a * 1.0).cosh();
        assert!(
            ((x[0] - exact) / exact).abs() < 1e-10,
            "{} vs {exact}",
            x[0]
        );
    }

    #[test]
    fn rk4_is_fourth_order() {
        // Halving the substep should cut the error by ~16.
        let p = PendulumParams::default();
        let x0 = Vector2::new(0.5, -1.0);
        let u = Vector1::new(3.0);
        let reference = rk4(&p, &x0, &u, 0.5, 4096);
        let e1 = (rk4(&p, &x0, &u, 0.5, 4) - reference).norm();
        let e2 = (rk4(&p, &x0, &u, 0.5, 8) - reference).norm();
        let ratio = e1 / e2;
        assert!((13.0..19.0).contains(&ratio), "order ratio {ratio}");
    }

    #[test]
    fn euler_transition_is_one_euler_step_of_the_ode() {
        // Expected values written out from the ODE by hand (not through the code
        // under test): g/L = 9.81, b = 0.1, m·L² = 1, so the torque enters ω with
        // weight dt/(m·L²) = 0.02 and a positive sign.
        let m = Pendulum::new(PendulumParams::default(), 0.02);
        let (theta, omega, u) = (0.3_f64, -0.7_f64, 4.0_f64);
        let next = m.transition(&Vector2::new(theta, omega), &Vector1::new(u));
        assert_eq!(next[0], theta + omega * 0.02);
        let accel = 9.81 * theta.sin() - 0.1 * omega + u;
        assert!((next[1] - (omega + accel * 0.02)).abs() < 1e-15);
        // The torque's share alone: doubling u adds u·dt/(m·L²) = 0.08 to ω.
        let twice = m.transition(&Vector2::new(theta, omega), &Vector1::new(2.0 * u));
        assert!((twice[1] - next[1] - 0.08).abs() < 1e-15);
    }
}
