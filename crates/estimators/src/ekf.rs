//! The extended Kalman filter, with the Jacobian from the model or by differences.

use crate::registry::{Boxed, BuildContext, EstimatorDef, ParamError, ParamReader};
use crate::{
    Estimator, EstimatorError, FdScheme, Innovation, Stage, check_start, check_state, fd_jacobian,
    kalman_gain, mask_measurement, symmetrise,
};
use estlab_model::Model;
use nalgebra::{SMatrix, SVector};

/// Where the EKF's transition Jacobian `F` comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JacobianSource {
    /// [`Model::transition_jacobian`], the analytical derivative.
    Analytic,
    /// Finite differences of [`Model::transition`] ([`crate::fd_jacobian`]).
    FiniteDifference(FdScheme),
}

/// Extended Kalman filter.
///
/// **Predict** (with the applied input `u`):
/// ```text
/// F      = ∂f/∂x (x_post, u)
/// x_pred = f(x_post, u)
/// P_pred = F·P_post·Fᵀ + Q,   then symmetrised
/// ```
/// With `inflation` λ (per unit time, DAPPER's `ExtKF(infl)`), the predict is
/// `P_pred = λ^dt·F·P_post·Fᵀ + Q`; without it (λ = 1) the factor is not applied.
/// **Update** (with a measurement `z`):
/// ```text
/// H = ∂h/∂x (x_pred),   ν = z − h(x_pred),   S = H·P_pred·Hᵀ + R
/// K = P_pred·Hᵀ·S⁻¹     (S⁻¹ by Cholesky)
/// x_post = x_pred + K·ν
/// P_post = (I − K·H)·P_pred·(I − K·H)ᵀ + K·R·Kᵀ,   then symmetrised  (Joseph form)
/// ```
/// The Joseph form keeps `P` positive semi-definite for any gain, not only the
/// optimal one, and is less sensitive to round-off than `(I − KH)P`.
///
/// When only some components of `z` arrive, the update uses those alone
/// ([`crate::mask_measurement`]).
#[derive(Debug, Clone)]
pub struct Ekf<Mdl, const N: usize, const M: usize, const U: usize = 1> {
    name: &'static str,
    model: Mdl,
    jacobian: JacobianSource,
    q: SMatrix<f64, N, N>,
    r: SMatrix<f64, M, M>,
    x: SVector<f64, N>,
    p: SMatrix<f64, N, N>,
    /// `λ^dt`, the predicted covariance's factor; `None` without inflation.
    inflation: Option<f64>,
    innovation: Option<Innovation<M>>,
    _input: std::marker::PhantomData<[f64; U]>,
}

impl<Mdl: Model<N, M, U>, const N: usize, const M: usize, const U: usize> Ekf<Mdl, N, M, U> {
    /// An EKF starting from the prior `(x0, p0)`; fails if the prior or the noise
    /// covariances are not finite or `p0`, `r` not positive definite.
    pub fn new(
        name: &'static str,
        model: Mdl,
        jacobian: JacobianSource,
        q: SMatrix<f64, N, N>,
        r: SMatrix<f64, M, M>,
        x0: SVector<f64, N>,
        p0: SMatrix<f64, N, N>,
    ) -> Result<Self, EstimatorError> {
        check_start(&x0, &p0, &q, &r)?;
        Ok(Self {
            name,
            model,
            jacobian,
            q,
            r,
            x: x0,
            p: p0,
            inflation: None,
            innovation: None,
            _input: std::marker::PhantomData,
        })
    }

    /// The same filter with multiplicative inflation `per_unit_time` (λ > 0):
    /// each predict multiplies `F·P·Fᵀ` by `λ^dt`; λ = 1 leaves it as it was.
    pub fn with_inflation(mut self, per_unit_time: f64) -> Self {
        self.inflation = (per_unit_time != 1.0).then(|| per_unit_time.powf(self.model.dt()));
        self
    }

    /// The filters' model.
    pub fn model(&self) -> &Mdl {
        &self.model
    }

    /// `R`.
    pub fn measurement_noise(&self) -> SMatrix<f64, M, M> {
        self.r
    }

    /// Sets the posterior of an update computed elsewhere (the IEKF's).
    pub(crate) fn set_posterior(
        &mut self,
        x: SVector<f64, N>,
        p: SMatrix<f64, N, N>,
        innovation: Innovation<M>,
    ) {
        self.x = x;
        self.p = p;
        self.innovation = Some(innovation);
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

    /// The transition Jacobian this filter would use at `(x, u)`.
    pub fn jacobian_at(&self, x: &SVector<f64, N>, u: &SVector<f64, U>) -> SMatrix<f64, N, N> {
        match self.jacobian {
            JacobianSource::Analytic => self.model.transition_jacobian(x, u),
            JacobianSource::FiniteDifference(scheme) => fd_jacobian(&self.model, x, u, scheme),
        }
    }
}

impl<Mdl: Model<N, M, U>, const N: usize, const M: usize, const U: usize> Estimator<N, M, U>
    for Ekf<Mdl, N, M, U>
{
    fn name(&self) -> &str {
        self.name
    }

    fn predict(&mut self, u: &SVector<f64, U>) -> Result<(), EstimatorError> {
        // With the analytical Jacobian, `f` and `F` in one call, which shares
        // their work (`Model::transition_with_jacobian`; the same numbers).
        let (x_pred, f) = match self.jacobian {
            JacobianSource::Analytic => self.model.transition_with_jacobian(&self.x, u),
            JacobianSource::FiniteDifference(scheme) => (
                self.model.transition(&self.x, u),
                fd_jacobian(&self.model, &self.x, u, scheme),
            ),
        };
        let fpf = f * self.p * f.transpose();
        let p_pred = match self.inflation {
            None => symmetrise(&(fpf + self.q)),
            Some(a) => symmetrise(&(fpf * a + self.q)),
        };
        check_state(Stage::Predict, &x_pred, &p_pred)?;
        self.x = x_pred;
        self.p = p_pred;
        self.innovation = None;
        Ok(())
    }

    fn update_masked(
        &mut self,
        z: &SVector<f64, M>,
        present: &[bool; M],
    ) -> Result<Innovation<M>, EstimatorError> {
        let mut h = self.model.measurement_jacobian(&self.x);
        let mut nu = z - self.model.measure(&self.x);
        let mut r = self.r;
        mask_measurement(present, &mut h, &mut nu, &mut r);
        let pht = self.p * h.transpose();
        let s_innov = h * pht + r;
        let gain = kalman_gain(&pht, &s_innov)?;
        let x_post = self.x + gain * nu;
        let i_kh = SMatrix::<f64, N, N>::identity() - gain * h;
        let p_post = symmetrise(&(i_kh * self.p * i_kh.transpose() + gain * r * gain.transpose()));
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

/// The EKF of a run: the context's model, noise and prior, the given Jacobian.
fn of_context<Mdl, const N: usize, const M: usize, const U: usize>(
    name: &'static str,
    jacobian: JacobianSource,
    ctx: &BuildContext<'_, Mdl, N, M, U>,
) -> Result<Ekf<Mdl, N, M, U>, EstimatorError>
where
    Mdl: Model<N, M, U> + Clone + 'static,
{
    Ekf::new(
        name,
        ctx.model.clone(),
        jacobian,
        ctx.q,
        ctx.r,
        ctx.prior_mean,
        ctx.prior_cov,
    )
}

/// `ekf-analytic`'s parameter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EkfParams {
    /// Multiplicative inflation per unit time, λ > 0 (default 1: none).
    pub inflation: f64,
}

impl Default for EkfParams {
    fn default() -> Self {
        Self { inflation: 1.0 }
    }
}

/// `ekf-analytic`: the EKF with the model's analytical Jacobian; parameter
/// `inflation` (per unit time, default 1).
#[derive(Debug, Clone, Copy)]
pub struct EkfAnalytic;

impl EstimatorDef for EkfAnalytic {
    const NAME: &'static str = "ekf-analytic";
    const SUMMARY: &'static str =
        "EKF, analytical Jacobian, Joseph update (inflation per unit time)";
    const PARAMS: &'static [&'static str] = &["inflation"];
    type Params = EkfParams;

    fn parse(p: &mut ParamReader<'_>, _n: usize) -> Result<EkfParams, ParamError> {
        Ok(EkfParams {
            inflation: inflation(p)?,
        })
    }

    fn build<Mdl, const N: usize, const M: usize, const U: usize>(
        params: &EkfParams,
        ctx: &BuildContext<'_, Mdl, N, M, U>,
    ) -> Result<Boxed<N, M, U>, EstimatorError>
    where
        Mdl: Model<N, M, U> + Clone + 'static,
    {
        Ok(Box::new(
            of_context(Self::NAME, JacobianSource::Analytic, ctx)?.with_inflation(params.inflation),
        ))
    }
}

/// The `inflation` parameter: a finite factor > 0, default 1 (none).
pub(crate) fn inflation(p: &ParamReader<'_>) -> Result<f64, ParamError> {
    match p.number("inflation")? {
        None => Ok(1.0),
        Some(v) if v.is_finite() && v > 0.0 => Ok(v),
        Some(v) => Err(ParamError::new(
            "inflation",
            format!("{v} is not allowed: a finite factor > 0 is required (1: none)"),
        )),
    }
}

/// `ekf-fd`: the EKF with a finite-difference Jacobian; parameter `scheme`
/// (`central`, the default, or `forward`).
#[derive(Debug, Clone, Copy)]
pub struct EkfFd;

impl EstimatorDef for EkfFd {
    const NAME: &'static str = "ekf-fd";
    const SUMMARY: &'static str = "EKF, finite-difference Jacobian (scheme: central|forward)";
    const PARAMS: &'static [&'static str] = &["scheme"];
    type Params = FdScheme;

    fn parse(p: &mut ParamReader<'_>, _n: usize) -> Result<FdScheme, ParamError> {
        match p.string("scheme")?.as_deref() {
            None | Some("central") => Ok(FdScheme::Central),
            Some("forward") => Ok(FdScheme::Forward),
            Some(other) => Err(ParamError::new(
                "scheme",
                format!("unknown scheme `{other}` (allowed: central, forward)"),
            )),
        }
    }

    fn build<Mdl, const N: usize, const M: usize, const U: usize>(
        scheme: &FdScheme,
        ctx: &BuildContext<'_, Mdl, N, M, U>,
    ) -> Result<Boxed<N, M, U>, EstimatorError>
    where
        Mdl: Model<N, M, U> + Clone + 'static,
    {
        Ok(Box::new(of_context(
            Self::NAME,
            JacobianSource::FiniteDifference(*scheme),
            ctx,
        )?))
    }
}
