//! The closed loop: truth, sensor, estimator and controller, one step in the
//! order `docs/runner.md` fixes, and the parallel driver over runs.
//!
//! One step `k` (`t_k = k·dt`):
//! 1. if a reading `z_k` arrives, the estimator updates (`x̂_{k|k}`, `P_{k|k}`);
//! 2. the plant's controller computes `u_k` from the estimate, clipped to its limits
//!    (or through the scenario's actuator, `crate::actuator`);
//! 3. the row for step `k` is recorded (truth, `z_k`, `u`, estimate, `P`, NEES, NIS);
//! 4. truth: `x_{k+1} = RK4(x_k, u_k, dt) + w_k`, plus any kick at `k + 1`;
//! 5. the estimator predicts with the applied `u_k`.
//!
//! A run *diverges* — and ends, with the step, time and reason recorded — when the
//! estimator returns an error, its NEES exceeds [`NEES_DIVERGENCE`], or the
//! plant's failure rule fires (the pendulum falls past `|θ| = π/2`).
//!
//! The runner is generic over [`Plant`]: it never names a state.

use crate::config::{Experiment, NoiseEntry, Scenario};
use crate::noise::NoiseTape;
use crate::plants::{Plant, PlantEntry};
use estlab_estimators::registry::{Boxed, BuildContext};
use estlab_estimators::{EstimatorError, RatePair, mahalanobis_sq, sqrt_psd};
use estlab_model::{rk4, rk4_varying};
use nalgebra::{SMatrix, SVector};
use std::collections::BTreeMap;
use std::ops::Range;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Condvar, Mutex, mpsc};

/// A NEES above this ends the run unless the experiment sets `divergence_nees`:
/// for a consistent filter `P(χ²(2) > 10⁶) = e^{−5·10⁵}`.
pub const NEES_DIVERGENCE: f64 = 1e6;

/// How a run ended.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum Outcome {
    /// Every step was simulated.
    #[default]
    Completed,
    /// The run ended early at `step`.
    Diverged {
        /// The step whose row carries status `diverged`.
        step: u64,
        /// Its time (s).
        t: f64,
        /// What ended it.
        cause: Cause,
        /// Why, in words.
        reason: String,
    },
}

/// What ended a run early: the tables count the plant's failures (the pendulum
/// fell) apart from the estimator's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cause {
    /// The truth left the plant's operating region ([`Plant::failure`]).
    PlantFailure,
    /// The estimator failed numerically, or its estimate or NEES became
    /// non-finite or exceeded [`NEES_DIVERGENCE`], or its smoother failed.
    Estimator,
    /// The run could not start: the estimator could not be built, or the
    /// scenario's truth or noise was undefined.
    Setup,
}

impl Cause {
    /// The cause of a divergence read back from a `runs.parquet`, which keeps
    /// only the reason's text: the inverse of how the runner words them (a
    /// plant's failure is `"<what> fell: <detail>"`, [`Plant::failure`]; a run
    /// that could not start begins with [`SETUP_PREFIX`]). Tested round trip
    /// on every cause in `tests/runner.rs`.
    pub fn from_logged(reason: &str) -> Self {
        if reason.starts_with(SETUP_PREFIX) {
            Cause::Setup
        } else if reason.contains(" fell: ") {
            Cause::PlantFailure
        } else {
            Cause::Estimator
        }
    }
}

/// How the reason of a run that could not start begins.
pub const SETUP_PREFIX: &str = "could not start: ";

impl Outcome {
    /// `completed` or `diverged`.
    pub fn status(&self) -> &'static str {
        match self {
            Outcome::Completed => "completed",
            Outcome::Diverged { .. } => "diverged",
        }
    }
}

/// Every step of one (scenario, estimator, run), column by column, in the
/// plant's layout order. Where a value is undefined (the estimate on a
/// divergence row) it is NaN; NEES is NaN there too.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RunTrace {
    /// Index into `Experiment::scenarios`.
    pub scenario: usize,
    /// Index into `Experiment::estimators`.
    pub estimator: usize,
    /// Run index.
    pub run: u64,
    /// Run seed.
    pub seed: u64,
    /// The true state, one column per state.
    pub truth: Vec<Vec<f64>>,
    /// Readings, one column per measurement component (`None`: no reading).
    pub z: Vec<Vec<Option<f64>>>,
    /// Commanded input, one column per input.
    pub u_cmd: Vec<Vec<f64>>,
    /// Applied (clipped) input, one column per input.
    pub u: Vec<Vec<f64>>,
    /// `x̂_{k|k}`, one column per state.
    pub estimate: Vec<Vec<f64>>,
    /// `P_{k|k}` entries `(a, b)`, `a ≤ b`, in the layout's `cov_entries` order.
    pub cov: Vec<Vec<f64>>,
    /// NEES of the posterior.
    pub nees: Vec<f64>,
    /// NIS where an update happened.
    pub nis: Vec<Option<f64>>,
    /// A replay's held-out references, one column per state of
    /// `Experiment::reference_states` (empty for a simulation).
    pub reference: Vec<Vec<f64>>,
    /// A replay's normalised innovation of the first sensor, `ν₀/√S₀₀`, where it
    /// updated (empty for a simulation): what the whiteness tests read.
    pub innovation: Vec<Option<f64>>,
    /// An adaptive filter's `Q` and `R` after each step, one column per entry of
    /// `Experiment::noise_entries` (empty unless the experiment has an adaptive
    /// filter; null for the estimators that do not adapt and where undefined).
    pub noise: Vec<Vec<Option<f64>>>,
    /// A multiple-model filter's mode probabilities after each step, one column
    /// per mode up to `Experiment::mode_count` (empty unless the experiment has
    /// such a filter; null for the estimators without modes, for the modes an
    /// estimator does not have, and where undefined).
    pub modes: Vec<Vec<Option<f64>>>,
    /// How the run ended.
    pub outcome: Outcome,
    /// The estimator's wall time, with `timing: true` (else zero).
    pub wall: WallTime,
}

/// Wall time spent in an estimator's updates and predicts over one run, and
/// the updates (observation cycles) among them. It is a measurement of the
/// machine, not part of what the run computed: any two compare equal, so
/// traces are equal by their numbers alone, whatever the machine's load.
#[derive(Debug, Clone, Copy, Default)]
pub struct WallTime {
    /// Seconds in `update_masked` and `predict`.
    pub seconds: f64,
    /// Updates.
    pub cycles: u64,
}

impl PartialEq for WallTime {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

/// Times `f` into `wall` when `on`.
#[inline]
fn timed<R>(on: bool, wall: &mut WallTime, f: impl FnOnce() -> R) -> R {
    if !on {
        return f();
    }
    let start = std::time::Instant::now();
    let r = f();
    wall.seconds += start.elapsed().as_secs_f64();
    r
}

impl RunTrace {
    /// An empty trace for `n` states, `m` readings and `u` inputs with room for
    /// `steps` rows in every column (no reallocation while a run is simulated).
    /// `cov` covariance entries are kept (the layout's `cov_entries`).
    pub fn with_capacity(steps: usize, n: usize, m: usize, u: usize, cov: usize) -> Self {
        let cols = |k: usize| {
            (0..k)
                .map(|_| Vec::with_capacity(steps))
                .collect::<Vec<_>>()
        };
        Self {
            truth: cols(n),
            z: (0..m).map(|_| Vec::with_capacity(steps)).collect(),
            u_cmd: cols(u),
            u: cols(u),
            estimate: cols(n),
            cov: cols(cov),
            nees: Vec::with_capacity(steps),
            nis: Vec::with_capacity(steps),
            ..Self::default()
        }
    }

    /// An empty trace shaped like `self` (same columns), for decoding.
    pub fn empty_like(&self) -> Self {
        Self::with_capacity(
            0,
            self.truth.len(),
            self.z.len(),
            self.u.len(),
            self.cov.len(),
        )
    }

    /// Number of recorded steps.
    pub fn len(&self) -> usize {
        self.nees.len()
    }

    /// Whether no step was recorded.
    pub fn is_empty(&self) -> bool {
        self.nees.is_empty()
    }

    /// Status of row `i`: `ok`, or `diverged` on the last row of a diverged run.
    pub fn row_status(&self, i: usize) -> &'static str {
        match self.outcome {
            Outcome::Diverged { .. } if i + 1 == self.len() => "diverged",
            _ => "ok",
        }
    }

    /// Whether the estimate at row `i` is defined (a divergence row has none).
    pub fn has_estimate(&self, i: usize) -> bool {
        self.estimate
            .first()
            .is_some_and(|c| c.get(i).is_some_and(|v| v.is_finite()))
    }

    /// A divergence row: the truth and readings, everything the estimator
    /// would have produced undefined (NaN).
    pub(crate) fn push_undefined<const N: usize, const M: usize>(
        &mut self,
        x: &SVector<f64, N>,
        z: &[Option<f64>; M],
    ) {
        let nan = f64::NAN;
        self.push_truth(x, z);
        for c in self.u_cmd.iter_mut().chain(&mut self.u) {
            c.push(nan);
        }
        for c in self.estimate.iter_mut().chain(&mut self.cov) {
            c.push(nan);
        }
        self.nees.push(nan);
        self.nis.push(None);
        for c in self.noise.iter_mut().chain(&mut self.modes) {
            c.push(None);
        }
    }

    /// With `entries` adapted-noise columns (`Experiment::noise_entries`).
    pub fn with_noise(mut self, entries: usize, steps: usize) -> Self {
        self.noise = (0..entries).map(|_| Vec::with_capacity(steps)).collect();
        self
    }

    /// With `modes` mode-probability columns (`Experiment::mode_count`).
    pub fn with_modes(mut self, modes: usize, steps: usize) -> Self {
        self.modes = (0..modes).map(|_| Vec::with_capacity(steps)).collect();
        self
    }

    /// The mode probabilities an estimator reported after a step (`None`: it
    /// has no modes); columns past its modes get null.
    pub(crate) fn push_modes(&mut self, probabilities: Option<&[f64]>) {
        for (i, c) in self.modes.iter_mut().enumerate() {
            c.push(probabilities.and_then(|p| p.get(i).copied()));
        }
    }

    /// The noise covariances an estimator reported after a step (`None`: it
    /// does not adapt them).
    pub(crate) fn push_noise<const N: usize, const M: usize>(
        &mut self,
        entries: &[NoiseEntry],
        noise: Option<(SMatrix<f64, N, N>, SMatrix<f64, M, M>)>,
    ) {
        for (c, e) in self.noise.iter_mut().zip(entries) {
            c.push(noise.map(|(q, r)| match *e {
                NoiseEntry::Q(a, b) => q[(a, b)],
                NoiseEntry::R(i, j) => r[(i, j)],
            }));
        }
    }

    fn push_truth<const N: usize, const M: usize>(
        &mut self,
        x: &SVector<f64, N>,
        z: &[Option<f64>; M],
    ) {
        for (c, v) in self.truth.iter_mut().zip(x.iter()) {
            c.push(*v);
        }
        for (c, v) in self.z.iter_mut().zip(z) {
            c.push(*v);
        }
    }

    #[allow(clippy::too_many_arguments)]
    pub(crate) fn push<const N: usize, const M: usize, const U: usize>(
        &mut self,
        x: &SVector<f64, N>,
        z: &[Option<f64>; M],
        u_cmd: &SVector<f64, U>,
        u: &SVector<f64, U>,
        xh: &SVector<f64, N>,
        p: &SMatrix<f64, N, N>,
        cov_entries: &[(usize, usize)],
        nees: f64,
        nis: Option<f64>,
    ) {
        self.push_truth(x, z);
        for (c, v) in self.u_cmd.iter_mut().zip(u_cmd.iter()) {
            c.push(*v);
        }
        for (c, v) in self.u.iter_mut().zip(u.iter()) {
            c.push(*v);
        }
        for (c, v) in self.estimate.iter_mut().zip(xh.iter()) {
            c.push(*v);
        }
        for (c, &(a, b)) in self.cov.iter_mut().zip(cov_entries) {
            c.push(p[(a, b)]);
        }
        self.nees.push(nees);
        self.nis.push(nis);
    }

    /// Appends the rows of `more` (the same trace, continued) to `self`.
    pub fn extend(&mut self, more: RunTrace) {
        let cat = |a: &mut Vec<Vec<f64>>, b: Vec<Vec<f64>>| {
            for (x, y) in a.iter_mut().zip(b) {
                x.extend(y);
            }
        };
        cat(&mut self.truth, more.truth);
        for (x, y) in self.z.iter_mut().zip(more.z) {
            x.extend(y);
        }
        cat(&mut self.u_cmd, more.u_cmd);
        cat(&mut self.u, more.u);
        cat(&mut self.estimate, more.estimate);
        cat(&mut self.cov, more.cov);
        self.nees.extend(more.nees);
        self.nis.extend(more.nis);
        cat(&mut self.reference, more.reference);
        self.innovation.extend(more.innovation);
        for (x, y) in self.noise.iter_mut().zip(more.noise) {
            x.extend(y);
        }
        for (x, y) in self.modes.iter_mut().zip(more.modes) {
            x.extend(y);
        }
        self.outcome = more.outcome;
    }
}

/// All traces of one run index: every scenario × estimator, in that order.
#[derive(Debug, Clone, PartialEq)]
pub struct RunOutput {
    /// Run index.
    pub run: u64,
    /// Run seed.
    pub seed: u64,
    /// `traces[s * estimators + e]`.
    pub traces: Vec<RunTrace>,
}

/// Why a batch of runs stopped.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The cancel flag was raised (Ctrl-C).
    #[error("interrupted")]
    Cancelled,
    /// A sink failed.
    #[error(transparent)]
    Sink(#[from] Box<dyn std::error::Error + Send + Sync>),
    /// The thread pool could not be built.
    #[error("cannot start {0} worker threads: {1}")]
    Threads(usize, String),
}

/// Simulates one (scenario, estimator) pair of one run on its noise tape.
pub fn simulate(
    exp: &Experiment,
    scenario: usize,
    estimator: usize,
    run: u64,
    tape: &NoiseTape,
) -> RunTrace {
    if let Some(log) = &exp.scenarios[scenario].log {
        return with_plant!(&exp.plant, p => crate::replay::replay_on(exp, p, scenario, log, estimator, run, tape));
    }
    with_plant!(&exp.plant, p => simulate_on(exp, p, scenario, estimator, run, tape))
}

/// [`simulate`] for a concrete plant.
pub fn simulate_on<P, const N: usize, const M: usize, const U: usize>(
    exp: &Experiment,
    plant: &P,
    scenario: usize,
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
    let q_true = plant.q_true();
    // The truth's noise and initial state are drawn through square roots
    // `L·Lᵀ = Q_true`, `L·Lᵀ = P₀`: the Cholesky factor where the matrix is
    // positive definite (every shipped plant's Q_true with q > 0), otherwise a
    // PSD square root, so a singular Q_true (noise on some states only, or none)
    // still drives the states it covers. Validation guarantees both are finite.
    let prior_mean = SVector::<f64, N>::from_column_slice(&sc.prior.mean);
    let prior_cov = SMatrix::<f64, N, N>::from_row_slice(&sc.prior.cov);
    let (Some(q_chol), Some(p0_chol)) = (sqrt_psd(&q_true), sqrt_psd(&prior_cov)) else {
        let mut trace = RunTrace::with_capacity(0, N, M, U, plant.layout().cov_entries().len())
            .with_noise(exp.noise_entries().len(), 0)
            .with_modes(exp.mode_count(), 0);
        (trace.scenario, trace.estimator, trace.run, trace.seed) =
            (scenario, estimator, run, exp.run_seed(run));
        trace.push_undefined(&prior_mean, &[None; M]);
        trace.outcome = Outcome::Diverged {
            step: 0,
            t: exp.time(0),
            cause: Cause::Setup,
            reason: format!("{SETUP_PREFIX}Q_true or the prior covariance is not finite"),
        };
        return trace;
    };
    let layout = plant.layout();
    let cov_entries = layout.cov_entries();
    let noise_entries: Vec<NoiseEntry> = exp.noise_entries().into_iter().map(|e| e.1).collect();
    let mut trace = RunTrace::with_capacity(exp.steps as usize, N, M, U, cov_entries.len())
        .with_noise(noise_entries.len(), exp.steps as usize)
        .with_modes(exp.mode_count(), exp.steps as usize);
    (trace.scenario, trace.estimator, trace.run, trace.seed) =
        (scenario, estimator, run, exp.run_seed(run));
    let diverge = |trace: &mut RunTrace, k: u64, cause: Cause, reason: String| {
        trace.outcome = Outcome::Diverged {
            step: k,
            t: exp.time(k),
            cause,
            reason,
        };
    };
    let mut x = prior_mean + p0_chol * SVector::<f64, N>::from_column_slice(&tape.initial[..N]);
    let none = [None; M];
    let built = build_estimator(exp, plant, scenario, estimator, trace.seed);
    let mut est = match built {
        Ok(e) => e,
        Err(e) => {
            trace.push_undefined(&x, &none);
            diverge(
                &mut trace,
                0,
                Cause::Setup,
                format!("{SETUP_PREFIX}estimator: {e}"),
            );
            return trace;
        }
    };
    let truth = match plant.truth(&sc.truth) {
        Ok(t) => t,
        Err(e) => {
            trace.push_undefined(&x, &none);
            diverge(&mut trace, 0, Cause::Setup, format!("{SETUP_PREFIX}{e}"));
            return trace;
        }
    };
    let limits = plant.limits();
    let mut actuator = crate::actuator::ActuatorState::<U>::default();
    let mut pending: Option<String> = None;
    let mut kicks = sc.kicks.iter().peekable();
    for k in 0..exp.steps {
        let i = k as usize;
        // 1. readings and update
        let mut z = [None; M];
        let mut present = [false; M];
        let mut zv = SVector::<f64, M>::zeros();
        for j in 0..M {
            if !sc.sensor_measures_at(j, k) {
                continue;
            }
            let s = sc.sensor_at(j, k);
            let d = i * M + j;
            let err = if tape.outlier_u[d] < s.outlier_prob {
                s.outlier_sigma * tape.outlier_n[d]
            } else {
                s.sigma * tape.measurement[d]
            };
            let reading = plant.reading(&x, j, &truth) + s.bias + err;
            z[j] = Some(reading);
            zv[j] = reading;
            present[j] = true;
        }
        if let Some(reason) = pending.take() {
            trace.push_undefined(&x, &z);
            diverge(&mut trace, k, Cause::Estimator, reason);
            return trace;
        }
        let mut nis = None;
        if present.iter().any(|p| *p) {
            trace.wall.cycles += 1;
            match timed(exp.timing, &mut trace.wall, || {
                est.update_masked(&zv, &present)
            }) {
                Ok(innov) => nis = innov.nis(),
                Err(e) => {
                    trace.push_undefined(&x, &z);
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
        // 2. control
        let u_cmd = plant.control(&xh, exp.time(k));
        let mut u = SVector::<f64, U>::from_fn(|r, _| u_cmd[r].clamp(-limits[r], limits[r]));
        // With an actuator (docs/actuator.md) the truth feels its output and
        // the filters predict with its step mean if they know it, else with
        // the clipped command; `u` records what the truth feels (its mean).
        let mut u_filter = u;
        let applied = sc.actuator.map(|a| {
            let out = actuator.step(&a, &u_cmd, &limits, dt);
            u = out.mean(dt);
            if a.filters_know {
                u_filter = u;
            }
            out
        });
        // 3. record
        let nees = mahalanobis_sq(&(x - xh), &p).unwrap_or(f64::NAN);
        trace.push(&x, &z, &u_cmd, &u, &xh, &p, &cov_entries, nees, nis);
        trace.push_noise(&noise_entries, est.noise());
        trace.push_modes(est.mode_probabilities());
        // With `divergence_nees: .inf` a NEES never ends a run, not even an
        // undefined one (a deterministic model's covariance may become singular).
        let nees_undefined = !nees.is_finite() && exp.divergence_nees.is_finite();
        if !u.iter().all(|v| v.is_finite()) || !xh.iter().all(|v| v.is_finite()) || nees_undefined {
            diverge(
                &mut trace,
                k,
                Cause::Estimator,
                format!("{}: non-finite estimate or NEES", spec.label),
            );
            return trace;
        }
        if nees > exp.divergence_nees {
            diverge(
                &mut trace,
                k,
                Cause::Estimator,
                format!(
                    "{}: NEES {nees:.3e} exceeds {:e}",
                    spec.label, exp.divergence_nees
                ),
            );
            return trace;
        }
        if let Some(reason) = plant.failure(&x) {
            diverge(&mut trace, k, Cause::PlantFailure, reason);
            return trace;
        }
        if k + 1 == exp.steps {
            break;
        }
        // 4. truth
        let w = q_chol * SVector::<f64, N>::from_column_slice(&tape.process[i * N..(i + 1) * N]);
        x = match applied {
            Some(a) if a.lag > 0.0 => {
                rk4_varying(&truth, &x, |s| a.at(s), dt, plant.truth_substeps()) + w
            }
            _ => rk4(&truth, &x, &u, dt, plant.truth_substeps()) + w,
        };
        while let Some(kick) = kicks.peek() {
            if kick.step > k + 1 {
                break;
            }
            x[kick.state] += kick.delta;
            kicks.next();
        }
        // 5. predict
        if let Err(e) = timed(exp.timing, &mut trace.wall, || est.predict(&u_filter)) {
            pending = Some(format!("{}: {e}", spec.label));
        }
    }
    if let Err(reason) = apply_smoother(&mut trace, est.as_ref(), &cov_entries, true) {
        diverge(
            &mut trace,
            exp.steps.saturating_sub(1),
            Cause::Estimator,
            format!("{}: {reason}", spec.label),
        );
    }
    trace
}

/// For a smoother (`rts-*`) after a completed run: replaces the trace's
/// estimates, covariances and (with `nees`) NEES by the smoothed ones. The
/// NIS stays the forward pass's. Nothing for a causal filter.
pub(crate) fn apply_smoother<const N: usize, const M: usize, const U: usize>(
    trace: &mut RunTrace,
    est: &dyn estlab_estimators::Estimator<N, M, U>,
    cov_entries: &[(usize, usize)],
    nees: bool,
) -> Result<(), String> {
    let Some(smoothed) = est.smoothed() else {
        return Ok(());
    };
    let smoothed = smoothed.map_err(|e| format!("smoother: {e}"))?;
    if smoothed.len() != trace.len() {
        return Err(format!(
            "smoother: {} smoothed steps for {} recorded",
            smoothed.len(),
            trace.len()
        ));
    }
    for (k, (x, p)) in smoothed.iter().enumerate() {
        for (c, v) in trace.estimate.iter_mut().zip(x.iter()) {
            c[k] = *v;
        }
        for (c, &(a, b)) in trace.cov.iter_mut().zip(cov_entries) {
            c[k] = p[(a, b)];
        }
        if nees {
            let truth = SVector::<f64, N>::from_fn(|i, _| trace.truth[i][k]);
            trace.nees[k] = mahalanobis_sq(&(truth - x), p).unwrap_or(f64::NAN);
        }
    }
    Ok(())
}

/// Builds estimator `estimator` of `exp` for a run of scenario `scenario` with
/// seed `seed`, exactly as the runner does: the plant's model, `Q = q_scale ·
/// Q_true`, `R = r_scale · R` of the plant, the scenario's prior.
pub fn build_estimator<P, const N: usize, const M: usize, const U: usize>(
    exp: &Experiment,
    plant: &P,
    scenario: usize,
    estimator: usize,
    seed: u64,
) -> Result<Boxed<N, M, U>, EstimatorError>
where
    P: Plant<N, M, U>,
{
    let spec = &exp.estimators[estimator];
    build_scaled(
        exp,
        plant,
        scenario,
        estimator,
        seed,
        spec.q_scale,
        spec.r_scale,
        &[],
    )
}

/// The filters' prior mean in scenario `sc`: the prior as configured, except on
/// a log with `start: first-reading` (docs/replay.md), where each measured
/// state's mean is the first reading the filters get of it, `z0[j]`, the
/// reading of sensor `j` at step 0 (emulated noise, bias and quantisation
/// included: only what the filters see). A sensor without a reading at step 0
/// leaves its state's configured mean: a later reading would be look-ahead.
pub fn prior_mean<const N: usize>(
    sc: &Scenario,
    sensors: &[estlab_model::layout::SensorDef],
    z0: &[Option<f64>],
) -> SVector<f64, N> {
    let mut mean = SVector::<f64, N>::from_column_slice(&sc.prior.mean);
    if sc.log.as_ref().is_some_and(|l| l.start_at_first_reading) {
        for (sensor, z) in sensors.iter().zip(z0) {
            if let (Some(z), true) = (z, sensor.direct) {
                mean[sensor.state] = *z;
            }
        }
    }
    mean
}

/// [`build_estimator`] with the noise scales given instead of the spec's
/// (what `estlab tune` scores), and the readings at step 0 (`z0`, one per
/// sensor; empty for a simulation) that a replay's prior may start from
/// ([`prior_mean`]).
#[allow(clippy::too_many_arguments)]
pub fn build_scaled<P, const N: usize, const M: usize, const U: usize>(
    exp: &Experiment,
    plant: &P,
    scenario: usize,
    estimator: usize,
    seed: u64,
    q_scale: f64,
    r_scale: f64,
    z0: &[Option<f64>],
) -> Result<Boxed<N, M, U>, EstimatorError>
where
    P: Plant<N, M, U>,
{
    let sc = &exp.scenarios[scenario];
    let spec = &exp.estimators[estimator];
    let model = plant.model();
    let layout = plant.layout();
    let pairs: Vec<RatePair> = layout
        .rate_pairs()
        .into_iter()
        .map(|(sensor, state, rate)| RatePair {
            sensor,
            state,
            rate,
        })
        .collect();
    let direct: Vec<Option<usize>> = layout
        .sensors
        .iter()
        .map(|s| s.direct.then_some(s.state))
        .collect();
    let ctx = BuildContext {
        model: &model,
        q: plant.q_true() * q_scale,
        r: plant.r() * r_scale,
        prior_mean: prior_mean(sc, &layout.sensors, z0),
        prior_cov: SMatrix::<f64, N, N>::from_row_slice(&sc.prior.cov),
        rate_pairs: &pairs,
        direct: &direct,
        seed,
        label: &spec.label,
    };
    match spec.entry.0.downcast_ref::<PlantEntry<P, N, M, U>>() {
        Some(entry) => entry.build(&spec.params, &ctx),
        None => Err(EstimatorError::InvalidParameter(format!(
            "{} was not registered for the {} plant",
            spec.name, layout.plant
        ))),
    }
}

/// Simulates every scenario × estimator of run `run`.
pub fn simulate_run(exp: &Experiment, run: u64) -> RunOutput {
    let seed = exp.run_seed(run);
    let layout = exp.layout();
    let tape = NoiseTape::draw(seed, exp.steps, layout.n(), layout.m());
    let mut traces = Vec::with_capacity(exp.scenarios.len() * exp.estimators.len());
    for s in 0..exp.scenarios.len() {
        for e in 0..exp.estimators.len() {
            traces.push(simulate(exp, s, e, run, &tape));
        }
    }
    RunOutput { run, seed, traces }
}

/// Runs `runs` on `threads` worker threads (0: all cores), calling `per_run` on
/// the workers (simulation's companions: a recording, a frame, metrics) and then
/// `sink` on the calling thread **in run order**, so outputs do not depend on the
/// thread count or on scheduling.
///
/// Workers take the next run index from a shared counter, so runs finish roughly
/// in order; results are reordered on the calling thread while the workers go on
/// (no barrier between batches). A worker does not start a run more than a small
/// window ahead of the sink, which bounds memory however many runs there are.
/// `cancel` is checked before every run; the first error in run order stops
/// everything and is returned.
pub fn drive<T: Send>(
    exp: &Experiment,
    runs: Range<u64>,
    threads: usize,
    cancel: &AtomicBool,
    per_run: impl Fn(&RunOutput) -> Result<T, Box<dyn std::error::Error + Send + Sync>> + Sync,
    mut sink: impl FnMut(RunOutput, T) -> Result<(), Box<dyn std::error::Error + Send + Sync>>,
) -> Result<(), RunError> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| RunError::Threads(threads, e.to_string()))?;
    let workers = pool.current_num_threads();
    let window = (workers as u64 * 4).max(8);
    let next = AtomicU64::new(runs.start);
    let consumed = (Mutex::new(runs.start), Condvar::new());
    let stop = AtomicBool::new(false);
    let halt = |stop: &AtomicBool| {
        stop.store(true, Ordering::SeqCst);
        let _guard = consumed.0.lock().unwrap_or_else(|e| e.into_inner());
        consumed.1.notify_all();
    };
    let (tx, rx) = mpsc::channel::<(u64, Result<(RunOutput, T), RunError>)>();
    let mut result = Ok(());
    pool.in_place_scope(|scope| {
        for _ in 0..workers {
            let tx = tx.clone();
            let (next, consumed, stop, per_run, end) =
                (&next, &consumed, &stop, &per_run, runs.end);
            scope.spawn(move |_| {
                loop {
                    if stop.load(Ordering::SeqCst) {
                        break;
                    }
                    let run = next.fetch_add(1, Ordering::SeqCst);
                    if run >= end {
                        break;
                    }
                    let mut done = consumed.0.lock().unwrap_or_else(|e| e.into_inner());
                    while run >= *done + window && !stop.load(Ordering::SeqCst) {
                        done = consumed.1.wait(done).unwrap_or_else(|e| e.into_inner());
                    }
                    drop(done);
                    if stop.load(Ordering::SeqCst) {
                        break;
                    }
                    let r = if cancel.load(Ordering::SeqCst) {
                        Err(RunError::Cancelled)
                    } else {
                        let out = simulate_run(exp, run);
                        per_run(&out)
                            .map(|extra| (out, extra))
                            .map_err(RunError::from)
                    };
                    if tx.send((run, r)).is_err() {
                        break;
                    }
                }
            });
        }
        drop(tx);
        let mut pending = BTreeMap::new();
        let mut expect = runs.start;
        'receive: for (run, r) in rx.iter() {
            pending.insert(run, r);
            while let Some(r) = pending.remove(&expect) {
                if let Err(e) = r.and_then(|(out, extra)| sink(out, extra).map_err(RunError::from))
                {
                    result = Err(e);
                    halt(&stop);
                    break 'receive;
                }
                expect += 1;
                *consumed.0.lock().unwrap_or_else(|e| e.into_inner()) = expect;
                consumed.1.notify_all();
            }
        }
    });
    if result.is_ok() && cancel.load(Ordering::SeqCst) {
        result = Err(RunError::Cancelled);
    }
    result
}
