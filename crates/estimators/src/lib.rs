//! # estlab-estimators — the estimators estlab compares
//!
//! One trait, [`Estimator`], and its implementations written against
//! [`estlab_model::Model`]:
//!
//! | name | type | what it is |
//! |---|---|---|
//! | `ekf-analytic` | [`Ekf`] with [`JacobianSource::Analytic`] | EKF, `F` from the model's analytical Jacobian |
//! | `ekf-fd` | [`Ekf`] with [`JacobianSource::FiniteDifference`] | the same EKF, `F` by central (default) or forward differences of `f` |
//! | `ukf` | [`Ukf`] | additive-noise UKF, Merwe scaled sigma points |
//! | `naive-diff` | [`NaiveDiff`] | no model: last angle and the difference quotient of the last two |
//! | `ekf-faer` | [`FaerEkf`] | the `ekf-analytic` equations on faer's dense kernels, for large state vectors |
//! | `ukf-faer` | [`FaerUkf`] | the `ukf` equations on faer's dense kernels |
//! | `ckf` | [`Ckf`] | cubature Kalman filter: 2n spherical-radial points |
//! | `iekf` | [`Iekf`] | iterated EKF: Gauss–Newton measurement update |
//! | `enkf` | [`Enkf`] | stochastic ensemble Kalman filter, perturbed observations |
//! | `pf` | [`Pf`] | particle filter: regularised with progressive correction, or bootstrap |
//! | `ekf-sage-husa` | [`AdaptiveEkf`] | EKF adapting `Q` and `R`: Sage–Husa, forgetting factor |
//! | `ekf-akhlaghi` | [`AdaptiveEkf`] | EKF adapting `Q` and `R`: Akhlaghi et al. 2017 |
//! | `rts-ekf`, `rts-ukf` | [`Rts`] | Rauch–Tung–Striebel smoother over the EKF / UKF (offline) |
//! | `sr-ukf` | [`SrUkf`] | square-root UKF (van der Merwe & Wan 2001): propagates `S`, `S·Sᵀ = P`, by QR and Cholesky rank-one updates |
//! | `sr-ckf` | [`SrCkf`] | square-root CKF (Arasaratnam & Haykin 2009): QR of the weighted-centred points |
//! | `sr-ekf` | [`SrEkf`] | square-root covariance EKF, analytical Jacobian, QR array form (Morf–Kailath) |
//! | `imm` | [`Imm`] | interacting multiple model: EKF or UKF modes differing in `Q`, Markov switching |
//! | `etkf` | [`Etkf`] | ensemble transform Kalman filter: the symmetric square-root EnKF, inflation, random rotations |
//! | `letkf` | [`Letkf`] | the ETKF localised on a ring of states: one local analysis per state, Gaspari–Cohn or step taper |
//!
//! The first four use nalgebra's fixed-size types; the faer ones allocate their
//! buffers once, at construction. No filter step allocates (tests/no_alloc.rs);
//! the smoothers (`rts-*`) push each forward step onto their history. Numerical
//! failure (non-finite values, a covariance that is not positive definite, a failed
//! Cholesky) is an [`EstimatorError`]; nothing here panics on numbers. What a
//! failure *means* (a divergence that ends a run) is the caller's decision.
//!
//! Not here: noise generation, scenarios, the control loop (`estlab-sim`).
//!
//! ## Notation
//! `x` state, `P` its covariance, `F = ∂f/∂x`, `Q` process noise, `H = ∂h/∂x`,
//! `R` measurement noise, `ν = z − h(x⁻)` innovation, `S` its covariance, `K` gain.
//! `x_pred`/`p_pred` are `x̂_{k|k−1}`, `P_{k|k−1}`; `x_post`/`p_post` are `x̂_{k|k}`.

use nalgebra::{Cholesky, SMatrix, SVector};
use std::fmt;

mod adaptive;
mod ckf;
mod dense;
mod ekf;
mod ekf_faer;
mod enkf;
mod ensemble;
mod etkf;
mod iekf;
mod imm;
mod jacobian;
mod letkf;
mod naive;
mod pf;
pub mod registry;
mod rts;
mod square_root;
mod sr_ckf;
mod sr_ekf;
mod sr_ukf;
mod ukf;
mod ukf_faer;

pub use adaptive::{AdaptParams, AdaptRule, AdaptiveEkf, AkhlaghiDef, SageHusaDef};
pub use ckf::{Ckf, CkfDef};
pub use ekf::{Ekf, EkfAnalytic, EkfFd, EkfParams, JacobianSource};
pub use ekf_faer::{EkfFaerDef, FaerEkf};
pub use enkf::{Enkf, EnkfDef, EnkfParams};
pub use ensemble::{estimator_rng, sqrt_psd};
pub use etkf::{Etkf, EtkfDef, EtkfParams};
pub use iekf::{Iekf, IekfDef, IekfParams};
pub use imm::{
    DEFAULT_Q_SCALES, DEFAULT_TRANSITION, Imm, ImmDef, ImmFilter, ImmMode, ImmParams,
    stationary_distribution,
};
pub use jacobian::{FdScheme, fd_jacobian, fd_jacobian_with_step};
pub use letkf::{Letkf, LetkfDef, LetkfParams, Taper, ring_distance};
pub use naive::{NaiveDiff, NaiveDiffDef, RatePair};
pub use pf::{Pf, PfDef, PfParams, PfScheme};
pub use registry::{
    BuildContext, EstimatorDef, ParamError, ParamReader, ParamValue, Params, Registry, builtin,
};
pub use rts::{ForwardStep, Rts, RtsEkfDef, RtsUkfDef, SmoothableFilter, rts_smooth};
pub use square_root::{RankOne, cholesky_rank_one, lower_triangularise, lower_triangularise_led};
pub use sr_ckf::{SrCkf, SrCkfDef};
pub use sr_ekf::{SrEkf, SrEkfDef};
pub use sr_ukf::{SrUkf, SrUkfDef};
pub use ukf::{SigmaWeights, Ukf, UkfDef, UkfParams, unscented_transform};
pub use ukf_faer::{FaerUkf, UkfFaerDef};

/// Which half of a filter step failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// The time update (predict).
    Predict,
    /// The measurement update.
    Update,
    /// Construction from a prior.
    Init,
}

impl fmt::Display for Stage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Stage::Predict => "predict",
            Stage::Update => "update",
            Stage::Init => "init",
        })
    }
}

/// A numerical failure of an estimator step. The estimator's state after an error
/// is unspecified; the caller should stop using it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EstimatorError {
    /// A state, covariance or innovation contains NaN or ±∞.
    #[error("{stage}: {what} is not finite")]
    NonFinite {
        /// The half of the step that failed.
        stage: Stage,
        /// The quantity that is not finite.
        what: &'static str,
    },
    /// A covariance that must be positive definite is not (its Cholesky failed).
    #[error("{stage}: {what} is not positive definite (Cholesky failed)")]
    NotPositiveDefinite {
        /// The half of the step that failed.
        stage: Stage,
        /// The matrix (or factor) that lost definiteness.
        what: &'static str,
    },
    /// A parameter makes the estimator undefined (e.g. UKF `n + λ ≤ 0`).
    #[error("invalid estimator parameter: {0}")]
    InvalidParameter(String),
}

/// The innovation of a measurement update: `ν = z − ẑ` and `S = Cov(ν)`.
///
/// When only some components arrived (sensors at different rates), the missing
/// components have `ν_i = 0` and the `i`-th row and column of `S` are those of the
/// identity, so `νᵀS⁻¹ν` is exactly the NIS of the components that arrived
/// ([`mask_measurement`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Innovation<const M: usize> {
    /// `ν = z − ẑ`.
    pub nu: SVector<f64, M>,
    /// `S`, the innovation covariance the filter predicted.
    pub s: SMatrix<f64, M, M>,
    /// Which components of `z` arrived.
    pub present: [bool; M],
}

impl<const M: usize> Innovation<M> {
    /// The innovation of a full measurement (every component present).
    pub fn full(nu: SVector<f64, M>, s: SMatrix<f64, M, M>) -> Self {
        Self {
            nu,
            s,
            present: [true; M],
        }
    }

    /// Normalised innovation squared `ε_ν = νᵀ S⁻¹ ν` (χ²(m) if consistent, `m`
    /// the components present), or `None` if `S` is not positive definite.
    pub fn nis(&self) -> Option<f64> {
        mahalanobis_sq(&self.nu, &self.s)
    }

    /// Degrees of freedom of the NIS: the number of components present.
    pub fn dof(&self) -> usize {
        self.present.iter().filter(|p| **p).count()
    }
}

/// Whether every component is present.
#[inline]
pub fn all_present<const M: usize>(present: &[bool; M]) -> bool {
    present.iter().all(|p| *p)
}

/// Makes a linearised measurement update ignore the components that did not
/// arrive: their rows of `H` and entries of `ν` become 0, their rows and columns
/// of `R` those of the identity. Then `S = H·P·Hᵀ + R` is block-diagonal between
/// present and missing components, the gain's missing columns are exactly 0, and
/// the update equals the update with the present components alone.
///
/// Does nothing when every component is present (so a full update's arithmetic is
/// unchanged).
#[inline]
pub fn mask_measurement<const N: usize, const M: usize>(
    present: &[bool; M],
    h: &mut SMatrix<f64, M, N>,
    nu: &mut SVector<f64, M>,
    r: &mut SMatrix<f64, M, M>,
) {
    if all_present(present) {
        return;
    }
    for (i, &here) in present.iter().enumerate() {
        if !here {
            h.row_mut(i).fill(0.0);
            nu[i] = 0.0;
            r.row_mut(i).fill(0.0);
            r.column_mut(i).fill(0.0);
            r[(i, i)] = 1.0;
        }
    }
}

/// `eᵀ P⁻¹ e` via a Cholesky solve; `None` if `P` is not positive definite or the
/// result is not finite. With `e = x − x̂` this is the NEES.
pub fn mahalanobis_sq<const N: usize>(e: &SVector<f64, N>, p: &SMatrix<f64, N, N>) -> Option<f64> {
    let chol = Cholesky::new(*p)?;
    let v = chol.solve(e);
    let d = e.dot(&v);
    d.is_finite().then_some(d)
}

/// A recursive state estimator for an `N`-state model with `M` measurements.
///
/// The driver calls, each step, [`update`](Self::update) when a measurement arrives,
/// reads [`state`](Self::state)/[`covariance`](Self::covariance) (the posterior),
/// then [`predict`](Self::predict) with the torque that was actually applied.
///
/// ```
/// use estlab_estimators::{Ekf, Estimator, JacobianSource};
/// use estlab_model::{Pendulum, PendulumParams, white_accel_q};
/// use nalgebra::{Matrix1, Matrix2, Vector1, Vector2};
///
/// let model = Pendulum::new(PendulumParams::default(), 0.02);
/// let mut ekf = Ekf::new(
///     "ekf-analytic", model, JacobianSource::Analytic,
///     white_accel_q(0.2, 0.02), Matrix1::new(0.06_f64.powi(2)),
///     Vector2::new(0.1, 0.0), Matrix2::new(0.01, 0.0, 0.0, 0.25),
/// ).unwrap();
/// let innovation = ekf.update(&Vector1::new(0.12)).unwrap();
/// assert!(innovation.nis().unwrap() >= 0.0);
/// ekf.predict(&Vector1::new(-3.0)).unwrap();
/// assert!(ekf.covariance()[(1, 1)] < 0.25 + 1.0);
/// ```
///
/// `U` is the number of inputs (1 for every shipped plant).
pub trait Estimator<const N: usize, const M: usize, const U: usize = 1>: Send {
    /// The registry name (`ekf-analytic`, `ukf`, …).
    fn name(&self) -> &str;
    /// Time update with the applied input `u`: `x̂_{k+1|k}`, `P_{k+1|k}`.
    fn predict(&mut self, u: &SVector<f64, U>) -> Result<(), EstimatorError>;
    /// Measurement update with the components of `z` flagged in `present` (the
    /// others are ignored; sensors may run at different rates): `x̂_{k|k}`,
    /// `P_{k|k}`; returns the innovation.
    fn update_masked(
        &mut self,
        z: &SVector<f64, M>,
        present: &[bool; M],
    ) -> Result<Innovation<M>, EstimatorError>;
    /// Measurement update with every component of `z`.
    fn update(&mut self, z: &SVector<f64, M>) -> Result<Innovation<M>, EstimatorError> {
        self.update_masked(z, &[true; M])
    }
    /// The current estimate (posterior after an update, prediction otherwise).
    fn state(&self) -> SVector<f64, N>;
    /// The covariance of [`state`](Self::state).
    fn covariance(&self) -> SMatrix<f64, N, N>;
    /// The innovation of the most recent update, if any happened since the last
    /// predict.
    fn last_innovation(&self) -> Option<Innovation<M>>;
    /// The noise covariances `(Q, R)` in use now, for estimators that adapt
    /// them (`None`: the fixed ones they were built with).
    fn noise(&self) -> Option<(SMatrix<f64, N, N>, SMatrix<f64, M, M>)> {
        None
    }
    /// For a smoother: the smoothed `(x̂_{k|T}, P_{k|T})` of every step so far,
    /// the last one the current estimate (`None`: a causal filter).
    fn smoothed(&self) -> Option<Result<Smoothed<N>, EstimatorError>> {
        None
    }
    /// For a multiple-model estimator ([`Imm`]): the current mode probabilities,
    /// in mode order, summing to 1 (posterior after an update, Markov-predicted
    /// after a predict). `None`: a single-model estimator.
    fn mode_probabilities(&self) -> Option<&[f64]> {
        None
    }
}

/// A smoothed trajectory: `(x̂_{k|T}, P_{k|T})` for every step `k`.
pub type Smoothed<const N: usize> = Vec<(SVector<f64, N>, SMatrix<f64, N, N>)>;

/// `(P + Pᵀ)/2`: removes the round-off asymmetry that would otherwise accumulate.
#[inline]
pub(crate) fn symmetrise<const N: usize>(p: &SMatrix<f64, N, N>) -> SMatrix<f64, N, N> {
    (p + p.transpose()) * 0.5
}

/// The checks every filter makes when it starts: a finite prior with `P₀`
/// positive definite, a finite `Q`, and `R` positive definite.
pub(crate) fn check_start<const N: usize, const M: usize>(
    x0: &SVector<f64, N>,
    p0: &SMatrix<f64, N, N>,
    q: &SMatrix<f64, N, N>,
    r: &SMatrix<f64, M, M>,
) -> Result<(), EstimatorError> {
    check_state(Stage::Init, x0, p0)?;
    if !q.iter().all(|v| v.is_finite()) {
        return Err(EstimatorError::NonFinite {
            stage: Stage::Init,
            what: "process noise Q",
        });
    }
    innovation_cholesky(r).map_err(|_| EstimatorError::NotPositiveDefinite {
        stage: Stage::Init,
        what: "measurement noise R",
    })?;
    Ok(())
}

/// For sigma-point filters: sets the components of a predicted reading that
/// did not arrive to 0 (at every point, so their rows of `S` and columns of
/// `P_xz` vanish off the diagonal). Nothing when all are present.
#[inline]
pub(crate) fn zero_missing<const M: usize>(present: &[bool; M], y: &mut SVector<f64, M>) {
    if all_present(present) {
        return;
    }
    for (i, &here) in present.iter().enumerate() {
        if !here {
            y[i] = 0.0;
        }
    }
}

/// For sigma-point filters: the missing components' `ν` to 0 and their rows
/// and columns of `R` to those of the identity, so the update uses the present
/// components alone. Nothing when all are present.
#[inline]
pub(crate) fn mask_innovation<const M: usize>(
    present: &[bool; M],
    nu: &mut SVector<f64, M>,
    r: &mut SMatrix<f64, M, M>,
) {
    if all_present(present) {
        return;
    }
    for (i, &here) in present.iter().enumerate() {
        if !here {
            nu[i] = 0.0;
            r.row_mut(i).fill(0.0);
            r.column_mut(i).fill(0.0);
            r[(i, i)] = 1.0;
        }
    }
}

/// Checks that `x` and `P` are finite and `P` is positive definite.
#[inline]
pub(crate) fn check_state<const N: usize>(
    stage: Stage,
    x: &SVector<f64, N>,
    p: &SMatrix<f64, N, N>,
) -> Result<(), EstimatorError> {
    check_finite(stage, x, p)?;
    if !is_positive_definite(p) {
        return Err(EstimatorError::NotPositiveDefinite {
            stage,
            what: "covariance",
        });
    }
    Ok(())
}

/// Checks that `x` and `P` are finite.
#[inline]
pub(crate) fn check_finite<const N: usize>(
    stage: Stage,
    x: &SVector<f64, N>,
    p: &SMatrix<f64, N, N>,
) -> Result<(), EstimatorError> {
    if !x.iter().all(|v| v.is_finite()) {
        return Err(EstimatorError::NonFinite {
            stage,
            what: "state",
        });
    }
    if !p.iter().all(|v| v.is_finite()) {
        return Err(EstimatorError::NonFinite {
            stage,
            what: "covariance",
        });
    }
    Ok(())
}

/// Whether a symmetric matrix is positive definite. For `N ≤ 2` by Sylvester's
/// criterion (leading minors positive: `p₀₀ > 0`, `det P > 0`), which the compiler
/// resolves at compile time; otherwise by attempting a Cholesky factorisation.
/// NaN entries are never positive definite.
#[inline]
pub fn is_positive_definite<const N: usize>(p: &SMatrix<f64, N, N>) -> bool {
    match N {
        1 => p[(0, 0)] > 0.0,
        2 => p[(0, 0)] > 0.0 && p[(0, 0)] * p[(1, 1)] - p[(0, 1)] * p[(1, 0)] > 0.0,
        _ => Cholesky::new(*p).is_some(),
    }
}

/// The Kalman gain `K = P_xz · S⁻¹` (for the EKF `P_xz = P Hᵀ`), or the typed
/// error that says `S` is unusable. A scalar `S` is divided directly; larger ones
/// go through a Cholesky solve (`Kᵀ = S⁻¹ P_xzᵀ`, `S` symmetric).
#[inline]
pub(crate) fn kalman_gain<const N: usize, const M: usize>(
    p_xz: &SMatrix<f64, N, M>,
    s_innov: &SMatrix<f64, M, M>,
) -> Result<SMatrix<f64, N, M>, EstimatorError> {
    if M == 1 {
        return Ok(p_xz / scalar_innovation_covariance(s_innov[(0, 0)])?);
    }
    let chol = innovation_cholesky(s_innov)?;
    Ok(chol.solve(&p_xz.transpose()).transpose())
}

/// A scalar innovation covariance `s`, or the typed error that says it is
/// unusable (not finite, or not > 0), as [`innovation_cholesky`] says of a
/// matrix.
#[inline]
pub(crate) fn scalar_innovation_covariance(s: f64) -> Result<f64, EstimatorError> {
    if !s.is_finite() {
        return Err(EstimatorError::NonFinite {
            stage: Stage::Update,
            what: "innovation covariance S",
        });
    }
    if s <= 0.0 {
        return Err(EstimatorError::NotPositiveDefinite {
            stage: Stage::Update,
            what: "innovation covariance S",
        });
    }
    Ok(s)
}

/// Cholesky factor of `S`, or the typed error that says `S` is unusable.
#[inline]
pub(crate) fn innovation_cholesky<const M: usize>(
    s: &SMatrix<f64, M, M>,
) -> Result<Cholesky<f64, nalgebra::Const<M>>, EstimatorError> {
    if !s.iter().all(|v| v.is_finite()) {
        return Err(EstimatorError::NonFinite {
            stage: Stage::Update,
            what: "innovation covariance S",
        });
    }
    Cholesky::new(*s).ok_or(EstimatorError::NotPositiveDefinite {
        stage: Stage::Update,
        what: "innovation covariance S",
    })
}
