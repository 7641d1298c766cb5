//! `ekf-faer`: the EKF of [`crate::Ekf`] on faer's dense kernels.

use crate::dense::{Core, factor_innovation, gain_solve, load, mul, store};
use crate::registry::{Boxed, BuildContext, EstimatorDef, ParamError, ParamReader};
use crate::{Estimator, EstimatorError, Innovation, Stage, all_present};
use estlab_model::Model;
use faer::{Accum, Mat};
use nalgebra::{SMatrix, SVector};

/// The extended Kalman filter with the model's analytical Jacobian, computed
/// with faer's dense matrix products and Cholesky factorisations instead of
/// nalgebra's fixed-size arithmetic: the equations of [`crate::Ekf`] (Joseph
/// update, symmetrised), term for term.
///
/// It pays off for large state vectors (the 20- and 64-state chains,
/// `reports/bench/`): faer's kernels are blocked and vectorised, nalgebra's
/// fixed-size products are unrolled loops. Every buffer a step needs is
/// allocated once in [`FaerEkf::new`], so no step allocates
/// (`crates/estimators/tests/no_alloc.rs`). The model is still called through
/// [`Model`], so every plant has this filter; its results agree with
/// [`crate::Ekf`] to round-off (`crates/estimators/tests/faer_backend.rs`).
pub struct FaerEkf<Mdl, const N: usize, const M: usize, const U: usize = 1> {
    model: Mdl,
    core: Core<N, M>,
    // Workspace, each named after what it holds during a step.
    f: Mat<f64>,
    fp: Mat<f64>,
    h: Mat<f64>,
    r_masked: Mat<f64>,
    pht: Mat<f64>,
    kr: Mat<f64>,
    _input: std::marker::PhantomData<[f64; U]>,
}

impl<Mdl, const N: usize, const M: usize, const U: usize> std::fmt::Debug
    for FaerEkf<Mdl, N, M, U>
{
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FaerEkf")
            .field("x", &self.core.x)
            .field("p", &self.core.p)
            .finish_non_exhaustive()
    }
}

impl<Mdl: Model<N, M, U>, const N: usize, const M: usize, const U: usize> FaerEkf<Mdl, N, M, U> {
    /// Registry name.
    pub const NAME: &'static str = "ekf-faer";

    /// An EKF from the prior `(x0, p0)`; the same checks as [`crate::Ekf::new`].
    pub fn new(
        model: Mdl,
        q: SMatrix<f64, N, N>,
        r: SMatrix<f64, M, M>,
        x0: SVector<f64, N>,
        p0: SMatrix<f64, N, N>,
    ) -> Result<Self, EstimatorError> {
        Ok(Self {
            model,
            core: Core::new(&q, &r, x0, &p0)?,
            f: Mat::zeros(N, N),
            fp: Mat::zeros(N, N),
            h: Mat::zeros(M, N),
            r_masked: Mat::zeros(M, M),
            pht: Mat::zeros(N, M),
            kr: Mat::zeros(N, M),
            _input: std::marker::PhantomData,
        })
    }
}

impl<Mdl: Model<N, M, U>, const N: usize, const M: usize, const U: usize> Estimator<N, M, U>
    for FaerEkf<Mdl, N, M, U>
{
    fn name(&self) -> &str {
        Self::NAME
    }

    fn predict(&mut self, u: &SVector<f64, U>) -> Result<(), EstimatorError> {
        let (x_pred, f) = self.model.transition_with_jacobian(&self.core.x, u);
        load(self.f.as_mut(), &f);
        // P⁻ = F·P·Fᵀ + Q
        mul(
            self.fp.as_mut(),
            Accum::Replace,
            self.f.as_ref(),
            self.core.p.as_ref(),
            1.0,
        );
        mul(
            self.core.next.as_mut(),
            Accum::Replace,
            self.fp.as_ref(),
            self.f.transpose(),
            1.0,
        );
        self.core.next += &self.core.q;
        self.core.accept(Stage::Predict, x_pred)?;
        self.core.innovation = None;
        Ok(())
    }

    fn update_masked(
        &mut self,
        z: &SVector<f64, M>,
        present: &[bool; M],
    ) -> Result<Innovation<M>, EstimatorError> {
        load(
            self.h.as_mut(),
            &self.model.measurement_jacobian(&self.core.x),
        );
        let mut nu = z - self.model.measure(&self.core.x);
        self.r_masked.copy_from(&self.core.r);
        if !all_present(present) {
            for (i, &here) in present.iter().enumerate() {
                if !here {
                    self.h.row_mut(i).fill(0.0);
                    nu[i] = 0.0;
                    self.r_masked.row_mut(i).fill(0.0);
                    self.r_masked.col_mut(i).fill(0.0);
                    self.r_masked[(i, i)] = 1.0;
                }
            }
        }
        // S = H·P·Hᵀ + R,  Kᵀ = S⁻¹·(P·Hᵀ)ᵀ
        mul(
            self.pht.as_mut(),
            Accum::Replace,
            self.core.p.as_ref(),
            self.h.transpose(),
            1.0,
        );
        mul(
            self.core.s.as_mut(),
            Accum::Replace,
            self.h.as_ref(),
            self.pht.as_ref(),
            1.0,
        );
        self.core.s += &self.r_masked;
        factor_innovation(&mut self.core.chol_m, self.core.s.as_ref())?;
        self.core.gain_t.copy_from(self.pht.transpose());
        gain_solve(
            &mut self.core.chol_m,
            self.core.s.as_ref(),
            self.core.gain_t.as_mut(),
        );
        // x⁺ = x⁻ + K·ν (a matrix-vector product: a loop costs less than a call)
        let x_post = SVector::<f64, N>::from_fn(|i, _| {
            self.core.x[i]
                + (0..M)
                    .map(|j| self.core.gain_t[(j, i)] * nu[j])
                    .sum::<f64>()
        });
        // P⁺ = (I − K·H)·P⁻·(I − K·H)ᵀ + K·R·Kᵀ; `f` holds I − K·H.
        mul(
            self.f.as_mut(),
            Accum::Replace,
            self.core.gain_t.transpose(),
            self.h.as_ref(),
            -1.0,
        );
        for i in 0..N {
            self.f[(i, i)] += 1.0;
        }
        mul(
            self.fp.as_mut(),
            Accum::Replace,
            self.f.as_ref(),
            self.core.p.as_ref(),
            1.0,
        );
        mul(
            self.core.next.as_mut(),
            Accum::Replace,
            self.fp.as_ref(),
            self.f.transpose(),
            1.0,
        );
        mul(
            self.kr.as_mut(),
            Accum::Replace,
            self.core.gain_t.transpose(),
            self.r_masked.as_ref(),
            1.0,
        );
        mul(
            self.core.next.as_mut(),
            Accum::Add,
            self.kr.as_ref(),
            self.core.gain_t.as_ref(),
            1.0,
        );
        self.core.accept(Stage::Update, x_post)?;
        Ok(self.core.innovation(nu, present))
    }

    fn state(&self) -> SVector<f64, N> {
        self.core.x
    }

    fn covariance(&self) -> SMatrix<f64, N, N> {
        store(self.core.p.as_ref())
    }

    fn last_innovation(&self) -> Option<Innovation<M>> {
        self.core.innovation
    }
}

/// `ekf-faer`: [`FaerEkf`]. No parameters.
#[derive(Debug, Clone, Copy)]
pub struct EkfFaerDef;

impl EstimatorDef for EkfFaerDef {
    const NAME: &'static str = "ekf-faer";
    const SUMMARY: &'static str =
        "EKF, analytical Jacobian, Joseph update, on faer's dense kernels";
    const PARAMS: &'static [&'static str] = &[];
    type Params = ();

    fn parse(_: &mut ParamReader<'_>, _n: usize) -> Result<(), ParamError> {
        Ok(())
    }

    fn build<Mdl, const N: usize, const M: usize, const U: usize>(
        _: &(),
        ctx: &BuildContext<'_, Mdl, N, M, U>,
    ) -> Result<Boxed<N, M, U>, EstimatorError>
    where
        Mdl: Model<N, M, U> + Clone + 'static,
    {
        Ok(Box::new(FaerEkf::new(
            ctx.model.clone(),
            ctx.q,
            ctx.r,
            ctx.prior_mean,
            ctx.prior_cov,
        )?))
    }
}
