//! `sr-ukf`: the square-root unscented Kalman filter (van der Merwe & Wan 2001).

use crate::registry::{Boxed, BuildContext, EstimatorDef, ParamError, ParamReader};
use crate::square_root::{
    Columns, RankOne, check_factor, check_triangular, cholesky_rank_one, masked_r_sqrt,
    start_factors,
};
use crate::{
    Estimator, EstimatorError, Innovation, SigmaWeights, Stage, UkfDef, UkfParams, mask_innovation,
    zero_missing,
};
use estlab_model::Model;
use nalgebra::{SMatrix, SVector};

/// Square-root UKF: the additive-noise [`crate::Ukf`] (the same Merwe sigma
/// points and weights, parameters `alpha`, `beta`, `kappa`) propagating the lower
/// Cholesky factor `S` of `P` instead of `P`.
///
/// **Predict:** points `χ_0 = x`, `χ_{±i} = x ± √(n+λ)·S_i` through `f`,
/// `x⁻ = Σ Wm_i·𝒳_i`, then
/// ```text
/// S⁻ = tria([√Wi·(𝒳_1 − x⁻) … √Wi·(𝒳_2n − x⁻), √Q])     (Householder, N × 3N)
/// S⁻ = cholupdate(S⁻, √|W0c|·(𝒳_0 − x⁻), sign W0c)       (a downdate when W0c < 0)
/// ```
/// **Update:** points redrawn from `(x⁻, S⁻)` through `h` (as the UKF does):
/// ```text
/// S_y = tria([√Wi·(𝒴_i − ẑ)…, √R]),  S_y = cholupdate(S_y, √|W0c|·(𝒴_0 − ẑ), sign W0c)
/// P_xz = Σ Wc_i (χ_i − x⁻)(𝒴_i − ẑ)ᵀ,   K = (P_xz / S_yᵀ) / S_y   (two triangular solves)
/// x⁺ = x⁻ + K·ν,   U = K·S_y,   S⁺ = cholupdate(S⁻, U_j, −1)  for j = 1…M
/// ```
/// A downdate that would leave `S·Sᵀ` indefinite is an
/// [`EstimatorError::NotPositiveDefinite`] naming which one, never a NaN.
/// Missing components are masked as in the UKF (`h`'s missing components 0 at
/// every point, `R`'s rows and columns the identity's); their columns of `U` are
/// 0 and are skipped.
#[derive(Debug, Clone)]
pub struct SrUkf<Mdl, const N: usize, const M: usize, const U: usize = 1> {
    model: Mdl,
    weights: SigmaWeights,
    roots: Roots,
    q_sqrt: SMatrix<f64, N, N>,
    r: SMatrix<f64, M, M>,
    r_sqrt: SMatrix<f64, M, M>,
    x: SVector<f64, N>,
    s: SMatrix<f64, N, N>,
    innovation: Option<Innovation<M>>,
    /// The predict's pre-array (`N` rows, `2N + N` columns) and the
    /// update's (`M` rows, `2N + M` columns).
    work_n: Columns<N>,
    work_m: Columns<M>,
    _input: std::marker::PhantomData<[f64; U]>,
}

/// The square roots of the weights that every step uses, taken once when the
/// filter is built (the same numbers as taking them at every step).
#[derive(Debug, Clone, Copy)]
struct Roots {
    /// `√(n + λ)`, the spread's factor.
    spread: f64,
    /// `√Wi`, the ± points' factor in the pre-array.
    other: f64,
    /// `√|W0c|`, the zeroth point's factor in its rank-one update.
    cov0: f64,
}

impl Roots {
    fn of(w: &SigmaWeights) -> Self {
        Self {
            spread: w.n_plus_lambda.sqrt(),
            other: w.other.sqrt(),
            cov0: w.cov0.abs().sqrt(),
        }
    }
}

/// The propagated sigma points of `(x, S)`: the centre `y0`, the mean, and the
/// `±` points as columns, with the spread `L = √(n+λ)·S` they came from.
struct Propagated<const N: usize, const K: usize> {
    y0: SVector<f64, K>,
    mean: SVector<f64, K>,
    plus: SMatrix<f64, K, N>,
    minus: SMatrix<f64, K, N>,
    spread: SMatrix<f64, N, N>,
}

fn propagate<const N: usize, const K: usize>(
    x: &SVector<f64, N>,
    s: &SMatrix<f64, N, N>,
    w: &SigmaWeights,
    roots: &Roots,
    g: impl Fn(&SVector<f64, N>) -> SVector<f64, K>,
) -> Propagated<N, K> {
    let spread = s * roots.spread;
    let y0 = g(x);
    let mut plus = SMatrix::<f64, K, N>::zeros();
    let mut minus = SMatrix::<f64, K, N>::zeros();
    let mut sum = SVector::<f64, K>::zeros();
    for i in 0..N {
        let col = spread.column(i);
        let yp = g(&(x + col));
        let ym = g(&(x - col));
        sum += yp + ym;
        plus.set_column(i, &yp);
        minus.set_column(i, &ym);
    }
    let mean = y0 * w.mean0 + sum * w.other;
    Propagated {
        y0,
        mean,
        plus,
        minus,
        spread,
    }
}

impl<Mdl, const N: usize, const M: usize, const U: usize> SrUkf<Mdl, N, M, U> {
    /// Registry name.
    pub const NAME: &'static str = "sr-ukf";

    /// An SR-UKF from the prior `(x0, p0)`; the checks of [`crate::Ukf::new`].
    pub fn new(
        model: Mdl,
        params: UkfParams,
        q: SMatrix<f64, N, N>,
        r: SMatrix<f64, M, M>,
        x0: SVector<f64, N>,
        p0: SMatrix<f64, N, N>,
    ) -> Result<Self, EstimatorError> {
        let weights = SigmaWeights::new(N, &params)?;
        let (s0, q_sqrt, r_sqrt) = start_factors(&x0, &p0, &q, &r)?;
        Ok(Self {
            model,
            roots: Roots::of(&weights),
            weights,
            q_sqrt,
            r,
            r_sqrt,
            x: x0,
            s: s0,
            innovation: None,
            work_n: Columns::with_capacity(3 * N),
            work_m: Columns::with_capacity(2 * N + M),
            _input: std::marker::PhantomData,
        })
    }

    /// The lower-triangular factor `S` (non-negative diagonal), `S·Sᵀ = P`.
    pub fn factor(&self) -> SMatrix<f64, N, N> {
        self.s
    }

    /// The sigma-point weights in use.
    pub fn weights(&self) -> &SigmaWeights {
        &self.weights
    }
}

/// `tria([√Wi·(±points − mean), extra])` then the zeroth point's rank-one
/// update (or downdate when `W0c < 0`): the factor of `Σ_i W_i (𝒴_i − ȳ)(𝒴_i − ȳ)ᵀ + extra·extraᵀ`: the QR
/// (triangularisation) of the weighted spread of points 1…2N beside `extra`
/// in `work`, then a rank-one update or downdate by the zeroth point as the
/// sign of its weight says.
fn factor_of<const N: usize, const K: usize>(
    work: &mut Columns<K>,
    w: &SigmaWeights,
    roots: &Roots,
    p: &Propagated<N, K>,
    extra: &SMatrix<f64, K, K>,
    stage: Stage,
    what: &'static str,
) -> Result<SMatrix<f64, K, K>, EstimatorError> {
    let sw = roots.other;
    work.start(2 * N + K);
    for i in 0..N {
        work.set(i, &(p.plus.column(i) - p.mean), sw);
        work.set(N + i, &(p.minus.column(i) - p.mean), sw);
    }
    work.set_block(2 * N, extra);
    let mut s = work.triangularise();
    if w.cov0 != 0.0 {
        let kind = if w.cov0 > 0.0 {
            RankOne::Update
        } else {
            RankOne::Downdate
        };
        let d0 = (p.y0 - p.mean) * roots.cov0;
        cholesky_rank_one(&mut s, &d0, kind, stage, what)?;
    }
    Ok(s)
}

impl<Mdl: Model<N, M, U>, const N: usize, const M: usize, const U: usize> Estimator<N, M, U>
    for SrUkf<Mdl, N, M, U>
{
    fn name(&self) -> &str {
        Self::NAME
    }

    fn predict(&mut self, u: &SVector<f64, U>) -> Result<(), EstimatorError> {
        let model = &self.model;
        let p = propagate(&self.x, &self.s, &self.weights, &self.roots, |x| {
            model.transition(x, u)
        });
        let q_sqrt = self.q_sqrt;
        let s = factor_of(
            &mut self.work_n,
            &self.weights,
            &self.roots,
            &p,
            &q_sqrt,
            Stage::Predict,
            "predicted covariance (downdate by the zeroth sigma point, W0c < 0)",
        )?;
        check_factor(Stage::Predict, &p.mean, &s)?;
        self.x = p.mean;
        self.s = s;
        self.innovation = None;
        Ok(())
    }

    fn update_masked(
        &mut self,
        z: &SVector<f64, M>,
        present: &[bool; M],
    ) -> Result<Innovation<M>, EstimatorError> {
        let model = &self.model;
        let p = propagate(&self.x, &self.s, &self.weights, &self.roots, |x| {
            let mut y = model.measure(x);
            zero_missing(present, &mut y);
            y
        });
        let mut r = self.r;
        let mut nu = z - p.mean;
        mask_innovation(present, &mut nu, &mut r);
        let r_sqrt = masked_r_sqrt(present, &r, &self.r_sqrt)?;
        let s_y = factor_of(
            &mut self.work_m,
            &self.weights,
            &self.roots,
            &p,
            &r_sqrt,
            Stage::Update,
            "innovation covariance S (downdate by the zeroth sigma point, W0c < 0)",
        )?;
        check_triangular(Stage::Update, &s_y, "innovation covariance S")?;
        // P_xz = Wi·Σ L_i (𝒴_i⁺ − 𝒴_i⁻)ᵀ (χ_0 − x = 0).
        let mut p_xz = SMatrix::<f64, N, M>::zeros();
        for i in 0..N {
            p_xz += p.spread.column(i) * (p.plus.column(i) - p.minus.column(i)).transpose();
        }
        p_xz *= self.weights.other;
        // Kᵀ = S_y⁻ᵀ·(S_y⁻¹·P_xzᵀ): a forward then a backward substitution.
        let not_pd = || EstimatorError::NotPositiveDefinite {
            stage: Stage::Update,
            what: "innovation covariance S",
        };
        let w = s_y
            .solve_lower_triangular(&p_xz.transpose())
            .ok_or_else(not_pd)?;
        let gain = s_y
            .tr_solve_lower_triangular(&w)
            .ok_or_else(not_pd)?
            .transpose();
        let x_post = self.x + gain * nu;
        let u_mat = gain * s_y;
        let mut s_post = self.s;
        for (j, &here) in present.iter().enumerate() {
            if here {
                cholesky_rank_one(
                    &mut s_post,
                    &u_mat.column(j).into_owned(),
                    RankOne::Downdate,
                    Stage::Update,
                    "posterior covariance (downdate by a column of K·S_y)",
                )?;
            }
        }
        check_factor(Stage::Update, &x_post, &s_post)?;
        self.x = x_post;
        self.s = s_post;
        let innovation = Innovation {
            nu,
            s: s_y * s_y.transpose(),
            present: *present,
        };
        self.innovation = Some(innovation);
        Ok(innovation)
    }

    fn state(&self) -> SVector<f64, N> {
        self.x
    }

    fn covariance(&self) -> SMatrix<f64, N, N> {
        self.s * self.s.transpose()
    }

    fn last_innovation(&self) -> Option<Innovation<M>> {
        self.innovation
    }
}

/// `sr-ukf`: [`SrUkf`]; the parameters of `ukf` (`alpha`, `beta`, `kappa`).
#[derive(Debug, Clone, Copy)]
pub struct SrUkfDef;

impl EstimatorDef for SrUkfDef {
    const NAME: &'static str = "sr-ukf";
    const SUMMARY: &'static str = "square-root UKF (van der Merwe & Wan), QR + Cholesky rank-one updates (alpha, beta, kappa)";
    const PARAMS: &'static [&'static str] = &["alpha", "beta", "kappa"];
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
        Ok(Box::new(SrUkf::new(
            ctx.model.clone(),
            *params,
            ctx.q,
            ctx.r,
            ctx.prior_mean,
            ctx.prior_cov,
        )?))
    }
}
