//! `iekf`: the iterated extended Kalman filter (Bell & Cathey 1993).

use crate::registry::{Boxed, BuildContext, EstimatorDef, ParamError, ParamReader};
use crate::{
    Ekf, Estimator, EstimatorError, Innovation, JacobianSource, Stage, check_state, kalman_gain,
    mask_measurement, symmetrise,
};
use estlab_model::Model;
use nalgebra::{SMatrix, SVector};

/// How the measurement update iterates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IekfParams {
    /// At most this many linearisations (≥ 1; 1 is the EKF). Default 10.
    pub max_iterations: u32,
    /// Stop when the step `‖x_{i+1} − x_i‖` is at most `tolerance·max(1, ‖x_i‖)`.
    /// Default 1e-10.
    pub tolerance: f64,
}

impl Default for IekfParams {
    fn default() -> Self {
        Self {
            max_iterations: 10,
            tolerance: 1e-10,
        }
    }
}

/// The iterated EKF: the EKF's predict; the update is Gauss–Newton on the
/// maximum a posteriori state, relinearising `h` at each iterate,
///
/// ```text
/// x_0 = x⁻,   H_i = ∂h/∂x(x_i),   K_i = P⁻·H_iᵀ·(H_i·P⁻·H_iᵀ + R)⁻¹
/// x_{i+1} = x⁻ + K_i·(z − h(x_i) − H_i·(x⁻ − x_i))
/// ```
///
/// until the step is below the tolerance or `max_iterations` linearisations
/// have been made; then `P⁺ = (I − K·H)·P⁻·(I − K·H)ᵀ + K·R·Kᵀ` with the last
/// `H` and `K` (Joseph form, symmetrised). With one iteration it is the EKF.
/// The innovation reported (for NIS) is the prior's: `ν = z − h(x⁻)`,
/// `S = H_0·P⁻·H_0ᵀ + R`. Missing readings are masked as in the EKF.
#[derive(Debug, Clone)]
pub struct Iekf<Mdl, const N: usize, const M: usize, const U: usize = 1> {
    ekf: Ekf<Mdl, N, M, U>,
    params: IekfParams,
}

impl<Mdl: Model<N, M, U>, const N: usize, const M: usize, const U: usize> Iekf<Mdl, N, M, U> {
    /// Registry name.
    pub const NAME: &'static str = "iekf";

    /// An IEKF from the prior `(x0, p0)` (the checks of [`Ekf::new`]).
    pub fn new(
        model: Mdl,
        params: IekfParams,
        q: SMatrix<f64, N, N>,
        r: SMatrix<f64, M, M>,
        x0: SVector<f64, N>,
        p0: SMatrix<f64, N, N>,
    ) -> Result<Self, EstimatorError> {
        if params.max_iterations == 0 || params.tolerance.is_nan() || params.tolerance < 0.0 {
            return Err(EstimatorError::InvalidParameter(format!(
                "IEKF needs max_iterations ≥ 1 and tolerance ≥ 0 (got {params:?})"
            )));
        }
        Ok(Self {
            ekf: Ekf::new(Self::NAME, model, JacobianSource::Analytic, q, r, x0, p0)?,
            params,
        })
    }
}

impl<Mdl: Model<N, M, U>, const N: usize, const M: usize, const U: usize> Estimator<N, M, U>
    for Iekf<Mdl, N, M, U>
{
    fn name(&self) -> &str {
        Self::NAME
    }

    fn predict(&mut self, u: &SVector<f64, U>) -> Result<(), EstimatorError> {
        self.ekf.predict(u)
    }

    fn update_masked(
        &mut self,
        z: &SVector<f64, M>,
        present: &[bool; M],
    ) -> Result<Innovation<M>, EstimatorError> {
        let (model, r0) = (self.ekf.model(), self.ekf.measurement_noise());
        let (x_prior, p_prior) = (self.ekf.state(), self.ekf.covariance());
        // One Gauss–Newton step from the iterate `xi`: its H, gain, masked R,
        // the innovation it linearises and the next iterate.
        let step = |xi: &SVector<f64, N>| -> Result<_, EstimatorError> {
            let mut h = model.measurement_jacobian(xi);
            let mut nu = z - model.measure(xi) - h * (x_prior - xi);
            let mut r = r0;
            mask_measurement(present, &mut h, &mut nu, &mut r);
            let pht = p_prior * h.transpose();
            let s = h * pht + r;
            let gain = kalman_gain(&pht, &s)?;
            Ok((h, gain, r, nu, s, x_prior + gain * nu))
        };
        // The first linearisation is at the prediction: the EKF's update, and
        // the innovation reported.
        let (mut h, mut gain, mut r, nu, s, mut xi) = step(&x_prior)?;
        let innovation = Innovation {
            nu,
            s,
            present: *present,
        };
        let mut moved = (xi - x_prior).norm();
        let mut from = x_prior.norm().max(1.0);
        for _ in 1..self.params.max_iterations {
            if moved <= self.params.tolerance * from {
                break;
            }
            let (h2, gain2, r2, _, _, next) = step(&xi)?;
            (moved, from) = ((next - xi).norm(), xi.norm().max(1.0));
            (h, gain, r, xi) = (h2, gain2, r2, next);
        }
        let i_kh = SMatrix::<f64, N, N>::identity() - gain * h;
        let p_post = symmetrise(&(i_kh * p_prior * i_kh.transpose() + gain * r * gain.transpose()));
        check_state(Stage::Update, &xi, &p_post)?;
        self.ekf.set_posterior(xi, p_post, innovation);
        Ok(innovation)
    }

    fn state(&self) -> SVector<f64, N> {
        self.ekf.state()
    }

    fn covariance(&self) -> SMatrix<f64, N, N> {
        self.ekf.covariance()
    }

    fn last_innovation(&self) -> Option<Innovation<M>> {
        self.ekf.last_innovation()
    }
}

/// `iekf`: [`Iekf`]; parameters `max_iterations` (default 10) and `tolerance`
/// (default 1e-10).
#[derive(Debug, Clone, Copy)]
pub struct IekfDef;

impl EstimatorDef for IekfDef {
    const NAME: &'static str = "iekf";
    const SUMMARY: &'static str = "iterated EKF, Gauss-Newton update (max_iterations, tolerance)";
    const PARAMS: &'static [&'static str] = &["max_iterations", "tolerance"];
    type Params = IekfParams;

    fn parse(p: &mut ParamReader<'_>, _n: usize) -> Result<IekfParams, ParamError> {
        let d = IekfParams::default();
        let max_iterations = match p.number("max_iterations")? {
            None => d.max_iterations,
            Some(v) if v >= 1.0 && v.fract() == 0.0 && v <= 1000.0 => v as u32,
            Some(v) => {
                return Err(ParamError::new(
                    "max_iterations",
                    format!("{v} is not allowed: a whole number from 1 to 1000"),
                ));
            }
        };
        let tolerance = match p.number("tolerance")? {
            None => d.tolerance,
            Some(v) if v >= 0.0 && v.is_finite() => v,
            Some(v) => {
                return Err(ParamError::new(
                    "tolerance",
                    format!("{v} is not allowed: a finite number ≥ 0"),
                ));
            }
        };
        Ok(IekfParams {
            max_iterations,
            tolerance,
        })
    }

    fn build<Mdl, const N: usize, const M: usize, const U: usize>(
        params: &IekfParams,
        ctx: &BuildContext<'_, Mdl, N, M, U>,
    ) -> Result<Boxed<N, M, U>, EstimatorError>
    where
        Mdl: Model<N, M, U> + Clone + 'static,
    {
        Ok(Box::new(Iekf::new(
            ctx.model.clone(),
            *params,
            ctx.q,
            ctx.r,
            ctx.prior_mean,
            ctx.prior_cov,
        )?))
    }
}
