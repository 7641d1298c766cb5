//! `etkf`: the ensemble transform Kalman filter, a deterministic square-root
//! EnKF with the symmetric transform (Bishop, Etherton & Majumdar 2001; Hunt,
//! Kostelich & Szunyogh 2007; DAPPER's `EnKF('Sqrt')`). `docs/estimators.md`.

use crate::enkf::{inflate, member_count};
use crate::ensemble::{
    checked_ensemble_moments, estimator_rng, normals, propagate, sample_moments, sqrt_psd,
};
use crate::registry::{Boxed, BuildContext, EstimatorDef, ParamError, ParamReader, ParamValue};
use crate::{
    Estimator, EstimatorError, Innovation, Stage, check_start, innovation_cholesky,
    mask_innovation, symmetrise, zero_missing,
};
use estlab_model::Model;
use nalgebra::{DMatrix, DVector, SMatrix, SVector, SymmetricEigen};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// The ETKF's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EtkfParams {
    /// Members (≥ 2). Default 20.
    pub members: usize,
    /// The anomalies' factor after each analysis, λ > 0. Default 1 (none).
    pub inflation: f64,
    /// A random mean-preserving rotation of the anomalies after each analysis.
    /// Default false.
    pub rotate: bool,
}

impl Default for EtkfParams {
    fn default() -> Self {
        Self {
            members: 20,
            inflation: 1.0,
            rotate: false,
        }
    }
}

/// The ensemble-space analysis of a square-root EnKF, from the whitened
/// anomalies of the readings `Ŷ = L⁻¹·Y` (`m × N_e`, `L·Lᵀ = R`) and the
/// whitened innovation `d̂ = L⁻¹·(z − ȳ)`:
///
/// ```text
/// C = ŶᵀŶ + (N_e − 1)·I = V·diag(d)·Vᵀ
/// w = V·diag(1/d)·Vᵀ·Ŷᵀ·d̂              (the mean's weights)
/// T = √(N_e − 1)·V·diag(d^−½)·Vᵀ        (the symmetric square-root transform)
/// ```
///
/// The analysis member `i` is `x̄ + Σⱼ Aⱼ·(wⱼ + Tⱼᵢ)`, `Aⱼ = xⱼ − x̄`. `None` when
/// `C` has a non-finite entry (its eigenvalues are ≥ N_e − 1 > 0 otherwise).
pub(crate) fn transform(yw: &DMatrix<f64>, dw: &DVector<f64>) -> Option<DMatrix<f64>> {
    let ne = yw.ncols();
    let n1 = (ne - 1) as f64;
    let mut c = yw.tr_mul(yw);
    for i in 0..ne {
        c[(i, i)] += n1;
    }
    if !c.iter().all(|v| v.is_finite()) {
        return None;
    }
    let e = SymmetricEigen::new(c);
    let v = &e.eigenvectors;
    let b = yw.tr_mul(dw);
    // w = V·diag(1/d)·Vᵀ·b
    let vb = v.tr_mul(&b);
    let scaled = DVector::from_fn(ne, |i, _| vb[i] / e.eigenvalues[i]);
    let w = v * scaled;
    // T = √n1·V·diag(d^−½)·Vᵀ; the columns of W = w·1ᵀ + T are the members' weights.
    let mut vs = v.clone();
    for (j, mut col) in vs.column_iter_mut().enumerate() {
        col *= (n1 / e.eigenvalues[j]).sqrt();
    }
    let mut weights = vs * v.transpose();
    for mut col in weights.column_iter_mut() {
        col += &w;
    }
    Some(weights)
}

/// A random orthogonal `N_e × N_e` matrix `O` with `O·1 = 1` (so it keeps the
/// anomalies' zero mean): `H·diag(1, Q)·H`, with `Q` Haar-distributed on the
/// orthogonal group of size `N_e − 1` (QR of a Gaussian matrix, the signs of
/// `R`'s diagonal moved into `Q`) and `H` the Householder reflection taking
/// `e₀` to `1/√N_e`. DAPPER's `genOG_1`.
pub(crate) fn mean_preserving_rotation(ne: usize, rng: &mut ChaCha8Rng) -> DMatrix<f64> {
    let k = ne - 1;
    let g = DMatrix::<f64>::from_fn(k, k, |_, _| StandardNormal.sample(rng));
    let qr = g.qr();
    let (mut q, r) = (qr.q(), qr.r());
    for j in 0..k {
        if r[(j, j)] < 0.0 {
            q.column_mut(j).neg_mut();
        }
    }
    let mut block = DMatrix::<f64>::identity(ne, ne);
    block.view_mut((1, 1), (k, k)).copy_from(&q);
    // v = e₀ − 1/√N_e; H = I − 2vvᵀ/(vᵀv).
    let s = 1.0 / (ne as f64).sqrt();
    let mut v = DVector::<f64>::from_element(ne, -s);
    v[0] += 1.0;
    let vv = v.dot(&v);
    let mut h = DMatrix::<f64>::identity(ne, ne);
    h.ger(-2.0 / vv, &v, &v, 1.0);
    &h * block * &h
}

/// `xᵢ ← x̄ + Σⱼ Oᵢⱼ·(xⱼ − x̄)`: the anomalies rotated by `O`.
pub(crate) fn rotate<const N: usize>(members: &mut [SVector<f64, N>], o: &DMatrix<f64>) {
    let mean = members.iter().sum::<SVector<f64, N>>() / members.len() as f64;
    let anomalies: Vec<SVector<f64, N>> = members.iter().map(|x| x - mean).collect();
    for (i, x) in members.iter_mut().enumerate() {
        let mut acc = mean;
        for (j, a) in anomalies.iter().enumerate() {
            acc += a * o[(i, j)];
        }
        *x = acc;
    }
}

/// The ETKF. `N_e` members `xᵢ` start as draws from `N(x̂₀, P₀)`;
///
/// ```text
/// predict:  xᵢ ← f(xᵢ, u) + chol(Q)·εᵢ            (no draw when Q = 0)
/// update:   yᵢ = h(xᵢ), ȳ its mean, Y = [yᵢ − ȳ], A = [xᵢ − x̄], L·Lᵀ = R
///           Ŷ = L⁻¹Y, d̂ = L⁻¹(z − ȳ), and W = w·1ᵀ + T as in `transform`
///           xᵢ ← x̄ + A·W[:, i]
///           then, with inflation λ ≠ 1, xᵢ ← x̄ + λ(xᵢ − x̄), and with `rotate`,
///           the anomalies times a random mean-preserving rotation
/// ```
///
/// The analysis mean is the Kalman update of the sample mean with the sample
/// covariance, and the analysis sample covariance equals the Kalman posterior
/// exactly, with no perturbed observations (`tests/etkf.rs`). The reported
/// state and covariance are the members' mean and unbiased covariance; the
/// innovation is `ν = z − ȳ`, `S = YYᵀ/(N_e − 1) + R`. Missing readings: their
/// rows of `Y` and `ν` are 0 and `R`'s those of the identity. The update works
/// in ensemble space (`N_e × N_e` heap matrices, allocated per update).
#[derive(Debug, Clone)]
pub struct Etkf<Mdl, const N: usize, const M: usize, const U: usize = 1> {
    core: SqrtEnsemble<Mdl, N, M, U>,
    params: EtkfParams,
}

/// What the square-root ensemble filters (`etkf`, `letkf`) share: the model,
/// the noise, the members and their moments, the filter's own random stream,
/// the predict, the whitening of the readings and what follows an analysis.
#[derive(Debug, Clone)]
pub(crate) struct SqrtEnsemble<Mdl, const N: usize, const M: usize, const U: usize> {
    pub(crate) model: Mdl,
    q_sqrt: SMatrix<f64, N, N>,
    /// `Q = 0`: the predict draws no noise.
    deterministic: bool,
    r: SMatrix<f64, M, M>,
    pub(crate) members: Vec<SVector<f64, N>>,
    noise: Vec<SVector<f64, N>>,
    predicted: Vec<SVector<f64, M>>,
    x: SVector<f64, N>,
    p: SMatrix<f64, N, N>,
    rng: ChaCha8Rng,
    innovation: Option<Innovation<M>>,
    _input: std::marker::PhantomData<[f64; U]>,
}

impl<Mdl: Model<N, M, U>, const N: usize, const M: usize, const U: usize>
    SqrtEnsemble<Mdl, N, M, U>
{
    /// `members` members drawn from `N(x0, p0)` with `rng`, after the checks
    /// every filter makes when it starts.
    pub(crate) fn new(
        model: Mdl,
        members: usize,
        q: SMatrix<f64, N, N>,
        r: SMatrix<f64, M, M>,
        x0: SVector<f64, N>,
        p0: SMatrix<f64, N, N>,
        mut rng: ChaCha8Rng,
    ) -> Result<Self, EstimatorError> {
        check_start(&x0, &p0, &q, &r)?;
        let sqrt = |what| EstimatorError::NotPositiveDefinite {
            stage: Stage::Init,
            what,
        };
        let q_sqrt = sqrt_psd(&q).ok_or(sqrt("process noise Q"))?;
        let p0_sqrt = sqrt_psd(&p0).ok_or(sqrt("prior covariance"))?;
        let drawn: Vec<_> = (0..members)
            .map(|_| x0 + p0_sqrt * normals::<N>(&mut rng))
            .collect();
        let (x, p) = sample_moments(&drawn);
        Ok(Self {
            model,
            q_sqrt,
            deterministic: q.iter().all(|v| *v == 0.0),
            r,
            predicted: vec![SVector::zeros(); members],
            noise: vec![SVector::zeros(); members],
            members: drawn,
            x,
            p: symmetrise(&p),
            rng,
            innovation: None,
            _input: std::marker::PhantomData,
        })
    }

    /// Every member through the model, plus `chol(Q)·εᵢ` unless the model
    /// is deterministic; the moments are the members', checked.
    pub(crate) fn predict(&mut self, u: &SVector<f64, U>) -> Result<(), EstimatorError> {
        self.innovation = None;
        let moments = propagate(
            &self.model,
            &mut self.members,
            &mut self.noise,
            &self.q_sqrt,
            self.deterministic,
            &mut self.rng,
            u,
        );
        let (x, p) = moments.unbiased();
        (self.x, self.p) = checked_ensemble_moments(Stage::Predict, x, p, self.members.len())?;
        Ok(())
    }

    /// The whitened readings of the members ([`Whitened`]).
    pub(crate) fn whiten(
        &mut self,
        z: &SVector<f64, M>,
        present: &[bool; M],
    ) -> Result<Whitened<M>, EstimatorError> {
        whiten(
            &self.model,
            &self.members,
            &mut self.predicted,
            &self.r,
            z,
            present,
        )
    }

    /// After an analysis: inflation, the rotation, the members' moments
    /// (checked), and the innovation kept.
    pub(crate) fn finish(
        &mut self,
        innovation: Innovation<M>,
        inflation: f64,
        rotation: bool,
    ) -> Result<Innovation<M>, EstimatorError> {
        post_process(&mut self.members, inflation, rotation, &mut self.rng);
        let (x, p) = sample_moments(&self.members);
        (self.x, self.p) = checked_ensemble_moments(Stage::Update, x, p, self.members.len())?;
        self.innovation = Some(innovation);
        Ok(innovation)
    }
}

impl<Mdl, const N: usize, const M: usize, const U: usize> SqrtEnsemble<Mdl, N, M, U> {
    pub(crate) fn state(&self) -> SVector<f64, N> {
        self.x
    }

    pub(crate) fn covariance(&self) -> SMatrix<f64, N, N> {
        self.p
    }

    pub(crate) fn last_innovation(&self) -> Option<Innovation<M>> {
        self.innovation
    }
}

impl<Mdl: Model<N, M, U>, const N: usize, const M: usize, const U: usize> Etkf<Mdl, N, M, U> {
    /// Registry name.
    pub const NAME: &'static str = "etkf";

    /// An ETKF of `params.members` members drawn from `N(x0, p0)` with `rng`.
    pub fn new(
        model: Mdl,
        params: EtkfParams,
        q: SMatrix<f64, N, N>,
        r: SMatrix<f64, M, M>,
        x0: SVector<f64, N>,
        p0: SMatrix<f64, N, N>,
        rng: ChaCha8Rng,
    ) -> Result<Self, EstimatorError> {
        check_start(&x0, &p0, &q, &r)?;
        if params.members < 2 || !(params.inflation.is_finite() && params.inflation > 0.0) {
            return Err(EstimatorError::InvalidParameter(format!(
                "ETKF needs at least 2 members and a finite inflation > 0 (got {}, {})",
                params.members, params.inflation
            )));
        }
        Ok(Self {
            core: SqrtEnsemble::new(model, params.members, q, r, x0, p0, rng)?,
            params,
        })
    }
}

impl<Mdl, const N: usize, const M: usize, const U: usize> Etkf<Mdl, N, M, U> {
    /// The members.
    pub fn members(&self) -> &[SVector<f64, N>] {
        &self.core.members
    }
}

/// What the square-root ensemble filters' updates start from: the members'
/// predicted readings `yᵢ` (missing components 0), the innovation `ν = z − ȳ`
/// with `S = YYᵀ/(N_e − 1) + R` (masked), and the whitened `Ŷ = L⁻¹Y`,
/// `d̂ = L⁻¹ν` (`m × N_e` and `m`).
pub(crate) struct Whitened<const M: usize> {
    pub(crate) innovation: Innovation<M>,
    pub(crate) yw: DMatrix<f64>,
    pub(crate) dw: DVector<f64>,
}

fn whiten<Mdl: Model<N, M, U>, const N: usize, const M: usize, const U: usize>(
    model: &Mdl,
    members: &[SVector<f64, N>],
    predicted: &mut [SVector<f64, M>],
    r: &SMatrix<f64, M, M>,
    z: &SVector<f64, M>,
    present: &[bool; M],
) -> Result<Whitened<M>, EstimatorError> {
    let ne = members.len();
    let mut ybar = SVector::<f64, M>::zeros();
    for (y, x) in predicted.iter_mut().zip(members) {
        *y = model.measure(x);
        zero_missing(present, y);
        ybar += *y;
    }
    ybar /= ne as f64;
    let mut r = *r;
    let mut nu = z - ybar;
    mask_innovation(present, &mut nu, &mut r);
    let chol = innovation_cholesky(&r)?;
    let mut yw = DMatrix::<f64>::zeros(M, ne);
    let mut pyy = SMatrix::<f64, M, M>::zeros();
    for (j, y) in predicted.iter().enumerate() {
        let dy = y - ybar;
        pyy.ger(1.0, &dy, &dy, 1.0);
        let mut col = dy;
        chol.l_dirty().solve_lower_triangular_mut(&mut col);
        yw.column_mut(j).copy_from(&col);
    }
    let mut dnu = nu;
    chol.l_dirty().solve_lower_triangular_mut(&mut dnu);
    let s = symmetrise(&(pyy / (ne as f64 - 1.0) + r));
    Ok(Whitened {
        innovation: Innovation {
            nu,
            s,
            present: *present,
        },
        yw,
        dw: DVector::from_column_slice(dnu.as_slice()),
    })
}

/// After an analysis: inflation, then the random rotation.
fn post_process<const N: usize>(
    members: &mut [SVector<f64, N>],
    inflation: f64,
    rotation: bool,
    rng: &mut ChaCha8Rng,
) {
    if inflation != 1.0 {
        inflate(members, inflation);
    }
    if rotation {
        let o = mean_preserving_rotation(members.len(), rng);
        rotate(members, &o);
    }
}

impl<Mdl: Model<N, M, U>, const N: usize, const M: usize, const U: usize> Estimator<N, M, U>
    for Etkf<Mdl, N, M, U>
{
    fn name(&self) -> &str {
        Self::NAME
    }

    fn predict(&mut self, u: &SVector<f64, U>) -> Result<(), EstimatorError> {
        self.core.predict(u)
    }

    fn update_masked(
        &mut self,
        z: &SVector<f64, M>,
        present: &[bool; M],
    ) -> Result<Innovation<M>, EstimatorError> {
        let wh = self.core.whiten(z, present)?;
        let weights = transform(&wh.yw, &wh.dw).ok_or(EstimatorError::NonFinite {
            stage: Stage::Update,
            what: "ensemble transform",
        })?;
        let members = &mut self.core.members;
        let mean = members.iter().sum::<SVector<f64, N>>() / members.len() as f64;
        let anomalies: Vec<SVector<f64, N>> = members.iter().map(|x| x - mean).collect();
        for (i, x) in members.iter_mut().enumerate() {
            let mut acc = mean;
            for (j, a) in anomalies.iter().enumerate() {
                acc += a * weights[(j, i)];
            }
            *x = acc;
        }
        self.core
            .finish(wh.innovation, self.params.inflation, self.params.rotate)
    }

    fn state(&self) -> SVector<f64, N> {
        self.core.state()
    }

    fn covariance(&self) -> SMatrix<f64, N, N> {
        self.core.covariance()
    }

    fn last_innovation(&self) -> Option<Innovation<M>> {
        self.core.last_innovation()
    }
}

/// The most members of the transform filters: their update works on
/// `N_e × N_e` matrices (an eigen-decomposition per update; 10⁴ members are
/// 800 MB), where the EnKF's work grows only linearly.
pub const MAX_TRANSFORM_MEMBERS: usize = 10_000;

/// `members` of `etkf` and `letkf`: 2 to [`MAX_TRANSFORM_MEMBERS`].
pub(crate) fn transform_members(p: &ParamReader<'_>, default: usize) -> Result<usize, ParamError> {
    let m = member_count(p, "members", default)?;
    if m > MAX_TRANSFORM_MEMBERS {
        return Err(ParamError::new(
            "members",
            format!(
                "{m} is not allowed: from 2 to {MAX_TRANSFORM_MEMBERS} (the update works on members × members matrices)"
            ),
        ));
    }
    Ok(m)
}

/// The `rotate` parameter: true or false, default false.
pub(crate) fn rotate_param(p: &ParamReader<'_>) -> Result<bool, ParamError> {
    match p.value("rotate") {
        None => Ok(false),
        Some(ParamValue::Bool(b)) => Ok(*b),
        Some(other) => Err(ParamError::new(
            "rotate",
            format!("{} is not allowed: true or false", other.describe()),
        )),
    }
}

/// `etkf`: [`Etkf`]; parameters `members` (default 20), `inflation` (default
/// 1), `rotate` (default false).
#[derive(Debug, Clone, Copy)]
pub struct EtkfDef;

impl EstimatorDef for EtkfDef {
    const NAME: &'static str = "etkf";
    const SUMMARY: &'static str =
        "ensemble transform Kalman filter, symmetric square root (members, inflation, rotate)";
    const PARAMS: &'static [&'static str] = &["members", "inflation", "rotate"];
    type Params = EtkfParams;

    fn parse(p: &mut ParamReader<'_>, _n: usize) -> Result<EtkfParams, ParamError> {
        Ok(EtkfParams {
            members: transform_members(p, EtkfParams::default().members)?,
            inflation: crate::ekf::inflation(p)?,
            rotate: rotate_param(p)?,
        })
    }

    fn build<Mdl, const N: usize, const M: usize, const U: usize>(
        params: &EtkfParams,
        ctx: &BuildContext<'_, Mdl, N, M, U>,
    ) -> Result<Boxed<N, M, U>, EstimatorError>
    where
        Mdl: Model<N, M, U> + Clone + 'static,
    {
        Ok(Box::new(Etkf::new(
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
    use rand::SeedableRng;

    #[test]
    fn the_rotation_is_orthogonal_and_keeps_the_ones_vector() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for ne in [2usize, 3, 10, 24] {
            let o = mean_preserving_rotation(ne, &mut rng);
            let eye = DMatrix::<f64>::identity(ne, ne);
            assert!(
                (&o * o.transpose() - &eye).amax() < 1e-13,
                "OOᵀ ≠ I at {ne}"
            );
            let ones = DVector::<f64>::from_element(ne, 1.0);
            assert!((&o * &ones - &ones).amax() < 1e-13, "O·1 ≠ 1 at {ne}");
            // Not the identity (a rotation was drawn) once there is room.
            if ne > 2 {
                assert!((&o - &eye).amax() > 1e-3, "no rotation at {ne}");
            }
        }
    }
}
