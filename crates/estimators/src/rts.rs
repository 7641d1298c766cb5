//! `rts-ekf`, `rts-ukf`: Rauch–Tung–Striebel smoothing of a finished run
//! (Rauch, Tung & Striebel 1965; the unscented form of Särkkä 2008).

use crate::registry::{Boxed, BuildContext, EstimatorDef, ParamError, ParamReader};
use crate::{
    Ekf, Estimator, EstimatorError, Innovation, JacobianSource, Smoothed, Stage, Ukf, UkfParams,
    symmetrise, unscented_transform,
};
use estlab_model::Model;
use nalgebra::{Cholesky, SMatrix, SVector};

/// One step of a forward pass, what the smoother needs of it: the posterior
/// `x̂_{k|k}`, `P_{k|k}`, the prediction from it `x̂_{k+1|k}`, `P_{k+1|k}`, and
/// the cross covariance `C_k = Cov(x_k, x_{k+1} | z_{1..k})`: `P_{k|k}·F_kᵀ`
/// for the EKF, `Σ Wcᵢ(χᵢ − x̂_{k|k})(f(χᵢ) − x̂_{k+1|k})ᵀ` for the UKF.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForwardStep<const N: usize> {
    /// `x̂_{k|k}`.
    pub x: SVector<f64, N>,
    /// `P_{k|k}`.
    pub p: SMatrix<f64, N, N>,
    /// `x̂_{k+1|k}`.
    pub x_next: SVector<f64, N>,
    /// `P_{k+1|k}`.
    pub p_next: SMatrix<f64, N, N>,
    /// `C_k`.
    pub cross: SMatrix<f64, N, N>,
}

/// The RTS backward pass. `steps[k]` are the forward steps `k = 0 … T−2` and
/// `last` the final posterior `(x̂_{T−1|T−1}, P_{T−1|T−1})`; returns the smoothed
/// `(x̂_{k|T}, P_{k|T})` for `k = 0 … T−1`:
///
/// ```text
/// G_k = C_k·P_{k+1|k}⁻¹
/// x̂_{k|T} = x̂_{k|k} + G_k·(x̂_{k+1|T} − x̂_{k+1|k})
/// P_{k|T} = P_{k|k} + G_k·(P_{k+1|T} − P_{k+1|k})·G_kᵀ      (symmetrised)
/// ```
pub fn rts_smooth<const N: usize>(
    steps: &[ForwardStep<N>],
    last: (SVector<f64, N>, SMatrix<f64, N, N>),
) -> Result<Smoothed<N>, EstimatorError> {
    let mut out = vec![last; steps.len() + 1];
    for (k, s) in steps.iter().enumerate().rev() {
        let chol = Cholesky::new(s.p_next).ok_or(EstimatorError::NotPositiveDefinite {
            stage: Stage::Update,
            what: "predicted covariance (smoother gain)",
        })?;
        // G = C·P⁻¹, i.e. Gᵀ = P⁻¹·Cᵀ (P symmetric).
        let gain = chol.solve(&s.cross.transpose()).transpose();
        let (x_next, p_next) = out[k + 1];
        let x = s.x + gain * (x_next - s.x_next);
        let p = symmetrise(&(s.p + gain * (p_next - s.p_next) * gain.transpose()));
        if !x.iter().chain(p.iter()).all(|v| v.is_finite()) {
            return Err(EstimatorError::NonFinite {
                stage: Stage::Update,
                what: "smoothed state",
            });
        }
        out[k] = (x, p);
    }
    Ok(out)
}

/// How a forward filter gives the smoother its cross covariance `C_k`.
pub trait SmoothableFilter<const N: usize, const M: usize, const U: usize>:
    Estimator<N, M, U>
{
    /// `C_k` for a predict with `u` from the current posterior.
    fn cross_covariance(&self, u: &SVector<f64, U>) -> Result<SMatrix<f64, N, N>, EstimatorError>;
}

impl<Mdl: Model<N, M, U>, const N: usize, const M: usize, const U: usize> SmoothableFilter<N, M, U>
    for Ekf<Mdl, N, M, U>
{
    fn cross_covariance(&self, u: &SVector<f64, U>) -> Result<SMatrix<f64, N, N>, EstimatorError> {
        let f = self.jacobian_at(&self.state(), u);
        Ok(self.covariance() * f.transpose())
    }
}

impl<Mdl: Model<N, M, U>, const N: usize, const M: usize, const U: usize> SmoothableFilter<N, M, U>
    for Ukf<Mdl, N, M, U>
{
    fn cross_covariance(&self, u: &SVector<f64, U>) -> Result<SMatrix<f64, N, N>, EstimatorError> {
        let model = self.model();
        let ut = unscented_transform(
            Stage::Predict,
            &self.state(),
            &self.covariance(),
            self.weights(),
            |x| model.transition(x, u),
        )?;
        Ok(ut.cross)
    }
}

/// A forward filter that remembers its steps, so that the run can be smoothed
/// when it is over ([`Estimator::smoothed`]). In the loop it *is* the forward
/// filter (the controller sees the causal estimate; the smoother cannot drive
/// it); the runner then replaces the run's estimates by the smoothed ones, so
/// the tables show the offline reference the causal filters are judged against.
/// It keeps one [`ForwardStep`] per predict (a growing buffer: the only
/// estimator here whose steps allocate).
#[derive(Debug, Clone)]
pub struct Rts<F, const N: usize> {
    name: &'static str,
    forward: F,
    steps: Vec<ForwardStep<N>>,
}

impl<F, const N: usize> Rts<F, N> {
    /// Wraps a forward filter.
    pub fn new(name: &'static str, forward: F) -> Self {
        Self {
            name,
            forward,
            steps: Vec::new(),
        }
    }
}

impl<F, const N: usize, const M: usize, const U: usize> Estimator<N, M, U> for Rts<F, N>
where
    F: SmoothableFilter<N, M, U>,
{
    fn name(&self) -> &str {
        self.name
    }

    fn predict(&mut self, u: &SVector<f64, U>) -> Result<(), EstimatorError> {
        let (x, p) = (self.forward.state(), self.forward.covariance());
        let cross = self.forward.cross_covariance(u)?;
        self.forward.predict(u)?;
        self.steps.push(ForwardStep {
            x,
            p,
            x_next: self.forward.state(),
            p_next: self.forward.covariance(),
            cross,
        });
        Ok(())
    }

    fn update_masked(
        &mut self,
        z: &SVector<f64, M>,
        present: &[bool; M],
    ) -> Result<Innovation<M>, EstimatorError> {
        self.forward.update_masked(z, present)
    }

    fn state(&self) -> SVector<f64, N> {
        self.forward.state()
    }

    fn covariance(&self) -> SMatrix<f64, N, N> {
        self.forward.covariance()
    }

    fn last_innovation(&self) -> Option<Innovation<M>> {
        self.forward.last_innovation()
    }

    fn smoothed(&self) -> Option<Result<Smoothed<N>, EstimatorError>> {
        Some(rts_smooth(
            &self.steps,
            (self.forward.state(), self.forward.covariance()),
        ))
    }
}

/// `rts-ekf`: [`Rts`] over `ekf-analytic`. No parameters.
#[derive(Debug, Clone, Copy)]
pub struct RtsEkfDef;

impl EstimatorDef for RtsEkfDef {
    const NAME: &'static str = "rts-ekf";
    const SMOOTHS: bool = true;
    const SUMMARY: &'static str =
        "RTS smoother over the EKF (offline: the run's estimates are the smoothed ones)";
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
        let ekf = Ekf::new(
            "ekf-analytic",
            ctx.model.clone(),
            JacobianSource::Analytic,
            ctx.q,
            ctx.r,
            ctx.prior_mean,
            ctx.prior_cov,
        )?;
        Ok(Box::new(Rts::new(Self::NAME, ekf)))
    }
}

/// `rts-ukf`: [`Rts`] over `ukf` (unscented RTS, Särkkä 2008); the UKF's
/// parameters `alpha`, `beta`, `kappa`.
#[derive(Debug, Clone, Copy)]
pub struct RtsUkfDef;

impl EstimatorDef for RtsUkfDef {
    const NAME: &'static str = "rts-ukf";
    const SMOOTHS: bool = true;
    const SUMMARY: &'static str =
        "unscented RTS smoother over the UKF (offline: the run's estimates are the smoothed ones)";
    const PARAMS: &'static [&'static str] = &["alpha", "beta", "kappa"];
    type Params = UkfParams;

    fn parse(p: &mut ParamReader<'_>, n: usize) -> Result<UkfParams, ParamError> {
        <crate::UkfDef as EstimatorDef>::parse(p, n)
    }

    fn build<Mdl, const N: usize, const M: usize, const U: usize>(
        params: &UkfParams,
        ctx: &BuildContext<'_, Mdl, N, M, U>,
    ) -> Result<Boxed<N, M, U>, EstimatorError>
    where
        Mdl: Model<N, M, U> + Clone + 'static,
    {
        let ukf = Ukf::new(
            ctx.model.clone(),
            *params,
            ctx.q,
            ctx.r,
            ctx.prior_mean,
            ctx.prior_cov,
        )?;
        Ok(Box::new(Rts::new(Self::NAME, ukf)))
    }
}
