//! Per-run metrics and Monte-Carlo accumulators, fed run by run in run order.

use estlab_metrics::consistency::{Consistency, ConsistencyAcc};
use estlab_metrics::run::{RunMetrics, TraceRef};
use estlab_sim::{Cause, Experiment, Outcome, RunOutput, RunTrace};

/// One row of `metrics.parquet`.
#[derive(Debug, Clone, PartialEq)]
pub struct MetricsRow {
    /// Scenario index.
    pub scenario: usize,
    /// Estimator index.
    pub estimator: usize,
    /// Run index.
    pub run: u64,
    /// Run seed.
    pub seed: u64,
    /// How the run ended.
    pub outcome: Outcome,
    /// Its metrics (over the recorded steps before any divergence).
    pub metrics: RunMetrics,
}

/// Per-step accumulators of one (scenario, estimator).
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// ANEES/ANIS sums.
    pub consistency: ConsistencyAcc,
    /// Σ (x_s − x̂_s)² per state and step over completed runs.
    pub sq_err: Vec<Vec<f64>>,
    /// Per adapted noise entry ([`Experiment::noise_entries`]), each completed
    /// run's time average over its last third ([`adapted_average`]); empty
    /// for an estimator that does not adapt.
    pub adapted: Vec<Vec<f64>>,
    /// The estimator's wall time and observation cycles summed over the
    /// completed runs (the seconds are zero without `timing: true`).
    pub wall: estlab_sim::runner::WallTime,
    /// The completed runs in `wall`.
    pub timed_runs: usize,
}

/// A run's time average of an adapted noise entry over the steps
/// `⌊2·len/3⌋ ≤ k < len` that report one (`None` if none does): late enough
/// that a forgetting-factor estimate has mostly left its start behind
/// (Sage–Husa's b = 0.98 forgets with a time constant of 50 updates, 5 s at
/// 10 Hz; the last third of the kick's 10 s run starts 6.7 s in, of
/// sigma-step's 20 s 13.3 s in), and long enough to average its noise.
pub fn adapted_average(col: &[Option<f64>]) -> Option<f64> {
    let from = col.len() * 2 / 3;
    let (sum, n) = col[from..]
        .iter()
        .flatten()
        .fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    (n > 0).then(|| sum / n as f64)
}

/// Everything the tables need, accumulated in run order.
#[derive(Debug, Clone)]
pub struct Collector {
    /// Per-run rows, in (run, scenario, estimator) order.
    pub rows: Vec<MetricsRow>,
    /// `series[s * estimators + e]`.
    pub series: Vec<Series>,
    estimators: usize,
}

/// The steps of a trace its metrics are over: all of them, except a
/// divergence row without an estimate.
pub fn metric_steps(tr: &RunTrace) -> usize {
    match tr.outcome {
        Outcome::Diverged { .. } if !tr.has_estimate(tr.len().saturating_sub(1)) => {
            tr.len().saturating_sub(1)
        }
        _ => tr.len(),
    }
}

/// The metric view of a trace, without a divergence row's undefined values;
/// `bound` is the Cramér–Rao bound's diagonal along its truth
/// ([`estlab_sim::pcrb::bound_diagonal`], empty without one).
pub fn trace_ref<'a>(
    exp: &Experiment,
    limits: &'a [f64],
    tr: &'a RunTrace,
    bound: &'a [Vec<f64>],
) -> TraceRef<'a> {
    let sc = &exp.scenarios[tr.scenario];
    let layout = exp.layout();
    let n = metric_steps(tr);
    let fell = matches!(
        &tr.outcome,
        Outcome::Diverged {
            cause: Cause::PlantFailure,
            ..
        }
    );
    let cut = |v: &'a Vec<f64>| &v[..n];
    TraceRef {
        dt: exp.dt,
        limits,
        disturbance: sc.disturbance_step().map(|d| d as usize),
        planned_steps: exp.steps as usize,
        truth: tr.truth.iter().map(cut).collect(),
        estimate: tr.estimate.iter().map(cut).collect(),
        variance: (0..layout.n())
            .map(|i| &tr.cov[layout.variance_entry(i)][..n])
            .collect(),
        nees: &tr.nees[..n],
        nis: &tr.nis[..n],
        u: tr.u.iter().map(cut).collect(),
        u_cmd: tr.u_cmd.iter().map(cut).collect(),
        fell,
        focus: layout.focus,
        upright: layout.upright,
        analysis: (exp.burn_in_steps + 1..n as u64)
            .filter(|&k| sc.measures_at(k))
            .map(|k| k as usize)
            .collect(),
        bound: bound.iter().map(|c| &c[..n.min(c.len())]).collect(),
    }
}

impl Collector {
    /// An empty collector for `exp`.
    pub fn new(exp: &Experiment) -> Self {
        let steps = exp.steps as usize;
        let ns = exp.layout().n();
        let n = exp.scenarios.len() * exp.estimators.len();
        let entries = exp.noise_entries().len();
        let series = (0..n)
            .map(|i| {
                let sc = &exp.scenarios[i / exp.estimators.len()];
                let dof = (0..exp.steps).map(|k| sc.readings_at(k)).collect();
                Series {
                    consistency: ConsistencyAcc::with_dof(steps, ns, dof),
                    sq_err: vec![vec![0.0; steps]; ns],
                    adapted: vec![Vec::new(); entries],
                    wall: Default::default(),
                    timed_runs: 0,
                }
            })
            .collect();
        // Reserved up front: growing by doubling would hold the old and the new
        // buffer at once (1.5× the final size) when the last run arrives.
        // Untouched capacity is not resident, so a shard reserving for every run
        // costs nothing; the cap keeps a huge study from asking for it all at once.
        let expected = usize::try_from(exp.runs)
            .unwrap_or(usize::MAX)
            .saturating_mul(n);
        Self {
            rows: Vec::with_capacity(expected.min(1 << 20)),
            series,
            estimators: exp.estimators.len(),
        }
    }

    /// The metrics rows of one run: pure, so workers can compute them in parallel
    /// and hand them to [`add_prepared`](Self::add_prepared).
    pub fn prepare(exp: &Experiment, out: &RunOutput) -> Vec<MetricsRow> {
        let limits = exp.plant.limits();
        out.traces
            .iter()
            .map(|tr| {
                let bound =
                    estlab_sim::pcrb::bound_diagonal(exp, tr, metric_steps(tr)).unwrap_or_default();
                MetricsRow {
                    scenario: tr.scenario,
                    estimator: tr.estimator,
                    run: tr.run,
                    seed: tr.seed,
                    outcome: tr.outcome.clone(),
                    metrics: RunMetrics::compute(&trace_ref(exp, &limits, tr, &bound)),
                }
            })
            .collect()
    }

    /// Adds one run whose rows [`prepare`](Self::prepare) computed. Call in run
    /// order: the per-step sums are accumulated here.
    pub fn add_prepared(&mut self, out: &RunOutput, rows: Vec<MetricsRow>) {
        self.rows.extend(rows);
        for tr in &out.traces {
            if tr.outcome == Outcome::Completed {
                let s = &mut self.series[tr.scenario * self.estimators + tr.estimator];
                s.wall.seconds += tr.wall.seconds;
                s.wall.cycles += tr.wall.cycles;
                s.timed_runs += 1;
                for (acc, col) in s.adapted.iter_mut().zip(&tr.noise) {
                    acc.extend(adapted_average(col));
                }
                if s.consistency.add(&tr.nees, &tr.nis) {
                    for (st, acc) in s.sq_err.iter_mut().enumerate() {
                        let (x, xh) = (&tr.truth[st], &tr.estimate[st]);
                        for i in 0..tr.len() {
                            acc[i] += (x[i] - xh[i]).powi(2);
                        }
                    }
                }
            }
        }
    }

    /// Adds one run ([`prepare`](Self::prepare) then
    /// [`add_prepared`](Self::add_prepared)). Call in run order.
    pub fn add(&mut self, exp: &Experiment, out: &RunOutput) {
        let rows = Self::prepare(exp, out);
        self.add_prepared(out, rows);
    }

    /// The finished consistency series of (scenario, estimator).
    pub fn consistency(&self, scenario: usize, estimator: usize) -> Consistency {
        self.series[scenario * self.estimators + estimator]
            .consistency
            .finish()
    }

    /// The wall time of (scenario, estimator) over its completed runs.
    pub fn wall(&self, scenario: usize, estimator: usize) -> (estlab_sim::runner::WallTime, usize) {
        let s = &self.series[scenario * self.estimators + estimator];
        (s.wall, s.timed_runs)
    }

    /// RMS error of every state per step across the completed runs of
    /// (scenario, estimator), in layout order.
    pub fn rmse_per_step(&self, scenario: usize, estimator: usize) -> Vec<Vec<f64>> {
        let s = &self.series[scenario * self.estimators + estimator];
        let n = s.consistency.runs() as f64;
        s.sq_err
            .iter()
            .map(|v| {
                v.iter()
                    .map(|x| if n > 0.0 { (x / n).sqrt() } else { f64::NAN })
                    .collect()
            })
            .collect()
    }
}

/// The metrics as a sink: each run's metrics on the workers
/// ([`Collector::prepare`]), added in run order.
pub struct MetricsSink<'a> {
    rows: RowsOf<'a>,
    /// What has been collected.
    pub collector: Collector,
}

struct RowsOf<'a>(&'a Experiment);

impl estlab_sim::sink::Prepare for RowsOf<'_> {
    fn prepare(
        &self,
        out: &RunOutput,
    ) -> Result<estlab_sim::sink::Prepared, estlab_sim::sink::SinkError> {
        Ok(Box::new(Collector::prepare(self.0, out)))
    }
}

impl estlab_sim::sink::Accept for Collector {
    fn accept(
        &mut self,
        out: &RunOutput,
        prepared: estlab_sim::sink::Prepared,
    ) -> Result<(), estlab_sim::sink::SinkError> {
        let rows = estlab_sim::sink::prepared::<Vec<MetricsRow>>(prepared, "metrics")?;
        self.add_prepared(out, rows);
        Ok(())
    }
}

impl<'a> MetricsSink<'a> {
    /// An empty collector for `exp`.
    pub fn new(exp: &'a Experiment) -> Self {
        Self {
            rows: RowsOf(exp),
            collector: Collector::new(exp),
        }
    }
}

impl estlab_sim::sink::Sink for MetricsSink<'_> {
    fn parts(
        &mut self,
    ) -> (
        &dyn estlab_sim::sink::Prepare,
        &mut dyn estlab_sim::sink::Accept,
    ) {
        (&self.rows, &mut self.collector)
    }
}
