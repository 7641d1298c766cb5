//! `enkf`: the stochastic ensemble Kalman filter with perturbed observations
//! (Evensen 1994; Burgers, van Leeuwen & Evensen 1998).

use crate::ensemble::{
    checked_ensemble_moments, estimator_rng, normals, propagate, sample_moments, sqrt_psd,
};
use crate::registry::{Boxed, BuildContext, EstimatorDef, ParamError, ParamReader};
use crate::{
    Estimator, EstimatorError, Innovation, Stage, check_start, kalman_gain, mask_innovation,
    symmetrise, zero_missing,
};
use estlab_model::Model;
use nalgebra::{SMatrix, SVector};
use rand_chacha::ChaCha8Rng;

/// The ensemble's size and inflation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnkfParams {
    /// Members (≥ 2). Default 100.
    pub members: usize,
    /// The anomalies' factor after each analysis, λ > 0. Default 1 (none).
    pub inflation: f64,
}

impl Default for EnkfParams {
    fn default() -> Self {
        Self {
            members: 100,
            inflation: 1.0,
        }
    }
}

/// The stochastic EnKF. `N_e` members `xᵢ` start as draws from `N(x̂₀, P₀)`;
///
/// ```text
/// predict:  xᵢ ← f(xᵢ, u) + chol(Q)·εᵢ,                 εᵢ ~ N(0, I)
/// update:   yᵢ = h(xᵢ),  ȳ = mean(yᵢ),  P_yy, P_xy the unbiased sample (cross) covariances
///           S = P_yy + R,  K = P_xy·S⁻¹
///           xᵢ ← xᵢ + K·(z + chol(R)·ηᵢ − yᵢ),           ηᵢ ~ N(0, I)
///           with inflation λ ≠ 1: xᵢ ← x̄ + λ·(xᵢ − x̄)        (DAPPER's `infl`)
/// ```
///
/// The reported state and covariance are the members' sample mean and unbiased
/// sample covariance (`1/(N_e − 1)`); the innovation is `ν = z − ȳ` with `S`
/// above, so NIS is defined as for the UKF. In a linear-Gaussian model the mean
/// and covariance approach the Kalman filter's as `N_e` grows, with an error
/// of order `1/√N_e` (`tests/sampling.rs`).
///
/// Missing readings: their `yᵢ`, `z` and perturbations are 0 and `R`'s row and
/// column those of the identity, so their gain columns vanish. The draws come
/// from the estimator's own stream ([`crate::estimator_rng`]), `N_e·n` normals
/// per predict (none when `Q = 0`: a deterministic model adds nothing) and
/// `N_e·m` per update whatever arrived. Members live in one
/// buffer allocated at construction; no step allocates.
#[derive(Debug, Clone)]
pub struct Enkf<Mdl, const N: usize, const M: usize, const U: usize = 1> {
    model: Mdl,
    q_sqrt: SMatrix<f64, N, N>,
    /// `Q = 0`: the predict draws no noise.
    deterministic: bool,
    inflation: f64,
    r: SMatrix<f64, M, M>,
    r_sqrt: SMatrix<f64, M, M>,
    members: Vec<SVector<f64, N>>,
    /// The predict's process-noise draws `εᵢ`, one per member.
    noise: Vec<SVector<f64, N>>,
    predicted: Vec<SVector<f64, M>>,
    x: SVector<f64, N>,
    p: SMatrix<f64, N, N>,
    rng: ChaCha8Rng,
    innovation: Option<Innovation<M>>,
    _input: std::marker::PhantomData<[f64; U]>,
}

impl<Mdl: Model<N, M, U>, const N: usize, const M: usize, const U: usize> Enkf<Mdl, N, M, U> {
    /// Registry name.
    pub const NAME: &'static str = "enkf";

    /// An EnKF of `params.members` members drawn from `N(x0, p0)` with `rng`.
    pub fn new(
        model: Mdl,
        params: EnkfParams,
        q: SMatrix<f64, N, N>,
        r: SMatrix<f64, M, M>,
        x0: SVector<f64, N>,
        p0: SMatrix<f64, N, N>,
        mut rng: ChaCha8Rng,
    ) -> Result<Self, EstimatorError> {
        check_start(&x0, &p0, &q, &r)?;
        if params.members < 2 {
            return Err(EstimatorError::InvalidParameter(format!(
                "EnKF needs at least 2 members (got {})",
                params.members
            )));
        }
        let sqrt = |what| EstimatorError::NotPositiveDefinite {
            stage: Stage::Init,
            what,
        };
        let q_sqrt = sqrt_psd(&q).ok_or(sqrt("process noise Q"))?;
        let r_sqrt = sqrt_psd(&r).ok_or(sqrt("measurement noise R"))?;
        let p0_sqrt = sqrt_psd(&p0).ok_or(sqrt("prior covariance"))?;
        let members: Vec<_> = (0..params.members)
            .map(|_| x0 + p0_sqrt * normals::<N>(&mut rng))
            .collect();
        let (x, p) = sample_moments(&members);
        if !(params.inflation.is_finite() && params.inflation > 0.0) {
            return Err(EstimatorError::InvalidParameter(format!(
                "EnKF inflation must be finite and > 0 (got {})",
                params.inflation
            )));
        }
        Ok(Self {
            model,
            q_sqrt,
            deterministic: q.iter().all(|v| *v == 0.0),
            inflation: params.inflation,
            r,
            r_sqrt,
            predicted: vec![SVector::zeros(); params.members],
            noise: vec![SVector::zeros(); params.members],
            members,
            x,
            p: symmetrise(&p),
            rng,
            innovation: None,
            _input: std::marker::PhantomData,
        })
    }

    fn refresh(&mut self, stage: Stage) -> Result<(), EstimatorError> {
        let (x, p) = sample_moments(&self.members);
        (self.x, self.p) = checked_ensemble_moments(stage, x, p, self.members.len())?;
        Ok(())
    }
}

impl<Mdl: Model<N, M, U>, const N: usize, const M: usize, const U: usize> Estimator<N, M, U>
    for Enkf<Mdl, N, M, U>
{
    fn name(&self) -> &str {
        Self::NAME
    }

    fn predict(&mut self, u: &SVector<f64, U>) -> Result<(), EstimatorError> {
        let moments = propagate(
            &self.model,
            &mut self.members,
            &mut self.noise,
            &self.q_sqrt,
            self.deterministic,
            &mut self.rng,
            u,
        );
        self.innovation = None;
        let (x, p) = moments.unbiased();
        (self.x, self.p) = checked_ensemble_moments(Stage::Predict, x, p, self.members.len())?;
        Ok(())
    }

    fn update_masked(
        &mut self,
        z: &SVector<f64, M>,
        present: &[bool; M],
    ) -> Result<Innovation<M>, EstimatorError> {
        let count = self.members.len() as f64;
        let mut ybar = SVector::<f64, M>::zeros();
        for (y, x) in self.predicted.iter_mut().zip(&self.members) {
            *y = self.model.measure(x);
            zero_missing(present, y);
            ybar += *y;
        }
        ybar /= count;
        let mut pyy = SMatrix::<f64, M, M>::zeros();
        let mut pxy = SMatrix::<f64, N, M>::zeros();
        for (y, x) in self.predicted.iter().zip(&self.members) {
            let dy = y - ybar;
            pyy.ger(1.0, &dy, &dy, 1.0);
            pxy.ger(1.0, &(x - self.x), &dy, 1.0);
        }
        let (pyy, pxy) = (pyy / (count - 1.0), pxy / (count - 1.0));
        let mut r = self.r;
        let mut nu = z - ybar;
        mask_innovation(present, &mut nu, &mut r);
        let s = symmetrise(&(pyy + r));
        let gain = kalman_gain(&pxy, &s)?;
        let mut zm = *z;
        zero_missing(present, &mut zm);
        for (x, y) in self.members.iter_mut().zip(&self.predicted) {
            let mut perturbed = zm + self.r_sqrt * normals::<M>(&mut self.rng);
            zero_missing(present, &mut perturbed);
            *x += gain * (perturbed - y);
        }
        if self.inflation != 1.0 {
            inflate(&mut self.members, self.inflation);
        }
        self.refresh(Stage::Update)?;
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

/// `enkf`: [`Enkf`]; parameter `members` (default 100).
#[derive(Debug, Clone, Copy)]
pub struct EnkfDef;

impl EstimatorDef for EnkfDef {
    const NAME: &'static str = "enkf";
    const SUMMARY: &'static str = "stochastic ensemble Kalman filter (perturbed observations)";
    const PARAMS: &'static [&'static str] = &["members", "inflation"];
    type Params = EnkfParams;

    fn parse(p: &mut ParamReader<'_>, _n: usize) -> Result<EnkfParams, ParamError> {
        Ok(EnkfParams {
            members: member_count(p, "members", EnkfParams::default().members)?,
            inflation: crate::ekf::inflation(p)?,
        })
    }

    fn build<Mdl, const N: usize, const M: usize, const U: usize>(
        params: &EnkfParams,
        ctx: &BuildContext<'_, Mdl, N, M, U>,
    ) -> Result<Boxed<N, M, U>, EstimatorError>
    where
        Mdl: Model<N, M, U> + Clone + 'static,
    {
        Ok(Box::new(Enkf::new(
            ctx.model.clone(),
            *params,
            ctx.q,
            ctx.r,
            ctx.prior_mean,
            ctx.prior_cov,
            estimator_rng(ctx.seed, ctx.label),
        )?))
    }
}

/// `xᵢ ← x̄ + λ·(xᵢ − x̄)`: the anomalies multiplied by `λ` about their mean.
pub(crate) fn inflate<const N: usize>(members: &mut [SVector<f64, N>], lambda: f64) {
    let mean = members.iter().sum::<SVector<f64, N>>() / members.len() as f64;
    for x in members {
        *x = mean + (*x - mean) * lambda;
    }
}

/// A member or particle count from 2 to 10⁷.
pub(crate) fn member_count(
    p: &ParamReader<'_>,
    key: &str,
    default: usize,
) -> Result<usize, ParamError> {
    match p.count(key)? {
        None => Ok(default),
        Some(v) if (2..=10_000_000).contains(&v) => Ok(v as usize),
        Some(v) => Err(ParamError::new(
            key,
            format!("{v} is not allowed: a whole number from 2 to 10000000"),
        )),
    }
}
