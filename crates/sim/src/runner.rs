//! The closed loop: truth, sensor, estimator and controller, one step in the
//! order `shared/DOMAIN.md` fixes, and the parallel driver over runs.
//!
//! One step `k` (`t_k = k·dt`):
//! 1. if a reading `z_k` arrives, the estimator updates (`x̂_{k|k}`, `P_{k|k}`);
//! 2. the controller computes `u_k = clip(−kp·θ̂ − kd·ω̂, ±limit)`;
//! 3. the row for step `k` is recorded (truth, `z_k`, `u`, estimate, `P`, NEES, NIS);
//! 4. truth: `x_{k+1} = RK4(x_k, u_k, dt) + w_k`, plus any kick at `k + 1`;
//! 5. the estimator predicts with the applied `u_k`.
//!
//! A run *diverges* — and ends, with the step, time and reason recorded — when the
//! estimator returns an error, its NEES exceeds [`NEES_DIVERGENCE`], or the
//! pendulum falls past `|θ| = π/2`.

use crate::config::{Experiment, Scenario};
use crate::noise::NoiseTape;
use crate::registry::BuildContext;
use estlab_estimators::mahalanobis_sq;
use estlab_model::{Pendulum, rk4, white_accel_q};
use nalgebra::{Cholesky, Matrix2, Vector1, Vector2};
use std::collections::BTreeMap;
use std::ops::Range;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Condvar, Mutex, mpsc};

/// A NEES above this ends the run: for a consistent filter `P(χ²(2) > 10⁶) = e^{−5·10⁵}`.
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
        /// Why, in words.
        reason: String,
    },
}

impl Outcome {
    /// `completed` or `diverged`.
    pub fn status(&self) -> &'static str {
        match self {
            Outcome::Completed => "completed",
            Outcome::Diverged { .. } => "diverged",
        }
    }
}

/// Every step of one (scenario, estimator, run), column by column. Where a value
/// is undefined (the estimate on a divergence row) it is NaN; NEES is NaN there too.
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
    /// True θ_k.
    pub theta_true: Vec<f64>,
    /// True ω_k.
    pub omega_true: Vec<f64>,
    /// z_k where a reading arrived.
    pub z: Vec<Option<f64>>,
    /// Commanded torque.
    pub u_cmd: Vec<f64>,
    /// Applied (clipped) torque.
    pub u: Vec<f64>,
    /// θ̂_{k|k}.
    pub theta_hat: Vec<f64>,
    /// ω̂_{k|k}.
    pub omega_hat: Vec<f64>,
    /// P_θθ.
    pub p_tt: Vec<f64>,
    /// P_θω.
    pub p_to: Vec<f64>,
    /// P_ωω.
    pub p_oo: Vec<f64>,
    /// NEES of the posterior.
    pub nees: Vec<f64>,
    /// NIS where an update happened.
    pub nis: Vec<Option<f64>>,
    /// How the run ended.
    pub outcome: Outcome,
}

impl RunTrace {
    /// An empty trace with room for `steps` rows in every column (no reallocation
    /// while a run is simulated).
    pub fn with_capacity(steps: usize) -> Self {
        let v = || Vec::with_capacity(steps);
        Self {
            theta_true: v(),
            omega_true: v(),
            z: Vec::with_capacity(steps),
            u_cmd: v(),
            u: v(),
            theta_hat: v(),
            omega_hat: v(),
            p_tt: v(),
            p_to: v(),
            p_oo: v(),
            nees: v(),
            nis: Vec::with_capacity(steps),
            ..Self::default()
        }
    }

    /// Number of recorded steps.
    pub fn len(&self) -> usize {
        self.theta_true.len()
    }

    /// Whether no step was recorded.
    pub fn is_empty(&self) -> bool {
        self.theta_true.is_empty()
    }

    /// Status of row `i`: `ok`, or `diverged` on the last row of a diverged run.
    pub fn row_status(&self, i: usize) -> &'static str {
        match self.outcome {
            Outcome::Diverged { .. } if i + 1 == self.len() => "diverged",
            _ => "ok",
        }
    }

    /// A divergence row: the truth and measurement, everything the estimator
    /// would have produced undefined (NaN).
    fn push_undefined(&mut self, x: Vector2<f64>, z: Option<f64>) {
        let nan = f64::NAN;
        self.push(
            x,
            z,
            nan,
            nan,
            Vector2::repeat(nan),
            Matrix2::repeat(nan),
            nan,
            None,
        );
    }

    #[allow(clippy::too_many_arguments)]
    fn push(
        &mut self,
        x: Vector2<f64>,
        z: Option<f64>,
        u_cmd: f64,
        u: f64,
        xh: Vector2<f64>,
        p: Matrix2<f64>,
        nees: f64,
        nis: Option<f64>,
    ) {
        self.theta_true.push(x[0]);
        self.omega_true.push(x[1]);
        self.z.push(z);
        self.u_cmd.push(u_cmd);
        self.u.push(u);
        self.theta_hat.push(xh[0]);
        self.omega_hat.push(xh[1]);
        self.p_tt.push(p[(0, 0)]);
        self.p_to.push(p[(0, 1)]);
        self.p_oo.push(p[(1, 1)]);
        self.nees.push(nees);
        self.nis.push(nis);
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
    let sc: &Scenario = &exp.scenarios[scenario];
    let spec = &exp.estimators[estimator];
    let dt = exp.dt;
    let q_true = white_accel_q(exp.q, dt);
    // Q_true is PD for q > 0; q = 0 means no process noise.
    let q_chol = Cholesky::new(q_true)
        .map(|c| c.unpack())
        .unwrap_or_else(Matrix2::zeros);
    let p0_chol = Cholesky::new(sc.prior.cov)
        .map(|c| c.unpack())
        .unwrap_or_else(Matrix2::zeros);
    let mut trace = RunTrace::with_capacity(exp.steps as usize);
    (trace.scenario, trace.estimator, trace.run, trace.seed) =
        (scenario, estimator, run, exp.run_seed(run));
    let ctx = BuildContext {
        model: Pendulum::new(exp.plant, dt),
        q: q_true * spec.q_scale,
        r: exp.sigma_z * exp.sigma_z,
        prior: &sc.prior,
        params: &spec.kind.params,
    };
    let diverge = |trace: &mut RunTrace, k: u64, reason: String| {
        trace.outcome = Outcome::Diverged {
            step: k,
            t: exp.time(k),
            reason,
        };
    };
    let mut x = sc.prior.mean + p0_chol * Vector2::new(tape.initial[0], tape.initial[1]);
    let mut est = match spec.kind.build(&ctx) {
        Ok(e) => e,
        Err(e) => {
            trace.push_undefined(x, None);
            diverge(&mut trace, 0, format!("estimator could not start: {e}"));
            return trace;
        }
    };
    let mut pending: Option<String> = None;
    let mut kicks = sc.kicks.iter().peekable();
    for k in 0..exp.steps {
        let i = k as usize;
        // 1. measurement and update
        let z = sc.measures_at(k).then(|| {
            let s = &sc.sensor;
            let err = if tape.outlier_u[i] < s.outlier_prob {
                s.outlier_sigma * tape.outlier_n[i]
            } else {
                s.sigma * tape.measurement[i]
            };
            x[0] + s.bias + err
        });
        if let Some(reason) = pending.take() {
            trace.push_undefined(x, z);
            diverge(&mut trace, k, reason);
            return trace;
        }
        let mut nis = None;
        if let Some(zv) = z {
            match est.update(&Vector1::new(zv)) {
                Ok(innov) => nis = innov.nis(),
                Err(e) => {
                    trace.push_undefined(x, z);
                    diverge(&mut trace, k, format!("{}: {e}", spec.label));
                    return trace;
                }
            }
        }
        let (xh, p) = (est.state(), est.covariance());
        // 2. control
        let u_cmd = -exp.kp * xh[0] - exp.kd * xh[1];
        let u = u_cmd.clamp(-exp.torque_limit, exp.torque_limit);
        // 3. record
        let nees = mahalanobis_sq(&(x - xh), &p).unwrap_or(f64::NAN);
        trace.push(x, z, u_cmd, u, xh, p, nees, nis);
        if !u.is_finite() || !nees.is_finite() {
            diverge(
                &mut trace,
                k,
                format!("{}: non-finite estimate or NEES", spec.label),
            );
            return trace;
        }
        if nees > NEES_DIVERGENCE {
            diverge(
                &mut trace,
                k,
                format!(
                    "{}: NEES {nees:.3e} exceeds {NEES_DIVERGENCE:e}",
                    spec.label
                ),
            );
            return trace;
        }
        if x[0].abs() > std::f64::consts::FRAC_PI_2 {
            diverge(
                &mut trace,
                k,
                format!("pendulum fell: |θ| = {:.3} rad > π/2", x[0].abs()),
            );
            return trace;
        }
        if k + 1 == exp.steps {
            break;
        }
        // 4. truth
        let w = q_chol * Vector2::new(tape.process[i][0], tape.process[i][1]);
        x = rk4(&sc.truth, &x, u, dt, exp.substeps) + w;
        while let Some(&&(step, d_omega)) = kicks.peek() {
            if step > k + 1 {
                break;
            }
            x[1] += d_omega;
            kicks.next();
        }
        // 5. predict
        if let Err(e) = est.predict(u) {
            pending = Some(format!("{}: {e}", spec.label));
        }
    }
    trace
}

/// Simulates every scenario × estimator of run `run`.
pub fn simulate_run(exp: &Experiment, run: u64) -> RunOutput {
    let seed = exp.run_seed(run);
    let tape = NoiseTape::draw(seed, exp.steps);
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
