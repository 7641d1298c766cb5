//! `estlab aggregate`: merge the shards (or re-aggregate runs.parquet).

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
