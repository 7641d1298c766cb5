//! `sr-ekf`: the square-root covariance EKF in array form (Morf & Kailath 1975).

use crate::registry::{Boxed, BuildContext, EstimatorDef, ParamError, ParamReader};
use crate::square_root::{Tria, array_update, check_factor, masked_r_sqrt, start_factors};
use crate::{Estimator, EstimatorError, Innovation, Stage, mask_measurement};
use estlab_model::Model;
use nalgebra::{SMatrix, SVector};

/// Square-root covariance EKF: the `ekf-analytic` equations (the model's
/// analytical Jacobians) propagating the lower Cholesky factor `S` of `P`,
/// every factor from a Householder triangularisation (`tria`):
///
/// ```text
/// predict:  F = ∂f/∂x(x, u),  x⁻ = f(x, u),  S⁻ = tria([F·S, √Q])           (N × 2N)
/// update:   H = ∂h/∂x(x⁻),  ν = z − h(x⁻)
///           tria([[√R, H·S⁻], [0, S⁻]]) = [[S_y, 0], [K̄, S⁺]]               ((M+N) × (M+N))
///           K = K̄·S_y⁻¹,  x⁺ = x⁻ + K̄·(S_y⁻¹·ν)
/// ```
///
/// The pre-array's `A·Aᵀ` is `[[H·P⁻·Hᵀ + R, H·P⁻], [P⁻·Hᵀ, P⁻]]`; an orthogonal
/// `Θ` leaves it unchanged, so `S_y·S_yᵀ = S`, `K̄ = P⁻·Hᵀ·S_y⁻ᵀ` and
/// `S⁺·S⁺ᵀ = P⁻ − K̄·K̄ᵀ = P⁻ − P⁻Hᵀ·S⁻¹·H·P⁻`. For the optimal gain this is the
/// Joseph form's `P⁺` too, and it is positive semi-definite by construction.
/// Missing components are masked as in the EKF ([`crate::mask_measurement`]).
/// With `inflation` λ (per unit time, as the EKF's) the predict's pre-array is
/// `[√(λ^dt)·F·S, √Q]`, so `P⁻ = λ^dt·F·P·Fᵀ + Q`.
#[derive(Debug, Clone)]
pub struct SrEkf<Mdl, const N: usize, const M: usize, const U: usize = 1> {
    model: Mdl,
    q_sqrt: SMatrix<f64, N, N>,
    /// `Q = 0`: the predict's pre-array is `F·S` alone (its `√Q` block would
    /// be zeros, which the reflections leave zero and add nothing to).
    noiseless: bool,
    r: SMatrix<f64, M, M>,
    r_sqrt: SMatrix<f64, M, M>,
    x: SVector<f64, N>,
    s: SMatrix<f64, N, N>,
    /// `√(λ^dt)`; `None` without inflation.
    inflation_sqrt: Option<f64>,
    innovation: Option<Innovation<M>>,
    work: Tria,
    _input: std::marker::PhantomData<[f64; U]>,
}

impl<Mdl, const N: usize, const M: usize, const U: usize> SrEkf<Mdl, N, M, U> {
    /// Registry name.
    pub const NAME: &'static str = "sr-ekf";

    /// An SR-EKF from the prior `(x0, p0)`; the checks of [`crate::Ekf::new`].
    pub fn new(
        model: Mdl,
        q: SMatrix<f64, N, N>,
        r: SMatrix<f64, M, M>,
        x0: SVector<f64, N>,
        p0: SMatrix<f64, N, N>,
    ) -> Result<Self, EstimatorError> {
        let (s0, q_sqrt, r_sqrt) = start_factors(&x0, &p0, &q, &r)?;
        Ok(Self {
            model,
            noiseless: q_sqrt.iter().all(|v| *v == 0.0),
            q_sqrt,
            r,
            r_sqrt,
            x: x0,
            s: s0,
            inflation_sqrt: None,
            innovation: None,
            work: Tria::with_capacity((2 * N * N).max((M + N) * (M + N))),
            _input: std::marker::PhantomData,
        })
    }

    /// The lower-triangular factor `S` (non-negative diagonal), `S·Sᵀ = P`.
    pub fn factor(&self) -> SMatrix<f64, N, N> {
        self.s
    }
}

impl<Mdl: Model<N, M, U>, const N: usize, const M: usize, const U: usize> SrEkf<Mdl, N, M, U> {
    /// The same filter with multiplicative inflation `per_unit_time` (λ > 0)
    /// of the predicted covariance; λ = 1 leaves it as it was.
    pub fn with_inflation(mut self, per_unit_time: f64) -> Self {
        self.inflation_sqrt =
            (per_unit_time != 1.0).then(|| per_unit_time.powf(self.model.dt()).sqrt());
        self
    }
}

impl<Mdl: Model<N, M, U>, const N: usize, const M: usize, const U: usize> Estimator<N, M, U>
    for SrEkf<Mdl, N, M, U>
{
    fn name(&self) -> &str {
        Self::NAME
    }

    fn predict(&mut self, u: &SVector<f64, U>) -> Result<(), EstimatorError> {
        let (x_pred, f) = self.model.transition_with_jacobian(&self.x, u);
        let noiseless = self.noiseless;
        self.work.start(N, if noiseless { N } else { 2 * N });
        match self.inflation_sqrt {
            None => self.work.put(0, 0, &(f * self.s)),
            Some(a) => self.work.put(0, 0, &(f * self.s * a)),
        }
        if !noiseless {
            self.work.put(0, N, &self.q_sqrt);
        }
        self.work.triangularise();
        let s = self.work.block::<N, N>(0, 0);
        check_factor(Stage::Predict, &x_pred, &s)?;
        self.x = x_pred;
        self.s = s;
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
        let r_sqrt = masked_r_sqrt(present, &r, &self.r_sqrt)?;
        self.work.start(M + N, M + N);
        self.work.put(0, 0, &r_sqrt);
        self.work.put(0, M, &(h * self.s));
        self.work.put(M, M, &self.s);
        // `√R` is lower triangular and the block below it zero.
        self.work.triangularise_led(M);
        let (x_post, s_post, innovation) = array_update(&self.work, &self.x, nu, present)?;
        self.x = x_post;
        self.s = s_post;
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

/// `sr-ekf`: [`SrEkf`]; parameter `inflation` (per unit time, default 1).
#[derive(Debug, Clone, Copy)]
pub struct SrEkfDef;

impl EstimatorDef for SrEkfDef {
    const NAME: &'static str = "sr-ekf";
    const SUMMARY: &'static str =
        "square-root covariance EKF, analytical Jacobian, QR array form (Morf-Kailath)";
    const PARAMS: &'static [&'static str] = &["inflation"];
    type Params = crate::EkfParams;

    fn parse(p: &mut ParamReader<'_>, _n: usize) -> Result<crate::EkfParams, ParamError> {
        Ok(crate::EkfParams {
            inflation: crate::ekf::inflation(p)?,
        })
    }

    fn build<Mdl, const N: usize, const M: usize, const U: usize>(
        params: &crate::EkfParams,
        ctx: &BuildContext<'_, Mdl, N, M, U>,
    ) -> Result<Boxed<N, M, U>, EstimatorError>
    where
        Mdl: Model<N, M, U> + Clone + 'static,
    {
        Ok(Box::new(
            SrEkf::new(
                ctx.model.clone(),
                ctx.q,
                ctx.r,
                ctx.prior_mean,
                ctx.prior_cov,
            )?
            .with_inflation(params.inflation),
        ))
    }
}
