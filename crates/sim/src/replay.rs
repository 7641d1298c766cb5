//! Open-loop replay of a log (`docs/replay.md`): the log's input drives the
//! filters' predict, its measured channel (decimated, with seeded noise added,
//! quantised, with dropouts) is what they update with, and its references are
//! kept beside the estimates for the tables. There is no truth: the measured
//! states' "truth" columns hold the logged channel the readings come from, the
//! others NaN, and NEES is undefined.
//!
//! The order of a step is the simulation's (`docs/runner.md`): readings and
//! update, record, predict with the input held from the latest log row at or
//! before `t_k`. The noise comes from the same per-run streams, so estimators
//! share common random numbers and a run does not depend on the thread count.

use crate::config::{Experiment, NoiseEntry, Scenario};
use crate::log::Log;
use crate::noise::NoiseTape;
use crate::plants::Plant;
use crate::runner::{Cause, Outcome, RunTrace, SETUP_PREFIX, build_scaled};
use nalgebra::SVector;

/// Replays `log`, the log of scenario `scenario`, through estimator
/// `estimator` for run `run`.
#[allow(clippy::too_many_arguments)]
pub fn replay_on<P, const N: usize, const M: usize, const U: usize>(
    exp: &Experiment,
    plant: &P,
    scenario: usize,
    log: &Log,
    estimator: usize,
    run: u64,
    tape: &NoiseTape,
) -> RunTrace
where
    P: Plant<N, M, U>,
{
    let sc: &Scenario = &exp.scenarios[scenario];
    let spec = &exp.estimators[estimator];
    let dt = exp.dt;
    let layout = plant.layout();
    let cov_entries = layout.cov_entries();
    let refs = exp.reference_states();
    let steps = sc.steps;
    let noise_entries: Vec<NoiseEntry> = exp.noise_entries().into_iter().map(|e| e.1).collect();
    let mut trace = RunTrace::with_capacity(steps as usize, N, M, U, cov_entries.len())
        .with_noise(noise_entries.len(), steps as usize)
        .with_modes(exp.mode_count(), steps as usize);
    trace.reference = refs
        .iter()
        .map(|_| Vec::with_capacity(steps as usize))
        .collect();
    (trace.scenario, trace.estimator, trace.run, trace.seed) =
        (scenario, estimator, run, exp.run_seed(run));
    // A log has no truth: only the estimator, or its construction, ends a
    // replay early.
    let diverge = |trace: &mut RunTrace, k: u64, cause: Cause, reason: String| {
        trace.outcome = Outcome::Diverged {
            step: k,
            t: exp.time(k),
            cause,
            reason,
        };
    };
    // Each sensor's logged channel at t.
    let measured =
        |t: f64| -> [f64; M] { std::array::from_fn(|j| log.interpolate(&log.measured[j], t)) };
    // The logged channel of each directly measured state, NaN for the others
    // (a reading that is an expression of the state, a range, is no state).
    let logged = |t: f64| {
        let mut x = SVector::<f64, N>::from_element(f64::NAN);
        for (j, s) in layout.sensors.iter().enumerate() {
            if s.direct {
                x[s.state] = log.interpolate(&log.measured[j], t);
            }
        }
        x
    };
    let push_refs = |trace: &mut RunTrace, t: f64| {
        for (c, state) in trace.reference.iter_mut().zip(&refs) {
            let v = log
                .reference
                .iter()
                .find(|r| r.0 == *state)
                .map_or(f64::NAN, |r| log.interpolate(&r.2, t));
            c.push(v);
        }
    };
    // The readings of step k from the logged channel `x`: the scenario's
    // sensors, their bias and (emulated) noise, quantised.
    let readings = |k: u64, logged_z: &[f64; M]| {
        let i = k as usize;
        let mut z = [None; M];
        let mut present = [false; M];
        let mut zv = SVector::<f64, M>::zeros();
        for j in 0..M {
            if !sc.sensor_measures_at(j, k) {
                continue;
            }
            let s = sc.sensor_at(j, k);
            let mut reading = logged_z[j] + s.bias;
            if log.emulate_noise {
                reading += s.sigma * tape.measurement[i * M + j];
            }
            if log.quantum > 0.0 {
                reading = (reading / log.quantum).round() * log.quantum;
            }
            z[j] = Some(reading);
            zv[j] = reading;
            present[j] = true;
        }
        (z, present, zv)
    };
    // The prior may start from the first readings (`start: first-reading`):
    // those of step 0, as the filters get them.
    let (z0, _, _) = readings(0, &measured(log.time(0, dt)));
    let built = build_scaled(
        exp,
        plant,
        scenario,
        estimator,
        trace.seed,
        spec.q_scale,
        spec.r_scale,
        &z0,
    );
    let mut est = match built {
        Ok(e) => e,
        Err(e) => {
            trace.push_undefined(&logged(log.time(0, dt)), &[None; M]);
            push_refs(&mut trace, log.time(0, dt));
            trace.innovation.push(None);
            diverge(
                &mut trace,
                0,
                Cause::Setup,
                format!("{SETUP_PREFIX}estimator: {e}"),
            );
            return trace;
        }
    };
    let known = logged_filter_inputs(exp, plant, scenario, steps);
    for k in 0..steps {
        let t = log.time(k, dt);
        let x = logged(t);
        // 1. readings and update
        let (z, present, zv) = readings(k, &measured(t));
        let mut nis = None;
        let mut innovation = None;
        if present.iter().any(|p| *p) {
            match est.update_masked(&zv, &present) {
                Ok(innov) => {
                    nis = innov.nis();
                    if present[0] && innov.s[(0, 0)] > 0.0 {
                        innovation = Some(innov.nu[0] / innov.s[(0, 0)].sqrt());
                    }
                }
                Err(e) => {
                    trace.push_undefined(&x, &z);
                    push_refs(&mut trace, t);
                    trace.innovation.push(None);
                    diverge(
                        &mut trace,
                        k,
                        Cause::Estimator,
                        format!("{}: {e}", spec.label),
                    );
                    return trace;
                }
            }
        }
        let (xh, p) = (est.state(), est.covariance());
        // 2. the logged input, held from the latest row at or before t
        // (through the actuator the filters know, if any)
        let row = log.row_at(t);
        let logged_u = SVector::<f64, U>::from_fn(|r, _| log.input[r][row]);
        let u = known.as_ref().map_or(logged_u, |v| v[k as usize]);
        // 3. record
        trace.push(&x, &z, &logged_u, &u, &xh, &p, &cov_entries, f64::NAN, nis);
        trace.push_noise(&noise_entries, est.noise());
        trace.push_modes(est.mode_probabilities());
        push_refs(&mut trace, t);
        trace.innovation.push(innovation);
        if !xh.iter().all(|v| v.is_finite()) {
            diverge(
                &mut trace,
                k,
                Cause::Estimator,
                format!("{}: non-finite estimate", spec.label),
            );
            return trace;
        }
        if k + 1 == steps {
            break;
        }
        // 5. predict
        if let Err(e) = est.predict(&u) {
            diverge(
                &mut trace,
                k + 1,
                Cause::Estimator,
                format!("{}: {e}", spec.label),
            );
            return trace;
        }
    }
    // A log has no truth: the smoothed estimates replace the forward ones, NEES stays undefined.
    if let Err(reason) =
        crate::runner::apply_smoother(&mut trace, est.as_ref(), &cov_entries, false)
    {
        diverge(
            &mut trace,
            steps.saturating_sub(1),
            Cause::Estimator,
            format!("{}: {reason}", spec.label),
        );
    }
    trace
}

/// How well the plant's model predicts the log open loop: from each reading
/// step `k` (every sensor period), the filters' model is run from the logged
/// state `[θ(t_k), ω_ref(t_k)]` with the logged input for one sensor period and
/// compared with the logged θ there. Returns the RMS of that one-period
/// prediction error for the first sensor's state, and the number of windows.
/// `None` without a reference for every state.
pub fn model_fit<P, const N: usize, const M: usize, const U: usize>(
    exp: &Experiment,
    plant: &P,
    scenario: usize,
) -> Option<(f64, usize)>
where
    P: Plant<N, M, U>,
{
    use estlab_model::Model;
    let sc = &exp.scenarios[scenario];
    let log = sc.log.as_ref()?;
    let layout = plant.layout();
    let model = plant.model();
    let dt = exp.dt;
    let every = sc.sensors.first()?.every;
    let state_at = |t: f64| -> Option<SVector<f64, N>> {
        let mut x = SVector::<f64, N>::from_element(f64::NAN);
        for (j, s) in layout.sensors.iter().enumerate() {
            if s.direct {
                x[s.state] = log.interpolate(&log.measured[j], t);
            }
        }
        for r in &log.reference {
            x[r.0] = log.interpolate(&r.2, t);
        }
        x.iter().all(|v| v.is_finite()).then_some(x)
    };
    // The one-step fit compares a predicted state with a reading of it.
    if !layout.sensors.first().is_some_and(|s| s.direct) {
        return None;
    }
    let watched = layout.sensors[0].state;
    let known = logged_filter_inputs(exp, plant, scenario, sc.steps);
    let (mut sum, mut n) = (0.0, 0usize);
    let mut k = 0;
    while k + every < sc.steps {
        let mut x = state_at(log.time(k, dt))?;
        for s in k..k + every {
            let row = log.row_at(log.time(s, dt));
            let u = known.as_ref().map_or_else(
                || SVector::<f64, U>::from_fn(|r, _| log.input[r][row]),
                |v| v[s as usize],
            );
            x = model.transition(&x, &u);
        }
        let want = log.interpolate(&log.measured[0], log.time(k + every, dt));
        sum += (x[watched] - want).powi(2);
        n += 1;
        k += every;
    }
    (n > 0).then(|| ((sum / n as f64).sqrt(), n))
}

/// A log's inputs through the actuator the filters know (docs/actuator.md),
/// one per step; `None` without one (the logged inputs as they are). A log
/// is replayed as logged, beyond the plant's limits too (docs/replay.md):
/// the actuator's stages apply without the clip.
fn logged_filter_inputs<P, const N: usize, const M: usize, const U: usize>(
    exp: &Experiment,
    _plant: &P,
    scenario: usize,
    steps: u64,
) -> Option<Vec<SVector<f64, U>>>
where
    P: Plant<N, M, U>,
{
    let sc = &exp.scenarios[scenario];
    let a = sc.actuator.filter(|a| a.filters_know)?;
    let log = sc.log.as_ref()?;
    let commands: Vec<Vec<f64>> = (0..U)
        .map(|r| {
            (0..steps)
                .map(|k| log.input[r][log.row_at(log.time(k, exp.dt))])
                .collect()
        })
        .collect();
    Some(crate::actuator::filter_inputs(
        &a,
        &commands,
        steps as usize,
        &SVector::<f64, U>::from_element(f64::INFINITY),
        exp.dt,
    ))
}
