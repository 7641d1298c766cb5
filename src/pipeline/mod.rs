//! The commands: `experiment` (load → drive the sinks → tables and reports →
//! commit all files at once), `aggregate` (merge shards), `list` and `validate`,
//! and what they share (where files go, loading, the tables and the summary
//! recording).

mod aggregate;
mod catalog;
mod experiment;
mod identify;
mod manifest;
mod plan;
mod replay;
mod shard;
mod tune;

pub use aggregate::{AggregateArgs, aggregate};
pub use catalog::{list, plant, validate};
pub use experiment::{ExperimentArgs, experiment};
pub use identify::{IdentifyArgs, identify};
pub use plan::{PlanArgs, plan};
pub use replay::{ReplayArgs, replay};
pub use tune::{TuneArgs, tune};

use crate::Failure;
use anyhow::{Context as _, anyhow};
use estlab_recording::{RecordPolicy, RecordingSink, SummarySeries};
use estlab_sim::output::Staging;
use estlab_sim::sink::{Accept, NoPrepare, Prepared, Sink, SinkError, drive_sinks};
use estlab_sim::{Experiment, Registry, RunOutput, config};
use estlab_tables::collect::{Collector, MetricsSink};
use estlab_tables::replay::ReplaySink;
use estlab_tables::runs::{RunsSink, RunsWriter};
use estlab_tables::{plots, runs, summary};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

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

/// The process's one interrupt flag, set by Ctrl-C (or SIGTERM). The handler
/// is installed by the first pipeline that asks; every later one (a second
/// pipeline in one process) gets the same flag, which that handler sets.
/// Failing to install it is an error: a run that cannot be interrupted
/// cleanly would leave staged files behind.
fn install_interrupt() -> Result<Arc<AtomicBool>, Failure> {
    static FLAG: OnceLock<Result<Arc<AtomicBool>, String>> = OnceLock::new();
    FLAG.get_or_init(|| {
        let flag = Arc::new(AtomicBool::new(false));
        let f = flag.clone();
        ctrlc::set_handler(move || f.store(true, Ordering::SeqCst))
            .map(|()| flag)
            .map_err(|e| format!("could not install the Ctrl-C handler: {e}"))
    })
    .clone()
    .map_err(|e| Failure::Run(anyhow!(e)))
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

/// Writes metrics, consistency, summary, paired tables and plots into staging,
/// and with `timing: true` the wall times measured on `threads` workers
/// (`None`: aggregated, not measured); returns the text to print and the
/// tables (for the summary recording).
fn write_tables(
    exp: &Experiment,
    c: &Collector,
    layout: &Layout,
    staging: &Staging,
    command: &str,
    threads: Option<usize>,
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
    if let Some(timing) = summary::timing_markdown(exp, c, threads) {
        std::fs::write(stage(layout.reports.join("timing.md"))?, timing)
            .context("writing timing.md")?;
    }
    let text = format!(
        "## Verdict\n\n{}{}",
        summary::verdict(exp, c, &tables),
        summary::markdown_tables(exp, &tables)
    );
    Ok((text, tables))
}

/// Writes a replay's metrics, consistency and summary tables and `summary.md`
/// into staging; returns the text to print.
fn write_replay_tables(
    exp: &Experiment,
    c: &estlab_tables::replay::ReplayCollector,
    layout: &Layout,
    staging: &Staging,
    command: &str,
) -> anyhow::Result<String> {
    let stage = |p: PathBuf| {
        staging
            .stage(&p)
            .with_context(|| format!("staging {}", p.display()))
    };
    use estlab_tables::replay;
    let rows = replay::rows(exp, c);
    let facts = replay::log_facts(exp);
    summary::write_parquet(
        &mut replay::metrics_frame(exp, c)?,
        &stage(layout.data.join("metrics.parquet"))?,
    )?;
    summary::write_parquet(
        &mut replay::consistency_frame(exp, c)?,
        &stage(layout.data.join("consistency.parquet"))?,
    )?;
    summary::write_csv(
        &mut replay::summary_frame(exp, &rows, &facts)?,
        &stage(layout.reports.join("summary.csv"))?,
    )?;
    let text =
        replay::markdown(exp, &rows, &facts) + &summary::adapted_markdown(exp, &c.adapted(exp));
    let md = format!(
        "# {}\n\n{}\n\nPlant: {}.\n\n{text}\n## Reproduce\n\n```sh\n{command}\n```\n",
        exp.name,
        exp.description,
        exp.plant.describe()
    );
    std::fs::write(stage(layout.reports.join("summary.md"))?, &md).context("writing summary.md")?;
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The handler is installed once per process: a second pipeline gets the
    /// first one's flag, the one the handler sets (before, it got a fresh
    /// flag that nothing ever set).
    #[test]
    fn every_pipeline_in_a_process_shares_the_flag_the_handler_sets() {
        let a = install_interrupt().expect("the handler installs");
        let b = install_interrupt().expect("a second call is no error");
        assert!(Arc::ptr_eq(&a, &b));
    }
}
