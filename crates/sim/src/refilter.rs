//! One estimator run again, open loop, over the inputs and readings a run
//! recorded, with its noise covariances scaled: what `estlab tune` scores.
//!
//! The data stay fixed while `Q` and `R` change (in closed loop a different
//! filter would steer the plant elsewhere, and the likelihood would compare
//! different data). The step order is the runner's: update with `z_k` if it
//! arrived, score, then predict with the applied `u_k`. The readings and
//! inputs are exogenous given the past, so the innovations' Gaussian
//! log-likelihood `Σ −½ (log det S + νᵀS⁻¹ν + m log 2π)` is the data's
//! likelihood under the filter's model (docs/tuning.md).

use crate::config::Experiment;
use crate::plants::Plant;
use crate::runner::{RunTrace, build_scaled};
use estlab_estimators::mahalanobis_sq;
use nalgebra::{Cholesky, SVector};

/// What one pass scores.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Scores {
    /// The innovations' Gaussian log-likelihood.
    pub log_likelihood: f64,
    /// Σ NIS over the updates.
    pub nis_sum: f64,
    /// Σ of the updates' degrees of freedom (readings present).
    pub nis_dof: usize,
    /// Updates.
    pub updates: usize,
    /// Σ of the squared innovations' components present: the one-update-ahead
    /// prediction errors of the readings.
    pub innovation_sq_sum: f64,
    /// Σ NEES over the steps with a finite truth.
    pub nees_sum: f64,
    /// Steps in `nees_sum`.
    pub nees_steps: usize,
    /// Σ of the squared error of the focus state against the truth, or in a
    /// log against its held-out reference, where there is one.
    pub focus_sq_sum: f64,
    /// Steps in `focus_sq_sum`.
    pub focus_steps: usize,
    /// Per state, Σ of its squared error against the truth, or in a log
    /// against its held-out reference (empty or 0 for a state without one).
    pub state_sq_sum: Vec<f64>,
    /// Per state, the steps in `state_sq_sum`.
    pub state_steps: Vec<usize>,
}

impl Scores {
    /// The sum of two passes (runs or scenarios pooled).
    pub fn add(&mut self, o: &Scores) {
        self.log_likelihood += o.log_likelihood;
        self.nis_sum += o.nis_sum;
        self.nis_dof += o.nis_dof;
        self.updates += o.updates;
        self.innovation_sq_sum += o.innovation_sq_sum;
        self.nees_sum += o.nees_sum;
        self.nees_steps += o.nees_steps;
        self.focus_sq_sum += o.focus_sq_sum;
        self.focus_steps += o.focus_steps;
        if self.state_sq_sum.len() < o.state_sq_sum.len() {
            self.state_sq_sum.resize(o.state_sq_sum.len(), 0.0);
            self.state_steps.resize(o.state_steps.len(), 0);
        }
        for (a, b) in self.state_sq_sum.iter_mut().zip(&o.state_sq_sum) {
            *a += b;
        }
        for (a, b) in self.state_steps.iter_mut().zip(&o.state_steps) {
            *a += b;
        }
    }

    /// RMSE of state `i` against its reference (NaN without one).
    pub fn state_rmse(&self, i: usize) -> f64 {
        match (self.state_sq_sum.get(i), self.state_steps.get(i)) {
            (Some(&sq), Some(&n)) if n > 0 => (sq / n as f64).sqrt(),
            _ => f64::NAN,
        }
    }

    /// RMS one-update-ahead prediction error of the readings (NaN without
    /// an update).
    pub fn prediction_rms(&self) -> f64 {
        if self.nis_dof == 0 {
            f64::NAN
        } else {
            (self.innovation_sq_sum / self.nis_dof as f64).sqrt()
        }
    }

    /// RMSE of the focus state (NaN without a reference).
    pub fn focus_rmse(&self) -> f64 {
        if self.focus_steps == 0 {
            f64::NAN
        } else {
            (self.focus_sq_sum / self.focus_steps as f64).sqrt()
        }
    }
}

/// Runs estimator `trace.estimator` of `exp` over `trace`'s applied inputs and
/// readings with `Q = q_scale·Q_true` and `R = r_scale·R`, scoring the steps
/// before `until`; an error names the step where the filter failed (a non-PD
/// `S`, or the estimator's own).
pub fn refilter(
    exp: &Experiment,
    trace: &RunTrace,
    q_scale: f64,
    r_scale: f64,
    until: usize,
) -> Result<Scores, String> {
    with_plant!(&exp.plant, p => refilter_on(exp, p, trace, q_scale, r_scale, until, None))
}

/// [`refilter`], also returning the first sensor's normalised innovations
/// `ν₀/√S₀₀` on its updates (for a whiteness test).
pub fn refilter_innovations(
    exp: &Experiment,
    trace: &RunTrace,
    q_scale: f64,
    r_scale: f64,
    until: usize,
) -> Result<(Scores, Vec<f64>), String> {
    let mut e = Vec::new();
    let s = with_plant!(&exp.plant, p => refilter_on(exp, p, trace, q_scale, r_scale, until, Some(&mut e)))?;
    Ok((s, e))
}

fn refilter_on<P, const N: usize, const M: usize, const U: usize>(
    exp: &Experiment,
    plant: &P,
    trace: &RunTrace,
    q_scale: f64,
    r_scale: f64,
    until: usize,
    mut innovations: Option<&mut Vec<f64>>,
) -> Result<Scores, String>
where
    P: Plant<N, M, U>,
{
    let mut est = build_scaled(
        exp,
        plant,
        trace.scenario,
        trace.estimator,
        trace.seed,
        q_scale,
        r_scale,
        &first_readings(trace),
    )
    .map_err(|e| format!("the estimator could not start: {e}"))?;
    let mut s = Scores::default();
    let focus = plant.layout().focus;
    // The focus state's reference: a log's held-out channel, else the truth.
    let reference = exp
        .reference_states()
        .iter()
        .position(|&r| r == focus)
        .filter(|_| exp.is_replay())
        .map_or(&trace.truth[focus], |k| &trace.reference[k]);
    // The filters' inputs: the recorded ones, or, with an actuator, what
    // this experiment's filters make of the commands (docs/actuator.md).
    let sc = &exp.scenarios[trace.scenario];
    // A log is replayed as logged, beyond the limits too (no clip).
    let limits = if exp.is_replay() {
        SVector::<f64, U>::from_element(f64::INFINITY)
    } else {
        plant.limits()
    };
    let inputs = sc
        .actuator
        .filter(|a| a.filters_know || !exp.is_replay())
        .map(|a| crate::actuator::filter_inputs(&a, &trace.u_cmd, trace.len(), &limits, exp.dt));
    // Every state's reference: a log's held-out channels, else the truth.
    let references: Vec<(usize, &Vec<f64>)> = if exp.is_replay() {
        exp.reference_states()
            .iter()
            .zip(&trace.reference)
            .map(|(&i, r)| (i, r))
            .collect()
    } else {
        trace.truth.iter().enumerate().collect()
    };
    s.state_sq_sum = vec![0.0; N];
    s.state_steps = vec![0; N];
    let ln_2pi = (2.0 * std::f64::consts::PI).ln();
    // Rows with an estimate: a diverged run's last row has none (and no input).
    let rows = (0..trace.len())
        .filter(|&i| trace.has_estimate(i))
        .count()
        .min(until);
    for (k, &want) in reference.iter().enumerate().take(rows) {
        let mut zv = SVector::<f64, M>::zeros();
        let mut present = [false; M];
        for j in 0..M {
            if let Some(z) = trace.z[j][k] {
                zv[j] = z;
                present[j] = true;
            }
        }
        if present.iter().any(|p| *p) {
            let innov = est
                .update_masked(&zv, &present)
                .map_err(|e| format!("step {k}: {e}"))?;
            // Missing components have an identity block in S (and ν = 0), so
            // the full determinant is the present block's.
            let chol = Cholesky::new(innov.s).ok_or_else(|| {
                format!("step {k}: the innovation covariance is not positive definite")
            })?;
            let ln_det: f64 = 2.0 * chol.l().diagonal().iter().map(|d| d.ln()).sum::<f64>();
            let nis = innov
                .nis()
                .ok_or_else(|| format!("step {k}: the NIS is not finite"))?;
            let m = innov.dof();
            if let Some(out) = innovations.as_deref_mut()
                && present[0]
                && innov.s[(0, 0)] > 0.0
            {
                out.push(innov.nu[0] / innov.s[(0, 0)].sqrt());
            }
            s.log_likelihood += -0.5 * (ln_det + nis + m as f64 * ln_2pi);
            s.nis_sum += nis;
            s.nis_dof += m;
            s.updates += 1;
            s.innovation_sq_sum += (0..M)
                .filter(|&j| present[j])
                .map(|j| innov.nu[j] * innov.nu[j])
                .sum::<f64>();
        }
        let x = SVector::<f64, N>::from_fn(|i, _| trace.truth[i][k]);
        if x.iter().all(|v| v.is_finite())
            && let Some(nees) = mahalanobis_sq(&(x - est.state()), &est.covariance())
        {
            s.nees_sum += nees;
            s.nees_steps += 1;
        }
        let err = want - est.state()[focus];
        if err.is_finite() {
            s.focus_sq_sum += err * err;
            s.focus_steps += 1;
        }
        for &(i, r) in &references {
            let e = r[k] - est.state()[i];
            if e.is_finite() {
                s.state_sq_sum[i] += e * e;
                s.state_steps[i] += 1;
            }
        }
        if k + 1 < rows {
            let u = inputs.as_ref().map_or_else(
                || SVector::<f64, U>::from_fn(|i, _| trace.u[i][k]),
                |v| v[k],
            );
            est.predict(&u).map_err(|e| format!("step {k}: {e}"))?;
        }
    }
    Ok(s)
}

/// The readings of `trace`'s first step, one per sensor: what a replay's prior
/// started from (`runner::prior_mean`).
fn first_readings(trace: &RunTrace) -> Vec<Option<f64>> {
    trace
        .z
        .iter()
        .map(|c| c.first().copied().flatten())
        .collect()
}
