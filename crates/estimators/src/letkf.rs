//! `letkf`: the local ensemble transform Kalman filter (Hunt, Kostelich &
//! Szunyogh 2007; DAPPER's `LETKF`) on a ring of states. `docs/estimators.md`.

use crate::ensemble::estimator_rng;
use crate::etkf::{SqrtEnsemble, rotate_param, transform};
use crate::registry::{Boxed, BuildContext, EstimatorDef, ParamError, ParamReader};
use crate::{Estimator, EstimatorError, Innovation, Stage, check_start};
use estlab_model::Model;
use nalgebra::{DMatrix, DVector, SMatrix, SVector};
use rand_chacha::ChaCha8Rng;

/// How a reading's weight falls with its distance from the state analysed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Taper {
    /// Gaspari & Cohn (1999) eq. 4.10, the fifth-order piecewise rational
    /// function, with its half-support `c = 1.82·radius` (DAPPER's scaling,
    /// meant to give about e^−½ at the radius; it gives 0.63), zero beyond `2c`.
    GaspariCohn,
    /// Weight 1 within the radius, 0 beyond.
    Step,
}

impl Taper {
    /// The weight at distance `d` for `radius`.
    pub fn weight(self, d: f64, radius: f64) -> f64 {
        match self {
            Taper::Step => {
                if d <= radius {
                    1.0
                } else {
                    0.0
                }
            }
            Taper::GaspariCohn => {
                let c = radius * 1.82;
                let z = d / c;
                let (z2, z3) = (z * z, z * z * z);
                if z <= 1.0 {
                    1.0 + z2 * (-z3 / 4.0 + z2 / 2.0) + z3 * (5.0 / 8.0) - z2 * (5.0 / 3.0)
                } else if z <= 2.0 {
                    z2 * (z3 / 12.0 - z2 / 2.0) + z3 * (5.0 / 8.0) + z2 * (5.0 / 3.0) - z * 5.0
                        + 4.0
                        - (2.0 / 3.0) / z
                } else {
                    0.0
                }
            }
        }
    }
}

/// Readings whose weight is at most this are left out of a local analysis
/// (DAPPER's cut-off).
pub const TAPER_CUTOFF: f64 = 1e-3;

/// The LETKF's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LetkfParams {
    /// Members (≥ 2). Default 20.
    pub members: usize,
    /// The anomalies' factor after each analysis, λ > 0. Default 1.
    pub inflation: f64,
    /// A random mean-preserving rotation after each analysis. Default false.
    pub rotate: bool,
    /// Localisation radius in grid points of the ring (> 0). Default 4.
    pub radius: f64,
    /// Default [`Taper::GaspariCohn`].
    pub taper: Taper,
}

impl Default for LetkfParams {
    fn default() -> Self {
        Self {
            members: 20,
            inflation: 1.0,
            rotate: false,
            radius: 4.0,
            taper: Taper::GaspariCohn,
        }
    }
}

/// The distance between grid points `a` and `b` of a ring of `n`.
pub fn ring_distance(a: usize, b: usize, n: usize) -> f64 {
    let d = a.abs_diff(b);
    d.min(n - d) as f64
}

/// The LETKF. The states are the points of a ring, in order; every reading
/// measures one state (`x[k]` plus noise), which is its location.
///
/// ```text
/// predict:  as the ETKF's
/// update:   Ŷ = L⁻¹Y, d̂ = L⁻¹(z − ȳ) over every reading, as the ETKF's; then for
///           each state k: the readings j with ρⱼ = taper(dist(k, loc j)) > 10⁻³,
///           their rows of Ŷ and d̂ times √ρⱼ, the ETKF's transform W of those
///           alone, and member i's state k ← x̄ₖ + Σⱼ Aₖⱼ·W[j, i]
///           then inflation and rotation, as the ETKF's, on the whole ensemble
/// ```
///
/// A state with no reading in range keeps its forecast. One local analysis per
/// state: DAPPER's Lorenz-96 setting analyses batches of two neighbouring
/// states together, with the mean of their distances.
#[derive(Debug, Clone)]
pub struct Letkf<Mdl, const N: usize, const M: usize, const U: usize = 1> {
    core: SqrtEnsemble<Mdl, N, M, U>,
    params: LetkfParams,
    /// The state each reading measures.
    locations: [usize; M],
}

impl<Mdl: Model<N, M, U>, const N: usize, const M: usize, const U: usize> Letkf<Mdl, N, M, U> {
    /// Registry name.
    pub const NAME: &'static str = "letkf";

    /// A LETKF whose reading `j` measures state `locations[j]`.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        model: Mdl,
        params: LetkfParams,
        locations: [usize; M],
        q: SMatrix<f64, N, N>,
        r: SMatrix<f64, M, M>,
        x0: SVector<f64, N>,
        p0: SMatrix<f64, N, N>,
        rng: ChaCha8Rng,
    ) -> Result<Self, EstimatorError> {
        check_start(&x0, &p0, &q, &r)?;
        if (0..M).any(|i| (0..M).any(|j| i != j && r[(i, j)] != 0.0)) {
            return Err(EstimatorError::InvalidParameter(
                "the LETKF localises each reading by its row of R^(-1/2)·Y: it needs a diagonal R (uncorrelated readings)".into(),
            ));
        }
        if params.members < 2
            || !(params.inflation.is_finite() && params.inflation > 0.0)
            || !(params.radius.is_finite() && params.radius > 0.0)
            || locations.iter().any(|&k| k >= N)
        {
            return Err(EstimatorError::InvalidParameter(format!(
                "LETKF needs at least 2 members, a finite inflation > 0, a finite radius > 0 and readings of states (got {}, {}, {})",
                params.members, params.inflation, params.radius
            )));
        }
        Ok(Self {
            core: SqrtEnsemble::new(model, params.members, q, r, x0, p0, rng)?,
            params,
            locations,
        })
    }
}

impl<Mdl, const N: usize, const M: usize, const U: usize> Letkf<Mdl, N, M, U> {
    /// The members.
    pub fn members(&self) -> &[SVector<f64, N>] {
        &self.core.members
    }
}

impl<Mdl: Model<N, M, U>, const N: usize, const M: usize, const U: usize> Estimator<N, M, U>
    for Letkf<Mdl, N, M, U>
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
        let members = &mut self.core.members;
        let ne = members.len();
        let mean = members.iter().sum::<SVector<f64, N>>() / ne as f64;
        let anomalies: Vec<SVector<f64, N>> = members.iter().map(|x| x - mean).collect();
        let mut local: Vec<(usize, f64)> = Vec::with_capacity(M);
        for k in 0..N {
            local.clear();
            for (j, &at) in self.locations.iter().enumerate() {
                if !present[j] {
                    continue;
                }
                let rho = self
                    .params
                    .taper
                    .weight(ring_distance(k, at, N), self.params.radius);
                if rho > TAPER_CUTOFF {
                    local.push((j, rho.sqrt()));
                }
            }
            if local.is_empty() {
                continue;
            }
            let yl = DMatrix::from_fn(local.len(), ne, |r, c| {
                let (j, s) = local[r];
                wh.yw[(j, c)] * s
            });
            let dl = DVector::from_fn(local.len(), |r, _| {
                let (j, s) = local[r];
                wh.dw[j] * s
            });
            let weights = transform(&yl, &dl).ok_or(EstimatorError::NonFinite {
                stage: Stage::Update,
                what: "local ensemble transform",
            })?;
            for (i, x) in members.iter_mut().enumerate() {
                let mut acc = mean[k];
                for (j, a) in anomalies.iter().enumerate() {
                    acc += a[k] * weights[(j, i)];
                }
                x[k] = acc;
            }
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

/// `letkf`: [`Letkf`]; parameters `members` (default 20), `inflation`
/// (default 1), `rotate` (default false), `radius` (default 4), `taper`
/// (`gaspari-cohn`, the default, or `step`). Refuses a plant whose readings
/// are not each one state.
#[derive(Debug, Clone, Copy)]
pub struct LetkfDef;

impl EstimatorDef for LetkfDef {
    const NAME: &'static str = "letkf";
    const SUMMARY: &'static str = "local ETKF on a ring of states (members, inflation, rotate, radius, taper: gaspari-cohn|step)";
    const PARAMS: &'static [&'static str] = &["members", "inflation", "rotate", "radius", "taper"];
    const NEEDS_DIRECT_READINGS: bool = true;
    type Params = LetkfParams;

    fn parse(p: &mut ParamReader<'_>, _n: usize) -> Result<LetkfParams, ParamError> {
        let d = LetkfParams::default();
        let radius = match p.number("radius")? {
            None => d.radius,
            Some(v) if v.is_finite() && v > 0.0 => v,
            Some(v) => {
                return Err(ParamError::new(
                    "radius",
                    format!("{v} is not allowed: a finite radius > 0 (grid points) is required"),
                ));
            }
        };
        let taper = match p.string("taper")?.as_deref() {
            None | Some("gaspari-cohn") => Taper::GaspariCohn,
            Some("step") => Taper::Step,
            Some(other) => {
                return Err(ParamError::new(
                    "taper",
                    format!("unknown taper `{other}` (allowed: gaspari-cohn, step)"),
                ));
            }
        };
        Ok(LetkfParams {
            members: crate::etkf::transform_members(p, d.members)?,
            inflation: crate::ekf::inflation(p)?,
            rotate: rotate_param(p)?,
            radius,
            taper,
        })
    }

    fn build<Mdl, const N: usize, const M: usize, const U: usize>(
        params: &LetkfParams,
        ctx: &BuildContext<'_, Mdl, N, M, U>,
    ) -> Result<Boxed<N, M, U>, EstimatorError>
    where
        Mdl: Model<N, M, U> + Clone + 'static,
    {
        let mut locations = [0usize; M];
        for (j, at) in locations.iter_mut().enumerate() {
            *at = ctx.direct.get(j).copied().flatten().ok_or_else(|| {
                EstimatorError::InvalidParameter(format!(
                    "letkf needs every reading to measure one state of a ring; reading {j} does not"
                ))
            })?;
        }
        Ok(Box::new(Letkf::new(
            ctx.model.clone(),
            *params,
            locations,
            ctx.q,
            ctx.r,
            ctx.prior_mean,
            ctx.prior_cov,
            estimator_rng(ctx.seed, ctx.label),
        )?))
    }
}
