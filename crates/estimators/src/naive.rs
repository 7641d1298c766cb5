//! Naive differencing: the model-free baseline.

use crate::{Estimator, EstimatorError, Innovation, Stage, check_state};
use nalgebra::{Matrix2, SVector, Vector1, Vector2};

/// No model at all: `θ̂` is the last measured angle and `ω̂` the difference quotient
/// of the two latest measurements, both held between measurements.
///
/// ```text
/// θ̂ = z_j,   ω̂ = (z_j − z_{j−1}) / T_s,   T_s = time between z_{j−1} and z_j
/// Var θ̂ = R,   Var ω̂ = 2R / T_s²,   Cov(θ̂, ω̂) = R / T_s
/// ```
///
/// (the covariance of `(z_j, (z_j − z_{j−1})/T_s)` for independent noises of
/// variance `R`; the motion between samples is ignored, which is exactly what
/// makes differencing noisy and overconfident). `T_s` is counted in predict calls,
/// so a dropout lengthens it. Until two measurements have arrived, `ω̂` and its
/// variance stay at the prior's; after the first, `θ̂ = z` with variance `R`.
///
/// The innovation reported by an update is that of the hold predictor,
/// `ν = z − θ̂_held`, `S = Var θ̂_held + R`.
#[derive(Debug, Clone)]
pub struct NaiveDiff {
    dt: f64,
    r: f64,
    x: Vector2<f64>,
    p: Matrix2<f64>,
    last_z: Option<f64>,
    steps_since_last: u32,
    innovation: Option<Innovation<1>>,
}

impl NaiveDiff {
    /// Registry name.
    pub const NAME: &'static str = "naive-diff";

    /// A differencing estimator for filter step `dt`, measurement variance `r`, and
    /// the prior `(x0, p0)` that stands until measurements replace it.
    pub fn new(
        dt: f64,
        r: f64,
        x0: Vector2<f64>,
        p0: Matrix2<f64>,
    ) -> Result<Self, EstimatorError> {
        check_state(Stage::Init, &x0, &p0)?;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(EstimatorError::InvalidParameter(format!(
                "dt must be positive, got {dt}"
            )));
        }
        if !(r.is_finite() && r > 0.0) {
            return Err(EstimatorError::InvalidParameter(format!(
                "R must be positive, got {r}"
            )));
        }
        Ok(Self {
            dt,
            r,
            x: x0,
            p: p0,
            last_z: None,
            steps_since_last: 0,
            innovation: None,
        })
    }
}

impl Estimator<2, 1> for NaiveDiff {
    fn name(&self) -> &str {
        Self::NAME
    }

    fn predict(&mut self, _u: f64) -> Result<(), EstimatorError> {
        self.steps_since_last = self.steps_since_last.saturating_add(1);
        self.innovation = None;
        Ok(())
    }

    fn update(&mut self, z: &Vector1<f64>) -> Result<Innovation<1>, EstimatorError> {
        let z = z[0];
        if !z.is_finite() {
            return Err(EstimatorError::NonFinite {
                stage: Stage::Update,
                what: "measurement",
            });
        }
        let innovation = Innovation {
            nu: Vector1::new(z - self.x[0]),
            s: nalgebra::Matrix1::new(self.p[(0, 0)] + self.r),
        };
        let r = self.r;
        match self.last_z {
            Some(prev) if self.steps_since_last > 0 => {
                let ts = f64::from(self.steps_since_last) * self.dt;
                self.x = Vector2::new(z, (z - prev) / ts);
                self.p = Matrix2::new(r, r / ts, r / ts, 2.0 * r / (ts * ts));
            }
            _ => {
                // First measurement (or a second one within the same step): only θ.
                self.x[0] = z;
                self.p = Matrix2::new(r, 0.0, 0.0, self.p[(1, 1)]);
            }
        }
        self.last_z = Some(z);
        self.steps_since_last = 0;
        check_state(Stage::Update, &self.x, &self.p)?;
        self.innovation = Some(innovation);
        Ok(innovation)
    }

    fn state(&self) -> SVector<f64, 2> {
        self.x
    }

    fn covariance(&self) -> Matrix2<f64> {
        self.p
    }

    fn last_innovation(&self) -> Option<Innovation<1>> {
        self.innovation
    }
}
