//! `sr-ckf`: the square-root cubature Kalman filter (Arasaratnam & Haykin 2009).

use crate::registry::{Boxed, BuildContext, EstimatorDef, ParamError, ParamReader};
use crate::square_root::{Tria, array_update, check_factor, masked_r_sqrt, start_factors};
use crate::{Estimator, EstimatorError, Innovation, Stage, mask_innovation, zero_missing};
use estlab_model::Model;
use nalgebra::{SMatrix, SVector};

/// Square-root CKF: the [`crate::Ckf`] (2n points `x ± √n·S_i`, each weighted
/// `1/(2n)`) propagating the lower Cholesky factor `S` of `P`, with every
/// factor from a Householder triangularisation (`tria`) and no rank-one step:
///
/// ```text
/// predict:  𝒳_i = f(χ_i),  x⁻ = Σ 𝒳_i/(2n),  𝒳* = [𝒳_i − x⁻]/√(2n)
///           S⁻ = tria([𝒳*, √Q])                                        (N × 3N)
/// update:   χ_i redrawn from (x⁻, S⁻),  𝒵_i = h(χ_i),  ẑ = Σ 𝒵_i/(2n)
///           𝒵* = [𝒵_i − ẑ]/√(2n),  χ* = [χ_i − x⁻]/√(2n)
///           tria([[𝒵*, √R], [χ*, 0]]) = [[S_zz, 0], [P_xz·S_zz⁻ᵀ, S⁺]]      ((M+N) × (2N+M))
///           K = (P_xz·S_zz⁻ᵀ)·S_zz⁻¹,  x⁺ = x⁻ + K·ν
/// ```
///
/// (the joint pre-array's `A·Aᵀ` is `[[S, P_zx], [P_xz, P⁻]]`, so the lower-right
/// block of its triangular factor is the factor of `P⁻ − P_xz·S⁻¹·P_zx`).
/// Missing components are masked as in the CKF.
#[derive(Debug, Clone)]
pub struct SrCkf<Mdl, const N: usize, const M: usize, const U: usize = 1> {
    model: Mdl,
    q_sqrt: SMatrix<f64, N, N>,
    r: SMatrix<f64, M, M>,
    r_sqrt: SMatrix<f64, M, M>,
    x: SVector<f64, N>,
    s: SMatrix<f64, N, N>,
    innovation: Option<Innovation<M>>,
    work: Tria,
    _input: std::marker::PhantomData<[f64; U]>,
}

/// The cubature points of `(x, S)` through `g`: the mean and the `±` images as
/// columns, with `L = √n·S`.
struct Cubature<const N: usize, const K: usize> {
    mean: SVector<f64, K>,
    plus: SMatrix<f64, K, N>,
    minus: SMatrix<f64, K, N>,
    spread: SMatrix<f64, N, N>,
}

fn cubature<const N: usize, const K: usize>(
    x: &SVector<f64, N>,
    s: &SMatrix<f64, N, N>,
    g: impl Fn(&SVector<f64, N>) -> SVector<f64, K>,
) -> Cubature<N, K> {
    let spread = s * (N as f64).sqrt();
    let w = 1.0 / (2 * N) as f64;
    let mut plus = SMatrix::<f64, K, N>::zeros();
    let mut minus = SMatrix::<f64, K, N>::zeros();
    let mut mean = SVector::<f64, K>::zeros();
    for i in 0..N {
        let yp = g(&(x + spread.column(i)));
        let ym = g(&(x - spread.column(i)));
        mean += (yp + ym) * w;
        plus.set_column(i, &yp);
        minus.set_column(i, &ym);
    }
    Cubature {
        mean,
        plus,
        minus,
        spread,
    }
}

impl<Mdl, const N: usize, const M: usize, const U: usize> SrCkf<Mdl, N, M, U> {
    /// Registry name.
    pub const NAME: &'static str = "sr-ckf";

    /// An SR-CKF from the prior `(x0, p0)`; the checks of [`crate::Ckf::new`].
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
            q_sqrt,
            r,
            r_sqrt,
            x: x0,
            s: s0,
            innovation: None,
            work: Tria::with_capacity((3 * N * N).max((M + N) * (2 * N + M))),
            _input: std::marker::PhantomData,
        })
    }

    /// The lower-triangular factor `S` (non-negative diagonal), `S·Sᵀ = P`.
    pub fn factor(&self) -> SMatrix<f64, N, N> {
        self.s
    }
}

impl<Mdl: Model<N, M, U>, const N: usize, const M: usize, const U: usize> Estimator<N, M, U>
    for SrCkf<Mdl, N, M, U>
{
    fn name(&self) -> &str {
        Self::NAME
    }

    fn predict(&mut self, u: &SVector<f64, U>) -> Result<(), EstimatorError> {
        let model = &self.model;
        let c = cubature(&self.x, &self.s, |x| model.transition(x, u));
        let sw = (1.0 / (2 * N) as f64).sqrt();
        self.work.start(N, 3 * N);
        for i in 0..N {
            self.work.put_column(0, i, &(c.plus.column(i) - c.mean), sw);
            self.work
                .put_column(0, N + i, &(c.minus.column(i) - c.mean), sw);
        }
        self.work.put(0, 2 * N, &self.q_sqrt);
        self.work.triangularise();
        let s = self.work.block::<N, N>(0, 0);
        check_factor(Stage::Predict, &c.mean, &s)?;
        self.x = c.mean;
        self.s = s;
        self.innovation = None;
        Ok(())
    }

    fn update_masked(
        &mut self,
        z: &SVector<f64, M>,
        present: &[bool; M],
    ) -> Result<Innovation<M>, EstimatorError> {
        let model = &self.model;
        let c = cubature(&self.x, &self.s, |x| {
            let mut y = model.measure(x);
            zero_missing(present, &mut y);
            y
        });
        let mut r = self.r;
        let mut nu = z - c.mean;
        mask_innovation(present, &mut nu, &mut r);
        let r_sqrt = masked_r_sqrt(present, &r, &self.r_sqrt)?;
        let sw = (1.0 / (2 * N) as f64).sqrt();
        // Rows 0..M: [𝒵*, √R]; rows M..M+N: [χ*, 0] with χ_i − x⁻ = ±L_i.
        self.work.start(M + N, 2 * N + M);
        for i in 0..N {
            self.work.put_column(0, i, &(c.plus.column(i) - c.mean), sw);
            self.work
                .put_column(0, N + i, &(c.minus.column(i) - c.mean), sw);
            let li = c.spread.column(i).into_owned();
            self.work.put_column(M, i, &li, sw);
            self.work.put_column(M, N + i, &li, -sw);
        }
        self.work.put(0, 2 * N, &r_sqrt);
        self.work.triangularise();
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

/// `sr-ckf`: [`SrCkf`]. No parameters.
#[derive(Debug, Clone, Copy)]
pub struct SrCkfDef;

impl EstimatorDef for SrCkfDef {
    const NAME: &'static str = "sr-ckf";
    const SUMMARY: &'static str = "square-root cubature KF (Arasaratnam & Haykin), QR-based";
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
        Ok(Box::new(SrCkf::new(
            ctx.model.clone(),
            ctx.q,
            ctx.r,
            ctx.prior_mean,
            ctx.prior_cov,
        )?))
    }
}
