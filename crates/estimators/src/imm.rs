//! The interacting multiple model filter (Bar-Shalom, Li & Kirubarajan 2001,
//! §11.6.6): a bank of EKFs or UKFs of the same model that differ in `Q` (and
//! optionally `R`), switching between them by a Markov chain.
//!
//! The maths and the defaults: `docs/estimators.md`, "imm".

use crate::registry::{Boxed, BuildContext, EstimatorDef, ParamError, ParamReader, ParamValue};
use crate::{
    Ekf, Estimator, EstimatorError, Innovation, JacobianSource, Stage, Ukf, UkfParams, all_present,
    innovation_cholesky, scalar_innovation_covariance,
};
use estlab_model::Model;
use nalgebra::{DMatrix, DVector, SMatrix, SVector};
use std::fmt;

/// Which filter every mode of an [`Imm`] runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImmFilter {
    /// [`Ekf`] with the analytical Jacobian (`ekf-analytic`).
    EkfAnalytic,
    /// [`Ukf`] with the default Merwe parameters (`ukf`).
    Ukf,
}

/// One mode: its filter's `Q = q_scale · Q` and `R = r_scale · R` of the run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImmMode {
    /// Multiplies the run's filter `Q` (itself `q_scale · Q_true` of the entry).
    pub q_scale: f64,
    /// Multiplies the run's filter `R`.
    pub r_scale: f64,
}

impl ImmMode {
    /// A mode with `Q = q_scale · Q`, the run's `R`.
    pub fn q(q_scale: f64) -> Self {
        Self {
            q_scale,
            r_scale: 1.0,
        }
    }
}

/// The parameters of `imm`, validated ([`ImmParams::new`]).
#[derive(Debug, Clone, PartialEq)]
pub struct ImmParams {
    /// The filter every mode runs.
    pub filter: ImmFilter,
    /// The modes (at least one).
    pub modes: Vec<ImmMode>,
    /// The Markov transition matrix, `transition[i][j] = P(mode j now | mode i
    /// one step before)`: square, one row and column per mode, rows sum to 1.
    pub transition: Vec<Vec<f64>>,
    /// The mode probabilities at the start (sum to 1).
    pub initial: Vec<f64>,
}

/// Default modes: `q_scale` 0.5 (quiet) and 100 (manoeuvre), chosen on the
/// kick (`docs/estimators.md`, "imm"; `tools/imm_tradeoff.py`).
pub const DEFAULT_Q_SCALES: [f64; 2] = [0.5, 100.0];
/// Default transition matrix for the default modes.
pub const DEFAULT_TRANSITION: [[f64; 2]; 2] = [[0.9985, 0.0015], [0.1, 0.9]];

/// How far a row of the transition matrix (and the initial probabilities) may
/// sum from 1.
const SUM_TOLERANCE: f64 = 1e-9;

impl Default for ImmParams {
    /// Two `ekf-analytic` modes, `q_scale` 0.5 and 100, transition
    /// `[[0.9985, 0.0015], [0.1, 0.9]]`, starting at its stationary distribution.
    fn default() -> Self {
        Self::new(
            ImmFilter::EkfAnalytic,
            DEFAULT_Q_SCALES.iter().map(|q| ImmMode::q(*q)).collect(),
            DEFAULT_TRANSITION.iter().map(|r| r.to_vec()).collect(),
            None,
        )
        .expect("the default IMM parameters are valid")
    }
}

impl ImmParams {
    /// Validated parameters: at least one mode, every `q_scale`, `r_scale`
    /// finite and > 0; `transition` square with one row per mode, entries
    /// finite and ≥ 0, rows summing to 1 within 1e-9; `initial` (default: the
    /// transition matrix's stationary distribution, uniform if it has none or
    /// several) one entry per mode, ≥ 0, summing to 1 within 1e-9. The error
    /// names the offending field (`modes[1].q_scale`, `transition[0]`, …).
    pub fn new(
        filter: ImmFilter,
        modes: Vec<ImmMode>,
        transition: Vec<Vec<f64>>,
        initial: Option<Vec<f64>>,
    ) -> Result<Self, ParamError> {
        let k = modes.len();
        if k == 0 {
            return Err(ParamError::new(
                "modes",
                "is empty: at least one mode is required, e.g. [{ q_scale: 1 }, { q_scale: 100 }]",
            ));
        }
        for (i, m) in modes.iter().enumerate() {
            for (key, v) in [("q_scale", m.q_scale), ("r_scale", m.r_scale)] {
                if !(v.is_finite() && v > 0.0) {
                    return Err(ParamError::new(
                        format!("modes[{i}].{key}"),
                        format!("{v} is not allowed: a finite number > 0"),
                    ));
                }
            }
        }
        if transition.len() != k {
            return Err(ParamError::new(
                "transition",
                format!(
                    "has {} rows but there {}: a {k} × {k} matrix is required",
                    transition.len(),
                    modes_phrase(k)
                ),
            ));
        }
        for (i, row) in transition.iter().enumerate() {
            if row.len() != k {
                return Err(ParamError::new(
                    format!("transition[{i}]"),
                    format!(
                        "has {} entries but there {}: each row has one per mode",
                        row.len(),
                        modes_phrase(k)
                    ),
                ));
            }
            for (j, v) in row.iter().enumerate() {
                if !(v.is_finite() && *v >= 0.0) {
                    return Err(ParamError::new(
                        format!("transition[{i}][{j}]"),
                        format!("{v} is not allowed: a probability, finite and ≥ 0"),
                    ));
                }
            }
            let sum: f64 = row.iter().sum();
            if (sum - 1.0).abs() > SUM_TOLERANCE {
                return Err(ParamError::new(
                    format!("transition[{i}]"),
                    format!(
                        "sums to {sum}, not 1: row i holds P(next mode | mode i), which must \
                         sum to 1 (within {SUM_TOLERANCE:e})"
                    ),
                ));
            }
        }
        let initial = match initial {
            Some(p) => {
                if p.len() != k {
                    return Err(ParamError::new(
                        "initial",
                        format!(
                            "has {} entries but there {}: one probability per mode",
                            p.len(),
                            modes_phrase(k)
                        ),
                    ));
                }
                for (i, v) in p.iter().enumerate() {
                    if !(v.is_finite() && *v >= 0.0) {
                        return Err(ParamError::new(
                            format!("initial[{i}]"),
                            format!("{v} is not allowed: a probability, finite and ≥ 0"),
                        ));
                    }
                }
                let sum: f64 = p.iter().sum();
                if (sum - 1.0).abs() > SUM_TOLERANCE {
                    return Err(ParamError::new(
                        "initial",
                        format!(
                            "sums to {sum}, not 1: the initial mode probabilities must sum \
                             to 1 (within {SUM_TOLERANCE:e})"
                        ),
                    ));
                }
                p
            }
            None => stationary_distribution(&transition).unwrap_or_else(|| vec![1.0 / k as f64; k]),
        };
        Ok(Self {
            filter,
            modes,
            transition,
            initial,
        })
    }
}

fn modes_phrase(k: usize) -> String {
    if k == 1 {
        "is 1 mode".to_string()
    } else {
        format!("are {k} modes")
    }
}

/// The stationary distribution `π = Πᵀπ`, `Σπ = 1` of a row-stochastic matrix
/// `Π`, or `None` if it is not unique (the linear system is singular) or the
/// solution is not a probability vector (residual > 1e-12, an entry < −1e-12).
/// Tiny negative entries are set to 0 and the rest renormalised.
pub fn stationary_distribution(transition: &[Vec<f64>]) -> Option<Vec<f64>> {
    let k = transition.len();
    if k == 0 || transition.iter().any(|r| r.len() != k) {
        return None;
    }
    let pt = DMatrix::from_fn(k, k, |r, c| transition[c][r]);
    // (Πᵀ − I)·π = 0 with the last equation replaced by Σπ = 1.
    let mut a = &pt - DMatrix::identity(k, k);
    a.row_mut(k - 1).fill(1.0);
    let mut b = DVector::zeros(k);
    b[k - 1] = 1.0;
    let pi = a.lu().solve(&b)?;
    if !pi.iter().all(|v| v.is_finite() && *v >= -1e-12) {
        return None;
    }
    let mut pi = pi.map(|v| v.max(0.0));
    let total = pi.sum();
    if total <= 0.0 {
        return None;
    }
    pi /= total;
    let residual = (&pt * &pi - &pi).amax();
    (residual <= 1e-12).then(|| pi.iter().copied().collect())
}

/// What the IMM needs of a mode's filter besides [`Estimator`]: its moments by
/// reference, and setting them to the mixed initial condition.
pub(crate) trait ModeFilter<const N: usize, const M: usize, const U: usize>:
    Estimator<N, M, U>
{
    fn moments(&self) -> (&SVector<f64, N>, &SMatrix<f64, N, N>);
    fn set_moments(&mut self, x: SVector<f64, N>, p: SMatrix<f64, N, N>);
}

impl<Mdl: Model<N, M, U>, const N: usize, const M: usize, const U: usize> ModeFilter<N, M, U>
    for Ekf<Mdl, N, M, U>
{
    #[inline]
    fn moments(&self) -> (&SVector<f64, N>, &SMatrix<f64, N, N>) {
        Ekf::moments(self)
    }
    #[inline]
    fn set_moments(&mut self, x: SVector<f64, N>, p: SMatrix<f64, N, N>) {
        Ekf::set_moments(self, x, p);
    }
}

impl<Mdl: Model<N, M, U>, const N: usize, const M: usize, const U: usize> ModeFilter<N, M, U>
    for Ukf<Mdl, N, M, U>
{
    #[inline]
    fn moments(&self) -> (&SVector<f64, N>, &SMatrix<f64, N, N>) {
        Ukf::moments(self)
    }
    #[inline]
    fn set_moments(&mut self, x: SVector<f64, N>, p: SMatrix<f64, N, N>) {
        Ukf::set_moments(self, x, p);
    }
}

/// The modes' filters, all of one type, held by value: every call to a mode
/// is a direct (inlinable) call, and the bank clones with the IMM.
#[derive(Debug, Clone)]
enum Bank<Mdl, const N: usize, const M: usize, const U: usize> {
    Ekf(Vec<Ekf<Mdl, N, M, U>>),
    Ukf(Vec<Ukf<Mdl, N, M, U>>),
}

/// Runs `$body` with `$modes` bound to the bank's slice of concrete filters.
macro_rules! with_modes {
    ($bank:expr, $modes:ident => $body:expr) => {
        match $bank {
            Bank::Ekf($modes) => $body,
            Bank::Ukf($modes) => $body,
        }
    };
}

/// Interacting multiple model filter.
///
/// `r` modes, each a full [`Ekf`] or [`Ukf`] of the same model with its own
/// `Q_j` (and `R_j`), and a Markov chain `π_ij = P(mode j | mode i before)`.
/// The runner calls `update` (if a reading came), then `predict`; one IMM
/// cycle is therefore split as
///
/// **predict** (with `μ_i` the current mode probabilities, `x̂_i, P_i` the
/// modes' posteriors):
/// ```text
/// c̄_j = Σ_i π_ij μ_i                                  (Markov prediction)
/// μ_{i|j} = π_ij μ_i / c̄_j                             (mixing probabilities)
/// x̂0_j = Σ_i μ_{i|j} x̂_i
/// P0_j = Σ_i μ_{i|j} (P_i + (x̂_i − x̂0_j)(x̂_i − x̂0_j)ᵀ)   (mixed initial conditions)
/// mode j predicts from (x̂0_j, P0_j);  μ_j ← c̄_j
/// ```
/// **update** (with the components that arrived):
/// ```text
/// each mode updates: ν_j, S_j
/// Λ_j = N(ν_j; 0, S_j),   μ_j ← Λ_j μ_j / Σ_i Λ_i μ_i   (in the log domain)
/// ```
/// Two modes (the defaults) compute the same quantities in closed form:
/// the mixtures as `wa·Pa + wb·Pb + wa·wb·D·Dᵀ` (`mixture_two`), the
/// probabilities from their log-odds (`posterior_two`).
///
/// After either, the reported estimate is the combination
/// `x̂ = Σ μ_j x̂_j`, `P = Σ μ_j (P_j + (x̂_j − x̂)(x̂_j − x̂)ᵀ)`. The reported
/// innovation is that of the predicted-measurement mixture, with the
/// probabilities before the update: `ν = Σ μ_j ν_j = z − Σ μ_j ẑ_j`,
/// `S = Σ μ_j (S_j + (ν_j − ν)(ν_j − ν)ᵀ)`.
///
/// The modes are concrete filters of the model `Mdl` ([`Ekf`] or [`Ukf`], as
/// [`ImmParams::filter`] says), held by value. The buffers are allocated
/// once, at construction: no step allocates.
#[derive(Clone)]
pub struct Imm<Mdl, const N: usize, const M: usize, const U: usize = 1> {
    bank: Bank<Mdl, N, M, U>,
    /// Row-major `π_ij`.
    transition: Vec<f64>,
    /// Current mode probabilities.
    mu: Vec<f64>,
    /// `μ_{i|j}` at `[i·r + j]`.
    mixing: Vec<f64>,
    /// `c̄_j`.
    c_bar: Vec<f64>,
    /// The mixed initial conditions `(x̂0_j, P0_j)`, written before any mode
    /// moves (each reads every mode's posterior).
    x_mixed: Vec<SVector<f64, N>>,
    p_mixed: Vec<SMatrix<f64, N, N>>,
    innovations: Vec<Innovation<M>>,
    log_weights: Vec<f64>,
    /// The combined moments, computed at the end of each step, where the
    /// modes' moments have just been written (the runner reads them after
    /// every step: after the update if a reading came, else after the
    /// predict).
    combined: (SVector<f64, N>, SMatrix<f64, N, N>),
    innovation: Option<Innovation<M>>,
}

impl<Mdl: Model<N, M, U>, const N: usize, const M: usize, const U: usize> fmt::Debug
    for Imm<Mdl, N, M, U>
{
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (x, p) = self.combined;
        f.debug_struct("Imm")
            .field("modes", &self.mu.len())
            .field("mode_probabilities", &self.mu)
            .field("x", &x)
            .field("p", &p)
            .finish()
    }
}

impl<Mdl: Model<N, M, U> + Clone, const N: usize, const M: usize, const U: usize>
    Imm<Mdl, N, M, U>
{
    /// An IMM whose modes all start from the prior `(x0, p0)`; mode `j` runs
    /// `params.filter` with `Q_j = q_scale_j · q` and `R_j = r_scale_j · r`.
    /// Fails as the modes' filters do (a prior or noise that is not usable).
    pub fn new(
        model: Mdl,
        params: &ImmParams,
        q: SMatrix<f64, N, N>,
        r: SMatrix<f64, M, M>,
        x0: SVector<f64, N>,
        p0: SMatrix<f64, N, N>,
    ) -> Result<Self, EstimatorError> {
        let k = params.modes.len();
        if k == 0
            || params.transition.len() != k
            || params.transition.iter().any(|row| row.len() != k)
            || params.initial.len() != k
        {
            return Err(EstimatorError::InvalidParameter(format!(
                "IMM with {k} modes needs a {k} × {k} transition matrix and {k} initial \
                 probabilities"
            )));
        }
        let noise = |mode: &ImmMode| (q * mode.q_scale, r * mode.r_scale);
        let bank = match params.filter {
            ImmFilter::EkfAnalytic => Bank::Ekf(
                params
                    .modes
                    .iter()
                    .map(|mode| {
                        let (qj, rj) = noise(mode);
                        let jacobian = JacobianSource::Analytic;
                        Ekf::new("ekf-analytic", model.clone(), jacobian, qj, rj, x0, p0)
                    })
                    .collect::<Result<_, _>>()?,
            ),
            ImmFilter::Ukf => Bank::Ukf(
                params
                    .modes
                    .iter()
                    .map(|mode| {
                        let (qj, rj) = noise(mode);
                        Ukf::new(model.clone(), UkfParams::default(), qj, rj, x0, p0)
                    })
                    .collect::<Result<_, _>>()?,
            ),
        };
        let zero_innovation = Innovation {
            nu: SVector::zeros(),
            s: SMatrix::identity(),
            present: [true; M],
        };
        Ok(Self {
            bank,
            transition: params.transition.iter().flatten().copied().collect(),
            mu: params.initial.clone(),
            mixing: vec![0.0; k * k],
            c_bar: vec![0.0; k],
            x_mixed: vec![SVector::zeros(); k],
            p_mixed: vec![SMatrix::zeros(); k],
            innovations: vec![zero_innovation; k],
            log_weights: vec![0.0; k],
            // Every mode starts at the prior, so their combination is the prior.
            combined: (x0, p0),
            innovation: None,
        })
    }
}

impl<Mdl, const N: usize, const M: usize, const U: usize> Imm<Mdl, N, M, U> {
    /// Registry name.
    pub const NAME: &'static str = "imm";

    /// The current mode probabilities `μ_j` (after an update the posterior
    /// ones, after a predict the Markov-predicted `c̄_j`), in mode order.
    pub fn mode_probabilities(&self) -> &[f64] {
        &self.mu
    }

    /// The number of modes.
    pub fn mode_count(&self) -> usize {
        self.mu.len()
    }

    /// Mode `j`'s own estimate `(x̂_j, P_j)`.
    pub fn mode_estimate(&self, j: usize) -> (SVector<f64, N>, SMatrix<f64, N, N>)
    where
        Mdl: Model<N, M, U>,
    {
        with_modes!(&self.bank, modes => {
            let (x, p) = modes[j].moments();
            (*x, *p)
        })
    }

    /// After a failed step the modes are partly stepped and no estimate is
    /// defined: `state()` and `covariance()` are NaN until a later step succeeds
    /// (the runner stops the run at the error and reads neither).
    fn fail(&mut self) {
        self.combined = (SVector::repeat(f64::NAN), SMatrix::repeat(f64::NAN));
        self.innovation = None;
    }

    /// `μ_j ∝ Λ_j c̄_j` for any number of modes, from the log-likelihoods in
    /// `log_weights`, normalised in the log domain.
    fn normalise(&mut self) -> Result<(), EstimatorError> {
        let mut top = f64::NEG_INFINITY;
        for (w, mu) in self.log_weights.iter_mut().zip(&self.mu) {
            *w += mu.ln();
            top = top.max(*w);
        }
        // (`max` passes over a NaN, so NaNs are looked for on their own.)
        if !top.is_finite() || self.log_weights.iter().any(|w| w.is_nan()) {
            return Err(EstimatorError::NonFinite {
                stage: Stage::Update,
                what: "IMM mode likelihoods",
            });
        }
        let mut total = 0.0;
        for (w, mu) in self.log_weights.iter().zip(self.mu.iter_mut()) {
            *mu = (w - top).exp();
            total += *mu;
        }
        for mu in &mut self.mu {
            *mu /= total;
        }
        Ok(())
    }

    /// The reported estimate after a step: the modes' mixture with weights `μ_j`.
    #[inline(always)]
    fn combine(&mut self)
    where
        Mdl: Model<N, M, U>,
    {
        let mu = &self.mu;
        self.combined = with_modes!(&self.bank, modes => match (&modes[..], &mu[..]) {
            ([a, b], &[wa, wb]) => combine_two(a, b, wa, wb),
            _ => mixture(modes, |j| mu[j]),
        });
    }
}

/// `acc += (p + d·dᵀ)·w`, element by element in the order nalgebra's
/// `acc += (p + d * d.transpose()) * w` computes it (so the result is the same
/// to the bit), without its general matrix product for the outer product.
#[inline(always)]
fn add_spread<const N: usize>(
    acc: &mut SMatrix<f64, N, N>,
    p: &SMatrix<f64, N, N>,
    d: &SVector<f64, N>,
    w: f64,
) {
    for c in 0..N {
        for r in 0..N {
            acc[(r, c)] += (p[(r, c)] + d[r] * d[c]) * w;
        }
    }
}

/// The mixture `x̂ = Σ w_j x̂_j`, `P = Σ w_j (P_j + (x̂_j − x̂)(x̂_j − x̂)ᵀ)` of
/// the modes' moments with weights `w(j)`.
#[inline(always)]
fn mixture<F: ModeFilter<N, M, U>, const N: usize, const M: usize, const U: usize>(
    modes: &[F],
    w: impl Fn(usize) -> f64,
) -> (SVector<f64, N>, SMatrix<f64, N, N>) {
    let mut x = SVector::<f64, N>::zeros();
    for (j, mode) in modes.iter().enumerate() {
        x += mode.moments().0 * w(j);
    }
    let mut p = SMatrix::<f64, N, N>::zeros();
    for (j, mode) in modes.iter().enumerate() {
        let (xj, pj) = mode.moments();
        add_spread(&mut p, pj, &(xj - x), w(j));
    }
    (x, p)
}

/// The mixture of two modes' moments with weights `wa + wb = 1`, in closed form:
/// ```text
/// x̂ = wa·x̂a + wb·x̂b,   P = wa·Pa + wb·Pb + wa·wb·D·Dᵀ,   D = x̂a − x̂b
/// ```
/// which is [`mixture`]'s `Σ w_j (P_j + (x̂_j − x̂)(x̂_j − x̂)ᵀ)`: `x̂a − x̂ = wb·D`
/// and `x̂b − x̂ = −wa·D`, so the spread is `(wa·wb² + wb·wa²)·D·Dᵀ = wa·wb·D·Dᵀ`.
/// `D·Dᵀ` (`ddt`, its upper triangle) is shared by every mixture of the same two
/// moments: a predict mixes the posteriors twice (each mode's start) and the
/// predictions once (the combination). `P` is computed on the upper triangle and
/// mirrored, so it is symmetric to the bit as the modes' own covariances are.
#[inline(always)]
fn mixture_two<const N: usize>(
    (xa, pa): (&SVector<f64, N>, &SMatrix<f64, N, N>),
    (xb, pb): (&SVector<f64, N>, &SMatrix<f64, N, N>),
    ddt: &SMatrix<f64, N, N>,
    wa: f64,
    wb: f64,
) -> (SVector<f64, N>, SMatrix<f64, N, N>) {
    let x = xa * wa + xb * wb;
    let wab = wa * wb;
    let mut p = SMatrix::<f64, N, N>::zeros();
    for c in 0..N {
        for r in 0..=c {
            let v = pa[(r, c)] * wa + pb[(r, c)] * wb + ddt[(r, c)] * wab;
            p[(r, c)] = v;
            p[(c, r)] = v;
        }
    }
    (x, p)
}

/// The upper triangle of `D·Dᵀ` for [`mixture_two`], `D = x̂a − x̂b` (the lower
/// one is left zero: [`mixture_two`] reads only the upper).
#[inline(always)]
fn spread_two<const N: usize>(xa: &SVector<f64, N>, xb: &SVector<f64, N>) -> SMatrix<f64, N, N> {
    let d = xa - xb;
    let mut ddt = SMatrix::<f64, N, N>::zeros();
    for c in 0..N {
        for r in 0..=c {
            ddt[(r, c)] = d[r] * d[c];
        }
    }
    ddt
}

/// [`mixture_two`] of two modes' current moments with weights `wa`, `wb`.
#[inline(always)]
fn combine_two<F: ModeFilter<N, M, U>, const N: usize, const M: usize, const U: usize>(
    a: &F,
    b: &F,
    wa: f64,
    wb: f64,
) -> (SVector<f64, N>, SMatrix<f64, N, N>) {
    let (ma, mb) = (a.moments(), b.moments());
    let ddt = spread_two(ma.0, mb.0);
    mixture_two(ma, mb, &ddt, wa, wb)
}

/// The Markov prediction `c̄_j` and mixing probabilities `w[j][i] = μ_{i|j}`
/// of two modes, with the general loop's operations in its order
/// (`Imm::predict`), from the row-major `π` and `μ`.
#[inline(always)]
fn mixing_two(t: &[f64; 4], mu: [f64; 2]) -> ([f64; 2], [[f64; 2]; 2]) {
    let mut c_bar = [0.0; 2];
    let mut w = [[0.0; 2]; 2];
    for j in 0..2 {
        let mut c = 0.0;
        for i in 0..2 {
            c += t[i * 2 + j] * mu[i];
        }
        c_bar[j] = c;
        for i in 0..2 {
            w[j][i] = if c > 0.0 {
                t[i * 2 + j] * mu[i] / c
            } else {
                mu[i]
            };
        }
    }
    (c_bar, w)
}

/// [`predict_modes`] for two modes: both mixed starts from the posteriors
/// before either moves, then each mode's prediction.
#[inline(always)]
fn predict_two<F: ModeFilter<N, M, U>, const N: usize, const M: usize, const U: usize>(
    a: &mut F,
    b: &mut F,
    w: &[[f64; 2]; 2],
    u: &SVector<f64, U>,
) -> Result<(), EstimatorError> {
    let (ma, mb) = (a.moments(), b.moments());
    let ddt = spread_two(ma.0, mb.0);
    let (xa, pa) = mixture_two(ma, mb, &ddt, w[0][0], w[0][1]);
    let (xb, pb) = mixture_two(ma, mb, &ddt, w[1][0], w[1][1]);
    a.set_moments(xa, pa);
    a.predict(u)?;
    b.set_moments(xb, pb);
    b.predict(u)
}

/// Mixing and mode-matched prediction: with `mixing[i·k + j] = μ_{i|j}`,
/// mode `j` starts from `Σ_i μ_{i|j}`-mixture of the posteriors (all mixed
/// before any mode moves) and predicts.
#[inline(always)]
fn predict_modes<F: ModeFilter<N, M, U>, const N: usize, const M: usize, const U: usize>(
    modes: &mut [F],
    mixing: &[f64],
    x_mixed: &mut [SVector<f64, N>],
    p_mixed: &mut [SMatrix<f64, N, N>],
    u: &SVector<f64, U>,
) -> Result<(), EstimatorError> {
    let k = modes.len();
    for (j, (x, p)) in x_mixed.iter_mut().zip(p_mixed.iter_mut()).enumerate() {
        (*x, *p) = mixture(modes, |i| mixing[i * k + j]);
    }
    for ((mode, x), p) in modes.iter_mut().zip(x_mixed).zip(p_mixed) {
        mode.set_moments(*x, *p);
        mode.predict(u)?;
    }
    Ok(())
}

/// Mode-matched updates, their innovations and log-likelihoods.
#[inline(always)]
fn update_modes<F: ModeFilter<N, M, U>, const N: usize, const M: usize, const U: usize>(
    modes: &mut [F],
    innovations: &mut [Innovation<M>],
    log_weights: &mut [f64],
    z: &SVector<f64, M>,
    present: &[bool; M],
) -> Result<(), EstimatorError> {
    for ((mode, innovation), w) in modes.iter_mut().zip(innovations).zip(log_weights) {
        *innovation = mode.update_masked(z, present)?;
        *w = log_likelihood(innovation)?;
    }
    Ok(())
}

/// `ln N(ν; 0, S)` over the components present (the missing ones have `ν_i = 0`
/// and identity rows of `S`, so they add nothing).
#[inline]
fn log_likelihood<const M: usize>(innovation: &Innovation<M>) -> Result<f64, EstimatorError> {
    let chol = innovation_cholesky(&innovation.s)?;
    let quad = innovation.nu.dot(&chol.solve(&innovation.nu));
    let l = chol.l_dirty();
    let log_det: f64 = (0..M).map(|i| 2.0 * l[(i, i)].ln()).sum();
    let dof = innovation.dof() as f64;
    Ok(-0.5 * (quad + log_det + dof * std::f64::consts::TAU.ln()))
}

/// The ratio `ρ = √(det S_a / det S_b)` of two modes' innovation covariances, as
/// a number where it is one, else by its logarithm.
#[derive(Debug, Clone, Copy, PartialEq)]
enum RootDetRatio {
    /// `ρ`, a normal number.
    Value(f64),
    /// `ln ρ`.
    Log(f64),
}

/// What the two-mode posterior ([`posterior_two`]) needs of the modes'
/// innovations: the quadratic forms `q_j = ν_jᵀS_j⁻¹ν_j` and `ρ`.
///
/// A scalar `S` is divided directly and `ρ = √(s_a/s_b)` is one square root
/// (by its logarithm where `s_a/s_b` is not a normal number). A matrix `S` goes
/// through its Cholesky factor `L` (`√det S = Π l_ii`), and
/// `ln ρ = Σ ln(l_a,ii / l_b,ii)`: logarithms of ratios near 1, which neither
/// under- nor overflow where the products `Π l_ii` would (many readings with a
/// small `S`). The missing components' identity rows have `l_ii = 1` in both
/// modes and `ν_i = 0`: they add nothing to either.
#[inline]
fn two_scores<const M: usize>(
    ia: &Innovation<M>,
    ib: &Innovation<M>,
) -> Result<([f64; 2], RootDetRatio), EstimatorError> {
    if M == 1 {
        let sa = scalar_innovation_covariance(ia.s[(0, 0)])?;
        let sb = scalar_innovation_covariance(ib.s[(0, 0)])?;
        let (na, nb) = (ia.nu[0], ib.nu[0]);
        let q = [na * (na / sa), nb * (nb / sb)];
        let r = sa / sb;
        let rho = if r.is_normal() {
            RootDetRatio::Value(r.sqrt())
        } else {
            RootDetRatio::Log(0.5 * (sa.ln() - sb.ln()))
        };
        return Ok((q, rho));
    }
    let (ca, cb) = (innovation_cholesky(&ia.s)?, innovation_cholesky(&ib.s)?);
    let q = [ia.nu.dot(&ca.solve(&ia.nu)), ib.nu.dot(&cb.solve(&ib.nu))];
    let (la, lb) = (ca.l_dirty(), cb.l_dirty());
    let log_rho = (0..M).map(|i| (la[(i, i)] / lb[(i, i)]).ln()).sum();
    Ok((q, RootDetRatio::Log(log_rho)))
}

/// The posterior probabilities of two modes, `μ_j ∝ N(ν_j; 0, S_j)·μ_j`, from
/// their quadratic forms `q`, `ρ` ([`two_scores`]) and the prior `μ`. The
/// Gaussians' `(2π)^{-m/2}` is the same for both and cancels; what is left is
/// the log-odds
/// ```text
/// δ = ln(μ_b Λ_b / μ_a Λ_a) = −½(q_b − q_a) + ln((μ_b / μ_a)·ρ)
/// μ_a = 1 / (1 + e^δ),   μ_b = e^δ / (1 + e^δ)
/// ```
/// with one `ln` and one `exp` (the exponent taken as `−|δ|`, so it never
/// overflows). Where `μ_a`, `μ_b`, their ratio or its product with `ρ` is not a
/// normal number (a probability of 0 or below 1e-308, an under- or overflow),
/// the logarithms are taken one by one. A `δ` that is NaN (both probabilities
/// 0, or both quadratic forms infinite) is an error.
#[inline]
fn posterior_two(
    [qa, qb]: [f64; 2],
    rho: RootDetRatio,
    [mu_a, mu_b]: [f64; 2],
) -> Result<[f64; 2], EstimatorError> {
    let mu_ratio = mu_b / mu_a;
    let normal = mu_a.is_normal() && mu_b.is_normal() && mu_ratio.is_normal();
    let log_mu = || {
        if normal {
            mu_ratio.ln()
        } else {
            mu_b.ln() - mu_a.ln()
        }
    };
    let log_ratio = match rho {
        RootDetRatio::Value(r) if normal && (mu_ratio * r).is_normal() => (mu_ratio * r).ln(),
        RootDetRatio::Value(r) => log_mu() + r.ln(),
        RootDetRatio::Log(log_rho) => log_mu() + log_rho,
    };
    let delta = -0.5 * (qb - qa) + log_ratio;
    if delta.is_nan() {
        return Err(EstimatorError::NonFinite {
            stage: Stage::Update,
            what: "IMM mode likelihoods",
        });
    }
    let e = (-delta.abs()).exp();
    let (big, small) = (1.0 / (1.0 + e), e / (1.0 + e));
    Ok(if delta <= 0.0 {
        [big, small]
    } else {
        [small, big]
    })
}

/// [`update_modes`] for two modes: each mode's update and what
/// [`posterior_two`] needs of their innovations.
#[inline(always)]
fn update_two<F: ModeFilter<N, M, U>, const N: usize, const M: usize, const U: usize>(
    a: &mut F,
    b: &mut F,
    innovations: &mut [Innovation<M>],
    z: &SVector<f64, M>,
    present: &[bool; M],
) -> Result<([f64; 2], RootDetRatio), EstimatorError> {
    let ia = a.update_masked(z, present)?;
    let ib = b.update_masked(z, present)?;
    innovations[0] = ia;
    innovations[1] = ib;
    two_scores(&ia, &ib)
}

impl<Mdl: Model<N, M, U>, const N: usize, const M: usize, const U: usize> Estimator<N, M, U>
    for Imm<Mdl, N, M, U>
{
    fn name(&self) -> &str {
        Self::NAME
    }

    fn predict(&mut self, u: &SVector<f64, U>) -> Result<(), EstimatorError> {
        let k = self.mu.len();
        let stepped = if let (Ok(t), &[mu_a, mu_b]) =
            (<&[f64; 4]>::try_from(&self.transition[..]), &self.mu[..])
        {
            // Two modes (the default): the mixing probabilities as the loops
            // below compute them, the mixtures in closed form (`mixture_two`;
            // tested against the general path).
            let (c_bar, w) = mixing_two(t, [mu_a, mu_b]);
            self.c_bar.copy_from_slice(&c_bar);
            with_modes!(&mut self.bank, modes => match &mut modes[..] {
                [a, b] => predict_two(a, b, &w, u),
                // `new` gives the bank one filter per probability.
                _ => Err(EstimatorError::InvalidParameter(
                    "IMM: two mode probabilities but not two modes".to_string(),
                )),
            })
        } else {
            // Markov prediction c̄_j and mixing probabilities μ_{i|j}.
            for j in 0..k {
                let mut c = 0.0;
                for i in 0..k {
                    c += self.transition[i * k + j] * self.mu[i];
                }
                self.c_bar[j] = c;
                for i in 0..k {
                    // A mode nothing can reach (c̄_j = 0) gets weight 0 below; its
                    // mixed start is then the current mixture (any would do).
                    self.mixing[i * k + j] = if c > 0.0 {
                        self.transition[i * k + j] * self.mu[i] / c
                    } else {
                        self.mu[i]
                    };
                }
            }
            // Mixed initial conditions, from every mode's posterior before any
            // moves, and the mode-matched predictions from them.
            let (mixing, x_mixed, p_mixed) = (&self.mixing, &mut self.x_mixed, &mut self.p_mixed);
            with_modes!(&mut self.bank, modes => predict_modes(modes, mixing, x_mixed, p_mixed, u))
        };
        if let Err(e) = stepped {
            self.fail();
            return Err(e);
        }
        // μ ← c̄ (`c_bar` is written in full before it is next read).
        std::mem::swap(&mut self.mu, &mut self.c_bar);
        self.combine();
        self.innovation = None;
        Ok(())
    }
    fn update_masked(
        &mut self,
        z: &SVector<f64, M>,
        present: &[bool; M],
    ) -> Result<Innovation<M>, EstimatorError> {
        // Mode-matched updates and what their likelihoods need.
        let (innovations, log_weights) = (&mut self.innovations, &mut self.log_weights);
        let updated = with_modes!(&mut self.bank, modes => match &mut modes[..] {
            // Two modes (the default): their posterior probabilities in closed form.
            [a, b] => update_two(a, b, innovations, z, present).map(Some),
            modes => update_modes(modes, innovations, log_weights, z, present).map(|()| None),
        });
        let two = match updated {
            Ok(two) => two,
            Err(e) => {
                self.fail();
                return Err(e);
            }
        };
        // The predicted-measurement mixture's innovation, with the prior μ.
        let mut nu = SVector::<f64, M>::zeros();
        for (innovation, mu) in self.innovations.iter().zip(&self.mu) {
            nu += innovation.nu * *mu;
        }
        let mut s = SMatrix::<f64, M, M>::zeros();
        for (innovation, mu) in self.innovations.iter().zip(&self.mu) {
            let d = innovation.nu - nu;
            s += (innovation.s + d * d.transpose()) * *mu;
        }
        if !all_present(present) {
            for (i, &here) in present.iter().enumerate() {
                if !here {
                    s.row_mut(i).fill(0.0);
                    s.column_mut(i).fill(0.0);
                    s[(i, i)] = 1.0;
                }
            }
        }
        // The posterior mode probabilities.
        let normalised = match (two, &self.mu[..]) {
            (Some((q, rho)), &[mu_a, mu_b]) => {
                posterior_two(q, rho, [mu_a, mu_b]).map(|mu| self.mu.copy_from_slice(&mu))
            }
            _ => self.normalise(),
        };
        if let Err(e) = normalised {
            self.fail();
            return Err(e);
        }
        self.combine();
        let innovation = Innovation {
            nu,
            s,
            present: *present,
        };
        self.innovation = Some(innovation);
        Ok(innovation)
    }

    fn state(&self) -> SVector<f64, N> {
        self.combined.0
    }

    fn covariance(&self) -> SMatrix<f64, N, N> {
        self.combined.1
    }

    fn last_innovation(&self) -> Option<Innovation<M>> {
        self.innovation
    }

    fn mode_probabilities(&self) -> Option<&[f64]> {
        Some(&self.mu)
    }
}

/// The parameter `key` as the experiment file wrote it (lists and maps arrive
/// structured, as [`ParamValue::List`] and [`ParamValue::Map`]), `None` if
/// absent; a boolean or an unreadable value is refused here.
fn tree<'a>(p: &'a ParamReader<'_>, key: &str) -> Result<Option<&'a ParamValue>, ParamError> {
    match p.value(key) {
        Some(ParamValue::Bool(b)) => Err(ParamError::new(
            key,
            format!("{b} is not a number, list or map"),
        )),
        Some(ParamValue::Other(s)) => Err(ParamError::new(key, format!("{s} is not allowed here"))),
        v => Ok(v),
    }
}

fn number(t: &ParamValue, field: impl FnOnce() -> String) -> Result<f64, ParamError> {
    match t {
        ParamValue::Number(v) => Ok(*v),
        other => Err(ParamError::new(
            field(),
            format!("{} is not a number", other.describe()),
        )),
    }
}

fn numbers(t: &ParamValue, field: &str) -> Result<Vec<f64>, ParamError> {
    match t {
        ParamValue::List(items) => items
            .iter()
            .enumerate()
            .map(|(i, v)| number(v, || format!("{field}[{i}]")))
            .collect(),
        other => Err(ParamError::new(
            field,
            format!("{} is not a list of numbers", other.describe()),
        )),
    }
}

fn parse_modes(t: &ParamValue) -> Result<Vec<ImmMode>, ParamError> {
    let ParamValue::List(items) = t else {
        return Err(ParamError::new(
            "modes",
            format!(
                "{} is not a list of modes, e.g. [{{ q_scale: 1 }}, {{ q_scale: 100 }}]",
                t.describe()
            ),
        ));
    };
    let mut modes = Vec::with_capacity(items.len());
    for (i, item) in items.iter().enumerate() {
        let ParamValue::Map(entries) = item else {
            return Err(ParamError::new(
                format!("modes[{i}]"),
                format!(
                    "{} is not a mode: a map {{ q_scale: …, r_scale: … }} (both optional, default 1)",
                    item.describe()
                ),
            ));
        };
        let mut mode = ImmMode::q(1.0);
        for (key, v) in entries {
            let field = || format!("modes[{i}].{key}");
            match key.as_str() {
                "q_scale" => mode.q_scale = number(v, field)?,
                "r_scale" => mode.r_scale = number(v, field)?,
                _ => {
                    return Err(ParamError::new(
                        field(),
                        "a mode takes no such parameter (its parameters: q_scale, r_scale)",
                    ));
                }
            }
        }
        modes.push(mode);
    }
    Ok(modes)
}

fn parse_transition(t: &ParamValue) -> Result<Vec<Vec<f64>>, ParamError> {
    match t {
        ParamValue::List(rows) => rows
            .iter()
            .enumerate()
            .map(|(i, row)| numbers(row, &format!("transition[{i}]")))
            .collect(),
        other => Err(ParamError::new(
            "transition",
            format!(
                "{} is not a matrix: a list of rows, e.g. [[0.98, 0.02], [0.1, 0.9]]",
                other.describe()
            ),
        )),
    }
}

/// `imm`: the interacting multiple model filter. Parameters `modes` (a list of
/// `{ q_scale, r_scale }`, default `q_scale` 0.5 and 100), `transition` (the
/// Markov matrix, default `[[0.9985, 0.0015], [0.1, 0.9]]`), `filter`
/// (`ekf-analytic`, the default, or `ukf`) and `initial` (the start's mode
/// probabilities, default the stationary distribution of `transition`).
#[derive(Debug, Clone, Copy)]
pub struct ImmDef;

impl EstimatorDef for ImmDef {
    const NAME: &'static str = "imm";
    const SUMMARY: &'static str =
        "interacting multiple model, EKF/UKF modes differing in Q (modes, transition, filter)";
    const PARAMS: &'static [&'static str] = &["modes", "transition", "filter", "initial"];
    type Params = ImmParams;

    fn parse(p: &mut ParamReader<'_>, _n: usize) -> Result<ImmParams, ParamError> {
        let filter = match p.string("filter")?.as_deref() {
            None | Some("ekf-analytic") => ImmFilter::EkfAnalytic,
            Some("ukf") => ImmFilter::Ukf,
            Some(other) => {
                return Err(ParamError::new(
                    "filter",
                    format!("\"{other}\" is not allowed: ekf-analytic or ukf"),
                ));
            }
        };
        let modes = match tree(p, "modes")? {
            Some(t) => parse_modes(t)?,
            None => DEFAULT_Q_SCALES.iter().map(|q| ImmMode::q(*q)).collect(),
        };
        let transition = match tree(p, "transition")? {
            Some(t) => parse_transition(t)?,
            // (No modes: `ImmParams::new` says so.)
            None if modes.len() <= 1 => vec![vec![1.0]],
            None if modes.len() == 2 => DEFAULT_TRANSITION.iter().map(|r| r.to_vec()).collect(),
            None => {
                return Err(ParamError::new(
                    "transition",
                    format!(
                        "is required with {} modes (the default is for two)",
                        modes.len()
                    ),
                ));
            }
        };
        let initial = tree(p, "initial")?
            .map(|t| numbers(t, "initial"))
            .transpose()?;
        ImmParams::new(filter, modes, transition, initial)
    }

    fn build<Mdl, const N: usize, const M: usize, const U: usize>(
        params: &ImmParams,
        ctx: &BuildContext<'_, Mdl, N, M, U>,
    ) -> Result<Boxed<N, M, U>, EstimatorError>
    where
        Mdl: Model<N, M, U> + Clone + 'static,
    {
        Ok(Box::new(Imm::<Mdl, N, M, U>::new(
            ctx.model.clone(),
            params,
            ctx.q,
            ctx.r,
            ctx.prior_mean,
            ctx.prior_cov,
        )?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `add_spread` is `acc += (p + d·dᵀ)·w` as nalgebra computes it, to the
    /// bit (the general path's outputs, for any number of modes but two, rest
    /// on it), on random symmetric and non-symmetric input.
    #[test]
    fn the_spread_is_nalgebras_expression_to_the_bit() {
        let mut state = 7u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64) * 6.0 - 3.0
        };
        for _ in 0..500 {
            let acc = SMatrix::<f64, 3, 3>::from_fn(|_, _| next());
            let p = SMatrix::<f64, 3, 3>::from_fn(|_, _| next());
            let d = SVector::<f64, 3>::from_fn(|_, _| next());
            let w = next().abs();
            let mut ours = acc;
            add_spread(&mut ours, &p, &d, w);
            let mut theirs = acc;
            theirs += (p + d * d.transpose()) * w;
            assert_eq!(ours, theirs);
        }
    }

    /// A small deterministic generator of numbers in [−3, 3).
    fn numbers(seed: u64) -> impl FnMut() -> f64 {
        let mut state = seed;
        move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64) * 6.0 - 3.0
        }
    }

    /// A random symmetric positive definite 3 × 3 matrix `A·Aᵀ + I/10`.
    fn spd(next: &mut impl FnMut() -> f64) -> SMatrix<f64, 3, 3> {
        let a = SMatrix::<f64, 3, 3>::from_fn(|_, _| next());
        a * a.transpose() + SMatrix::identity() * 0.1
    }

    /// The closed-form two-mode mixture is the sum over modes, `Σ w_j (P_j +
    /// (x̂_j − x̂)(x̂_j − x̂)ᵀ)` with `x̂ = Σ w_j x̂_j`, to a few ulps, and its `P`
    /// is symmetric to the bit; the spread term matters at these scales.
    #[test]
    fn the_two_mode_mixture_in_closed_form_is_the_sum_over_modes() {
        let mut next = numbers(11);
        let mut spread_share: f64 = 0.0;
        for _ in 0..500 {
            let (xa, xb) = (
                SVector::<f64, 3>::from_fn(|_, _| next()),
                SVector::from_fn(|_, _| next()),
            );
            let (pa, pb) = (spd(&mut next), spd(&mut next));
            let wa = (next() + 3.0) / 6.0;
            let wb = 1.0 - wa;
            let ddt = spread_two(&xa, &xb);
            let (x, p) = mixture_two((&xa, &pa), (&xb, &pb), &ddt, wa, wb);
            let x_sum = xa * wa + xb * wb;
            let mut p_sum = SMatrix::<f64, 3, 3>::zeros();
            for (xj, pj, w) in [(xa, pa, wa), (xb, pb, wb)] {
                let d = xj - x_sum;
                p_sum += (pj + d * d.transpose()) * w;
            }
            assert!(
                (x - x_sum).amax() <= 1e-15 * x_sum.amax().max(1.0),
                "{x} {x_sum}"
            );
            assert!((p - p_sum).amax() <= 1e-14 * p_sum.amax(), "{p} {p_sum}");
            assert_eq!(p, p.transpose());
            spread_share = spread_share.max((p - (pa * wa + pb * wb)).amax() / p.amax());
        }
        assert!(spread_share > 0.1, "spread share {spread_share}");
    }

    /// The log-odds posterior of two modes is the log-domain normalisation
    /// `μ_j ∝ exp(ℓ_j + ln μ_j − max)`, with `ℓ_j = −½(q_j + ln det S_j)`, with
    /// `ρ` given as a number and as its logarithm.
    #[test]
    fn the_two_mode_posterior_is_the_normalised_likelihoods() {
        let reference = |[qa, qb]: [f64; 2], [ga, gb]: [f64; 2], [ma, mb]: [f64; 2]| {
            let la = -0.5 * (qa + 2.0 * ga.ln()) + ma.ln();
            let lb = -0.5 * (qb + 2.0 * gb.ln()) + mb.ln();
            let top = la.max(lb);
            let (ea, eb) = ((la - top).exp(), (lb - top).exp());
            [ea / (ea + eb), eb / (ea + eb)]
        };
        let mut next = numbers(5);
        for k in 0..2000 {
            // Quadratic forms up to 40 (NIS far out), √det S over six decades,
            // probabilities down to 1e-12.
            let q = [0, 1].map(|_| (next() + 3.0) * 6.7);
            let g = [0, 1].map(|_| 10f64.powf(next()));
            let mu_a = 10f64.powf(-2.0 * (next() + 3.0));
            let mu = [mu_a, 1.0 - mu_a];
            let rho = if k % 2 == 0 {
                RootDetRatio::Value(g[0] / g[1])
            } else {
                RootDetRatio::Log(g[0].ln() - g[1].ln())
            };
            let ours = posterior_two(q, rho, mu).unwrap();
            let theirs = reference(q, g, mu);
            // Both round e^δ with a relative error of about |δ|·ε (|δ| < 60 here).
            for j in 0..2 {
                assert!(
                    (ours[j] - theirs[j]).abs() <= 1e-13 * theirs[j],
                    "{q:?} {g:?} {mu:?}: {ours:?} vs {theirs:?}"
                );
            }
            assert!((ours[0] + ours[1] - 1.0).abs() <= 2.0 * f64::EPSILON);
        }
    }

    /// The two-mode posterior at its edges: a probability of 0 stays 0, a
    /// likelihood ratio far beyond `exp`'s range gives 0 and 1 without overflow,
    /// a ratio of determinants that underflows while the quadratic forms make up
    /// for it is taken by its logarithm (a direct `ln` of the underflowed ratio
    /// would give [1, 0]), and a NaN (0/0) is the typed error.
    #[test]
    fn the_two_mode_posterior_at_its_edges() {
        let (q, one) = ([1.0, 1.0], RootDetRatio::Value(1.0));
        assert_eq!(posterior_two(q, one, [0.0, 1.0]).unwrap(), [0.0, 1.0]);
        assert_eq!(posterior_two(q, one, [1.0, 0.0]).unwrap(), [1.0, 0.0]);
        assert_eq!(posterior_two(q, one, [0.5, 0.5]).unwrap(), [0.5, 0.5]);
        // q_b − q_a = 4000: e^{−2000} underflows, the far mode gets exactly 0.
        assert_eq!(
            posterior_two([0.0, 4000.0], one, [0.5, 0.5]).unwrap(),
            [1.0, 0.0]
        );
        assert_eq!(
            posterior_two([4000.0, 0.0], one, [0.5, 0.5]).unwrap(),
            [0.0, 1.0]
        );
        // A subnormal prior takes the one-by-one path (e^δ at δ = −713.8 is
        // rounded to about 714·ε, a few subnormal steps).
        let tiny = 1e-310;
        let [a, b] = posterior_two(q, one, [1.0 - tiny, tiny]).unwrap();
        assert_eq!(a, 1.0);
        assert!((b - tiny).abs() <= 8.0 * f64::from_bits(1), "{b:e}");
        // Mode a: S = 1e-200 and ν²/S = 2000; mode b: S = 1e200, ν = 0. Their
        // ratio s_a/s_b = 1e-400 underflows; δ = 1000 + ½·ln(1e-400) = 539.48.
        let innovation = |nu: f64, s: f64| Innovation {
            nu: SVector::<f64, 1>::new(nu),
            s: SMatrix::<f64, 1, 1>::new(s),
            present: [true],
        };
        let (ia, ib) = (
            innovation((2000.0 * 1e-200f64).sqrt(), 1e-200),
            innovation(0.0, 1e200),
        );
        let (q, rho) = two_scores(&ia, &ib).unwrap();
        assert!(matches!(rho, RootDetRatio::Log(_)), "{rho:?}");
        let [a, b] = posterior_two(q, rho, [0.5, 0.5]).unwrap();
        let delta = -0.5 * (q[1] - q[0]) + 0.5 * (1e-200f64.ln() - 1e200f64.ln());
        assert!((delta - 539.483).abs() < 1e-3, "{delta}");
        assert!(
            (a - (-delta).exp()).abs() <= 1e-12 * (-delta).exp(),
            "{a:e}"
        );
        assert_eq!(b, 1.0);
        assert!(matches!(
            posterior_two(q, one, [0.0, 0.0]),
            Err(EstimatorError::NonFinite { .. })
        ));
        assert!(posterior_two([f64::NAN, 1.0], one, [0.5, 0.5]).is_err());
        let inf = f64::INFINITY;
        assert!(posterior_two([inf, inf], one, [0.5, 0.5]).is_err());
    }

    /// `(q, ρ)` of two innovations: a scalar `S` by division and one square
    /// root, a matrix one by its Cholesky factors, with `ln ρ` as a sum that
    /// does not underflow where `Π l_ii` does, and an unusable `S` as the typed
    /// errors of the general path.
    #[test]
    fn quadratic_forms_and_the_determinant_ratio() {
        let one = |nu: f64, s: f64| Innovation {
            nu: SVector::<f64, 1>::new(nu),
            s: SMatrix::<f64, 1, 1>::new(s),
            present: [true],
        };
        let ([qa, qb], rho) = two_scores(&one(0.3, 0.04), &one(0.1, 0.01)).unwrap();
        assert!((qa - 2.25).abs() <= 4.0 * f64::EPSILON * 2.25, "{qa}");
        assert!((qb - 1.0).abs() <= 4.0 * f64::EPSILON, "{qb}");
        assert_eq!(rho, RootDetRatio::Value(2.0));
        // S_a = [[4, 1], [1, 2]]: S_a⁻¹ = [[2, −1], [−1, 4]] / 7, det S_a = 7;
        // S_b = I.
        let nu = SVector::<f64, 2>::new(1.0, -2.0);
        let ia = Innovation {
            nu,
            s: SMatrix::<f64, 2, 2>::new(4.0, 1.0, 1.0, 2.0),
            present: [true, true],
        };
        let ib = Innovation {
            s: SMatrix::identity(),
            ..ia
        };
        let ([qa, qb], rho) = two_scores(&ia, &ib).unwrap();
        let qa_exact = (2.0 * 1.0 + 2.0 * 2.0 + 4.0 * 4.0) / 7.0;
        assert!(
            (qa - qa_exact).abs() <= 1e-15 * qa_exact,
            "{qa} vs {qa_exact}"
        );
        assert!((qb - 5.0).abs() <= 1e-15 * 5.0, "{qb}");
        let RootDetRatio::Log(log_rho) = rho else {
            panic!("{rho:?}")
        };
        assert!((log_rho - 0.5 * 7f64.ln()).abs() <= 1e-15, "{log_rho}");
        // Three readings with S = 1e-210·I against 4e-210·I: Π l_ii would be
        // 1e-315 and 8e-315 (subnormal), ln ρ = 3·ln(1/2) exactly enough.
        let third = |v: f64| Innovation {
            nu: SVector::<f64, 3>::repeat(1e-106),
            s: SMatrix::<f64, 3, 3>::identity() * v,
            present: [true; 3],
        };
        let (_, rho) = two_scores(&third(1e-210), &third(4e-210)).unwrap();
        let RootDetRatio::Log(log_rho) = rho else {
            panic!("{rho:?}")
        };
        assert!((log_rho - 3.0 * 0.5f64.ln()).abs() <= 1e-14, "{log_rho}");
        for (bad, ok) in [
            (one(0.1, 0.0), one(0.1, 1.0)),
            (one(0.1, 1.0), one(0.1, 0.0)),
        ] {
            assert!(matches!(
                two_scores(&bad, &ok),
                Err(EstimatorError::NotPositiveDefinite { .. })
            ));
        }
        assert!(matches!(
            two_scores(&one(0.1, f64::INFINITY), &one(0.1, 1.0)),
            Err(EstimatorError::NonFinite { .. })
        ));
    }
}
