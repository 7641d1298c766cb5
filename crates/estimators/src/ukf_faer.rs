//! `ukf-faer`: the UKF of [`crate::Ukf`] on faer's dense kernels.

use crate::dense::{Cholesky, Core, factor_innovation, gain_solve, mul, store};
use crate::registry::{Boxed, BuildContext, EstimatorDef, ParamError, ParamReader};
use crate::{
    Estimator, EstimatorError, Innovation, SigmaWeights, Stage, UkfDef, UkfParams, all_present,
};
use estlab_model::Model;
use faer::{Accum, Mat};
use nalgebra::{SMatrix, SVector};

/// The additive-noise UKF with Merwe scaled sigma points, computed with faer:
/// the equations of [`crate::Ukf`] (points redrawn for the update, `P⁺ = P⁻ −
/// K·S·Kᵀ`, symmetrised), with the sums over sigma points written as matrix
/// products of the deviations,
///
/// ```text
/// P = W0c·d₀d₀ᵀ + Wi·(D⁺·D⁺ᵀ + D⁻·D⁻ᵀ),   P_xz = Wi·L·(Z⁺ − Z⁻)ᵀ
/// ```
///
/// where the columns of `D±` are `g(x ± L_i) − ȳ` and `L` is the lower Cholesky
/// factor of `(n + λ)·P`. Every buffer is allocated in [`FaerUkf::new`].
pub struct FaerUkf<Mdl, const N: usize, const M: usize, const U: usize = 1> {
    model: Mdl,
    weights: SigmaWeights,
    core: Core<N, M>,
    spread: Cholesky,
    plus: Mat<f64>,
    minus: Mat<f64>,
    zplus: Mat<f64>,
    zminus: Mat<f64>,
    zdiff: Mat<f64>,
    cross: Mat<f64>,
    ks: Mat<f64>,
    _input: std::marker::PhantomData<[f64; U]>,
}

impl<Mdl, const N: usize, const M: usize, const U: usize> std::fmt::Debug
    for FaerUkf<Mdl, N, M, U>
{
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FaerUkf")
            .field("x", &self.core.x)
            .field("p", &self.core.p)
            .finish_non_exhaustive()
    }
}

/// `d ← d − mean` for every column of `d`.
fn centre<const K: usize>(d: &mut Mat<f64>, mean: &SVector<f64, K>) {
    for j in 0..d.ncols() {
        for i in 0..K {
            d[(i, j)] -= mean[i];
        }
    }
}

impl<Mdl: Model<N, M, U>, const N: usize, const M: usize, const U: usize> FaerUkf<Mdl, N, M, U> {
    /// Registry name.
    pub const NAME: &'static str = "ukf-faer";

    /// A UKF from the prior `(x0, p0)`; the same checks as [`crate::Ukf::new`].
    pub fn new(
        model: Mdl,
        params: UkfParams,
        q: SMatrix<f64, N, N>,
        r: SMatrix<f64, M, M>,
        x0: SVector<f64, N>,
        p0: SMatrix<f64, N, N>,
    ) -> Result<Self, EstimatorError> {
        let weights = SigmaWeights::new(N, &params)?;
        Ok(Self {
            model,
            weights,
            core: Core::new(&q, &r, x0, &p0)?,
            spread: Cholesky::new(N),
            plus: Mat::zeros(N, N),
            minus: Mat::zeros(N, N),
            zplus: Mat::zeros(M, N),
            zminus: Mat::zeros(M, N),
            zdiff: Mat::zeros(M, N),
            cross: Mat::zeros(N, M),
            ks: Mat::zeros(N, M),
            _input: std::marker::PhantomData,
        })
    }

    /// Factors `(n + λ)·P` into the sigma-point spread `L`.
    fn spread(&mut self, stage: Stage) -> Result<(), EstimatorError> {
        if self
            .spread
            .factor(self.core.p.as_ref(), self.weights.n_plus_lambda)
        {
            Ok(())
        } else {
            Err(EstimatorError::NotPositiveDefinite {
                stage,
                what: "covariance (sigma points)",
            })
        }
    }

    /// `x ± L_i`.
    fn point(&self, i: usize, sign: f64) -> SVector<f64, N> {
        SVector::<f64, N>::from_fn(|k, _| self.core.x[k] + sign * self.spread.l[(k, i)])
    }
}

impl<Mdl: Model<N, M, U>, const N: usize, const M: usize, const U: usize> Estimator<N, M, U>
    for FaerUkf<Mdl, N, M, U>
{
    fn name(&self) -> &str {
        Self::NAME
    }

    fn predict(&mut self, u: &SVector<f64, U>) -> Result<(), EstimatorError> {
        self.spread(Stage::Predict)?;
        let w = self.weights;
        let y0 = self.model.transition(&self.core.x, u);
        let mut sum = SVector::<f64, N>::zeros();
        for i in 0..N {
            let yp = self.model.transition(&self.point(i, 1.0), u);
            let ym = self.model.transition(&self.point(i, -1.0), u);
            sum += yp + ym;
            for k in 0..N {
                self.plus[(k, i)] = yp[k];
                self.minus[(k, i)] = ym[k];
            }
        }
        let mean = y0 * w.mean0 + sum * w.other;
        let d0 = y0 - mean;
        centre(&mut self.plus, &mean);
        centre(&mut self.minus, &mean);
        mul(
            self.core.next.as_mut(),
            Accum::Replace,
            self.plus.as_ref(),
            self.plus.transpose(),
            w.other,
        );
        mul(
            self.core.next.as_mut(),
            Accum::Add,
            self.minus.as_ref(),
            self.minus.transpose(),
            w.other,
        );
        for j in 0..N {
            for i in 0..N {
                self.core.next[(i, j)] += d0[i] * d0[j] * w.cov0 + self.core.q[(i, j)];
            }
        }
        self.core.accept(Stage::Predict, mean)?;
        self.core.innovation = None;
        Ok(())
    }

    fn update_masked(
        &mut self,
        z: &SVector<f64, M>,
        present: &[bool; M],
    ) -> Result<Innovation<M>, EstimatorError> {
        self.spread(Stage::Update)?;
        let w = self.weights;
        let full = all_present(present);
        let measure = |x: &SVector<f64, N>| {
            let mut y = self.model.measure(x);
            if !full {
                for (i, &here) in present.iter().enumerate() {
                    if !here {
                        y[i] = 0.0;
                    }
                }
            }
            y
        };
        let z0 = measure(&self.core.x);
        let mut sum = SVector::<f64, M>::zeros();
        for i in 0..N {
            let yp = measure(&self.point(i, 1.0));
            let ym = measure(&self.point(i, -1.0));
            sum += yp + ym;
            for k in 0..M {
                self.zplus[(k, i)] = yp[k];
                self.zminus[(k, i)] = ym[k];
                self.zdiff[(k, i)] = yp[k] - ym[k];
            }
        }
        let zhat = z0 * w.mean0 + sum * w.other;
        let dz0 = z0 - zhat;
        centre(&mut self.zplus, &zhat);
        centre(&mut self.zminus, &zhat);
        // S = W0c·dz₀dz₀ᵀ + Wi·(Z⁺Z⁺ᵀ + Z⁻Z⁻ᵀ) + R,  P_xz = Wi·L·(Z⁺ − Z⁻)ᵀ
        mul(
            self.core.s.as_mut(),
            Accum::Replace,
            self.zplus.as_ref(),
            self.zplus.transpose(),
            w.other,
        );
        mul(
            self.core.s.as_mut(),
            Accum::Add,
            self.zminus.as_ref(),
            self.zminus.transpose(),
            w.other,
        );
        let mut nu = z - zhat;
        for j in 0..M {
            for i in 0..M {
                let r = if full || (present[i] && present[j]) {
                    self.core.r[(i, j)]
                } else if i == j {
                    1.0
                } else {
                    0.0
                };
                self.core.s[(i, j)] += dz0[i] * dz0[j] * w.cov0 + r;
            }
            if !present[j] {
                nu[j] = 0.0;
            }
        }
        mul(
            self.cross.as_mut(),
            Accum::Replace,
            self.spread.l.as_ref(),
            self.zdiff.transpose(),
            w.other,
        );
        factor_innovation(&mut self.core.chol_m, self.core.s.as_ref())?;
        self.core.gain_t.copy_from(self.cross.transpose());
        gain_solve(
            &mut self.core.chol_m,
            self.core.s.as_ref(),
            self.core.gain_t.as_mut(),
        );
        let x_post = SVector::<f64, N>::from_fn(|i, _| {
            self.core.x[i]
                + (0..M)
                    .map(|j| self.core.gain_t[(j, i)] * nu[j])
                    .sum::<f64>()
        });
        // P⁺ = P⁻ − K·S·Kᵀ
        mul(
            self.ks.as_mut(),
            Accum::Replace,
            self.core.gain_t.transpose(),
            self.core.s.as_ref(),
            1.0,
        );
        self.core.next.copy_from(&self.core.p);
        mul(
            self.core.next.as_mut(),
            Accum::Add,
            self.ks.as_ref(),
            self.core.gain_t.as_ref(),
            -1.0,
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

/// `ukf-faer`: [`FaerUkf`]; the parameters of `ukf` (`alpha`, `beta`, `kappa`).
#[derive(Debug, Clone, Copy)]
pub struct UkfFaerDef;

impl EstimatorDef for UkfFaerDef {
    const NAME: &'static str = "ukf-faer";
    const SUMMARY: &'static str =
        "UKF, Merwe scaled sigma points (alpha, beta, kappa), on faer's dense kernels";
    const PARAMS: &'static [&'static str] = UkfDef::PARAMS;
    type Params = UkfParams;

    fn parse(p: &mut ParamReader<'_>, n: usize) -> Result<UkfParams, ParamError> {
        UkfDef::parse(p, n)
    }

    fn build<Mdl, const N: usize, const M: usize, const U: usize>(
        params: &UkfParams,
        ctx: &BuildContext<'_, Mdl, N, M, U>,
    ) -> Result<Boxed<N, M, U>, EstimatorError>
    where
        Mdl: Model<N, M, U> + Clone + 'static,
    {
        Ok(Box::new(FaerUkf::new(
            ctx.model.clone(),
            *params,
            ctx.q,
            ctx.r,
            ctx.prior_mean,
            ctx.prior_cov,
        )?))
    }
}
