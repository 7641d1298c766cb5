//! `pf`: a regularised particle filter with progressive correction (Musso,
//! Oudjane & Le Gland 2001; Oudjane & Musso 2000), or the plain bootstrap
//! filter (Gordon, Salmond & Smith 1993) as `scheme: bootstrap`.

use crate::enkf::member_count;
use crate::ensemble::{
    RunningMoments, checked_moments, estimator_rng, fill_normals, normals, sample_moments,
    sqrt_psd, weighted_moments,
};
use crate::registry::{Boxed, BuildContext, EstimatorDef, ParamError, ParamReader};
use crate::{
    Estimator, EstimatorError, Innovation, Stage, check_start, innovation_cholesky,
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
    /// Bootstrap only: resample when the ESS is at most `ner·N_p` (DAPPER's
    /// `NER`). Default 1: after every update.
    pub ner: f64,
    /// Bootstrap only: after a resampling, each duplicated particle is
    /// jittered by `reg·N_p^(−1/(n+4))·D·ε`, `D·Dᵀ` the weighted covariance
    /// before it (DAPPER's `reg`, Scott's bandwidth). Default 0: no jitter.
    pub reg: f64,
}

impl Default for PfParams {
    fn default() -> Self {
        Self {
            particles: 1_000,
            scheme: PfScheme::Regularised,
            stages: 5,
            ner: 1.0,
            reg: 0.0,
        }
    }
}

/// At most this many trial exponents per stage (each a pass of `N_p`
/// exponentials); as many halvings would pin it to `2⁻¹²` of the remainder.
const MAX_TRIALS: u32 = 12;

/// A stage's exponent is accepted once its ESS is within this fraction above
/// `N_p/2` (or the bracket has shrunk to `2⁻¹²` of the remaining exponent).
const ESS_TOLERANCE: f64 = 0.01;

/// The bootstrap filter's jitter treats the weights as degenerate when the
/// largest is within this of 1 (DAPPER's `weight_degeneracy`, `prec`).
const DEGENERATE: f64 = 1e-10;

/// `X(r) = (1 − r² + √(1 − r²))/(2r²)`: the `x = λs` at which a Gaussian
/// likelihood `e^{−λs·ε²}`, `ε ~ N(0, 1)`, leaves uniformly weighted particles
/// the fraction `r = √(1 + 4x)/(1 + 2x)` of their ESS (as the particles grow
/// many: `E[e^{−xε²}]²/E[e^{−2xε²}]`); the inverse of that map, solved as a
/// quadratic in `x`. `r ≥ 1` gives 0.
fn gaussian_sharpness(r: f64) -> f64 {
    let r = r.min(1.0);
    let q = 1.0 - r * r;
    (q + q.sqrt()) / (2.0 * r * r)
}

/// The particle filter. `N_p` particles `xᵢ` with weights `wᵢ` start as draws
/// from `N(x̂₀, P₀)`, weights `1/N_p`.
///
/// ```text
/// predict:  xᵢ ← f(xᵢ, u) + chol(Q)·εᵢ
/// update:   ℓᵢ = −½·(z − h(xᵢ))ᵀ R⁻¹ (z − h(xᵢ))         (components that arrived)
///           regularised: remaining exponent a = 1; for stage s = 1…S:
///             λ = a if ESS(w·e^{a·ℓ}) ≥ N_p/2 or s = S, else a λ < a with
///                 N_p/2 ≤ ESS(w·e^{λ·ℓ}) ≤ 1.01·N_p/2 (Illinois regula falsi
///                 on X(ESS(λ)/ESS(0)), see below);       ESS(w) = 1/Σwᵢ² (normalised)
///             wᵢ ∝ wᵢ·e^{λ·ℓᵢ};  a ← a − λ
///             unless this was the last stage and ESS ≥ N_p/2:
///               D = chol(Σ wᵢ(xᵢ − x̄)(xᵢ − x̄)ᵀ), systematic resampling, wᵢ = 1/N_p,
///               xᵢ ← xᵢ + h·D·εᵢ,  h = (4/(N_p(n+2)))^{1/(n+4)}
///           bootstrap: wᵢ ∝ wᵢ·e^{ℓᵢ}, then systematic resampling, no jitter;
///             with `ner` < 1 only when ESS ≤ ner·N_p, and with `reg` > 0 each
///             duplicate xᵢ ← xᵢ + reg·N_p^(−1/(n+4))·D·εᵢ, D·Dᵀ = Σwᵢ(xᵢ − x̄)(xᵢ − x̄)ᵀ/(1 − Σwᵢ²)
///             before resampling (DAPPER's `PartFilt(NER, reg)`: what keeps the
///             cloud alive in a model with no process noise)
/// ```
///
/// The reported state and covariance are the weighted mean and covariance
/// `Σwᵢ(xᵢ − x̄)(xᵢ − x̄)ᵀ`, so NEES is defined. The innovation (and NIS) uses
/// the predicted moments of the particles' readings: `ẑ = Σwᵢh(xᵢ)` and
/// `S = Σwᵢ(h(xᵢ) − ẑ)(h(xᵢ) − ẑ)ᵀ + R`, before the likelihood is applied.
///
/// Draws come from the estimator's own stream ([`crate::estimator_rng`]): `N_p·n`
/// normals per predict (none when `Q = 0`), and per resampling one uniform and (regularised)
/// `N_p·n` normals. Buffers are allocated at construction; no step allocates.
#[derive(Debug, Clone)]
pub struct Pf<Mdl, const N: usize, const M: usize, const U: usize = 1> {
    model: Mdl,
    params: PfParams,
    q_sqrt: SMatrix<f64, N, N>,
    /// `Q = 0`: the predict draws no noise.
    deterministic: bool,
    r: SMatrix<f64, M, M>,
    particles: Vec<SVector<f64, N>>,
    weights: Vec<f64>,
    loglik: Vec<f64>,
    /// Each particle's predicted reading `h(xᵢ)` (missing components 0).
    readings: Vec<SVector<f64, M>>,
    trial: Vec<f64>,
    best: Vec<f64>,
    /// Resampling's target buffer, and the draws `εᵢ` of a predict or a jitter.
    scratch: Vec<SVector<f64, N>>,
    x: SVector<f64, N>,
    p: SMatrix<f64, N, N>,
    rng: ChaCha8Rng,
    innovation: Option<Innovation<M>>,
    resamplings: u64,
    /// Passes of `N_p` exponentials spent searching for stage exponents.
    trials: u64,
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
            deterministic: q.iter().all(|v| *v == 0.0),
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
            trials: 0,
            _input: std::marker::PhantomData,
        };
        pf.refresh(Stage::Init)?;
        Ok(pf)
    }

    /// How many times the cloud has been resampled so far.
    pub fn resamplings(&self) -> u64 {
        self.resamplings
    }

    /// How many trial exponents the root search has evaluated so far (each a
    /// pass of `N_p` exponentials; the whole-remainder trial of each stage is
    /// not counted).
    pub fn exponent_trials(&self) -> u64 {
        self.trials
    }

    /// The particles and their weights.
    pub fn cloud(&self) -> (&[SVector<f64, N>], &[f64]) {
        (&self.particles, &self.weights)
    }

    fn refresh(&mut self, stage: Stage) -> Result<(), EstimatorError> {
        let (x, p) = weighted_moments(&self.particles, &self.weights);
        (self.x, self.p) = checked_moments(stage, x, p)?;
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

    /// Systematic resampling (one uniform): the particles become copies of
    /// the old ones, in order, weights `1/N_p`. With `sources`, `trial[i]`
    /// is the index particle `i` was copied from (as `f64`).
    fn systematic(&mut self, sources: bool) {
        let n = self.particles.len();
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
            if sources {
                self.trial[i] = j as f64;
            }
        }
        std::mem::swap(&mut self.particles, &mut self.scratch);
        self.weights.fill(step);
        self.resamplings += 1;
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
        self.systematic(false);
        if jitter {
            let h = (4.0 / (n as f64 * (N as f64 + 2.0))).powf(1.0 / (N as f64 + 4.0));
            let hd = d * h;
            fill_normals(&mut self.rng, &mut self.scratch);
            for (x, e) in self.particles.iter_mut().zip(&self.scratch) {
                *x += hd * e;
            }
        }
        Ok(())
    }

    /// Systematic resampling, then each particle that is a copy of another
    /// (its source index shared with a neighbour's) jittered by
    /// `reg·N_p^(−1/(n+4))·D·εᵢ`, `D` a square root of the unbiased weighted
    /// covariance before resampling. When one particle holds all the weight
    /// (`1 − max wᵢ < 1e-10`, [`DEGENERATE`]) that covariance is 0 and the
    /// cloud would become one point for good, since the model adds no noise;
    /// the unweighted sample covariance is used instead (DAPPER's `raw_C12`).
    fn resample_jitter_duplicates(&mut self, reg: f64) -> Result<(), EstimatorError> {
        let n = self.particles.len();
        let top = self.weights.iter().copied().fold(0.0, f64::max);
        let cov = if 1.0 - top < DEGENERATE {
            sample_moments(&self.particles).1
        } else {
            let (_, cov) = weighted_moments(&self.particles, &self.weights);
            let w2: f64 = self.weights.iter().map(|w| w * w).sum();
            if w2 < 1.0 { cov / (1.0 - w2) } else { cov }
        };
        let d = sqrt_psd(&symmetrise(&cov)).ok_or(EstimatorError::NonFinite {
            stage: Stage::Update,
            what: "particle covariance",
        })?;
        let hd = d * (reg * (n as f64).powf(-1.0 / (N as f64 + 4.0)));
        self.systematic(true);
        for i in 0..n {
            let dup = (i > 0 && self.trial[i - 1] == self.trial[i])
                || (i + 1 < n && self.trial[i + 1] == self.trial[i]);
            if dup {
                self.particles[i] += hd * normals::<N>(&mut self.rng);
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

    /// A stage's exponent when the whole remainder `a` would drop the ESS
    /// below `half` (`ess_a`): a `λ ∈ [0, a)` whose ESS is at least `half` and
    /// at most `(1 + ESS_TOLERANCE)·half`, or the largest feasible one tried
    /// once the bracket is `2⁻¹²·a` wide or `MAX_TRIALS` were spent. The
    /// weights become those of `λ` (normalised) and `λ` is returned.
    ///
    /// Regula falsi with the Illinois modification (Dowell & Jarratt 1971) on
    /// `ψ(λ) = X(ESS(λ)/ESS(0))`, where `X(r) = (1 − r² + √(1 − r²))/(2r²)`
    /// inverts the ESS of a Gaussian likelihood: for uniform weights and
    /// `ℓ = −s·ε²`, `ε ~ N(0, 1)`, `ESS(λ)/ESS(0) → √(1 + 4λs)/(1 + 2λs)` as
    /// the particles grow many, so `ψ(λ) = λs` is a straight line through 0
    /// (`tests`). The root `ψ(λ) = X(half/ESS(0))` is bracketed by 0, where
    /// `ψ = 0` and the ESS is at least `half` (each update leaves it there,
    /// by resampling or not), and `a`, whose ESS the caller has. The first
    /// secant therefore needs no new pass, and where the likelihood is close
    /// to Gaussian it lands within the tolerance at once; elsewhere Illinois
    /// (halving the stale end's residual when the same end moves twice)
    /// converges superlinearly, where bisection gains one bit per pass of
    /// `N_p` exponentials. The trial weights of the best feasible `λ` are
    /// kept, so none is computed twice.
    fn stage_exponent(&mut self, a: f64, ess_a: f64, half: f64) -> f64 {
        let ess0 = self.ess();
        let psi = |ess: f64| gaussian_sharpness(ess / ess0);
        let target = psi(half);
        // Residuals `target − ψ`: ≥ 0 exactly where the ESS is ≥ half.
        let (mut lo, mut hi) = (0.0, a);
        let (mut g_lo, mut g_hi) = (target, target - psi(ess_a));
        // `best` holds the weights at `lo`: at first the current ones.
        self.best.copy_from_slice(&self.weights);
        let mut best_sum: f64 = self.best.iter().sum();
        let mut moved = 0i8; // +1: lo moved last, −1: hi moved last
        for _ in 0..MAX_TRIALS {
            if hi - lo <= a * f64::powi(2.0, -12) {
                break;
            }
            let secant = lo + g_lo * (hi - lo) / (g_lo - g_hi);
            // Strictly inside the bracket (the secant can fall on an end when
            // one residual dwarfs the other, or be NaN if one is infinite).
            let lambda = if secant > lo && secant < hi {
                secant
            } else {
                0.5 * (lo + hi)
            };
            let (sum, ess) = self.trial(lambda);
            self.trials += 1;
            if ess >= half {
                lo = lambda;
                g_lo = target - psi(ess);
                best_sum = sum;
                std::mem::swap(&mut self.trial, &mut self.best);
                if ess <= (1.0 + ESS_TOLERANCE) * half {
                    break;
                }
                if moved == 1 {
                    g_hi *= 0.5;
                }
                moved = 1;
            } else {
                hi = lambda;
                g_hi = target - psi(ess);
                if moved == -1 {
                    g_lo *= 0.5;
                }
                moved = -1;
            }
        }
        std::mem::swap(&mut self.trial, &mut self.best);
        self.accept_trial(best_sum);
        lo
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
            // last stage); else the root search.
            let (whole_sum, whole_ess) = self.trial(remaining);
            let mut last = stage == self.params.stages || whole_ess >= half;
            let lambda = if last {
                self.accept_trial(whole_sum);
                remaining
            } else {
                self.stage_exponent(remaining, whole_ess, half)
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
        let mut moments = RunningMoments::new();
        self.model.transition_all(&mut self.particles, u);
        if self.deterministic {
            // A deterministic model: no process noise to draw.
            for (x, w) in self.particles.iter().zip(&self.weights) {
                moments.add(x, *w);
            }
        } else {
            fill_normals(&mut self.rng, &mut self.scratch);
            for ((x, e), w) in self
                .particles
                .iter_mut()
                .zip(&self.scratch)
                .zip(&self.weights)
            {
                *x += self.q_sqrt * e;
                moments.add(x, *w);
            }
        }
        self.innovation = None;
        let (x, p) = moments.weighted();
        (self.x, self.p) = checked_moments(Stage::Predict, x, p)?;
        Ok(())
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
                let n = self.particles.len() as f64;
                if self.params.ner >= 1.0 || self.ess() <= self.params.ner * n {
                    if self.params.reg > 0.0 {
                        self.resample_jitter_duplicates(self.params.reg)?;
                    } else {
                        self.resample(false)?;
                    }
                }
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
/// (`regularised` | `bootstrap`), `stages` (default 5), and for the bootstrap
/// `ner` (default 1) and `reg` (default 0).
#[derive(Debug, Clone, Copy)]
pub struct PfDef;

impl EstimatorDef for PfDef {
    const NAME: &'static str = "pf";
    const SUMMARY: &'static str =
        "particle filter: regularised with progressive correction, or scheme: bootstrap";
    const PARAMS: &'static [&'static str] = &["particles", "scheme", "stages", "ner", "reg"];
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
        let ner = match p.number("ner")? {
            None => d.ner,
            Some(v) if v > 0.0 && v <= 1.0 => v,
            Some(v) => {
                return Err(ParamError::new(
                    "ner",
                    format!("{v} is not allowed: a fraction of the particles, 0 < ner ≤ 1"),
                ));
            }
        };
        let reg = match p.number("reg")? {
            None => d.reg,
            Some(v) if v.is_finite() && v >= 0.0 => v,
            Some(v) => {
                return Err(ParamError::new(
                    "reg",
                    format!("{v} is not allowed: a finite bandwidth factor ≥ 0"),
                ));
            }
        };
        if scheme != PfScheme::Bootstrap {
            for key in ["ner", "reg"] {
                if p.value(key).is_some() {
                    return Err(ParamError::new(
                        key,
                        format!(
                            "`{key}` applies to scheme: bootstrap only (the regularised scheme resamples and jitters by its own rule)"
                        ),
                    ));
                }
            }
        }
        Ok(PfParams {
            particles: member_count(p, "particles", d.particles)?,
            scheme,
            stages,
            ner,
            reg,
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

#[cfg(test)]
mod tests {
    use super::*;
    use estlab_model::LinearModel;
    use nalgebra::{Matrix1, Matrix2, Vector2};
    use rand::SeedableRng;

    /// A filter whose weights and log-likelihoods the test sets directly.
    fn filter(n: usize) -> Pf<LinearModel<2, 1>, 2, 1> {
        let model = LinearModel {
            a: Matrix2::identity(),
            b: Vector2::zeros(),
            c: SMatrix::<f64, 1, 2>::new(1.0, 0.0),
            dt: 0.02,
        };
        let params = PfParams {
            particles: n,
            ..PfParams::default()
        };
        Pf::new(
            model,
            params,
            Matrix2::identity() * 1e-4,
            Matrix1::new(1e-2),
            Vector2::zeros(),
            Matrix2::identity(),
            ChaCha8Rng::seed_from_u64(1),
        )
        .unwrap()
    }

    /// ESS of `wᵢ·e^{λℓᵢ}` by direct summation, independent of `trial`.
    fn ess_at(w: &[f64], l: &[f64], lambda: f64) -> f64 {
        let v: Vec<f64> = w
            .iter()
            .zip(l)
            .map(|(w, l)| w * (lambda * l).exp())
            .collect();
        let s1: f64 = v.iter().sum();
        s1 * s1 / v.iter().map(|v| v * v).sum::<f64>()
    }

    #[test]
    fn stage_exponent_lands_just_above_half_the_particles_in_few_passes() {
        // Sharp likelihoods (ℓ spread over hundreds of nats, as after the kick)
        // and mild ones, on uniform and on uneven weights.
        for (k, (spread, uneven)) in [(400.0, false), (40.0, true), (4.0, false), (2.5, true)]
            .into_iter()
            .enumerate()
        {
            let n = 1_000;
            let mut f = filter(n);
            let mut rng = ChaCha8Rng::seed_from_u64(10 + k as u64);
            let mut l: Vec<f64> = (0..n)
                .map(|_| -spread * normals::<1>(&mut rng)[0].powi(2))
                .collect();
            let top = l.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            l.iter_mut().for_each(|v| *v -= top);
            let mut w: Vec<f64> = (0..n)
                .map(|i| if uneven { 1.0 + (i % 3) as f64 } else { 1.0 })
                .collect();
            let total: f64 = w.iter().sum();
            w.iter_mut().for_each(|v| *v /= total);
            let half = n as f64 / 2.0;
            let ess_one = ess_at(&w, &l, 1.0);
            assert!(ess_one < half, "case {k}: the whole exponent is feasible");
            f.weights.copy_from_slice(&w);
            f.loglik.copy_from_slice(&l);
            let lambda = f.stage_exponent(1.0, ess_one, half);
            // The independent check: the root by 200 bisections on `ess_at`.
            let (mut lo, mut hi) = (0.0, 1.0);
            for _ in 0..200 {
                let mid = 0.5 * (lo + hi);
                if ess_at(&w, &l, mid) >= half {
                    lo = mid
                } else {
                    hi = mid
                }
            }
            let ess = ess_at(&w, &l, lambda);
            assert!(
                ess >= half && ess <= 1.01 * half,
                "case {k}: λ {lambda} has ESS {ess}"
            );
            assert!(lambda <= lo, "case {k}: λ {lambda} beyond the root {lo}");
            // The weights are those of λ, normalised.
            let v: Vec<f64> = w
                .iter()
                .zip(&l)
                .map(|(w, l)| w * (lambda * l).exp())
                .collect();
            let s: f64 = v.iter().sum();
            for (a, b) in f.weights.iter().zip(&v) {
                assert!((a - b / s).abs() <= 1e-15, "case {k}: {a} vs {}", b / s);
            }
            assert!(
                (1.0 / f.weights.iter().map(|w| w * w).sum::<f64>() - ess).abs() < 1e-9 * ess,
                "case {k}"
            );
            // The bisection this replaced took 12 passes on every case.
            assert!(
                f.exponent_trials() <= 4,
                "case {k}: {} trials",
                f.exponent_trials()
            );
        }
    }

    #[test]
    fn gaussian_sharpness_inverts_the_ess_of_a_gaussian_likelihood() {
        // Closed form: r(x) = √(1 + 4x)/(1 + 2x), and X(r(x)) = x.
        for x in [0.0, 1e-3, 0.5, 3.23, 40.0] {
            let r = (1.0f64 + 4.0 * x).sqrt() / (1.0 + 2.0 * x);
            assert!((gaussian_sharpness(r) - x).abs() <= 1e-9 * (1.0 + x), "{x}");
        }
        assert_eq!(gaussian_sharpness(1.5), 0.0);
        // Against sampled particles: 10⁶ uniform weights, ℓ = −s·ε². The ESS
        // ratio of N draws estimates r to O(1/√N), so ψ/λ = s to a few ‰.
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (n, s) = (1_000_000, 7.0);
        let l: Vec<f64> = (0..n)
            .map(|_| -s * normals::<1>(&mut rng)[0].powi(2))
            .collect();
        let w = vec![1.0 / n as f64; n];
        for lambda in [0.05, 0.2, 0.5] {
            let r = ess_at(&w, &l, lambda) / n as f64;
            let psi = gaussian_sharpness(r);
            assert!(
                (psi / lambda / s - 1.0).abs() < 0.01,
                "λ {lambda}: ψ/λ = {}",
                psi / lambda
            );
        }
    }

    #[test]
    fn jitter_after_degenerate_weights_uses_the_unweighted_spread() {
        // All the weight on particle 0 of a cloud spread on a 2-D grid: every
        // particle becomes a copy of it, and each copy is jittered with
        // reg·h·D, D·Dᵀ the cloud's unweighted sample covariance (DAPPER's
        // `raw_C12` on degenerate weights). The weighted covariance is 0, so
        // without the rule the cloud would be one point.
        let n = 4000;
        let mut f = filter(n);
        for (i, x) in f.particles.iter_mut().enumerate() {
            *x = Vector2::new((i % 50) as f64 * 0.1, (i / 50) as f64 * 0.02);
        }
        let (_, cloud) = sample_moments(&f.particles);
        f.weights.fill(0.0);
        f.weights[0] = 1.0;
        let reg = 0.9;
        f.resample_jitter_duplicates(reg).unwrap();
        let h = reg * (n as f64).powf(-1.0 / 6.0);
        let (mean, jittered) = sample_moments(&f.particles);
        // The copies sit about particle 0 (at the origin) with covariance
        // h²·cloud: each entry within 6 standard errors of n draws.
        for (i, j) in [(0, 0), (1, 1), (0, 1)] {
            let want = h * h * cloud[(i, j)];
            let se = h * h * (cloud[(i, i)] * cloud[(j, j)]).sqrt() * (2.0 / n as f64).sqrt();
            assert!(
                (jittered[(i, j)] - want).abs() < 6.0 * se,
                "cov[{i}{j}] {} against h²·C {want} (se {se})",
                jittered[(i, j)]
            );
        }
        let se_mean = h * cloud[(0, 0)].sqrt() / (n as f64).sqrt();
        assert!(mean.norm() < 6.0 * se_mean * 2f64.sqrt(), "mean {mean}");
    }
}
