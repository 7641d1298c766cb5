//! `estlab plan`: the scripts that run an experiment as a Slurm job array (or a
//! Kubernetes Indexed Job) of shards, and merge them when all have finished.
//!
//! `--slurm` writes `DIR/slurm/<exp>/`:
//! - `array.sbatch`: the array `1-N`, one shard per task (`--shard auto` with
//!   `ESTLAB_SHARDS=N`, so a task id is its shard number);
//! - `aggregate.sbatch`: `estlab aggregate`, one task;
//! - `submit.sh [IDS]`: submits the array (or only the tasks `IDS`, e.g. `2,4`)
//!   and the aggregate job with `--dependency=afterok` on it, and prints both
//!   job ids.
//!
//! `--kubernetes` writes `DIR/kubernetes/<exp>/shards.yaml` (an Indexed Job)
//! and `aggregate.yaml`. The scripts call the binary that wrote them by its
//! absolute path and write under `DIR` (made absolute).

use super::*;

/// The Slurm submit script's name.
pub const SUBMIT: &str = "submit.sh";

/// `estlab plan`.
#[derive(Debug, clap::Args)]
pub struct PlanArgs {
    /// Experiment name (experiments/<name>.yaml) or path to a YAML file.
    pub experiment: String,
    /// Number of shards (array tasks).
    #[arg(long)]
    pub shards: u64,
    /// Write Slurm batch scripts.
    #[arg(long)]
    pub slurm: bool,
    /// Write Kubernetes Indexed Job manifests (not tested against a cluster).
    #[arg(long)]
    pub kubernetes: bool,
    /// Output root of the shards, the merged tables and the scripts.
    #[arg(long, default_value = ".")]
    pub out: PathBuf,
    /// Override the number of Monte-Carlo runs (passed to every shard).
    #[arg(long)]
    pub runs: Option<u64>,
    /// Override the base seed (passed to every shard).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Slurm partition (default: the cluster's default partition).
    #[arg(long)]
    pub partition: Option<String>,
    /// Time limit per shard, Slurm's `[D-]HH:MM:SS` (default: from the
    /// experiment's size, at least 10 minutes).
    #[arg(long)]
    pub time: Option<String>,
    /// Memory per shard, Slurm's notation (default: 2G).
    #[arg(long, default_value = "2G")]
    pub mem: String,
    /// CPUs (worker threads) per shard.
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Per-run recordings of each shard, as for `estlab experiment`.
    #[arg(long, value_enum, default_value_t = super::experiment::Record::All)]
    pub record: super::experiment::Record,
    /// Container image with estlab at the same absolute path (`--kubernetes`).
    #[arg(long, default_value = "estlab:latest")]
    pub image: String,
    /// PersistentVolumeClaim mounted at the output root (`--kubernetes`).
    #[arg(long, default_value = "estlab-data")]
    pub pvc: String,
}

/// Single-quotes `s` for a POSIX shell.
fn sh(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// A time limit from the experiment's size: an upper estimate of 50 µs of CPU
/// per row (the 64-state chain's UKF costs about 120 µs per estimator-step on
/// these 2-core machines, the kick about 10), times 4, at least 10 minutes.
fn default_time(exp: &Experiment, shards: u64, threads: usize) -> String {
    let rows = exp.rows() as f64 / shards as f64;
    let secs = (rows * 50e-6 * 4.0 / threads.max(1) as f64)
        .max(600.0)
        .ceil() as u64;
    let mins = secs.div_ceil(60);
    format!("{:02}:{:02}:00", mins / 60, mins % 60)
}

/// `estlab plan`.
pub fn plan(args: &PlanArgs) -> Result<(), Failure> {
    let bad = |m: String| Failure::BadInput(anyhow!(m));
    if !args.slurm && !args.kubernetes {
        return Err(bad(
            "say which engine: --slurm (batch scripts) or --kubernetes (Job manifests)".into(),
        ));
    }
    if args.shards == 0 {
        return Err(bad("--shards 0: at least 1 shard is required".into()));
    }
    let path = resolve(&args.experiment)?;
    let mut exp = load(&args.experiment)?;
    if let Some(r) = args.runs {
        exp = exp
            .with_runs(r)
            .map_err(|e| bad(format!("--runs {r}: {e}")))?;
    }
    if let Some(s) = args.seed {
        exp = exp.with_seed(s);
    }
    if args.shards > exp.runs {
        return Err(bad(format!(
            "--shards {}: more shards than the experiment's {} runs",
            args.shards, exp.runs
        )));
    }
    if let Some(t) = &args.time
        && !t
            .chars()
            .all(|c| c.is_ascii_digit() || c == ':' || c == '-')
    {
        return Err(bad(format!(
            "--time {t:?}: use Slurm's [D-]HH:MM:SS (e.g. 00:30:00)"
        )));
    }
    let abs = |p: &Path, what: &str| {
        p.canonicalize()
            .map_err(|e| Failure::Run(anyhow!("{what} {}: {e}", p.display())))
    };
    std::fs::create_dir_all(&args.out)
        .map_err(|e| Failure::Run(anyhow!("{}: {e}", args.out.display())))?;
    let out = abs(&args.out, "output root")?;
    let yaml = abs(&path, "experiment file")?;
    let bin = std::env::current_exe()
        .and_then(|p| p.canonicalize())
        .map_err(|e| Failure::Run(anyhow!("locating the estlab binary: {e}")))?;
    let (bin_s, yaml_s, out_s) = (
        bin.display().to_string(),
        yaml.display().to_string(),
        out.display().to_string(),
    );
    let mut overrides = String::new();
    if let Some(r) = args.runs {
        overrides += &format!(" --runs {r}");
    }
    if let Some(s) = args.seed {
        overrides += &format!(" --seed {s}");
    }
    let record = match args.record {
        super::experiment::Record::All => "all",
        super::experiment::Record::First => "first",
        super::experiment::Record::None => "none",
    };
    let shard_cmd = format!(
        "{} experiment {} --shard auto --out {} --threads {} --record {record}{overrides} --quiet",
        sh(&bin_s),
        sh(&yaml_s),
        sh(&out_s),
        args.threads
    );
    let aggregate_cmd = format!(
        "{} aggregate {} --out {} --quiet",
        sh(&bin_s),
        sh(&yaml_s),
        sh(&out_s)
    );
    let who = format!(
        "Written by `estlab plan {} --shards {}` (estlab {}, commit {}).",
        args.experiment,
        args.shards,
        env!("CARGO_PKG_VERSION"),
        manifest::commit()
    );
    let n = args.shards;
    let mut written = Vec::new();
    let write = |p: PathBuf, text: String, exec: bool| -> Result<PathBuf, Failure> {
        let fail = |e: std::io::Error| Failure::Run(anyhow!("writing {}: {e}", p.display()));
        if let Some(d) = p.parent() {
            std::fs::create_dir_all(d).map_err(fail)?;
        }
        std::fs::write(&p, text).map_err(fail)?;
        if exec {
            use std::os::unix::fs::PermissionsExt as _;
            std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o755)).map_err(fail)?;
        }
        Ok(p)
    };
    if args.slurm {
        let dir = out.join("slurm").join(&exp.name);
        let logs = dir.join("logs");
        std::fs::create_dir_all(&logs)
            .map_err(|e| Failure::Run(anyhow!("{}: {e}", logs.display())))?;
        let time = args
            .time
            .clone()
            .unwrap_or_else(|| default_time(&exp, n, args.threads));
        let partition = args
            .partition
            .as_ref()
            .map_or(String::new(), |p| format!("#SBATCH --partition={p}\n"));
        let array = format!(
            "#!/bin/bash\n# {who}\n# One shard per task; the task id is the shard number (ESTLAB_SHARDS).\n#SBATCH --job-name=estlab-{name}\n#SBATCH --array=1-{n}\n#SBATCH --cpus-per-task={threads}\n#SBATCH --time={time}\n#SBATCH --mem={mem}\n{partition}#SBATCH --output={logs}/%x-%A_%a.out\nset -euo pipefail\nexport ESTLAB_SHARDS={n}\nexec {shard_cmd}\n",
            name = exp.name,
            threads = args.threads,
            mem = args.mem,
            logs = logs.display(),
        );
        let aggregate = format!(
            "#!/bin/bash\n# {who}\n# Merges the shards once every array task has succeeded (submit.sh adds the dependency).\n#SBATCH --job-name=estlab-{name}-aggregate\n#SBATCH --cpus-per-task=1\n#SBATCH --time=01:00:00\n#SBATCH --mem={mem}\n{partition}#SBATCH --output={logs}/%x-%j.out\nset -euo pipefail\nexec {aggregate_cmd}\n",
            name = exp.name,
            mem = args.mem,
            logs = logs.display(),
        );
        let submit = format!(
            "#!/bin/bash\n# {who}\n# Usage: submit.sh [TASKS]   TASKS: shards to (re-)run, e.g. 2,4 (default: all {n})\nset -euo pipefail\nhere={here}\narray=$(sbatch --parsable ${{1:+--array=$1}} \"$here/array.sbatch\")\narray=${{array%%;*}}\naggregate=$(sbatch --parsable --dependency=afterok:$array \"$here/aggregate.sbatch\")\naggregate=${{aggregate%%;*}}\necho \"submitted: shards ${{1:-1-{n}}} as job array $array; estlab aggregate as job $aggregate once they succeed\"\necho \"array=$array aggregate=$aggregate\"\n",
            here = sh(&dir.display().to_string()),
        );
        written.push(write(dir.join("array.sbatch"), array, false)?);
        written.push(write(dir.join("aggregate.sbatch"), aggregate, false)?);
        written.push(write(dir.join(SUBMIT), submit, true)?);
    }
    if args.kubernetes {
        let dir = out.join("kubernetes").join(&exp.name);
        let (shards_yaml, aggregate_yaml) =
            kubernetes(args, &exp.name, &bin_s, &yaml_s, &out_s, &overrides, record);
        written.push(write(dir.join("shards.yaml"), shards_yaml, false)?);
        written.push(write(dir.join("aggregate.yaml"), aggregate_yaml, false)?);
    }
    for p in &written {
        println!("{}", p.display());
    }
    if args.slurm {
        println!(
            "run: bash {}",
            out.join("slurm").join(&exp.name).join(SUBMIT).display()
        );
    }
    if args.kubernetes {
        let d = out.join("kubernetes").join(&exp.name);
        println!(
            "run: kubectl apply -f {0}/shards.yaml && kubectl wait --for=condition=complete --timeout=24h job/estlab-{1} && kubectl apply -f {0}/aggregate.yaml",
            d.display(),
            exp.name
        );
    }
    Ok(())
}

/// The Indexed Job of the shards and the Job that merges them.
fn kubernetes(
    args: &PlanArgs,
    name: &str,
    bin: &str,
    yaml: &str,
    out: &str,
    overrides: &str,
    record: &str,
) -> (String, String) {
    let q = |s: &str| format!("\"{}\"", s.replace('\\', "\\\\").replace('"', "\\\""));
    let mut shard_args = vec![
        "experiment".to_string(),
        yaml.to_string(),
        "--shard".into(),
        "auto".into(),
        "--out".into(),
        out.to_string(),
        "--threads".into(),
        args.threads.to_string(),
        "--record".into(),
        record.into(),
        "--quiet".into(),
    ];
    shard_args.extend(overrides.split_whitespace().map(String::from));
    let list = |v: &[String]| v.iter().map(|s| q(s)).collect::<Vec<_>>().join(", ");
    let volume = format!(
        "          volumeMounts: [{{ name: data, mountPath: {} }}]\n      volumes: [{{ name: data, persistentVolumeClaim: {{ claimName: {} }} }}]\n",
        q(out),
        q(&args.pvc)
    );
    let shards = format!(
        "# Written by `estlab plan {exp} --shards {n} --kubernetes`: one shard per completion index.\napiVersion: batch/v1\nkind: Job\nmetadata:\n  name: estlab-{name}\nspec:\n  completionMode: Indexed\n  completions: {n}\n  parallelism: {n}\n  backoffLimitPerIndex: 2\n  template:\n    spec:\n      restartPolicy: Never\n      containers:\n        - name: shard\n          image: {image}\n          command: [{bin}]\n          args: [{args}]\n          env: [{{ name: ESTLAB_SHARDS, value: {nq} }}]\n          resources: {{ requests: {{ cpu: {cpu}, memory: {mem} }} }}\n{volume}",
        exp = args.experiment,
        n = args.shards,
        image = q(&args.image),
        bin = q(bin),
        args = list(&shard_args),
        nq = q(&args.shards.to_string()),
        cpu = q(&args.threads.to_string()),
        mem = q(&format!("{}i", args.mem.trim_end_matches('B'))),
    );
    let aggregate = format!(
        "# Written by `estlab plan {exp} --shards {n} --kubernetes`: apply once job/estlab-{name} is complete.\napiVersion: batch/v1\nkind: Job\nmetadata:\n  name: estlab-{name}-aggregate\nspec:\n  backoffLimit: 0\n  template:\n    spec:\n      restartPolicy: Never\n      containers:\n        - name: aggregate\n          image: {image}\n          command: [{bin}]\n          args: [{args}]\n{volume}",
        exp = args.experiment,
        n = args.shards,
        image = q(&args.image),
        bin = q(bin),
        args = list(&[
            "aggregate".into(),
            yaml.to_string(),
            "--out".into(),
            out.to_string(),
            "--quiet".into()
        ]),
    );
    (shards, aggregate)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args() -> PlanArgs {
        PlanArgs {
            experiment: "kick".into(),
            shards: 4,
            slurm: false,
            kubernetes: true,
            out: "/data/out".into(),
            runs: None,
            seed: Some(7),
            partition: None,
            time: None,
            mem: "2G".into(),
            threads: 2,
            record: super::super::experiment::Record::None,
            image: "estlab:1".into(),
            pvc: "claim".into(),
        }
    }

    #[test]
    fn the_indexed_job_names_the_shards_and_the_count() {
        let (shards, aggregate) = kubernetes(
            &args(),
            "kick",
            "/opt/estlab",
            "/src/experiments/kick.yaml",
            "/data/out",
            " --seed 7",
            "none",
        );
        let v: serde_yaml::Value = serde_yaml::from_str(&shards).unwrap();
        let spec = &v["spec"];
        assert_eq!(spec["completionMode"], "Indexed");
        assert_eq!(spec["completions"], 4);
        let c = &spec["template"]["spec"]["containers"][0];
        assert_eq!(c["command"][0], "/opt/estlab");
        assert_eq!(c["env"][0]["name"], "ESTLAB_SHARDS");
        assert_eq!(c["env"][0]["value"], "4");
        let a: Vec<&str> = c["args"]
            .as_sequence()
            .unwrap()
            .iter()
            .map(|x| x.as_str().unwrap())
            .collect();
        assert_eq!(
            a,
            [
                "experiment",
                "/src/experiments/kick.yaml",
                "--shard",
                "auto",
                "--out",
                "/data/out",
                "--threads",
                "2",
                "--record",
                "none",
                "--quiet",
                "--seed",
                "7"
            ]
        );
        let v: serde_yaml::Value = serde_yaml::from_str(&aggregate).unwrap();
        let c = &v["spec"]["template"]["spec"]["containers"][0];
        assert_eq!(c["args"][0], "aggregate");
        assert_eq!(
            v["spec"]["template"]["spec"]["volumes"][0]["persistentVolumeClaim"]["claimName"],
            "claim"
        );
    }

    #[test]
    fn shell_quoting_survives_quotes() {
        assert_eq!(sh("a b"), "'a b'");
        assert_eq!(sh("it's"), r"'it'\''s'");
    }
}
