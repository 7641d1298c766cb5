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
    /// The plant whose model the filters use: a built-in kind, or a model
    /// file (`plants/<name>.yaml`).
    #[arg(long, default_value = "dfki-pendulum")]
    pub plant: String,
    /// The log's columns.
    #[command(flatten)]
    pub columns: LogColumns,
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

/// How a log's columns map to the plant: the flags `estlab replay` and
/// `estlab identify` share (the DFKI logs' names by default).
#[derive(Debug, Clone, clap::Args)]
pub struct LogColumns {
    /// The time column (s).
    #[arg(long, default_value = "time")]
    pub time: String,
    /// The measured column (the plant's sensor); for a model file with
    /// several readings, `reading=column,…` for each.
    #[arg(long, default_value = "position")]
    pub measure: String,
    /// The applied-input column; for a model file with several inputs,
    /// `input=column,…` for each.
    #[arg(long, default_value = "torque")]
    pub input: String,
    /// The held-out reference of the velocity (`none`: no reference); for a
    /// model file, `state=column,…` (a bare column: the model's focus state).
    #[arg(long, default_value = "velocity")]
    pub reference: String,
}

impl LogColumns {
    /// The flags that differ from their defaults, each ` --flag value`, for a
    /// command line to reproduce a run.
    pub(super) fn changed_flags(&self) -> String {
        let mut out = String::new();
        for (flag, value, default) in [
            ("--time", &self.time, "time"),
            ("--measure", &self.measure, "position"),
            ("--input", &self.input, "torque"),
            ("--reference", &self.reference, "velocity"),
        ] {
            if value != default {
                out += &format!(" {flag} {value}");
            }
        }
        out
    }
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

/// Whether `--plant` names a model file rather than a built-in kind.
fn is_model_path(plant: &str) -> bool {
    plant.ends_with(".yaml") || plant.ends_with(".yml") || plant.contains('/')
}

/// A model file's replay columns, in the model's sensor and input order.
struct ModelColumns {
    file: String,
    measure: String,
    input: String,
    reference: String,
    estimators: String,
}

/// `name=column,…` (or one bare column for a model with one `what`) as the
/// columns in `names`' order.
fn mapping(flag: &str, given: &str, names: &[&str], what: &str) -> Result<Vec<String>, Failure> {
    let bad = |msg: String| Failure::BadInput(anyhow!("{flag} {given}: {msg}"));
    if !given.contains('=') {
        return match names {
            [_] => Ok(vec![given.to_string()]),
            [] => Ok(Vec::new()),
            _ => Err(bad(format!(
                "the model has {} {what}s ({}): give `{flag} {}`",
                names.len(),
                names.join(", "),
                names
                    .iter()
                    .map(|n| format!("{n}=<column>"))
                    .collect::<Vec<_>>()
                    .join(",")
            ))),
        };
    }
    let mut cols: Vec<Option<String>> = vec![None; names.len()];
    for pair in given.split(',') {
        let Some((name, col)) = pair.split_once('=') else {
            return Err(bad(format!("`{pair}` is not `{what}=column`")));
        };
        let name = name.trim();
        match names.iter().position(|n| *n == name) {
            Some(i) => cols[i] = Some(col.trim().to_string()),
            None => {
                return Err(bad(format!(
                    "`{name}` is not a {what} of the model ({})",
                    names.join(", ")
                )));
            }
        }
    }
    cols.into_iter()
        .zip(names)
        .map(|(c, n)| c.ok_or_else(|| bad(format!("no column for the {what} `{n}`"))))
        .collect()
}

fn model_columns(plant: &str, args: &LogColumns) -> Result<ModelColumns, Failure> {
    let path = std::path::absolute(plant)
        .map_err(|e| Failure::BadInput(anyhow!("--plant {plant}: {e}")))?;
    let text = std::fs::read_to_string(&path).map_err(|e| {
        Failure::BadInput(anyhow!("--plant {plant}: cannot read the model file: {e}"))
    })?;
    let spec = match config::check_model_text(&text, plant, 1.0 / 50.0) {
        (Some(spec), _) => spec,
        (None, problems) => {
            return Err(Failure::BadInput(anyhow!(
                "{}",
                config::ConfigError {
                    file: plant.into(),
                    problems,
                }
            )));
        }
    };
    let l = spec.layout;
    let sensors: Vec<&str> = l.sensors.iter().map(|s| s.name).collect();
    let inputs: Vec<&str> = l.inputs.iter().map(|s| s.name).collect();
    let list = |v: Vec<String>| {
        format!(
            "[{}]",
            v.iter().map(|c| quote(c)).collect::<Vec<_>>().join(", ")
        )
    };
    let measure = list(mapping("--measure", &args.measure, &sensors, "reading")?);
    let input = list(mapping("--input", &args.input, &inputs, "input")?);
    let reference = if args.reference.contains('=') {
        let states: Vec<&str> = l.states.iter().map(|s| s.name).collect();
        let mut out = Vec::new();
        for pair in args.reference.split(',') {
            let (state, col) = pair.split_once('=').unwrap_or((pair, ""));
            if !states.contains(&state.trim()) {
                return Err(Failure::BadInput(anyhow!(
                    "--reference {}: `{}` is not a state of the model ({})",
                    args.reference,
                    state.trim(),
                    states.join(", ")
                )));
            }
            out.push(format!("{}: {}", state.trim(), quote(col.trim())));
        }
        format!("{{ {} }}", out.join(", "))
    } else {
        format!(
            "{{ {}: {} }}",
            l.states[l.focus].name,
            quote(&args.reference)
        )
    };
    // naive differencing needs a reading of a state whose rate is a state.
    let naive = if l.rate_pairs().is_empty() {
        ""
    } else {
        ", naive-diff"
    };
    Ok(ModelColumns {
        file: path.display().to_string(),
        measure,
        input,
        reference,
        estimators: format!("[ekf-analytic, ekf-fd, ukf{naive}]"),
    })
}

/// The experiment `estlab replay` runs on `logs` (one scenario per log,
/// `(name, file)`) with the filters' model `plant` (a built-in kind, a model
/// file or a plant file), as YAML text: the DFKI defaults, `runs` noise seeds
/// from `seed`.
pub(super) fn logs_experiment_text(
    logs: &[(String, PathBuf)],
    plant: &str,
    cols: &LogColumns,
    runs: u64,
    seed: u64,
) -> Result<String, Failure> {
    // A plant file of a built-in kind (what `estlab identify` writes) is
    // replayed as that kind, with its values.
    let plant_file = is_model_path(plant)
        .then(|| std::path::absolute(plant).ok())
        .flatten()
        .filter(|p| config::builtin_plant_file(p).is_some());
    let model = (is_model_path(plant) && plant_file.is_none())
        .then(|| model_columns(plant, cols))
        .transpose()?;
    let reference = match (&model, cols.reference.as_str()) {
        (_, "none") => "{}".to_string(),
        (Some(m), _) => m.reference.clone(),
        (None, r) => format!("{{ omega: {} }}", quote(r)),
    };
    let (plant_yaml, measure, input, estimators) = match &model {
        Some(m) => (
            format!("{{ file: {} }}", quote(&m.file)),
            m.measure.clone(),
            m.input.clone(),
            m.estimators.clone(),
        ),
        None => (
            match &plant_file {
                Some(f) => format!("{{ file: {} }}", quote(&f.display().to_string())),
                None => format!("{{ kind: {} }}", quote(plant)),
            },
            format!("[{}]", quote(&cols.measure)),
            format!("[{}]", quote(&cols.input)),
            "[ekf-analytic, ekf-fd, ukf, naive-diff]".to_string(),
        ),
    };
    let files: Vec<String> = logs.iter().map(|(_, f)| f.display().to_string()).collect();
    let mut text = format!(
        "description: Every estimator over the log{s} {files}, open loop (estlab replay).\n\
         runs: {runs}\nseed: {seed}\nrates: {{ filter_hz: 50, sensor_hz: 10 }}\n\
         plant: {plant_yaml}\nfilter: {{ q_scale: 1 }}\n\
         estimators: {estimators}\n\
         scenarios:\n",
        s = if logs.len() == 1 { "" } else { "s" },
        files = files.join(", "),
    );
    for (name, file) in logs {
        text += &format!(
            "  - name: {name}\n    description: the log {file}\n    \
             log: {{ file: {qfile}, time: {time}, measure: {measure}, input: {input}, reference: {reference} }}\n",
            name = quote(name),
            file = file.display(),
            qfile = quote(&file.display().to_string()),
            time = quote(&cols.time),
        );
    }
    Ok(text)
}

/// Checks a generated replay experiment; its problems name the flag behind
/// each field (the generated YAML's line numbers mean nothing to the user).
pub(super) fn parse_generated(name: &str, text: &str) -> Result<Experiment, Failure> {
    config::parse_in(name, text, &Registry::builtin(), Path::new(".")).map_err(|problems| {
        let lines: Vec<String> = problems
            .iter()
            .map(|p| {
                let flag = match p.path.rsplit('.').next().unwrap_or("") {
                    "time" => " (--time)",
                    "file" => "",
                    s if s.starts_with("measure") => " (--measure)",
                    s if s.starts_with("input") => " (--input)",
                    s if s.starts_with("omega") || s.starts_with("reference") => " (--reference)",
                    "kind" => " (--plant)",
                    "runs" => " (--runs)",
                    _ => "",
                };
                format!("{}{flag}: {}", p.path, p.message)
            })
            .collect();
        Failure::BadInput(anyhow!("{}", lines.join("\n")))
    })
}

/// A safe scenario name for a log file.
pub(super) fn log_name(log: &Path) -> String {
    safe_name(
        &log.file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default(),
    )
}

/// `estlab replay`.
pub fn replay(args: &ReplayArgs) -> Result<(), Failure> {
    let name = match &args.name {
        Some(n) => n.clone(),
        None => log_name(&args.log),
    };
    let file = std::path::absolute(&args.log)
        .map_err(|e| Failure::BadInput(anyhow!("{}: {e}", args.log.display())))?;
    let text = logs_experiment_text(
        &[(name.clone(), file)],
        &args.plant,
        &args.columns,
        args.runs,
        args.seed,
    )?;
    let exp = parse_generated(&name, &text)?;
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
    command += &args.columns.changed_flags();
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
