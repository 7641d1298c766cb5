//! `estlab experiment`.

use super::*;

/// `estlab experiment`.
#[derive(Debug, clap::Args)]
pub struct ExperimentArgs {
    /// Experiment name (experiments/<name>.yaml) or path to a YAML file.
    pub experiment: String,
    /// Override the number of Monte-Carlo runs.
    #[arg(long)]
    pub runs: Option<u64>,
    /// Override the base seed (run i uses seed + i).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Run only shard I of N (e.g. 2/4), or `auto`: the shard from a Slurm job
    /// array or a Kubernetes Indexed Job; merge with `estlab aggregate`.
    #[arg(long, value_parser = shard::parse_shard)]
    pub shard: Option<shard::ShardArg>,
    /// Worker threads (0: all cores). Results do not depend on it.
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Output root: data/<exp>/ and reports/<exp>/ go below it.
    #[arg(long, default_value = ".")]
    pub out: PathBuf,
    /// Per-step Rerun recordings: every run, the first run of each scenario, or none.
    #[arg(long, value_enum, default_value_t = Record::All)]
    pub record: Record,
    /// Also stream the first run of each scenario and the summary to a Rerun
    /// viewer (started if `rerun` is on PATH).
    #[arg(long)]
    pub live: bool,
    /// No progress bar, no tables on the terminal.
    #[arg(long)]
    pub quiet: bool,
}

/// `--record`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Record {
    /// Every timestep of every run.
    All,
    /// One seed (the first run) per scenario.
    First,
    /// No per-run recordings (summary.rrd is still written).
    None,
}

impl From<Record> for RecordPolicy {
    fn from(r: Record) -> Self {
        match r {
            Record::All => RecordPolicy::All,
            Record::First => RecordPolicy::First,
            Record::None => RecordPolicy::None,
        }
    }
}

fn progress(total: u64, quiet: bool) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(total);
    pb.set_style(
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} runs, {elapsed} (eta {eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    pb.set_prefix("running");
    pb
}

/// The progress bar as a sink: one tick per run, in run order.
struct ProgressSink(ProgressBar);

impl Accept for ProgressSink {
    fn accept(&mut self, _out: &RunOutput, _p: Prepared) -> Result<(), SinkError> {
        self.0.inc(1);
        Ok(())
    }
}

impl Sink for ProgressSink {
    fn parts(&mut self) -> (&dyn estlab_sim::sink::Prepare, &mut dyn Accept) {
        (&NoPrepare, self)
    }
}

/// Time spent per phase, for the closing report.
#[derive(Debug, Default)]
struct Timing {
    simulate: Duration,
    parquet: Duration,
    tables: Duration,
    summary_rrd: Duration,
    /// Waiting, at the end, for the recordings still being written.
    recordings: Duration,
}

/// `estlab experiment`.
pub fn experiment(args: &ExperimentArgs) -> Result<(), Failure> {
    let exp = load(&args.experiment)?;
    let command = reproduce_command(args);
    run(exp, args, &command)
}

/// Runs a loaded experiment as `args` say; `command` reproduces it.
pub(super) fn run(
    mut exp: Experiment,
    args: &ExperimentArgs,
    command: &str,
) -> Result<(), Failure> {
    let started = Instant::now();
    if let Some(r) = args.runs {
        exp = exp
            .with_runs(r)
            .map_err(|e| Failure::BadInput(anyhow!("--runs {r}: {e}")))?;
    }
    if let Some(s) = args.seed {
        exp = exp.with_seed(s);
    }
    if exp.rows() > config::MAX_ROWS {
        return Err(Failure::BadInput(anyhow!(
            "--runs {}: {} rows exceeds the limit of {} rows; use fewer runs or --shard",
            exp.runs,
            exp.rows(),
            config::MAX_ROWS
        )));
    }
    // A replayed input beyond the plant's limits is used as logged, and said
    // (here and in summary.md), even with --quiet.
    for sc in &exp.scenarios {
        for b in sc.log.iter().flat_map(|l| &l.beyond_limits) {
            let file = sc
                .log
                .as_ref()
                .map_or_else(String::new, |l| l.file.display().to_string());
            eprintln!("warning: scenario `{}`, {file}: {b}", sc.name);
        }
    }
    let layout = Layout::new(&args.out, &exp);
    let cancel = install_interrupt()?;
    let shard = args
        .shard
        .map(shard::resolve)
        .transpose()
        .map_err(|e| Failure::BadInput(anyhow!("--shard auto: {e}")))?;
    let range = match shard {
        None => 0..exp.runs,
        Some((i, n)) => shard::range(exp.runs, i, n),
    };
    let staging = Staging::new();
    let runs_path = match shard {
        None => layout.data.join("runs.parquet"),
        Some((i, n)) => layout.shard_dir(i, n).join("runs.parquet"),
    };
    let tmp = staging
        .stage(&runs_path)
        .map_err(|e| Failure::Run(anyhow!("{}: {e}", runs_path.display())))?;
    let writer = RunsWriter::create(&tmp).map_err(|e| Failure::Run(e.into()))?;
    let mut timing = Timing::default();
    let t0 = Instant::now();
    let policy = RecordPolicy::from(args.record);
    if args.live {
        eprintln!("{}", estlab_recording::spawn_viewer());
    }
    let recordings = layout.reports.join("recordings");
    let live_run = args.live.then_some(range.start);
    let writers = if args.threads == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        args.threads
    };
    let mut recorder = RecordingSink::new(
        &exp,
        policy,
        recordings.clone(),
        &staging,
        live_run,
        writers,
    );
    let mut parquet_sink = RunsSink::new(&exp, writer);
    let mut metrics = MetricsSink::new(&exp);
    let mut replay = ReplaySink::new(&exp);
    let mut bar = ProgressSink(progress(range.end - range.start, args.quiet));
    // Workers: the recording, the run's Parquet rows and its metrics; then, in
    // run order: append, accumulate, count.
    let result = drive_sinks(
        &exp,
        range.clone(),
        args.threads,
        &cancel,
        &mut [
            &mut recorder,
            &mut parquet_sink,
            if exp.is_replay() {
                &mut replay as &mut dyn Sink
            } else {
                &mut metrics
            },
            &mut bar,
        ],
    );
    bar.0.finish_and_clear();
    let (writer, parquet) = parquet_sink.into_writer();
    let collector = metrics.collector;
    match result {
        Ok(()) => {}
        Err(estlab_sim::runner::RunError::Cancelled) => {
            return Err(Failure::Interrupted(format!(
                "nothing was written; the previous outputs in {} and {} are untouched",
                layout.data.display(),
                layout.reports.display()
            )));
        }
        Err(e) => return Err(Failure::Run(anyhow!("{e}"))),
    }
    timing.simulate = t0.elapsed().saturating_sub(parquet);
    let t = Instant::now();
    let rows = writer.finish(&exp).map_err(|e| Failure::Run(e.into()))?;
    timing.parquet = parquet + t.elapsed();
    if let Some((i, n)) = shard {
        let manifest_path = layout.shard_dir(i, n).join(manifest::FILE);
        let staged = staging
            .stage(&manifest_path)
            .map_err(|e| Failure::Run(anyhow!("{}: {e}", manifest_path.display())))?;
        manifest::Manifest::new(&exp, (i, n), range.clone(), rows, &[(&tmp, "runs.parquet")])
            .and_then(|m| m.write(&staged))
            .map_err(|e| Failure::Run(anyhow!("writing {}: {e}", manifest_path.display())))?;
        recorder.finish().map_err(|e| Failure::Run(e.into()))?;
        staging
            .commit(&layout.data, &[])
            .map_err(|e| Failure::Run(anyhow!("committing outputs: {e}")))?;
        if !args.quiet {
            println!(
                "shard {i}/{n}: runs {}..{} → {} ({rows} rows); merge with `estlab aggregate {}`",
                range.start,
                range.end,
                runs_path.display(),
                args.experiment
            );
        }
        return Ok(());
    }
    let t = Instant::now();
    let text = if exp.is_replay() {
        write_replay_tables(&exp, &replay.collector, &layout, &staging, command)
            .map_err(Failure::Run)?
    } else {
        let (text, tables) =
            write_tables(&exp, &collector, &layout, &staging, command, Some(writers))
                .map_err(Failure::Run)?;
        timing.tables = t.elapsed();
        let t = Instant::now();
        write_summary_recording(&exp, &collector, &layout, &staging, &tables, args.live)
            .map_err(Failure::Run)?;
        timing.summary_rrd = t.elapsed();
        text
    };
    if exp.is_replay() {
        timing.tables = t.elapsed();
    }
    let summary_rrd = timing.summary_rrd;
    if cancel.load(Ordering::SeqCst) {
        return Err(Failure::Interrupted(format!(
            "nothing was written; the previous outputs in {} are untouched",
            layout.data.display()
        )));
    }
    let t = Instant::now();
    let (record_busy, record_bytes) = recorder.finish().map_err(|e| Failure::Run(e.into()))?;
    timing.recordings = t.elapsed();
    let stale = stale_outputs(&layout);
    staging
        .commit(&layout.data, &stale)
        .map_err(|e| Failure::Run(anyhow!("committing outputs: {e}")))?;
    if !args.quiet {
        println!("{text}");
        println!(
            "{}: {} runs, {rows} rows in {:.2} s wall: simulation {:.2} s, Parquet {:.2} s, tables and plots {:.2} s, summary.rrd {:.2} s, then {:.2} s waiting for the recordings ({} recordings, {:.1} MB, written in the background by writers busy for {:.2} s in all)\n→ {}/summary.md, {}/runs.parquet, {}/",
            exp.name,
            exp.runs,
            started.elapsed().as_secs_f64(),
            timing.simulate.as_secs_f64(),
            timing.parquet.as_secs_f64(),
            timing.tables.as_secs_f64(),
            summary_rrd.as_secs_f64(),
            timing.recordings.as_secs_f64(),
            if policy == RecordPolicy::None {
                0
            } else {
                exp.scenarios.len() as u64
                    * if policy == RecordPolicy::All {
                        exp.runs
                    } else {
                        1
                    }
            },
            record_bytes as f64 / 1e6,
            record_busy.as_secs_f64(),
            layout.reports.display(),
            layout.data.display(),
            recordings.display()
        );
    }
    Ok(())
}

fn reproduce_command(args: &ExperimentArgs) -> String {
    let mut c = format!("cargo run --release -- experiment {}", args.experiment);
    if let Some(r) = args.runs {
        c += &format!(" --runs {r}");
    }
    if let Some(s) = args.seed {
        c += &format!(" --seed {s}");
    }
    c
}
