//! `pf`: a regularised particle filter with progressive correction (Musso,
//! Oudjane & Le Gland 2001; Oudjane & Musso 2000), or the plain bootstrap
//! filter (Gordon, Salmond & Smith 1993) as `scheme: bootstrap`.

use crate::enkf::member_count;
use crate::ensemble::{estimator_rng, normals, sqrt_psd, weighted_moments};
use crate::registry::{Boxed, BuildContext, EstimatorDef, ParamError, ParamReader};
use crate::{
    Estimator, EstimatorError, Innovation, Stage, check_start, check_state, innovation_cholesky,
    mask_innovation, symmetrise, zero_missing,
};
use estlab_model::Model;
use nalgebra::{Cholesky, Const, SMatrix, SVector};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardUniform};

/// How a reading's likelihood is applied.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PfScheme {
    /// Progressive correction in at most `stages` stages, systematic resampling
    /// and a Gaussian-kernel jitter after each (the default).
    Regularised,
    /// Gordon's bootstrap filter: the whole likelihood at once, systematic
    /// resampling after every update, no jitter.
    Bootstrap,
}

/// The particle filter's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PfParams {
    /// Particles (≥ 2). Default 1,000.
    pub particles: usize,
    /// Default [`PfScheme::Regularised`].
    pub scheme: PfScheme,
    /// At most this many correction stages (≥ 1). Default 5.
    pub stages: u32,
}

impl Default for PfParams {
    fn default() -> Self {
        Self {
            particles: 1_000,
            scheme: PfScheme::Regularised,
            stages: 5,
        }
    }
}

/// Bisection steps for a stage's exponent: to `2⁻¹²` of the remaining
/// exponent (each step is a pass of `N` exponentials; finer changes nothing
/// measurable).
const BISECTION_STEPS: u32 = 12;

/// The particle filter. `N_p` particles `xᵢ` with weights `wᵢ` start as draws
/// from `N(x̂₀, P₀)`, weights `1/N_p`.
///
/// ```text
/// predict:  xᵢ ← f(xᵢ, u) + chol(Q)·εᵢ
/// update:   ℓᵢ = −½·(z − h(xᵢ))ᵀ R⁻¹ (z − h(xᵢ))         (components that arrived)
///           regularised: remaining exponent a = 1; for stage s = 1…S:
///             λ = a if ESS(w·e^{a·ℓ}) ≥ N_p/2 or s = S, else the largest λ ≤ a
///                 with ESS(w·e^{λ·ℓ}) ≥ N_p/2 (bisection);     ESS(w) = 1/Σwᵢ² (normalised)
///             wᵢ ∝ wᵢ·e^{λ·ℓᵢ};  a ← a − λ
///             unless this was the last stage and ESS ≥ N_p/2:
///               D = chol(Σ wᵢ(xᵢ − x̄)(xᵢ − x̄)ᵀ), systematic resampling, wᵢ = 1/N_p,
///               xᵢ ← xᵢ + h·D·εᵢ,  h = (4/(N_p(n+2)))^{1/(n+4)}
///           bootstrap: wᵢ ∝ wᵢ·e^{ℓᵢ}, then systematic resampling, no jitter.
/// ```
///
/// The reported state and covariance are the weighted mean and covariance
/// `Σwᵢ(xᵢ − x̄)(xᵢ − x̄)ᵀ`, so NEES is defined. The innovation (and NIS) uses
/// the predicted moments of the particles' readings: `ẑ = Σwᵢh(xᵢ)` and
/// `S = Σwᵢ(h(xᵢ) − ẑ)(h(xᵢ) − ẑ)ᵀ + R`, before the likelihood is applied.
///
/// Draws come from the estimator's own stream ([`crate::estimator_rng`]): `N_p·n`
/// normals per predict, and per resampling one uniform and (regularised)
/// `N_p·n` normals. Buffers are allocated at construction; no step allocates.
#[derive(Debug, Clone)]
pub struct Pf<Mdl, const N: usize, const M: usize, const U: usize = 1> {
    model: Mdl,
    params: PfParams,
    q_sqrt: SMatrix<f64, N, N>,
    r: SMatrix<f64, M, M>,
    particles: Vec<SVector<f64, N>>,
    weights: Vec<f64>,
    loglik: Vec<f64>,
    /// Each particle's predicted reading `h(xᵢ)` (missing components 0).
    readings: Vec<SVector<f64, M>>,
    trial: Vec<f64>,
    best: Vec<f64>,
    scratch: Vec<SVector<f64, N>>,
    x: SVector<f64, N>,
    p: SMatrix<f64, N, N>,
    rng: ChaCha8Rng,
    innovation: Option<Innovation<M>>,
    resamplings: u64,
    _input: std::marker::PhantomData<[f64; U]>,
}

impl<Mdl: Model<N, M, U>, const N: usize, const M: usize, const U: usize> Pf<Mdl, N, M, U> {
    /// Registry name.
    pub const NAME: &'static str = "pf";

    /// A particle filter of `params.particles` particles drawn from `N(x0, p0)`.
    pub fn new(
        model: Mdl,
        params: PfParams,
        q: SMatrix<f64, N, N>,
        r: SMatrix<f64, M, M>,
        x0: SVector<f64, N>,
        p0: SMatrix<f64, N, N>,
        mut rng: ChaCha8Rng,
    ) -> Result<Self, EstimatorError> {
        check_start(&x0, &p0, &q, &r)?;
        if params.particles < 2 || params.stages == 0 {
            return Err(EstimatorError::InvalidParameter(format!(
                "the particle filter needs at least 2 particles and 1 stage (got {params:?})"
            )));
        }
        let sqrt = |what| EstimatorError::NotPositiveDefinite {
            stage: Stage::Init,
            what,
        };
        let q_sqrt = sqrt_psd(&q).ok_or(sqrt("process noise Q"))?;
        let p0_sqrt = sqrt_psd(&p0).ok_or(sqrt("prior covariance"))?;
        let n = params.particles;
        let particles: Vec<_> = (0..n)
            .map(|_| x0 + p0_sqrt * normals::<N>(&mut rng))
            .collect();
        let mut pf = Self {
            model,
            params,
            q_sqrt,
            r,
            scratch: particles.clone(),
            particles,
            weights: vec![1.0 / n as f64; n],
            loglik: vec![0.0; n],
            readings: vec![SVector::zeros(); n],
            trial: vec![0.0; n],
            best: vec![0.0; n],
            x: x0,
            p: p0,
            rng,
            innovation: None,
            resamplings: 0,
            _input: std::marker::PhantomData,
        };
        pf.refresh(Stage::Init)?;
        Ok(pf)
    }

    /// How many times the cloud has been resampled so far.
    pub fn resamplings(&self) -> u64 {
        self.resamplings
    }

    /// The particles and their weights.
    pub fn cloud(&self) -> (&[SVector<f64, N>], &[f64]) {
        (&self.particles, &self.weights)
    }

    fn refresh(&mut self, stage: Stage) -> Result<(), EstimatorError> {
        let (x, p) = weighted_moments(&self.particles, &self.weights);
        let p = symmetrise(&p);
        check_state(stage, &x, &p)?;
        self.x = x;
        self.p = p;
        Ok(())
    }

    /// Fills `trial` with the unnormalised weights `vᵢ = wᵢ·e^{λℓᵢ}` (`ℓ`
    /// shifted so that its maximum is 0) and returns `(Σvᵢ, (Σvᵢ)²/Σvᵢ²)`: their
    /// sum and the ESS they would have normalised.
    fn trial(&mut self, lambda: f64) -> (f64, f64) {
        let (mut s1, mut s2) = (0.0, 0.0);
        for ((v, w), l) in self.trial.iter_mut().zip(&self.weights).zip(&self.loglik) {
            *v = w * (lambda * l).exp();
            s1 += *v;
            s2 += *v * *v;
        }
        (s1, s1 * s1 / s2)
    }

    /// The weights become `trial` normalised by its sum.
    fn accept_trial(&mut self, sum: f64) {
        for (w, v) in self.weights.iter_mut().zip(&self.trial) {
            *w = v / sum;
        }
    }

    /// Multiplies the weights by `e^{λℓᵢ}` and normalises them.
    fn reweight(&mut self, lambda: f64) {
        let (sum, _) = self.trial(lambda);
        self.accept_trial(sum);
    }

    fn ess(&self) -> f64 {
        1.0 / self.weights.iter().map(|w| w * w).sum::<f64>()
    }

    /// Systematic resampling (one uniform), then, if `jitter`, the kernel
    /// jitter `h·D·εᵢ` with `D` from the weighted covariance before resampling.
    fn resample(&mut self, jitter: bool) -> Result<(), EstimatorError> {
        let n = self.particles.len();
        let d = if jitter {
            let (_, cov) = weighted_moments(&self.particles, &self.weights);
            sqrt_psd(&symmetrise(&cov)).ok_or(EstimatorError::NonFinite {
                stage: Stage::Update,
                what: "particle covariance",
            })?
        } else {
            SMatrix::zeros()
        };
        let u0: f64 = StandardUniform.sample(&mut self.rng);
        let step = 1.0 / n as f64;
        let mut cumulative = self.weights[0];
        let mut j = 0;
        for i in 0..n {
            let target = (u0 + i as f64) * step;
            while cumulative < target && j + 1 < n {
                j += 1;
                cumulative += self.weights[j];
            }
            self.scratch[i] = self.particles[j];
        }
        std::mem::swap(&mut self.particles, &mut self.scratch);
        self.weights.fill(step);
        self.resamplings += 1;
        if jitter {
            let h = (4.0 / (n as f64 * (N as f64 + 2.0))).powf(1.0 / (N as f64 + 4.0));
            let hd = d * h;
            for x in self.particles.iter_mut() {
                *x += hd * normals::<N>(&mut self.rng);
            }
        }
        Ok(())
    }

    /// Each particle's log-likelihood of the reading `zm` (missing components
    /// 0, `chol` the masked `R`'s factor) where the particles are now.
    fn likelihoods(
        &mut self,
        zm: &SVector<f64, M>,
        present: &[bool; M],
        chol: &Cholesky<f64, Const<M>>,
    ) -> Result<(), EstimatorError> {
        self.measure_all(present);
        self.score(zm, chol)
    }

    /// `readings[i] = h(xᵢ)` with the missing components 0.
    fn measure_all(&mut self, present: &[bool; M]) {
        for (y, x) in self.readings.iter_mut().zip(&self.particles) {
            *y = self.model.measure(x);
            zero_missing(present, y);
        }
    }

    /// The log-likelihoods of `zm` from the stored `readings`, shifted so
    /// that the maximum over the particles with weight is 0.
    fn score(
        &mut self,
        zm: &SVector<f64, M>,
        chol: &Cholesky<f64, Const<M>>,
    ) -> Result<(), EstimatorError> {
        let mut best = f64::NEG_INFINITY;
        for ((y, w), l) in self
            .readings
            .iter()
            .zip(&self.weights)
            .zip(&mut self.loglik)
        {
            let e = zm - y;
            *l = -0.5 * e.dot(&chol.solve(&e));
            if *w > 0.0 {
                best = best.max(*l);
            }
        }
        if !best.is_finite() {
            return Err(EstimatorError::NonFinite {
                stage: Stage::Update,
                what: "particle likelihood",
            });
        }
        for l in self.loglik.iter_mut() {
            *l -= best;
        }
        Ok(())
    }

    /// The regularised scheme's stages. After a resampling the particles have
    /// moved (jitter), so the remaining exponent applies to their new
    /// likelihoods.
    fn correct_progressively(
        &mut self,
        zm: &SVector<f64, M>,
        present: &[bool; M],
        chol: &Cholesky<f64, Const<M>>,
    ) -> Result<(), EstimatorError> {
        let half = self.particles.len() as f64 / 2.0;
        let mut remaining = 1.0;
        for stage in 1..=self.params.stages {
            // The whole remaining exponent if it keeps ESS ≥ N/2 (or at the
            // last stage); else bisection, keeping the trial weights of the
            // largest feasible exponent so that no exponential is computed twice.
            let (whole_sum, whole_ess) = self.trial(remaining);
            let mut last = stage == self.params.stages || whole_ess >= half;
            let lambda = if last {
                self.accept_trial(whole_sum);
                remaining
            } else {
                let (mut lo, mut hi) = (0.0, remaining);
                std::mem::swap(&mut self.trial, &mut self.best);
                self.best.copy_from_slice(&self.weights);
                let mut best_sum: f64 = self.best.iter().sum();
                for _ in 0..BISECTION_STEPS {
                    let mid = 0.5 * (lo + hi);
                    let (sum, ess) = self.trial(mid);
                    if ess >= half {
                        lo = mid;
                        best_sum = sum;
                        std::mem::swap(&mut self.trial, &mut self.best);
                    } else {
                        hi = mid;
                    }
                }
                std::mem::swap(&mut self.trial, &mut self.best);
                self.accept_trial(best_sum);
                lo
            };
            if lambda >= remaining {
                last = true;
            }
            remaining -= lambda;
            if !last || self.ess() < half {
                self.resample(true)?;
            }
            if last {
                break;
            }
            self.likelihoods(zm, present, chol)?;
        }
        Ok(())
    }
}

impl<Mdl: Model<N, M, U>, const N: usize, const M: usize, const U: usize> Estimator<N, M, U>
    for Pf<Mdl, N, M, U>
{
    fn name(&self) -> &str {
        Self::NAME
    }

    fn predict(&mut self, u: &SVector<f64, U>) -> Result<(), EstimatorError> {
        for x in self.particles.iter_mut() {
            *x = self.model.transition(x, u) + self.q_sqrt * normals::<N>(&mut self.rng);
        }
        self.innovation = None;
        self.refresh(Stage::Predict)
    }

    fn update_masked(
        &mut self,
        z: &SVector<f64, M>,
        present: &[bool; M],
    ) -> Result<Innovation<M>, EstimatorError> {
        let mut r = self.r;
        let mut zm = *z;
        zero_missing(present, &mut zm);
        // Each particle's reading once: the predicted reading's moments (for
        // ν and S), then the particles' log-likelihoods.
        self.measure_all(present);
        let mut zhat = SVector::<f64, M>::zeros();
        for (y, w) in self.readings.iter().zip(&self.weights) {
            zhat += y * *w;
        }
        let mut pzz = SMatrix::<f64, M, M>::zeros();
        let mut nu = zm - zhat;
        mask_innovation(present, &mut nu, &mut r);
        for (y, w) in self.readings.iter().zip(&self.weights) {
            let dy = y - zhat;
            pzz.ger(*w, &dy, &dy, 1.0);
        }
        let s = symmetrise(&(pzz + r));
        let chol = innovation_cholesky(&r)?;
        self.score(&zm, &chol)?;
        match self.params.scheme {
            PfScheme::Regularised => self.correct_progressively(&zm, present, &chol)?,
            PfScheme::Bootstrap => {
                self.reweight(1.0);
                self.resample(false)?;
            }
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

/// `pf`: [`Pf`]; parameters `particles` (default 1000), `scheme`
/// (`regularised` | `bootstrap`), `stages` (default 5).
#[derive(Debug, Clone, Copy)]
pub struct PfDef;

impl EstimatorDef for PfDef {
    const NAME: &'static str = "pf";
    const SUMMARY: &'static str =
        "particle filter: regularised with progressive correction, or scheme: bootstrap";
    const PARAMS: &'static [&'static str] = &["particles", "scheme", "stages"];
    type Params = PfParams;

    fn parse(p: &mut ParamReader<'_>, _n: usize) -> Result<PfParams, ParamError> {
        let d = PfParams::default();
        let scheme = match p.string("scheme")?.as_deref() {
            None | Some("regularised") => PfScheme::Regularised,
            Some("bootstrap") => PfScheme::Bootstrap,
            Some(other) => {
                return Err(ParamError::new(
                    "scheme",
                    format!("\"{other}\" is not a scheme: regularised or bootstrap"),
                ));
            }
        };
        let stages = match p.count("stages")? {
            None => d.stages,
            Some(v) if (1..=50).contains(&v) => v as u32,
            Some(v) => {
                return Err(ParamError::new(
                    "stages",
                    format!("{v} is not allowed: a whole number from 1 to 50"),
                ));
            }
        };
        Ok(PfParams {
            particles: member_count(p, "particles", d.particles)?,
            scheme,
            stages,
        })
    }

    fn build<Mdl, const N: usize, const M: usize, const U: usize>(
        params: &PfParams,
        ctx: &BuildContext<'_, Mdl, N, M, U>,
    ) -> Result<Boxed<N, M, U>, EstimatorError>
    where
        Mdl: Model<N, M, U> + Clone + 'static,
    {
        Ok(Box::new(Pf::new(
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
