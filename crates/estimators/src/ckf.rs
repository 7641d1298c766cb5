//! `ckf`: the cubature Kalman filter (Arasaratnam & Haykin 2009).

use crate::registry::{Boxed, BuildContext, EstimatorDef, ParamError, ParamReader};
use crate::ukf::UtMoments;
use crate::{
    Estimator, EstimatorError, Innovation, Stage, check_start, check_state, kalman_gain,
    mask_innovation, symmetrise, zero_missing,
};
use estlab_model::Model;
use nalgebra::{Cholesky, SMatrix, SVector};

/// The third-degree spherical-radial cubature rule: `2n` points
/// `x ± √n·L_i` (`L` the lower Cholesky factor of `P`), each weighted `1/(2n)`:
///
/// ```text
/// ȳ = Σ g(χ_i)/(2n),   P_y = Σ (g(χ_i) − ȳ)(…)ᵀ/(2n),   P_xy = Σ (χ_i − x)(g(χ_i) − ȳ)ᵀ/(2n)
/// ```
///
/// The filter is the additive-noise UKF's with these points: predict through
/// `f` plus `Q`; update with points drawn again from the prediction, through
/// `h`, plus `R`; `K = P_xz·S⁻¹`, `P⁺ = P⁻ − K·S·Kᵀ`, symmetrised. It is the UKF
/// with α = 1, β = 0, κ = 0 (λ = 0, so the centre point's weights vanish), which
/// `crates/estimators/tests/cubature.rs` checks to 1e-12, with one function
/// evaluation fewer per transform.
#[derive(Debug, Clone)]
pub struct Ckf<Mdl, const N: usize, const M: usize, const U: usize = 1> {
    model: Mdl,
    q: SMatrix<f64, N, N>,
    r: SMatrix<f64, M, M>,
    x: SVector<f64, N>,
    p: SMatrix<f64, N, N>,
    innovation: Option<Innovation<M>>,
    _input: std::marker::PhantomData<[f64; U]>,
}

/// Mean, covariance and cross covariance of `g` over the cubature points of
/// `(x, P)`.
fn cubature<const N: usize, const K: usize>(
    stage: Stage,
    x: &SVector<f64, N>,
    p: &SMatrix<f64, N, N>,
    g: impl Fn(&SVector<f64, N>) -> SVector<f64, K>,
) -> Result<UtMoments<N, K>, EstimatorError> {
    let l = Cholesky::new(p * N as f64)
        .ok_or(EstimatorError::NotPositiveDefinite {
            stage,
            what: "covariance (cubature points)",
        })?
        .unpack();
    let w = 1.0 / (2 * N) as f64;
    let mut plus = SMatrix::<f64, K, N>::zeros();
    let mut minus = SMatrix::<f64, K, N>::zeros();
    let mut mean = SVector::<f64, K>::zeros();
    for i in 0..N {
        let yp = g(&(x + l.column(i)));
        let ym = g(&(x - l.column(i)));
        mean += (yp + ym) * w;
        plus.set_column(i, &yp);
        minus.set_column(i, &ym);
    }
    let mut cov = SMatrix::<f64, K, K>::zeros();
    let mut cross = SMatrix::<f64, N, K>::zeros();
    for i in 0..N {
        let dp = plus.column(i) - mean;
        let dm = minus.column(i) - mean;
        cov += (dp * dp.transpose() + dm * dm.transpose()) * w;
        // χ_i − x = ±L_i.
        cross += l.column(i) * (plus.column(i) - minus.column(i)).transpose() * w;
    }
    Ok(UtMoments { mean, cov, cross })
}

impl<Mdl: Model<N, M, U>, const N: usize, const M: usize, const U: usize> Ckf<Mdl, N, M, U> {
    /// Registry name.
    pub const NAME: &'static str = "ckf";

    /// A CKF from the prior `(x0, p0)`; the checks of [`crate::Ukf::new`].
    pub fn new(
        model: Mdl,
        q: SMatrix<f64, N, N>,
        r: SMatrix<f64, M, M>,
        x0: SVector<f64, N>,
        p0: SMatrix<f64, N, N>,
    ) -> Result<Self, EstimatorError> {
        check_start(&x0, &p0, &q, &r)?;
        Ok(Self {
            model,
            q,
            r,
            x: x0,
            p: p0,
            innovation: None,
            _input: std::marker::PhantomData,
        })
    }
}

impl<Mdl: Model<N, M, U>, const N: usize, const M: usize, const U: usize> Estimator<N, M, U>
    for Ckf<Mdl, N, M, U>
{
    fn name(&self) -> &str {
        Self::NAME
    }

    fn predict(&mut self, u: &SVector<f64, U>) -> Result<(), EstimatorError> {
        let model = &self.model;
        let UtMoments { mean, cov, .. } =
            cubature(Stage::Predict, &self.x, &self.p, |x| model.transition(x, u))?;
        let p = symmetrise(&(cov + self.q));
        check_state(Stage::Predict, &mean, &p)?;
        self.x = mean;
        self.p = p;
        self.innovation = None;
        Ok(())
    }

    fn update_masked(
        &mut self,
        z: &SVector<f64, M>,
        present: &[bool; M],
    ) -> Result<Innovation<M>, EstimatorError> {
        let model = &self.model;
        // Missing components: h set to 0 at every point, R's row and column
        // those of the identity (as in the UKF).
        let UtMoments {
            mean: zhat,
            cov: pzz,
            cross: pxz,
        } = cubature(Stage::Update, &self.x, &self.p, |x| {
            let mut y = model.measure(x);
            zero_missing(present, &mut y);
            y
        })?;
        let mut r = self.r;
        let mut nu = z - zhat;
        mask_innovation(present, &mut nu, &mut r);
        let s = pzz + r;
        let gain = kalman_gain(&pxz, &s)?;
        let x = self.x + gain * nu;
        let p = symmetrise(&(self.p - gain * s * gain.transpose()));
        check_state(Stage::Update, &x, &p)?;
        self.x = x;
        self.p = p;
        let innovation = Innovation {
            nu,
            s,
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

/// `ckf`: [`Ckf`]. No parameters.
#[derive(Debug, Clone, Copy)]
pub struct CkfDef;

impl EstimatorDef for CkfDef {
    const NAME: &'static str = "ckf";
    const SUMMARY: &'static str = "cubature Kalman filter (2n spherical-radial points)";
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
        Ok(Box::new(Ckf::new(
            ctx.model.clone(),
            ctx.q,
            ctx.r,
            ctx.prior_mean,
            ctx.prior_cov,
        )?))
    }
}
