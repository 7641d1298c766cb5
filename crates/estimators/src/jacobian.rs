//! Finite-difference Jacobians of a model's transition.

use estlab_model::Model;
use nalgebra::{SMatrix, SVector};

/// Finite-difference scheme for `F = ∂f/∂x`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FdScheme {
    /// `F[:, i] = (f(x + h_i e_i) − f(x − h_i e_i)) / 2h_i`; truncation error
    /// `O(h²)`, round-off `O(ε/h)`, balanced by `h_i = ε^(1/3)·max(|x_i|, 1)`.
    /// `2N` evaluations of `f`.
    #[default]
    Central,
    /// `F[:, i] = (f(x + h_i e_i) − f(x)) / h_i`; truncation `O(h)`, round-off
    /// `O(ε/h)`, balanced by `h_i = √ε·max(|x_i|, 1)`. `N + 1` evaluations of `f`
    /// (`N` extra beyond the `f(x)` the predict needs anyway).
    Forward,
}

impl FdScheme {
    /// The relative step that balances truncation against round-off for this
    /// scheme: `ε^(1/3)` (central) or `√ε` (forward), `ε` the f64 machine epsilon.
    pub fn default_relative_step(self) -> f64 {
        match self {
            FdScheme::Central => f64::EPSILON.cbrt(),
            FdScheme::Forward => f64::EPSILON.sqrt(),
        }
    }
}

/// Finite-difference Jacobian with the scheme's default step rule.
pub fn fd_jacobian<const N: usize, const M: usize, const U: usize, Mdl: Model<N, M, U> + ?Sized>(
    model: &Mdl,
    x: &SVector<f64, N>,
    u: &SVector<f64, U>,
    scheme: FdScheme,
) -> SMatrix<f64, N, N> {
    fd_jacobian_with_step(model, x, u, scheme, scheme.default_relative_step())
}

/// Finite-difference Jacobian with step `h_i = relative_step·max(|x_i|, 1)`.
///
/// The step actually used is the representable difference `(x_i + h) − x_i`, not
/// `h` itself, which removes the representation error of the perturbed point from
/// the quotient.
pub fn fd_jacobian_with_step<
    const N: usize,
    const M: usize,
    const U: usize,
    Mdl: Model<N, M, U> + ?Sized,
>(
    model: &Mdl,
    x: &SVector<f64, N>,
    u: &SVector<f64, U>,
    scheme: FdScheme,
    relative_step: f64,
) -> SMatrix<f64, N, N> {
    let mut jac = SMatrix::<f64, N, N>::zeros();
    match scheme {
        FdScheme::Central => {
            for i in 0..N {
                let h = relative_step * x[i].abs().max(1.0);
                let (mut xp, mut xm) = (*x, *x);
                xp[i] = x[i] + h;
                xm[i] = x[i] - h;
                let width = xp[i] - xm[i];
                let col = (model.transition(&xp, u) - model.transition(&xm, u)) / width;
                jac.set_column(i, &col);
            }
        }
        FdScheme::Forward => {
            let f0 = model.transition(x, u);
            for i in 0..N {
                let h = relative_step * x[i].abs().max(1.0);
                let mut xp = *x;
                xp[i] = x[i] + h;
                let width = xp[i] - x[i];
                let col = (model.transition(&xp, u) - f0) / width;
                jac.set_column(i, &col);
            }
        }
    }
    jac
}
