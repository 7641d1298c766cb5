//! The experiment pipeline: load → run (parallel, in chunks) → stream per-step
//! data → tables and reports → commit all files at once.

use crate::Failure;
use anyhow::{Context as _, anyhow};
use estlab_recording::{RecordPolicy, RecordingSink, SummarySeries};
use estlab_sim::output::Staging;
use estlab_sim::sink::{Accept, NoPrepare, Prepared, Sink, SinkError, drive_sinks};
use estlab_sim::{Experiment, Registry, RunOutput, config};
use estlab_tables::collect::{Collector, MetricsSink};
use estlab_tables::runs::{RunsSink, RunsWriter};
use estlab_tables::{plots, runs, summary};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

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
    /// Run only shard I of N (e.g. 2/4); merge with `estlab aggregate`.
    #[arg(long, value_parser = parse_shard)]
    pub shard: Option<(u64, u64)>,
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

/// `estlab aggregate`.
#[derive(Debug, clap::Args)]
pub struct AggregateArgs {
    /// Experiment name or path (the file the shards were run from).
    pub experiment: String,
    /// Output root, as given to `estlab experiment`.
    #[arg(long, default_value = ".")]
    pub out: PathBuf,
    /// No tables on the terminal.
    #[arg(long)]
    pub quiet: bool,
}

fn parse_shard(s: &str) -> Result<(u64, u64), String> {
    let (i, n) = s
        .split_once('/')
        .ok_or_else(|| format!("`{s}` is not I/N (e.g. 1/4)"))?;
    let i: u64 = i
        .trim()
        .parse()
        .map_err(|_| format!("`{i}` is not a whole number"))?;
    let n: u64 = n
        .trim()
        .parse()
        .map_err(|_| format!("`{n}` is not a whole number"))?;
    if n == 0 || i == 0 || i > n {
        return Err(format!("shard {i}/{n}: need 1 ≤ I ≤ N"));
    }
    Ok((i, n))
}

/// Where an experiment's files go.
pub struct Layout {
    /// data/<exp>
    pub data: PathBuf,
    /// reports/<exp>
    pub reports: PathBuf,
}

impl Layout {
    fn new(out: &Path, exp: &Experiment) -> Self {
        Self {
            data: out.join("data").join(&exp.name),
            reports: out.join("reports").join(&exp.name),
        }
    }
    fn shard_dir(&self, i: u64, n: u64) -> PathBuf {
        self.data.join("shards").join(format!("{i}-of-{n}"))
    }
}

/// Finds `experiments/<name>.yaml`, or takes `name` as a path.
fn resolve(name: &str) -> Result<PathBuf, Failure> {
    let as_path = PathBuf::from(name);
    if as_path
        .extension()
        .is_some_and(|e| e == "yaml" || e == "yml")
        || name.contains('/')
    {
        if as_path.is_file() {
            return Ok(as_path);
        }
        return Err(Failure::BadInput(anyhow!(
            "{name}: no such experiment file"
        )));
    }
    let candidate = Path::new("experiments").join(format!("{name}.yaml"));
    if candidate.is_file() {
        return Ok(candidate);
    }
    let known = experiment_files(Path::new("experiments"))
        .iter()
        .filter_map(|p| p.file_stem().map(|s| s.to_string_lossy().into_owned()))
        .collect::<Vec<_>>();
    Err(Failure::BadInput(anyhow!(
        "no experiment `{name}`: {} does not exist (known: {}); pass a path to run a file elsewhere",
        candidate.display(),
        if known.is_empty() {
            "none — run from the repository root".to_string()
        } else {
            known.join(", ")
        }
    )))
}

fn experiment_files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|e| e == "yaml"))
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

fn load(name: &str) -> Result<Experiment, Failure> {
    let path = resolve(name)?;
    config::load(&path, &Registry::builtin()).map_err(|e| Failure::BadInput(anyhow!("{e}")))
}

/// `estlab list`.
pub fn list(dir: &Path) -> Result<(), Failure> {
    let files = experiment_files(dir);
    if files.is_empty() {
        return Err(Failure::BadInput(anyhow!(
            "{}: no experiment files (*.yaml) found",
            dir.display()
        )));
    }
    let registry = Registry::builtin();
    for f in files {
        let name = f
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        match config::load(&f, &registry) {
            Ok(e) => println!(
                "{name:<12} {} runs, {} scenario(s), {} estimators — {}",
                e.runs,
                e.scenarios.len(),
                e.estimators.len(),
                e.description
            ),
            Err(err) => {
                let first = err
                    .to_string()
                    .lines()
                    .next()
                    .unwrap_or_default()
                    .to_string();
                let more = err.problems.len().saturating_sub(1);
                let more = if more > 0 {
                    format!(" (+{more} more; run `estlab validate {}`)", f.display())
                } else {
                    String::new()
                };
                println!("{name:<12} INVALID: {first}{more}");
            }
        }
    }
    Ok(())
}

/// `estlab validate`.
pub fn validate(name: &str) -> Result<(), Failure> {
    let exp = load(name)?;
    println!(
        "{}: ok — {} runs × {} scenario(s) × {} estimators × {} steps = {} rows",
        exp.name,
        exp.runs,
        exp.scenarios.len(),
        exp.estimators.len(),
        exp.steps,
        exp.rows()
    );
    Ok(())
}

fn install_interrupt() -> Arc<AtomicBool> {
    let flag = Arc::new(AtomicBool::new(false));
    let f = flag.clone();
    // A handler may already be installed (a second pipeline in one process); the
    // first one's flag then serves.
    let _ = ctrlc::set_handler(move || f.store(true, Ordering::SeqCst));
    flag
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
    simulate_and_record: Duration,
    parquet: Duration,
    tables: Duration,
}

/// `estlab experiment`.
pub fn experiment(args: &ExperimentArgs) -> Result<(), Failure> {
    let started = Instant::now();
    let mut exp = load(&args.experiment)?;
    if let Some(r) = args.runs {
        if r == 0 {
            return Err(Failure::BadInput(anyhow!(
                "--runs 0: at least one run is required"
            )));
        }
        exp.runs = r;
    }
    if let Some(s) = args.seed {
        exp.seed = s;
    }
    if exp.rows() > config::MAX_ROWS {
        return Err(Failure::BadInput(anyhow!(
            "--runs {}: {} rows exceeds the limit of {} rows; use fewer runs or --shard",
            exp.runs,
            exp.rows(),
            config::MAX_ROWS
        )));
    }
    let layout = Layout::new(&args.out, &exp);
    let cancel = install_interrupt();
    let (range, shard) = match args.shard {
        None => (0..exp.runs, None),
        Some((i, n)) => ((i - 1) * exp.runs / n..i * exp.runs / n, Some((i, n))),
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
    let mut recorder = RecordingSink::new(&exp, policy, recordings.clone(), &staging, live_run);
    let mut parquet_sink = RunsSink::new(&exp, writer);
    let mut metrics = MetricsSink::new(&exp);
    let mut bar = ProgressSink(progress(range.end - range.start, args.quiet));
    // Workers: the recording, the run's Parquet rows and its metrics; then, in
    // run order: append, accumulate, count.
    let result = drive_sinks(
        &exp,
        range.clone(),
        args.threads,
        &cancel,
        &mut [&mut recorder, &mut parquet_sink, &mut metrics, &mut bar],
    );
    bar.0.finish_and_clear();
    let (record_cpu, record_bytes) = recorder.cost();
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
    timing.simulate_and_record = t0.elapsed().saturating_sub(parquet);
    let t = Instant::now();
    let rows = writer.finish(&exp).map_err(|e| Failure::Run(e.into()))?;
    timing.parquet = parquet + t.elapsed();
    if let Some((i, n)) = shard {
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
    let command = reproduce_command(args, &exp);
    let (text, tables) =
        write_tables(&exp, &collector, &layout, &staging, &command).map_err(Failure::Run)?;
    timing.tables = t.elapsed();
    let t = Instant::now();
    write_summary_recording(&exp, &collector, &layout, &staging, &tables, args.live)
        .map_err(Failure::Run)?;
    let summary_rrd = t.elapsed();
    if cancel.load(Ordering::SeqCst) {
        return Err(Failure::Interrupted(format!(
            "nothing was written; the previous outputs in {} are untouched",
            layout.data.display()
        )));
    }
    let stale = stale_outputs(&layout);
    staging
        .commit(&layout.data, &stale)
        .map_err(|e| Failure::Run(anyhow!("committing outputs: {e}")))?;
    if !args.quiet {
        println!("{text}");
        println!(
            "{}: {} runs, {rows} rows in {:.2} s wall: simulation and recording {:.2} s (of which {:.2} s CPU writing {} recordings, {:.1} MB), Parquet {:.2} s, tables and plots {:.2} s, summary.rrd {:.2} s\n→ {}/summary.md, {}/runs.parquet, {}/",
            exp.name,
            exp.runs,
            started.elapsed().as_secs_f64(),
            timing.simulate_and_record.as_secs_f64(),
            record_cpu.as_secs_f64(),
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
            timing.parquet.as_secs_f64(),
            timing.tables.as_secs_f64(),
            summary_rrd.as_secs_f64(),
            layout.reports.display(),
            layout.data.display(),
            recordings.display()
        );
    }
    Ok(())
}

fn reproduce_command(args: &ExperimentArgs, exp: &Experiment) -> String {
    let mut c = format!("cargo run --release -- experiment {}", args.experiment);
    if args.runs.is_some() {
        c += &format!(" --runs {}", exp.runs);
    }
    if args.seed.is_some() {
        c += &format!(" --seed {}", exp.seed);
    }
    c
}

/// Files of an earlier full run that this one replaces (plots and recordings of
/// scenarios or seeds that no longer exist); named outputs are replaced by rename.
fn stale_outputs(layout: &Layout) -> Vec<PathBuf> {
    let list = |dir: &Path, ext: &str| -> Vec<PathBuf> {
        std::fs::read_dir(dir)
            .map(|rd| {
                rd.filter_map(|e| e.ok().map(|e| e.path()))
                    .filter(|p| p.extension().is_some_and(|e| e == ext))
                    .collect()
            })
            .unwrap_or_default()
    };
    let mut v = list(&layout.reports, "svg");
    v.extend(list(&layout.reports.join("recordings"), "rrd"));
    v
}

/// `reports/<exp>/summary.rrd`.
fn write_summary_recording(
    exp: &Experiment,
    c: &Collector,
    layout: &Layout,
    staging: &Staging,
    tables: &summary::Tables,
    live: bool,
) -> anyhow::Result<()> {
    let mut per_scenario = Vec::new();
    for (s, sc) in exp.scenarios.iter().enumerate() {
        let mut series = Vec::new();
        let mut runs = 0;
        for e in 0..exp.estimators.len() {
            let cons = c.consistency(s, e);
            runs = runs.max(cons.runs);
            let row = tables
                .summary
                .iter()
                .find(|r| r.scenario == sc.name && r.estimator == exp.estimators[e].label);
            let layout = exp.layout();
            let (fo, up) = (&layout.states[layout.focus], &layout.states[layout.upright]);
            let mut per_state = c.rmse_per_step(s, e);
            series.push(SummarySeries {
                estimator: e,
                anees: cons.anees,
                anis: cons.anis,
                rmse_omega: per_state.swap_remove(layout.focus),
                rmse_omega_mean: row.map_or(f64::NAN, |r| r.mean(&format!("rmse_{}", fo.name))),
                rmse_theta_mean: row.map_or(f64::NAN, |r| r.mean(&format!("rmse_{}", up.name))),
            });
        }
        per_scenario.push((sc.name.clone(), runs, series));
    }
    let path = layout.reports.join("summary.rrd");
    let tmp = staging
        .stage(&path)
        .with_context(|| format!("staging {}", path.display()))?;
    estlab_recording::write_summary(exp, &per_scenario, &tmp, live)?;
    Ok(())
}

/// Writes metrics, consistency, summary, paired tables and plots into staging;
/// returns the text to print and the tables (for the summary recording).
fn write_tables(
    exp: &Experiment,
    c: &Collector,
    layout: &Layout,
    staging: &Staging,
    command: &str,
) -> anyhow::Result<(String, summary::Tables)> {
    let stage = |p: PathBuf| {
        staging
            .stage(&p)
            .with_context(|| format!("staging {}", p.display()))
    };
    let tables = summary::tables(exp, c);
    summary::write_parquet(
        &mut summary::metrics_frame(exp, c)?,
        &stage(layout.data.join("metrics.parquet"))?,
    )?;
    summary::write_parquet(
        &mut summary::consistency_frame(exp, c)?,
        &stage(layout.data.join("consistency.parquet"))?,
    )?;
    summary::write_csv(
        &mut summary::summary_frame(exp, &tables)?,
        &stage(layout.reports.join("summary.csv"))?,
    )?;
    summary::write_csv(
        &mut summary::paired_frame(&tables)?,
        &stage(layout.reports.join("paired.csv"))?,
    )?;
    let plots = plots::draw_all(exp, c, &tables, |name| {
        let p = layout.reports.join(name);
        staging
            .stage(&p)
            .map_err(|source| estlab_tables::TableError::Io {
                context: format!("staging {}", p.display()),
                source,
            })
    })?;
    let md = summary::summary_markdown(exp, c, &tables, command, &plots);
    std::fs::write(stage(layout.reports.join("summary.md"))?, &md).context("writing summary.md")?;
    let text = format!(
        "## Verdict\n\n{}{}",
        summary::verdict(exp, c, &tables),
        summary::markdown_tables(exp, &tables)
    );
    Ok((text, tables))
}

/// `estlab aggregate`.
pub fn aggregate(args: &AggregateArgs) -> Result<(), Failure> {
    let exp = load(&args.experiment)?;
    let layout = Layout::new(&args.out, &exp);
    let shards_root = layout.data.join("shards");
    let mut shard_files: Vec<(u64, u64, PathBuf)> = std::fs::read_dir(&shards_root)
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .filter_map(|e| {
                    let name = e.file_name().to_string_lossy().into_owned();
                    let (i, n) = name.split_once("-of-")?;
                    Some((
                        i.parse().ok()?,
                        n.parse().ok()?,
                        e.path().join("runs.parquet"),
                    ))
                })
                .collect()
        })
        .unwrap_or_default();
    shard_files.sort();
    let sources: Vec<PathBuf> = if shard_files.is_empty() {
        let whole = layout.data.join("runs.parquet");
        if !whole.is_file() {
            return Err(Failure::BadInput(anyhow!(
                "nothing to aggregate: neither {} nor {} exists; run `estlab experiment {} --shard I/N` first",
                shards_root.display(),
                whole.display(),
                args.experiment
            )));
        }
        vec![whole]
    } else {
        let n = shard_files[0].1;
        let have: Vec<u64> = shard_files
            .iter()
            .filter(|s| s.1 == n)
            .map(|s| s.0)
            .collect();
        let missing: Vec<String> = (1..=n)
            .filter(|i| !have.contains(i))
            .map(|i| format!("{i}/{n}"))
            .collect();
        if shard_files.iter().any(|s| s.1 != n) {
            return Err(Failure::BadInput(anyhow!(
                "{}: shards of different splits (N) are mixed; remove the old ones",
                shards_root.display()
            )));
        }
        if !missing.is_empty() {
            return Err(Failure::BadInput(anyhow!(
                "{}: shard(s) {} missing; run them with --shard",
                shards_root.display(),
                missing.join(", ")
            )));
        }
        shard_files.into_iter().map(|s| s.2).collect()
    };
    let mut collector = Collector::new(&exp);
    let staging = Staging::new();
    let same_file = sources.len() == 1 && sources[0] == layout.data.join("runs.parquet");
    let mut writer = if same_file {
        None
    } else {
        let runs_path = layout.data.join("runs.parquet");
        let tmp = staging
            .stage(&runs_path)
            .map_err(|e| Failure::Run(anyhow!("{}: {e}", runs_path.display())))?;
        Some(RunsWriter::create(&tmp).map_err(|e| Failure::Run(e.into()))?)
    };
    let mut total_runs = 0u64;
    for src in &sources {
        // Streamed a row group at a time. A bad input file is the user's to fix
        // (exit 2); failing to write the merged file is not.
        let mut failed_writing = false;
        runs::for_each_run(&exp, src, |out| {
            if let Some(w) = writer.as_mut() {
                w.write(&exp, &out).inspect_err(|_| failed_writing = true)?;
            }
            collector.add(&exp, &out);
            total_runs += 1;
            Ok(())
        })
        .map_err(|e| {
            if failed_writing {
                Failure::Run(e.into())
            } else {
                Failure::BadInput(e.into())
            }
        })?;
    }
    let mut exp = exp;
    exp.runs = total_runs;
    if let Some(w) = writer {
        w.finish(&exp).map_err(|e| Failure::Run(e.into()))?;
    }
    let command = format!(
        "cargo run --release -- experiment {0} --shard I/N  # for each I, then\ncargo run --release -- aggregate {0}",
        args.experiment
    );
    let (text, tables) =
        write_tables(&exp, &collector, &layout, &staging, &command).map_err(Failure::Run)?;
    write_summary_recording(&exp, &collector, &layout, &staging, &tables, false)
        .map_err(Failure::Run)?;
    // Run recordings were written by the shards themselves: keep them.
    let stale: Vec<PathBuf> = stale_outputs(&layout)
        .into_iter()
        .filter(|p| p.extension().is_some_and(|e| e == "svg"))
        .collect();
    staging
        .commit(&layout.data, &stale)
        .map_err(|e| Failure::Run(anyhow!("committing outputs: {e}")))?;
    if !args.quiet {
        println!("{text}");
        println!(
            "aggregated {total_runs} runs from {} file(s) → {}/summary.md",
            sources.len(),
            layout.reports.display()
        );
    }
    Ok(())
}
