//! The unscented Kalman filter with Merwe scaled sigma points.

use crate::registry::{Boxed, BuildContext, EstimatorDef, ParamError, ParamReader};
use crate::{
    Estimator, EstimatorError, Innovation, Stage, check_start, check_state, kalman_gain,
    mask_innovation, symmetrise, zero_missing,
};
use estlab_model::Model;
use nalgebra::{Cholesky, SMatrix, SVector};

/// Merwe scaled sigma-point parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UkfParams {
    /// Spread of the points around the mean, `0 < α ≤ 1` typically. Default 1.
    pub alpha: f64,
    /// Prior knowledge of the distribution; 2 is optimal for a Gaussian. Default 2.
    pub beta: f64,
    /// Secondary scaling; `None` means `3 − n`.
    pub kappa: Option<f64>,
}

impl Default for UkfParams {
    fn default() -> Self {
        Self {
            alpha: 1.0,
            beta: 2.0,
            kappa: None,
        }
    }
}

/// The weights of the `2n + 1` Merwe sigma points:
///
/// ```text
/// λ = α²(n + κ) − n
/// W0m = λ/(n + λ),   W0c = W0m + 1 − α² + β,   Wi = 1/(2(n + λ))  (i = 1…2n)
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SigmaWeights {
    /// `λ`.
    pub lambda: f64,
    /// `n + λ`, the factor under the square root of the spread.
    pub n_plus_lambda: f64,
    /// `W0m`.
    pub mean0: f64,
    /// `W0c`.
    pub cov0: f64,
    /// `Wi`, the same for mean and covariance.
    pub other: f64,
}

impl SigmaWeights {
    /// Weights for dimension `n`; an error if `n + λ ≤ 0` or a parameter is not
    /// finite (the sigma points would be undefined).
    pub fn new(n: usize, params: &UkfParams) -> Result<Self, EstimatorError> {
        let n_f = n as f64;
        let kappa = params.kappa.unwrap_or(3.0 - n_f);
        let UkfParams { alpha, beta, .. } = *params;
        if !(alpha.is_finite() && beta.is_finite() && kappa.is_finite()) || alpha == 0.0 {
            return Err(EstimatorError::InvalidParameter(format!(
                "UKF parameters must be finite with α ≠ 0 (α = {alpha}, β = {beta}, κ = {kappa})"
            )));
        }
        let lambda = alpha * alpha * (n_f + kappa) - n_f;
        let n_plus_lambda = n_f + lambda;
        if n_plus_lambda <= 0.0 {
            return Err(EstimatorError::InvalidParameter(format!(
                "UKF needs n + λ = α²(n + κ) > 0, got {n_plus_lambda} (n = {n}, α = {alpha}, κ = {kappa})"
            )));
        }
        let mean0 = lambda / n_plus_lambda;
        Ok(Self {
            lambda,
            n_plus_lambda,
            mean0,
            cov0: mean0 + 1.0 - alpha * alpha + beta,
            other: 1.0 / (2.0 * n_plus_lambda),
        })
    }

    /// `Σ Wm = W0m + 2n·Wi`, which is 1 by construction.
    pub fn mean_sum(&self, n: usize) -> f64 {
        self.mean0 + 2.0 * n as f64 * self.other
    }
}

/// The first two moments of `y = g(x)` for `x ~ (mean, cov)`, and the cross
/// covariance `Cov(x, y)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UtMoments<const N: usize, const K: usize> {
    /// `ȳ = Σ Wm_i·g(χ_i)`.
    pub mean: SMatrix<f64, K, 1>,
    /// `Σ Wc_i·(g(χ_i) − ȳ)(g(χ_i) − ȳ)ᵀ`.
    pub cov: SMatrix<f64, K, K>,
    /// `Σ Wc_i·(χ_i − x̄)(g(χ_i) − ȳ)ᵀ`.
    pub cross: SMatrix<f64, N, K>,
}

/// The unscented transform of `g` at `(x, P)`.
///
/// Sigma points: `L` the lower Cholesky factor of `(n + λ)·P`, `L_i` its columns,
/// `χ_0 = x`, `χ_i = x + L_i`, `χ_{n+i} = x − L_i`. The transformed points are kept
/// as a centre vector and two `K × N` matrices (no allocation). Because
/// `χ_0 − x = 0`, the cross covariance reduces to `Wi·Σ L_i (y_i⁺ − y_i⁻)ᵀ`.
pub fn unscented_transform<const N: usize, const K: usize>(
    stage: Stage,
    x: &SVector<f64, N>,
    p: &SMatrix<f64, N, N>,
    w: &SigmaWeights,
    g: impl Fn(&SVector<f64, N>) -> SMatrix<f64, K, 1>,
) -> Result<UtMoments<N, K>, EstimatorError> {
    transform::<N, K, true>(stage, x, p, w, g)
}

#[inline]
fn transform<const N: usize, const K: usize, const CROSS: bool>(
    stage: Stage,
    x: &SVector<f64, N>,
    p: &SMatrix<f64, N, N>,
    w: &SigmaWeights,
    g: impl Fn(&SVector<f64, N>) -> SMatrix<f64, K, 1>,
) -> Result<UtMoments<N, K>, EstimatorError> {
    let spread = Cholesky::new(p * w.n_plus_lambda)
        .ok_or(EstimatorError::NotPositiveDefinite {
            stage,
            what: "covariance (sigma points)",
        })?
        .unpack();
    let y0 = g(x);
    let mut plus = SMatrix::<f64, K, N>::zeros();
    let mut minus = SMatrix::<f64, K, N>::zeros();
    let mut sum = SMatrix::<f64, K, 1>::zeros();
    for i in 0..N {
        let col = spread.column(i);
        let yp = g(&(x + col));
        let ym = g(&(x - col));
        sum += yp + ym;
        plus.set_column(i, &yp);
        minus.set_column(i, &ym);
    }
    let mean = y0 * w.mean0 + sum * w.other;
    let d0 = y0 - mean;
    let mut cov = d0 * d0.transpose() * w.cov0;
    let mut cross = SMatrix::<f64, N, K>::zeros();
    for i in 0..N {
        let dp = plus.column(i) - mean;
        let dm = minus.column(i) - mean;
        cov += (dp * dp.transpose() + dm * dm.transpose()) * w.other;
        if CROSS {
            cross += spread.column(i) * (plus.column(i) - minus.column(i)).transpose() * w.other;
        }
    }
    Ok(UtMoments { mean, cov, cross })
}

/// Additive-noise unscented Kalman filter.
///
/// **Predict:** sigma points of `(x_post, P_post)` through `f`:
/// ```text
/// x_pred = Σ Wm_i f(χ_i, u),   P_pred = Σ Wc_i (f(χ_i) − x_pred)(…)ᵀ + Q
/// ```
/// **Update:** sigma points are drawn *again* from `(x_pred, P_pred)` — reusing the
/// propagated points would leave `Q` out of `S` — and passed through `h`:
/// ```text
/// ẑ = Σ Wm_i h(χ_i),   S = Σ Wc_i (h(χ_i) − ẑ)(…)ᵀ + R,   P_xz = Σ Wc_i (χ_i − x_pred)(h(χ_i) − ẑ)ᵀ
/// K = P_xz S⁻¹,   x_post = x_pred + K ν,   P_post = P_pred − K S Kᵀ,  then symmetrised
/// ```
/// A covariance whose Cholesky fails is an [`EstimatorError::NotPositiveDefinite`].
///
/// When only some components of `z` arrive, the missing components of `h` are
/// set to 0 at every sigma point and their rows of `R` to those of the identity:
/// their rows of `S` and columns of `P_xz` are then exactly 0 off the diagonal,
/// the gain's missing columns are 0, and the update uses the present components
/// alone.
#[derive(Debug, Clone)]
pub struct Ukf<Mdl, const N: usize, const M: usize, const U: usize = 1> {
    model: Mdl,
    weights: SigmaWeights,
    q: SMatrix<f64, N, N>,
    r: SMatrix<f64, M, M>,
    x: SVector<f64, N>,
    p: SMatrix<f64, N, N>,
    innovation: Option<Innovation<M>>,
    _input: std::marker::PhantomData<[f64; U]>,
}

impl<Mdl: Model<N, M, U>, const N: usize, const M: usize, const U: usize> Ukf<Mdl, N, M, U> {
    /// Registry name.
    pub const NAME: &'static str = "ukf";

    /// A UKF starting from the prior `(x0, p0)`.
    pub fn new(
        model: Mdl,
        params: UkfParams,
        q: SMatrix<f64, N, N>,
        r: SMatrix<f64, M, M>,
        x0: SVector<f64, N>,
        p0: SMatrix<f64, N, N>,
    ) -> Result<Self, EstimatorError> {
        let weights = SigmaWeights::new(N, &params)?;
        check_start(&x0, &p0, &q, &r)?;
        Ok(Self {
            model,
            weights,
            q,
            r,
            x: x0,
            p: p0,
            innovation: None,
            _input: std::marker::PhantomData,
        })
    }

    /// The sigma-point weights in use.
    pub fn weights(&self) -> &SigmaWeights {
        &self.weights
    }

    /// The filters' model.
    pub fn model(&self) -> &Mdl {
        &self.model
    }

    /// The current `(x̂, P)`, by reference (the IMM's mixing reads them).
    pub(crate) fn moments(&self) -> (&SVector<f64, N>, &SMatrix<f64, N, N>) {
        (&self.x, &self.p)
    }

    /// Replaces `(x̂, P)` (the IMM's mixed initial condition before a predict).
    pub(crate) fn set_moments(&mut self, x: SVector<f64, N>, p: SMatrix<f64, N, N>) {
        self.x = x;
        self.p = p;
    }
}

impl<Mdl: Model<N, M, U>, const N: usize, const M: usize, const U: usize> Estimator<N, M, U>
    for Ukf<Mdl, N, M, U>
{
    fn name(&self) -> &str {
        Self::NAME
    }

    fn predict(&mut self, u: &SVector<f64, U>) -> Result<(), EstimatorError> {
        let model = &self.model;
        let ut = transform::<N, N, false>(Stage::Predict, &self.x, &self.p, &self.weights, |x| {
            model.transition(x, u)
        })?;
        let p_pred = symmetrise(&(ut.cov + self.q));
        check_state(Stage::Predict, &ut.mean, &p_pred)?;
        self.x = ut.mean;
        self.p = p_pred;
        self.innovation = None;
        Ok(())
    }

    fn update_masked(
        &mut self,
        z: &SVector<f64, M>,
        present: &[bool; M],
    ) -> Result<Innovation<M>, EstimatorError> {
        let model = &self.model;
        let ut = transform::<N, M, true>(Stage::Update, &self.x, &self.p, &self.weights, |x| {
            let mut y = model.measure(x);
            zero_missing(present, &mut y);
            y
        })?;
        let mut r = self.r;
        let mut nu = z - ut.mean;
        mask_innovation(present, &mut nu, &mut r);
        let s_innov = ut.cov + r;
        let gain = kalman_gain(&ut.cross, &s_innov)?;
        let x_post = self.x + gain * nu;
        let p_post = symmetrise(&(self.p - gain * s_innov * gain.transpose()));
        check_state(Stage::Update, &x_post, &p_post)?;
        self.x = x_post;
        self.p = p_post;
        let innovation = Innovation {
            nu,
            s: s_innov,
            present: *present,
        };
        self.innovation = Some(innovation);
        Ok(innovation)
    }

    fn state(&self) -> SVector<f64, N> {
        self.x
    }

    fn covariance(&self) -> SMatrix<f64, N, N> {
        self.p
    }

    fn last_innovation(&self) -> Option<Innovation<M>> {
        self.innovation
    }
}

/// `ukf`: the additive-noise UKF; parameters `alpha` (default 1), `beta`
/// (default 2), `kappa` (default 3 − n).
#[derive(Debug, Clone, Copy)]
pub struct UkfDef;

impl EstimatorDef for UkfDef {
    const NAME: &'static str = "ukf";
    const SUMMARY: &'static str = "UKF, Merwe scaled sigma points (alpha, beta, kappa)";
    const PARAMS: &'static [&'static str] = &["alpha", "beta", "kappa"];
    type Params = UkfParams;

    fn parse(p: &mut ParamReader<'_>, n: usize) -> Result<UkfParams, ParamError> {
        let d = UkfParams::default();
        let kappa = p.number("kappa")?;
        let params = UkfParams {
            alpha: p.number("alpha")?.unwrap_or(d.alpha),
            beta: p.number("beta")?.unwrap_or(d.beta),
            kappa: kappa.or(d.kappa),
        };
        let field = if kappa.is_some() { "kappa" } else { "alpha" };
        SigmaWeights::new(n, &params).map_err(|e| ParamError::new(field, e.to_string()))?;
        Ok(params)
    }

    fn build<Mdl, const N: usize, const M: usize, const U: usize>(
        params: &UkfParams,
        ctx: &BuildContext<'_, Mdl, N, M, U>,
    ) -> Result<Boxed<N, M, U>, EstimatorError>
    where
        Mdl: Model<N, M, U> + Clone + 'static,
    {
        Ok(Box::new(Ukf::new(
            ctx.model.clone(),
            *params,
            ctx.q,
            ctx.r,
            ctx.prior_mean,
            ctx.prior_cov,
        )?))
    }
}
