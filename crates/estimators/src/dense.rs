//! Shared pieces of the faer (dynamic-size, dense) filters: a workspace for
//! Cholesky factorisations and in-place helpers, so that no step allocates.
//!
//! Every faer call here runs with [`Par::Seq`]: the filters run inside the
//! driver's own parallel loop over runs, and a sequential kernel keeps each
//! result independent of the thread count (`docs/estimators.md`, "faer backend").

use crate::{EstimatorError, Innovation, Stage};
use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::llt;
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatMut, MatRef, Par};
use nalgebra::{SMatrix, SVector};

/// `dst = lhs · rhs · alpha` (or `dst += …` with [`Accum::Add`]), sequential.
#[inline]
pub(crate) fn mul(
    dst: MatMut<'_, f64>,
    accum: Accum,
    lhs: MatRef<'_, f64>,
    rhs: MatRef<'_, f64>,
    alpha: f64,
) {
    matmul(dst, accum, lhs, rhs, alpha, Par::Seq);
}

/// Copies a nalgebra matrix into a faer one of the same shape.
#[inline]
pub(crate) fn load<const R: usize, const C: usize>(
    mut dst: MatMut<'_, f64>,
    src: &SMatrix<f64, R, C>,
) {
    for j in 0..C {
        for i in 0..R {
            dst[(i, j)] = src[(i, j)];
        }
    }
}

/// A faer matrix as a nalgebra one (`R × C` must be its shape).
#[inline]
pub(crate) fn store<const R: usize, const C: usize>(src: MatRef<'_, f64>) -> SMatrix<f64, R, C> {
    SMatrix::<f64, R, C>::from_fn(|i, j| src[(i, j)])
}

/// `P ← (P + Pᵀ)/2`, entry by entry as the nalgebra filters compute it.
#[inline]
pub(crate) fn symmetrise(mut p: MatMut<'_, f64>) {
    let n = p.nrows();
    for j in 0..n {
        for i in j + 1..n {
            let v = (p[(i, j)] + p[(j, i)]) * 0.5;
            p[(i, j)] = v;
            p[(j, i)] = v;
        }
    }
}

/// Whether every entry is finite.
#[inline]
pub(crate) fn all_finite(m: MatRef<'_, f64>) -> bool {
    (0..m.ncols()).all(|j| (0..m.nrows()).all(|i| m[(i, j)].is_finite()))
}

/// A preallocated lower Cholesky factor and the scratch its factorisation and
/// solves need.
pub(crate) struct Cholesky {
    /// The factor `L` (lower triangle; the strict upper triangle is zeroed).
    pub(crate) l: Mat<f64>,
    buffer: MemBuffer,
}

impl std::fmt::Debug for Cholesky {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Cholesky")
            .field("l", &self.l)
            .finish_non_exhaustive()
    }
}

impl Cholesky {
    /// Workspace for `n × n` factorisations.
    pub(crate) fn new(n: usize) -> Self {
        let req = StackReq::any_of(&[
            llt::factor::cholesky_in_place_scratch::<f64>(n, Par::Seq, Default::default()),
            llt::solve::solve_in_place_scratch::<f64>(n, n.max(1), Par::Seq),
        ]);
        Self {
            l: Mat::zeros(n, n),
            buffer: MemBuffer::new(req),
        }
    }

    /// Factors `a · scale` into [`l`](Self::l); `false` if it is not positive
    /// definite (or not finite).
    pub(crate) fn factor(&mut self, a: MatRef<'_, f64>, scale: f64) -> bool {
        let n = a.nrows();
        for j in 0..n {
            for i in 0..n {
                self.l[(i, j)] = if i >= j { a[(i, j)] * scale } else { 0.0 };
            }
        }
        if !all_finite(self.l.as_ref()) {
            return false;
        }
        let stack = MemStack::new(&mut self.buffer);
        let ok = llt::factor::cholesky_in_place(
            self.l.as_mut(),
            Default::default(),
            Par::Seq,
            stack,
            Default::default(),
        )
        .is_ok();
        // The factorisation may leave intermediate values above the diagonal;
        // the sigma points read whole columns of `L`.
        for j in 1..n {
            for i in 0..j {
                self.l[(i, j)] = 0.0;
            }
        }
        ok
    }

    /// `rhs ← (L·Lᵀ)⁻¹ · rhs` with the last factor.
    pub(crate) fn solve(&mut self, rhs: MatMut<'_, f64>) {
        let stack = MemStack::new(&mut self.buffer);
        llt::solve::solve_in_place(self.l.as_ref(), rhs, Par::Seq, stack);
    }
}

/// Checks that `x` and `P` are finite and `P` positive definite (factorising a
/// copy of `P` in `chol`).
pub(crate) fn check_state<const N: usize>(
    stage: Stage,
    x: &SVector<f64, N>,
    p: MatRef<'_, f64>,
    chol: &mut Cholesky,
) -> Result<(), EstimatorError> {
    if !x.iter().all(|v| v.is_finite()) {
        return Err(EstimatorError::NonFinite {
            stage,
            what: "state",
        });
    }
    if !all_finite(p) {
        return Err(EstimatorError::NonFinite {
            stage,
            what: "covariance",
        });
    }
    if !positive_definite(p, chol) {
        return Err(EstimatorError::NotPositiveDefinite {
            stage,
            what: "covariance",
        });
    }
    Ok(())
}

/// Whether the symmetric `p` is positive definite: for n ≤ 2 by Sylvester's
/// criterion, as [`crate::is_positive_definite`] decides it (a factorisation
/// call would cost more than the rest of a 2-state step), otherwise by
/// factorising it into `chol`.
fn positive_definite(p: MatRef<'_, f64>, chol: &mut Cholesky) -> bool {
    match p.nrows() {
        1 => p[(0, 0)] > 0.0,
        2 => p[(0, 0)] > 0.0 && p[(0, 0)] * p[(1, 1)] - p[(0, 1)] * p[(1, 0)] > 0.0,
        _ => chol.factor(p, 1.0),
    }
}

/// `Kᵀ ← S⁻¹·Kᵀ`, the gain from the cross covariance: a scalar `S` divides (as
/// the nalgebra filters do), a larger one is factorised and solved with. `S`
/// must have passed [`factor_innovation`].
pub(crate) fn gain_solve(chol: &mut Cholesky, s: MatRef<'_, f64>, mut gain_t: MatMut<'_, f64>) {
    if s.nrows() == 1 {
        let s = s[(0, 0)];
        for j in 0..gain_t.ncols() {
            gain_t[(0, j)] /= s;
        }
    } else {
        chol.solve(gain_t);
    }
}

/// Factors the innovation covariance `S` (a scalar is only checked), or the
/// typed error that says it is unusable.
pub(crate) fn factor_innovation(
    chol: &mut Cholesky,
    s: MatRef<'_, f64>,
) -> Result<(), EstimatorError> {
    if !all_finite(s) {
        return Err(EstimatorError::NonFinite {
            stage: Stage::Update,
            what: "innovation covariance S",
        });
    }
    let ok = if s.nrows() == 1 {
        s[(0, 0)] > 0.0
    } else {
        chol.factor(s, 1.0)
    };
    if !ok {
        return Err(EstimatorError::NotPositiveDefinite {
            stage: Stage::Update,
            what: "innovation covariance S",
        });
    }
    Ok(())
}

/// What both faer filters hold: the noise, the state and its covariance, the
/// innovation covariance and gain buffers, the factorisation workspaces and the
/// last innovation.
pub(crate) struct Core<const N: usize, const M: usize> {
    pub(crate) q: Mat<f64>,
    pub(crate) r: Mat<f64>,
    pub(crate) x: SVector<f64, N>,
    pub(crate) p: Mat<f64>,
    /// The next covariance, built in place, then swapped with `p`.
    pub(crate) next: Mat<f64>,
    pub(crate) s: Mat<f64>,
    /// `Kᵀ`.
    pub(crate) gain_t: Mat<f64>,
    pub(crate) chol_n: Cholesky,
    pub(crate) chol_m: Cholesky,
    pub(crate) innovation: Option<Innovation<M>>,
}

impl<const N: usize, const M: usize> Core<N, M> {
    /// From the prior and the noise, with the checks every filter makes
    /// ([`crate::check_start`]).
    pub(crate) fn new(
        q: &SMatrix<f64, N, N>,
        r: &SMatrix<f64, M, M>,
        x0: SVector<f64, N>,
        p0: &SMatrix<f64, N, N>,
    ) -> Result<Self, EstimatorError> {
        crate::check_start(&x0, p0, q, r)?;
        let mut c = Self {
            q: Mat::zeros(N, N),
            r: Mat::zeros(M, M),
            x: x0,
            p: Mat::zeros(N, N),
            next: Mat::zeros(N, N),
            s: Mat::zeros(M, M),
            gain_t: Mat::zeros(M, N),
            chol_n: Cholesky::new(N),
            chol_m: Cholesky::new(M),
            innovation: None,
        };
        load(c.q.as_mut(), q);
        load(c.r.as_mut(), r);
        load(c.p.as_mut(), p0);
        Ok(c)
    }

    /// Symmetrises `next`, checks it with `x`, and makes the pair the state.
    pub(crate) fn accept(
        &mut self,
        stage: Stage,
        x: SVector<f64, N>,
    ) -> Result<(), EstimatorError> {
        symmetrise(self.next.as_mut());
        check_state(stage, &x, self.next.as_ref(), &mut self.chol_n)?;
        self.x = x;
        std::mem::swap(&mut self.p, &mut self.next);
        Ok(())
    }

    /// Records the innovation `(ν, S)` of the update just accepted.
    pub(crate) fn innovation(&mut self, nu: SVector<f64, M>, present: &[bool; M]) -> Innovation<M> {
        let innovation = Innovation {
            nu,
            s: store(self.s.as_ref()),
            present: *present,
        };
        self.innovation = Some(innovation);
        innovation
    }
}
