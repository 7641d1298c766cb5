//! `ekf-sage-husa` and `ekf-akhlaghi`: EKFs that adapt `Q` and `R` from their
//! innovations (Sage & Husa 1969; Akhlaghi, Zhou & Huang 2017).

use crate::ensemble::symmetric_eigen;
use crate::registry::{Boxed, BuildContext, EstimatorDef, ParamError, ParamReader};
use crate::{
    Estimator, EstimatorError, Innovation, Stage, check_start, check_state, is_positive_definite,
    kalman_gain, mask_innovation, mask_measurement, symmetrise,
};
use estlab_model::Model;
use nalgebra::{Cholesky, SMatrix, SVector};

/// How the noise covariances adapt.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AdaptRule {
    /// Sage–Husa with forgetting factor `b` (default 0.98); `R` floored at
    /// `floor·R_nominal` (default 0.25).
    SageHusa {
        /// Forgetting factor, 0 < b < 1.
        b: f64,
        /// `R ≥ floor·R_nominal` (in the positive semi-definite order).
        floor: f64,
    },
    /// Akhlaghi et al. 2017 with factor `alpha` (default 0.3), `Q ≥ Q_nominal`.
    Akhlaghi {
        /// 0 < α < 1.
        alpha: f64,
    },
}

/// An adaptive filter's settings: the rule, and whether `Q` adapts too
/// (`adapt: r` keeps `Q` at its nominal value and adapts `R` alone).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdaptParams {
    /// How `Q` and `R` adapt.
    pub rule: AdaptRule,
    /// Whether `Q` adapts (default `true`).
    pub adapt_q: bool,
}

/// An EKF (analytical Jacobian, Joseph update) whose `Q` and `R` adapt on
/// every update; between updates it is [`crate::Ekf`]. With `d = z − h(x⁻)`
/// (`ν`), `H`, `K` and `P⁻`, `P⁺` of the update, `m` the predictions since the
/// previous update `j` and `Φ` the product of their transition Jacobians:
///
/// **Sage–Husa** (`d_k = (1−b)/(1−b^{k+1})`, `k` = 0 on the first update):
/// ```text
/// R ← (1−d_k)·R + d_k·(ν·νᵀ − H·P⁻·Hᵀ),  then  R ← max(R, floor·R_nominal)   (before the gain)
/// Q ← (1−d_k)·Q + d_k·(K·ν·νᵀ·Kᵀ + P⁺ − Φ·P⁺_j·Φᵀ)/m                          (after it; kept if not PD)
/// ```
/// **Akhlaghi** (`ε = z − h(x⁺)`):
/// ```text
/// R ← α·R + (1−α)·(ε·εᵀ + H·P⁺·Hᵀ)          (after the gain: used from the next update on)
/// Q ← α·Q + (1−α)·K·d·dᵀ·Kᵀ/m,  then  Q ← max(Q, Q_nominal)
/// ```
/// `max(A, B)` is the positive semi-definite maximum: whiten by `L = chol(B)`,
/// clip the eigenvalues of `L⁻¹·A·L⁻ᵀ` below 1 to 1, unwhiten. Neither adapts
/// `Q` on the first update (`m = 0`). Only the rows and columns of `R` of the
/// readings that arrived change. The current `Q` and `R` are reported by
/// [`Estimator::noise`] after every step, and the number of rejected `Q`
/// updates by [`AdaptiveEkf::rejected_q`]. Unlike the other filters, an update
/// allocates (the eigen-decomposition of the floors, on a heap copy).
#[derive(Debug, Clone)]
pub struct AdaptiveEkf<Mdl, const N: usize, const M: usize, const U: usize = 1> {
    name: &'static str,
    model: Mdl,
    rule: AdaptRule,
    adapt_q: bool,
    q: SMatrix<f64, N, N>,
    r: SMatrix<f64, M, M>,
    q_nominal: SMatrix<f64, N, N>,
    r_nominal: SMatrix<f64, M, M>,
    x: SVector<f64, N>,
    p: SMatrix<f64, N, N>,
    /// `P⁺` of the previous update (or the prior).
    p_last_update: SMatrix<f64, N, N>,
    /// `Φ`: the product of the transition Jacobians since then.
    phi: SMatrix<f64, N, N>,
    /// `m`: predictions since then.
    predictions: u32,
    /// `k`: updates so far.
    updates: u64,
    rejected_q: u64,
    innovation: Option<Innovation<M>>,
    _input: std::marker::PhantomData<[f64; U]>,
}

/// `max(A, B)` in the positive semi-definite order, `B` positive definite.
pub(crate) fn psd_max<const N: usize>(
    a: &SMatrix<f64, N, N>,
    b: &SMatrix<f64, N, N>,
) -> Option<SMatrix<f64, N, N>> {
    let l = Cholesky::new(*b)?.unpack();
    let l_inv = l.try_inverse()?;
    let w = symmetrise(&(l_inv * a * l_inv.transpose()));
    let (values, vectors) = symmetric_eigen(&w);
    let clipped = SMatrix::<f64, N, N>::from_diagonal(&values.map(|v| v.max(1.0)));
    let out = l * vectors * clipped * vectors.transpose() * l.transpose();
    let out = symmetrise(&out);
    out.iter().all(|v| v.is_finite()).then_some(out)
}

impl<Mdl: Model<N, M, U>, const N: usize, const M: usize, const U: usize>
    AdaptiveEkf<Mdl, N, M, U>
{
    /// An adaptive EKF starting from the prior, with the nominal `q`, `r`.
    pub fn new(
        name: &'static str,
        model: Mdl,
        params: AdaptParams,
        q: SMatrix<f64, N, N>,
        r: SMatrix<f64, M, M>,
        x0: SVector<f64, N>,
        p0: SMatrix<f64, N, N>,
    ) -> Result<Self, EstimatorError> {
        let AdaptParams { rule, adapt_q } = params;
        check_start(&x0, &p0, &q, &r)?;
        let unit = |v: f64| v > 0.0 && v < 1.0;
        let ok = match rule {
            AdaptRule::SageHusa { b, floor } => unit(b) && floor > 0.0 && floor.is_finite(),
            AdaptRule::Akhlaghi { alpha } => unit(alpha),
        };
        if !ok {
            return Err(EstimatorError::InvalidParameter(format!(
                "{name}: factors must lie in (0, 1) and the floor be > 0 (got {rule:?})"
            )));
        }
        if matches!(rule, AdaptRule::Akhlaghi { .. }) && !is_positive_definite(&q) {
            return Err(EstimatorError::NotPositiveDefinite {
                stage: Stage::Init,
                what: "process noise Q (its floor)",
            });
        }
        Ok(Self {
            name,
            model,
            rule,
            adapt_q,
            q,
            r,
            q_nominal: q,
            r_nominal: r,
            x: x0,
            p: p0,
            p_last_update: p0,
            phi: SMatrix::identity(),
            predictions: 0,
            updates: 0,
            rejected_q: 0,
            innovation: None,
            _input: std::marker::PhantomData,
        })
    }

    /// How many `Q` updates were rejected (not positive definite) and kept the
    /// previous `Q` (Sage–Husa only).
    pub fn rejected_q(&self) -> u64 {
        self.rejected_q
    }

    /// `new` where `present[i] && present[j]`, `old` elsewhere.
    fn blend_present(
        old: &SMatrix<f64, M, M>,
        new: &SMatrix<f64, M, M>,
        present: &[bool; M],
    ) -> SMatrix<f64, M, M> {
        SMatrix::<f64, M, M>::from_fn(|i, j| {
            if present[i] && present[j] {
                new[(i, j)]
            } else {
                old[(i, j)]
            }
        })
    }
}

impl<Mdl: Model<N, M, U>, const N: usize, const M: usize, const U: usize> Estimator<N, M, U>
    for AdaptiveEkf<Mdl, N, M, U>
{
    fn name(&self) -> &str {
        self.name
    }

    fn predict(&mut self, u: &SVector<f64, U>) -> Result<(), EstimatorError> {
        let (x_pred, f) = self.model.transition_with_jacobian(&self.x, u);
        let p_pred = symmetrise(&(f * self.p * f.transpose() + self.q));
        check_state(Stage::Predict, &x_pred, &p_pred)?;
        self.x = x_pred;
        self.p = p_pred;
        self.phi = f * self.phi;
        self.predictions += 1;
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
        // H and ν of the readings that arrived; R is masked below, once adapted.
        let mut r_before = self.r;
        mask_measurement(present, &mut h, &mut nu, &mut r_before);
        let hph = h * self.p * h.transpose();
        let m = f64::from(self.predictions);
        let d_k = match self.rule {
            AdaptRule::SageHusa { b, floor } => {
                let k = self.updates.min(i32::MAX as u64 - 1) as i32;
                let d = (1.0 - b) / (1.0 - b.powi(k + 1));
                let candidate = self.r * (1.0 - d) + (nu * nu.transpose() - hph) * d;
                let candidate = Self::blend_present(&self.r, &symmetrise(&candidate), present);
                self.r = psd_max(&candidate, &(self.r_nominal * floor)).ok_or(
                    EstimatorError::NonFinite {
                        stage: Stage::Update,
                        what: "adapted R",
                    },
                )?;
                d
            }
            AdaptRule::Akhlaghi { .. } => 0.0,
        };
        let mut r = self.r;
        // ν's missing entries are 0 already; this masks R's rows and columns.
        mask_innovation(present, &mut nu, &mut r);
        let pht = self.p * h.transpose();
        let s_innov = hph + r;
        let gain = kalman_gain(&pht, &s_innov)?;
        let x_post = self.x + gain * nu;
        let i_kh = SMatrix::<f64, N, N>::identity() - gain * h;
        let p_post = symmetrise(&(i_kh * self.p * i_kh.transpose() + gain * r * gain.transpose()));
        check_state(Stage::Update, &x_post, &p_post)?;
        let k_nu = gain * nu;
        match self.rule {
            AdaptRule::SageHusa { .. } => {
                if m > 0.0 && self.adapt_q {
                    let excess = k_nu * k_nu.transpose() + p_post
                        - self.phi * self.p_last_update * self.phi.transpose();
                    let candidate = symmetrise(&(self.q * (1.0 - d_k) + excess * (d_k / m)));
                    if is_positive_definite(&candidate) && candidate.iter().all(|v| v.is_finite()) {
                        self.q = candidate;
                    } else {
                        self.rejected_q += 1;
                    }
                }
            }
            AdaptRule::Akhlaghi { alpha } => {
                let mut eps = z - self.model.measure(&x_post);
                let mut hh = h;
                let mut rr = self.r;
                mask_measurement(present, &mut hh, &mut eps, &mut rr);
                let candidate = self.r * alpha
                    + (eps * eps.transpose() + hh * p_post * hh.transpose()) * (1.0 - alpha);
                self.r = Self::blend_present(&self.r, &symmetrise(&candidate), present);
                if m > 0.0 && self.adapt_q {
                    let candidate = self.q * alpha + k_nu * k_nu.transpose() * ((1.0 - alpha) / m);
                    self.q = psd_max(&symmetrise(&candidate), &self.q_nominal).ok_or(
                        EstimatorError::NonFinite {
                            stage: Stage::Update,
                            what: "adapted Q",
                        },
                    )?;
                }
            }
        }
        self.x = x_post;
        self.p = p_post;
        self.p_last_update = p_post;
        self.phi = SMatrix::identity();
        self.predictions = 0;
        self.updates += 1;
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

    fn noise(&self) -> Option<(SMatrix<f64, N, N>, SMatrix<f64, M, M>)> {
        Some((self.q, self.r))
    }
}

fn factor(p: &ParamReader<'_>, key: &str, default: f64) -> Result<f64, ParamError> {
    match p.number(key)? {
        None => Ok(default),
        Some(v) if v > 0.0 && v < 1.0 => Ok(v),
        Some(v) => Err(ParamError::new(
            key,
            format!("{v} is not allowed: a number strictly between 0 and 1"),
        )),
    }
}

/// `adapt: both` (default) or `adapt: r`.
fn adapt_q(p: &ParamReader<'_>) -> Result<bool, ParamError> {
    match p.string("adapt")?.as_deref() {
        None | Some("both") => Ok(true),
        Some("r") => Ok(false),
        Some(other) => Err(ParamError::new(
            "adapt",
            format!("\"{other}\" is not allowed: both (Q and R) or r (R alone)"),
        )),
    }
}

fn build_adaptive<Mdl, const N: usize, const M: usize, const U: usize>(
    name: &'static str,
    params: AdaptParams,
    ctx: &BuildContext<'_, Mdl, N, M, U>,
) -> Result<Boxed<N, M, U>, EstimatorError>
where
    Mdl: Model<N, M, U> + Clone + 'static,
{
    Ok(Box::new(AdaptiveEkf::new(
        name,
        ctx.model.clone(),
        params,
        ctx.q,
        ctx.r,
        ctx.prior_mean,
        ctx.prior_cov,
    )?))
}

/// `ekf-sage-husa`: [`AdaptiveEkf`] with [`AdaptRule::SageHusa`]; parameters
/// `b` (0.98), `floor` (0.25) and `adapt` (`both` | `r`).
#[derive(Debug, Clone, Copy)]
pub struct SageHusaDef;

impl EstimatorDef for SageHusaDef {
    const NAME: &'static str = "ekf-sage-husa";
    const SUMMARY: &'static str = "EKF adapting Q and R (Sage–Husa, forgetting factor b)";
    const PARAMS: &'static [&'static str] = &["b", "floor", "adapt"];
    const ADAPTS_NOISE: bool = true;
    type Params = AdaptParams;

    fn parse(p: &mut ParamReader<'_>, _n: usize) -> Result<AdaptParams, ParamError> {
        let floor = match p.number("floor")? {
            None => 0.25,
            Some(v) if v > 0.0 && v.is_finite() => v,
            Some(v) => {
                return Err(ParamError::new(
                    "floor",
                    format!("{v} is not allowed: a finite number > 0"),
                ));
            }
        };
        Ok(AdaptParams {
            rule: AdaptRule::SageHusa {
                b: factor(p, "b", 0.98)?,
                floor,
            },
            adapt_q: adapt_q(p)?,
        })
    }

    fn build<Mdl, const N: usize, const M: usize, const U: usize>(
        params: &AdaptParams,
        ctx: &BuildContext<'_, Mdl, N, M, U>,
    ) -> Result<Boxed<N, M, U>, EstimatorError>
    where
        Mdl: Model<N, M, U> + Clone + 'static,
    {
        build_adaptive(Self::NAME, *params, ctx)
    }
}

/// `ekf-akhlaghi`: [`AdaptiveEkf`] with [`AdaptRule::Akhlaghi`]; parameters
/// `alpha` (0.3) and `adapt` (`both` | `r`).
#[derive(Debug, Clone, Copy)]
pub struct AkhlaghiDef;

impl EstimatorDef for AkhlaghiDef {
    const NAME: &'static str = "ekf-akhlaghi";
    const SUMMARY: &'static str = "EKF adapting Q and R (Akhlaghi et al. 2017, factor alpha)";
    const PARAMS: &'static [&'static str] = &["alpha", "adapt"];
    const ADAPTS_NOISE: bool = true;
    type Params = AdaptParams;

    fn parse(p: &mut ParamReader<'_>, _n: usize) -> Result<AdaptParams, ParamError> {
        Ok(AdaptParams {
            rule: AdaptRule::Akhlaghi {
                alpha: factor(p, "alpha", 0.3)?,
            },
            adapt_q: adapt_q(p)?,
        })
    }

    fn build<Mdl, const N: usize, const M: usize, const U: usize>(
        params: &AdaptParams,
        ctx: &BuildContext<'_, Mdl, N, M, U>,
    ) -> Result<Boxed<N, M, U>, EstimatorError>
    where
        Mdl: Model<N, M, U> + Clone + 'static,
    {
        build_adaptive(Self::NAME, *params, ctx)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix2;

    #[test]
    fn psd_max_is_the_larger_matrix_in_the_loewner_order() {
        let b = Matrix2::new(2.0, 0.5, 0.5, 1.0);
        // A larger than B: unchanged. A smaller: B. Mixed: ≥ both.
        let big = b * 3.0;
        assert!((psd_max(&big, &b).unwrap() - big).abs().max() < 1e-12);
        assert!((psd_max(&(b * 0.2), &b).unwrap() - b).abs().max() < 1e-12);
        let a = Matrix2::new(5.0, 0.0, 0.0, 0.1);
        let c = psd_max(&a, &b).unwrap();
        for d in [c - a, c - b] {
            let (e, _) = symmetric_eigen(&d);
            assert!(e.iter().all(|v| *v > -1e-12), "{d}");
        }
    }
}
