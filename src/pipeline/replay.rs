//! `estlab replay LOG.csv`: every estimator over a user's own log, with no
//! experiment file. It builds the experiment `real-swingup.yaml` would for one
//! log (the DFKI defaults: columns `time, position, torque, velocity`, 50 Hz
//! filters, 10 Hz readings with N(0, 0.06²) added, 20 noise seeds) and runs it
//! exactly as `estlab experiment` does, into `data/<name>/` and
//! `reports/<name>/`.

use super::experiment::{ExperimentArgs, Record};
use super::*;

/// `estlab replay`.
#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// The log (CSV with a header row).
    pub log: PathBuf,
    /// The plant whose model the filters use.
    #[arg(long, default_value = "dfki-pendulum")]
    pub plant: String,
    /// The time column (s).
    #[arg(long, default_value = "time")]
    pub time: String,
    /// The measured column (the plant's sensor).
    #[arg(long, default_value = "position")]
    pub measure: String,
    /// The applied-input column.
    #[arg(long, default_value = "torque")]
    pub input: String,
    /// The held-out reference of the velocity (`none`: no reference).
    #[arg(long, default_value = "velocity")]
    pub reference: String,
    /// Noise seeds (runs).
    #[arg(long, default_value_t = 20)]
    pub runs: u64,
    /// Base seed.
    #[arg(long, default_value_t = 2026)]
    pub seed: u64,
    /// Output root: data/<name>/ and reports/<name>/ go below it.
    #[arg(long, default_value = ".")]
    pub out: PathBuf,
    /// The name of the outputs (default: the log's file stem).
    #[arg(long)]
    pub name: Option<String>,
    /// Per-run recordings, as for `estlab experiment` (default: the first seed).
    #[arg(long, value_enum, default_value_t = Record::First)]
    pub record: Record,
    /// Worker threads (0: all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// No progress bar, no tables on the terminal.
    #[arg(long)]
    pub quiet: bool,
}

/// A safe output name from a file stem: lower case, `-` for anything else.
fn safe_name(stem: &str) -> String {
    let s: String = stem
        .to_lowercase()
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '-'
            }
        })
        .collect();
    let s = s.trim_matches('-').to_string();
    if s.is_empty() { "replay".into() } else { s }
}

/// YAML double-quoted string.
fn quote(s: &str) -> String {
    format!("\"{}\"", s.replace('\\', "\\\\").replace('"', "\\\""))
}

/// `estlab replay`.
pub fn replay(args: &ReplayArgs) -> Result<(), Failure> {
    let name = match &args.name {
        Some(n) => n.clone(),
        None => safe_name(
            &args
                .log
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default(),
        ),
    };
    let file = std::path::absolute(&args.log)
        .map_err(|e| Failure::BadInput(anyhow!("{}: {e}", args.log.display())))?;
    let reference = if args.reference == "none" {
        "{}".to_string()
    } else {
        format!("{{ omega: {} }}", quote(&args.reference))
    };
    let text = format!(
        "description: Every estimator over the log {file}, open loop (estlab replay).\n\
         runs: {runs}\nseed: {seed}\nrates: {{ filter_hz: 50, sensor_hz: 10 }}\n\
         plant: {{ kind: {plant} }}\nfilter: {{ q_scale: 1 }}\n\
         estimators: [ekf-analytic, ekf-fd, ukf, naive-diff]\n\
         scenarios:\n  - name: {name}\n    description: the log {file}\n    \
         log: {{ file: {qfile}, time: {time}, measure: [{measure}], input: [{input}], reference: {reference} }}\n",
        file = file.display(),
        runs = args.runs,
        seed = args.seed,
        plant = quote(&args.plant),
        name = quote(&name),
        qfile = quote(&file.display().to_string()),
        time = quote(&args.time),
        measure = quote(&args.measure),
        input = quote(&args.input),
    );
    let exp = config::parse_in(&name, &text, &Registry::builtin(), Path::new(".")).map_err(
        |problems| {
            let lines: Vec<String> = problems
                .iter()
                .map(|p| {
                    // The generated YAML's line numbers mean nothing to the user:
                    // name the flag behind each field instead.
                    let flag = match p.path.rsplit('.').next().unwrap_or("") {
                        "time" => " (--time)",
                        "file" => "",
                        s if s.starts_with("measure") => " (--measure)",
                        s if s.starts_with("input") => " (--input)",
                        s if s.starts_with("omega") || s.starts_with("reference") => {
                            " (--reference)"
                        }
                        "kind" => " (--plant)",
                        "runs" => " (--runs)",
                        _ => "",
                    };
                    format!("{}{flag}: {}", p.path, p.message)
                })
                .collect();
            Failure::BadInput(anyhow!("{}", lines.join("\n")))
        },
    )?;
    let run_args = ExperimentArgs {
        experiment: name.clone(),
        runs: None,
        seed: None,
        shard: None,
        threads: args.threads,
        out: args.out.clone(),
        record: args.record,
        live: false,
        quiet: args.quiet,
    };
    let mut command = format!(
        "cargo run --release -- replay {} --plant {}",
        args.log.display(),
        args.plant
    );
    for (flag, value, default) in [
        ("--time", &args.time, "time"),
        ("--measure", &args.measure, "position"),
        ("--input", &args.input, "torque"),
        ("--reference", &args.reference, "velocity"),
    ] {
        if value != default {
            command += &format!(" {flag} {value}");
        }
    }
    command += &format!(" --runs {} --seed {}", args.runs, args.seed);
    super::experiment::run(exp, &run_args, &command)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_safe() {
        assert_eq!(safe_name("DDP Swingup (2)"), "ddp-swingup--2");
        assert_eq!(
            safe_name("energy_shaping_swingup"),
            "energy_shaping_swingup"
        );
        assert_eq!(safe_name("..."), "replay");
    }
}
