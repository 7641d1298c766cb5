//! `estlab aggregate`: merge the shards (or re-aggregate runs.parquet).

use super::manifest::{self, Manifest};
use super::plan;
use super::*;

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

/// `estlab aggregate`.
pub fn aggregate(args: &AggregateArgs) -> Result<(), Failure> {
    let mut exp = load(&args.experiment)?;
    if exp.is_replay() {
        return Err(Failure::BadInput(anyhow!(
            "{}: aggregating a replayed log is not supported yet (its runs.parquet does not carry every statistic back); run `estlab experiment {}` without --shard",
            args.experiment,
            args.experiment
        )));
    }
    let layout = Layout::new(&args.out, &exp);
    let shards_root = layout.data.join("shards");
    let found = shard_dirs(&shards_root);
    let sources: Vec<PathBuf> = if found.is_empty() {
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
        let (sources, total) = check_shards(&exp, &found, &shards_root, args)?;
        exp = exp
            .with_runs(total.0)
            .map_err(|e| {
                Failure::BadInput(anyhow!(
                    "{}: the shards hold no runs: {e}",
                    shards_root.display()
                ))
            })?
            .with_seed(total.1);
        sources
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
    exp = exp.with_runs(total_runs).map_err(|e| {
        Failure::BadInput(anyhow!(
            "{}: no runs to aggregate: {e}",
            layout.data.display()
        ))
    })?;
    if let Some(w) = writer {
        w.finish(&exp).map_err(|e| Failure::Run(e.into()))?;
    }
    let command = format!(
        "cargo run --release -- experiment {0} --shard I/N  # for each I, then\ncargo run --release -- aggregate {0}",
        args.experiment
    );
    let (text, tables) =
        write_tables(&exp, &collector, &layout, &staging, &command, None).map_err(Failure::Run)?;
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

/// `(I, N, dir)` of every `I-of-N` directory under `root`, sorted.
fn shard_dirs(root: &Path) -> Vec<(u64, u64, PathBuf)> {
    let mut v: Vec<(u64, u64, PathBuf)> = std::fs::read_dir(root)
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .filter_map(|e| {
                    let name = e.file_name().to_string_lossy().into_owned();
                    let (i, n) = name.split_once("-of-")?;
                    Some((i.parse().ok()?, n.parse().ok()?, e.path()))
                })
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// The `runs.parquet` of every shard in order, and the runs and base seed they
/// were made with; or why they cannot be merged (with the command that fixes it).
fn check_shards(
    exp: &Experiment,
    found: &[(u64, u64, PathBuf)],
    root: &Path,
    args: &AggregateArgs,
) -> Result<(Vec<PathBuf>, (u64, u64)), Failure> {
    let n = found[0].1;
    if found.iter().any(|s| s.1 != n) {
        let splits: Vec<String> = found
            .iter()
            .map(|s| format!("{}-of-{}", s.0, s.1))
            .collect();
        return Err(Failure::BadInput(anyhow!(
            "{}: shards of different splits are mixed ({}); remove the directories of the old split",
            root.display(),
            splits.join(", ")
        )));
    }
    // Each shard: finished (manifest present, files as recorded) or not.
    let mut done: Vec<(u64, PathBuf, Manifest)> = Vec::new();
    let mut broken: Vec<(u64, String)> = Vec::new();
    for i in 1..=n {
        let Some((_, _, dir)) = found.iter().find(|s| s.0 == i) else {
            broken.push((i, "missing".into()));
            continue;
        };
        match Manifest::read(dir).and_then(|m| m.verify(dir).map(|()| m)) {
            Ok(m) if m.shard == i && m.shards == n => done.push((i, dir.clone(), m)),
            Ok(m) => broken.push((
                i,
                format!(
                    "its manifest says shard {}/{}, not {i}/{n}",
                    m.shard, m.shards
                ),
            )),
            Err(e) => broken.push((i, format!("incomplete: {e}"))),
        }
    }
    // Shards from different configs or binaries never mix, finished or not.
    if let Some((_, d0, m0)) = done.first() {
        let others: Vec<String> = done
            .iter()
            .filter(|(_, _, m)| {
                (&m.config_sha256, &m.estlab_version, &m.commit)
                    != (&m0.config_sha256, &m0.estlab_version, &m0.commit)
            })
            .map(|(_, d, m)| format!("{} ({})", d.join(manifest::FILE).display(), m.origin()))
            .collect();
        if !others.is_empty() {
            return Err(Failure::BadInput(anyhow!(
                "shards of different configs or estlab builds cannot be merged: {} ({}) differs from {}; run every shard again from one experiment file and one binary",
                d0.join(manifest::FILE).display(),
                m0.origin(),
                others.join(", ")
            )));
        }
        // The file named now must be the one the shards ran (with their runs and seed).
        let now = exp
            .clone()
            .with_runs(m0.runs_total)
            .map_err(|e| Failure::BadInput(anyhow!("{}: {e}", d0.join(manifest::FILE).display())))?
            .with_seed(m0.base_seed);
        if manifest::config_hash(&now) != m0.config_sha256 {
            return Err(Failure::BadInput(anyhow!(
                "{}: the shards were run from another version of this experiment ({}), not from `{}` as it is now; run the shards again or restore the file",
                root.display(),
                m0.origin(),
                args.experiment
            )));
        }
    }
    if !broken.is_empty() {
        let ids: Vec<String> = broken.iter().map(|(i, _)| i.to_string()).collect();
        let why: Vec<String> = broken
            .iter()
            .map(|(i, w)| format!("  shard {i}/{n}: {w}"))
            .collect();
        let (runs, seed) = done.first().map_or((None, None), |(_, _, m)| {
            (Some(m.runs_total), Some(m.base_seed))
        });
        let mut flags = String::new();
        if let Some(r) = runs.filter(|r| *r != exp.runs) {
            flags += &format!(" --runs {r}");
        }
        if let Some(s) = seed.filter(|s| *s != exp.seed) {
            flags += &format!(" --seed {s}");
        }
        let out = args.out.display();
        let plain: Vec<String> = broken
            .iter()
            .map(|(i, _)| {
                format!(
                    "  estlab experiment {} --shard {i}/{n}{flags} --out {out}",
                    args.experiment
                )
            })
            .collect();
        let submit = args.out.join("slurm").join(&exp.name).join(plan::SUBMIT);
        let slurm = if submit.is_file() {
            let abs = submit.canonicalize().unwrap_or(submit);
            format!(
                "\nre-run only those on Slurm (the aggregate follows by itself):\n  bash {} {}",
                abs.display(),
                ids.join(",")
            )
        } else {
            String::new()
        };
        return Err(Failure::BadInput(anyhow!(
            "{}: {} of {n} shard(s) not finished:\n{}\nre-run them:\n{}\nthen `estlab aggregate {} --out {out}`{slurm}",
            root.display(),
            broken.len(),
            why.join("\n"),
            plain.join("\n"),
            args.experiment
        )));
    }
    let m0 = &done[0].2;
    let total = (m0.runs_total, m0.base_seed);
    Ok((
        done.into_iter()
            .map(|(_, d, _)| d.join("runs.parquet"))
            .collect(),
        total,
    ))
}
