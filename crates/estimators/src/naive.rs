//! Naive differencing: the model-free baseline.

use crate::registry::{Boxed, BuildContext, EstimatorDef, ParamError, ParamReader};
use crate::{Estimator, EstimatorError, Innovation, Stage, check_state};
use estlab_model::Model;
use nalgebra::{SMatrix, SVector};

/// One measured position and the state that is its rate: naive differencing
/// estimates `x[state] = z[sensor]` and `x[rate]` by the difference quotient.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RatePair {
    /// Measurement component.
    pub sensor: usize,
    /// The state it measures.
    pub state: usize,
    /// The state that is that state's time derivative.
    pub rate: usize,
}

/// No model at all: for every sensor that measures a position whose rate is a
/// state, `x̂_pos` is the last reading and `x̂_rate` the difference quotient of
/// the two latest readings, both held between readings:
///
/// ```text
/// x̂_pos = z_j,   x̂_rate = (z_j − z_{j−1}) / T_s,   T_s = time between z_{j−1} and z_j
/// Var x̂_pos = R,   Var x̂_rate = 2R / T_s²,   Cov(x̂_pos, x̂_rate) = R / T_s
/// ```
///
/// (the covariance of `(z_j, (z_j − z_{j−1})/T_s)` for independent noises of
/// variance `R`, the sensor's diagonal entry of `R`; the motion between samples is
/// ignored, which is exactly what makes differencing noisy and overconfident).
/// Pairs are independent of each other (zero cross-covariance). `T_s` is counted
/// in predict calls per sensor, so a dropout lengthens it. Until two readings of a
/// sensor have arrived, its rate and the rate's variance stay at the prior's; after
/// the first, `x̂_pos = z` with variance `R`. States in no pair keep the prior.
///
/// The innovation reported by an update is that of the hold predictor,
/// `ν = z − H·x̂_held`, `S = H·P_held·Hᵀ + R`, over the components present.
#[derive(Debug, Clone)]
pub struct NaiveDiff<const N: usize, const M: usize, const U: usize = 1> {
    dt: f64,
    r: SMatrix<f64, M, M>,
    pairs: Vec<RatePair>,
    x: SVector<f64, N>,
    p: SMatrix<f64, N, N>,
    last_z: [Option<f64>; M],
    steps_since_last: [u32; M],
    innovation: Option<Innovation<M>>,
    _input: std::marker::PhantomData<[f64; U]>,
}

impl<const N: usize, const M: usize, const U: usize> NaiveDiff<N, M, U> {
    /// Registry name.
    pub const NAME: &'static str = "naive-diff";

    /// A differencing estimator for filter step `dt`, measurement covariance `r`
    /// (its diagonal is used), the position/rate `pairs`, and the prior `(x0, p0)`
    /// that stands until readings replace it.
    pub fn new(
        dt: f64,
        r: SMatrix<f64, M, M>,
        pairs: Vec<RatePair>,
        x0: SVector<f64, N>,
        p0: SMatrix<f64, N, N>,
    ) -> Result<Self, EstimatorError> {
        check_state(Stage::Init, &x0, &p0)?;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(EstimatorError::InvalidParameter(format!(
                "dt must be positive, got {dt}"
            )));
        }
        for j in 0..M {
            let v = r[(j, j)];
            if !(v.is_finite() && v > 0.0) {
                return Err(EstimatorError::InvalidParameter(format!(
                    "R must be positive, got {v}"
                )));
            }
        }
        if pairs
            .iter()
            .any(|p| p.sensor >= M || p.state >= N || p.rate >= N)
        {
            return Err(EstimatorError::InvalidParameter(
                "a position/rate pair names a state or sensor that does not exist".into(),
            ));
        }
        Ok(Self {
            dt,
            r,
            pairs,
            x: x0,
            p: p0,
            last_z: [None; M],
            steps_since_last: [0; M],
            innovation: None,
            _input: std::marker::PhantomData,
        })
    }
}

impl NaiveDiff<2, 1> {
    /// The pendulum's differencing estimator: `θ̂` from the angle reading, `ω̂` its
    /// difference quotient, with scalar `R = r`.
    pub fn pendulum(
        dt: f64,
        r: f64,
        x0: SVector<f64, 2>,
        p0: SMatrix<f64, 2, 2>,
    ) -> Result<Self, EstimatorError> {
        let pairs = vec![RatePair {
            sensor: 0,
            state: 0,
            rate: 1,
        }];
        Self::new(dt, nalgebra::Matrix1::new(r), pairs, x0, p0)
    }
}

impl<const N: usize, const M: usize, const U: usize> Estimator<N, M, U> for NaiveDiff<N, M, U> {
    fn name(&self) -> &str {
        Self::NAME
    }

    fn predict(&mut self, _u: &SVector<f64, U>) -> Result<(), EstimatorError> {
        for s in &mut self.steps_since_last {
            *s = s.saturating_add(1);
        }
        self.innovation = None;
        Ok(())
    }

    fn update_masked(
        &mut self,
        z: &SVector<f64, M>,
        present: &[bool; M],
    ) -> Result<Innovation<M>, EstimatorError> {
        if (0..M).any(|j| present[j] && !z[j].is_finite()) {
            return Err(EstimatorError::NonFinite {
                stage: Stage::Update,
                what: "measurement",
            });
        }
        // The hold predictor's innovation over the present components (the
        // missing ones as in `mask_measurement`).
        let mut nu = SVector::<f64, M>::zeros();
        let mut s = SMatrix::<f64, M, M>::identity();
        let state_of = |j: usize| self.pairs.iter().find(|p| p.sensor == j).map(|p| p.state);
        for j in (0..M).filter(|&j| present[j]) {
            let Some(a) = state_of(j) else { continue };
            nu[j] = z[j] - self.x[a];
            for k in (0..M).filter(|&k| present[k]) {
                if let Some(b) = state_of(k) {
                    s[(j, k)] = self.p[(a, b)] + self.r[(j, k)];
                }
            }
        }
        let innovation = Innovation {
            nu,
            s,
            present: *present,
        };
        for idx in 0..self.pairs.len() {
            let pair = self.pairs[idx];
            let j = pair.sensor;
            if !present[j] {
                continue;
            }
            let (zj, r) = (z[j], self.r[(j, j)]);
            let (a, v) = (pair.state, pair.rate);
            match self.last_z[j] {
                Some(prev) if self.steps_since_last[j] > 0 => {
                    let ts = f64::from(self.steps_since_last[j]) * self.dt;
                    self.x[a] = zj;
                    self.x[v] = (zj - prev) / ts;
                    for i in 0..N {
                        for k in [a, v] {
                            self.p[(i, k)] = 0.0;
                            self.p[(k, i)] = 0.0;
                        }
                    }
                    self.p[(a, a)] = r;
                    self.p[(a, v)] = r / ts;
                    self.p[(v, a)] = r / ts;
                    self.p[(v, v)] = 2.0 * r / (ts * ts);
                }
                _ => {
                    // First reading (or a second one within the same step): only the position.
                    self.x[a] = zj;
                    for i in 0..N {
                        self.p[(i, a)] = 0.0;
                        self.p[(a, i)] = 0.0;
                    }
                    self.p[(a, a)] = r;
                }
            }
            self.last_z[j] = Some(zj);
            self.steps_since_last[j] = 0;
        }
        check_state(Stage::Update, &self.x, &self.p)?;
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

/// `naive-diff`: naive differencing of the readings. No parameters; it uses
/// neither the model nor `Q`.
#[derive(Debug, Clone, Copy)]
pub struct NaiveDiffDef;

impl EstimatorDef for NaiveDiffDef {
    const NAME: &'static str = "naive-diff";
    const SUMMARY: &'static str = "last reading and difference quotient, no model";
    const PARAMS: &'static [&'static str] = &[];
    const MODEL_BASED: bool = false;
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
        Ok(Box::new(NaiveDiff::<N, M, U>::new(
            ctx.model.dt(),
            ctx.r,
            ctx.rate_pairs.to_vec(),
            ctx.prior_mean,
            ctx.prior_cov,
        )?))
    }
}
