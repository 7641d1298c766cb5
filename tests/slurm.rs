//! Studies on a cluster: `estlab plan kick --shards 4 --slurm` submitted to a
//! real (single-node) Slurm, a failed shard and its re-run, shards of two
//! configs refused; and, without Slurm, the scripts `plan` writes, read and run
//! as Slurm would run them.
//!
//! The test that needs a live Slurm (`sbatch` and a responding controller) is
//! `#[ignore]`d, so `cargo test` lists it as ignored instead of passing it
//! unseen. `.ci/run` starts Slurm (`tools/slurm/start.sh`), sets
//! `ESTLAB_REQUIRE_SLURM=1` and runs the ignored tests (`-- --ignored`): asked
//! for, the test fails when Slurm is not up, whether or not the variable is
//! set, and says which.

mod common;
use common::manifest_dir;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

fn estlab(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_estlab"))
        .current_dir(manifest_dir())
        .args(args)
        .output()
        .expect("the estlab binary runs")
}

fn ok(args: &[&str]) -> String {
    let out = estlab(args);
    assert!(
        out.status.success(),
        "estlab {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("estlab-slurm-{name}-{}", std::process::id()));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).unwrap();
    dir
}

/// The merged outputs that must not depend on how the runs were split.
const TABLES: [&str; 5] = [
    "data/kick/runs.parquet",
    "data/kick/metrics.parquet",
    "data/kick/consistency.parquet",
    "reports/kick/summary.csv",
    "reports/kick/paired.csv",
];

fn assert_same_tables(a: &Path, b: &Path, what: &str) {
    for f in TABLES {
        let (x, y) = (fs::read(a.join(f)), fs::read(b.join(f)));
        assert!(x.is_ok() && y.is_ok(), "{f} missing {what}");
        assert!(x.unwrap() == y.unwrap(), "{f} differs {what}");
    }
}

fn slurm_available() -> bool {
    Command::new("scontrol")
        .arg("ping")
        .output()
        .is_ok_and(|o| o.status.success() && String::from_utf8_lossy(&o.stdout).contains("UP"))
        && Command::new("sbatch").arg("--version").output().is_ok()
}

/// Runs `submit.sh [tasks]`; returns the aggregate job's id.
fn submit(script: &Path, tasks: Option<&str>) -> String {
    let mut c = Command::new("bash");
    c.arg(script);
    if let Some(t) = tasks {
        c.arg(t);
    }
    let out = c.output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{} failed:\n{text}\n{}",
        script.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let ids = text
        .lines()
        .find(|l| l.starts_with("array="))
        .unwrap_or_else(|| panic!("no job ids in:\n{text}"));
    let agg = ids.split("aggregate=").nth(1).unwrap().trim();
    assert!(agg.chars().all(|c| c.is_ascii_digit()), "{ids}");
    agg.to_string()
}

/// `JobState` of a job, as `scontrol` says it.
fn job_state(id: &str) -> String {
    let out = Command::new("scontrol")
        .args(["show", "job", id])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    text.split_whitespace()
        .find_map(|w| w.strip_prefix("JobState="))
        .unwrap_or("UNKNOWN")
        .to_string()
}

/// Waits until the job has ended; its final state.
fn wait(id: &str, limit: Duration) -> String {
    let t0 = Instant::now();
    loop {
        let s = job_state(id);
        if !matches!(
            s.as_str(),
            "PENDING" | "RUNNING" | "CONFIGURING" | "COMPLETING"
        ) {
            return s;
        }
        // A dependency that can never be met leaves the job pending for ever.
        let reason = Command::new("squeue")
            .args(["-h", "-j", id, "-o", "%r"])
            .output()
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
            .unwrap_or_default();
        if reason.contains("DependencyNeverSatisfied") {
            let _ = Command::new("scancel").arg(id).output();
            return "DEPENDENCY_NEVER_SATISFIED".into();
        }
        assert!(t0.elapsed() < limit, "job {id} still {s} after {limit:?}");
        std::thread::sleep(Duration::from_millis(500));
    }
}

#[test]
#[ignore = "needs a running Slurm (bash tools/slurm/start.sh); .ci/run starts one and runs it with --ignored"]
fn a_study_on_slurm_merges_to_the_single_machine_tables_and_recovers_from_a_failed_shard() {
    // Run only when asked for (`--ignored`): then a missing Slurm is a failure,
    // never a silent pass.
    assert!(
        slurm_available(),
        "Slurm is not up (ESTLAB_REQUIRE_SLURM={}): start it with `bash tools/slurm/start.sh`, \
         or leave this ignored test out (`--skip a_study_on_slurm`)",
        std::env::var("ESTLAB_REQUIRE_SLURM").unwrap_or_else(|_| "unset".into())
    );
    let dir = scratch("study");
    let (single, cluster) = (dir.join("single"), dir.join("cluster"));
    ok(&[
        "experiment",
        "kick",
        "--out",
        single.to_str().unwrap(),
        "--record",
        "none",
        "--quiet",
    ]);

    // The whole path: plan, submit, wait for the aggregate, compare.
    let c = cluster.to_str().unwrap();
    let printed = ok(&[
        "plan", "kick", "--shards", "4", "--slurm", "--out", c, "--record", "none",
    ]);
    let script = cluster.join("slurm/kick/submit.sh");
    assert!(printed.contains("submit.sh"), "{printed}");
    let array = fs::read_to_string(cluster.join("slurm/kick/array.sbatch")).unwrap();
    assert!(
        array.contains("#SBATCH --array=1-4") && array.contains("--shard auto"),
        "{array}"
    );
    let agg = submit(&script, None);
    assert_eq!(wait(&agg, Duration::from_secs(300)), "COMPLETED");
    assert_same_tables(&single, &cluster, "between one machine and 4 Slurm shards");
    for i in 1..=4 {
        let m =
            fs::read_to_string(cluster.join(format!("data/kick/shards/{i}-of-4/manifest.json")))
                .unwrap();
        assert!(
            m.contains("\"config_sha256\"") && m.contains(&format!("\"shard\": {i}")),
            "{m}"
        );
    }

    // A failed task: shard 3 cannot create its directory (a file is in the way).
    let faulty = dir.join("faulty");
    let f = faulty.to_str().unwrap();
    ok(&[
        "plan", "kick", "--shards", "4", "--slurm", "--out", f, "--record", "none",
    ]);
    let shards = faulty.join("data/kick/shards");
    fs::create_dir_all(&shards).unwrap();
    fs::write(shards.join("3-of-4"), "in the way").unwrap();
    let agg = submit(&faulty.join("slurm/kick/submit.sh"), None);
    assert_eq!(
        wait(&agg, Duration::from_secs(300)),
        "DEPENDENCY_NEVER_SATISFIED"
    );
    let refused = estlab(&["aggregate", "kick", "--out", f]);
    assert_eq!(refused.status.code(), Some(2));
    let msg = String::from_utf8_lossy(&refused.stderr).into_owned();
    assert!(msg.contains("shard 3/4"), "{msg}");
    let rerun = msg
        .lines()
        .map(str::trim)
        .find(|l| l.starts_with("bash ") && l.ends_with(" 3"))
        .unwrap_or_else(|| panic!("no Slurm re-run command in:\n{msg}"))
        .to_string();
    fs::remove_file(shards.join("3-of-4")).unwrap();
    // The exact printed command: it re-runs shard 3 and the aggregate after it.
    let script = rerun.trim_start_matches("bash ").trim_end_matches(" 3");
    let agg = submit(Path::new(script), Some("3"));
    assert_eq!(wait(&agg, Duration::from_secs(300)), "COMPLETED");
    assert_same_tables(&single, &faulty, "after re-running the failed shard");

    // A shard that ran twice (identical manifest) is accepted.
    let before = fs::read(shards.join("2-of-4/manifest.json")).unwrap();
    let agg = submit(&faulty.join("slurm/kick/submit.sh"), Some("2"));
    assert_eq!(wait(&agg, Duration::from_secs(300)), "COMPLETED");
    assert_eq!(
        before,
        fs::read(shards.join("2-of-4/manifest.json")).unwrap()
    );
    assert_same_tables(&single, &faulty, "after a shard ran twice");
    let _ = fs::remove_dir_all(&dir);
}

#[test]
fn shards_of_two_configs_are_refused_by_name() {
    // No Slurm needed: `--shard I/N` by hand, shard 2 with another seed.
    let dir = scratch("mixed");
    let d = dir.to_str().unwrap();
    for (i, seed) in [(1, "1"), (2, "2")] {
        ok(&[
            "experiment",
            "kick",
            "--runs",
            "4",
            "--seed",
            seed,
            "--shard",
            &format!("{i}/2"),
            "--out",
            d,
            "--record",
            "none",
            "--quiet",
        ]);
    }
    let out = estlab(&["aggregate", "kick", "--out", d]);
    assert_eq!(out.status.code(), Some(2));
    let msg = String::from_utf8_lossy(&out.stderr);
    assert!(msg.contains("different configs"), "{msg}");
    assert!(
        msg.contains("1-of-2/manifest.json") && msg.contains("2-of-2/manifest.json"),
        "{msg}"
    );
    // The outputs of an earlier merge are untouched: there are none.
    assert!(!dir.join("reports/kick/summary.csv").exists());

    // A missing shard is listed with the command that runs it.
    fs::remove_dir_all(dir.join("data/kick/shards/2-of-2")).unwrap();
    let out = estlab(&["aggregate", "kick", "--out", d]);
    assert_eq!(out.status.code(), Some(2));
    let msg = String::from_utf8_lossy(&out.stderr);
    assert!(msg.contains("shard 2/2: missing"), "{msg}");
    assert!(msg.contains("--shard 2/2 --runs 4 --seed 1"), "{msg}");
    // A shard whose runs.parquet was damaged after it finished is incomplete.
    ok(&[
        "experiment",
        "kick",
        "--runs",
        "4",
        "--seed",
        "1",
        "--shard",
        "2/2",
        "--out",
        d,
        "--record",
        "none",
        "--quiet",
    ]);
    let p = dir.join("data/kick/shards/2-of-2/runs.parquet");
    let mut bytes = fs::read(&p).unwrap();
    bytes.truncate(bytes.len() / 2);
    fs::write(&p, bytes).unwrap();
    let out = estlab(&["aggregate", "kick", "--out", d]);
    assert_eq!(out.status.code(), Some(2));
    let msg = String::from_utf8_lossy(&out.stderr);
    assert!(
        msg.contains("shard 2/2: incomplete") && msg.contains("the manifest says"),
        "{msg}"
    );
    let _ = fs::remove_dir_all(&dir);
}

/// Runs a planned script with `bash` and `args`, with no Slurm or shard
/// variable inherited and `env` set (`SLURM_ARRAY_TASK_ID` for an array task
/// as Slurm would start it, `PATH`).
fn run_script(script: &Path, args: &[&str], env: &[(&str, String)]) -> Output {
    let mut c = Command::new("bash");
    c.arg(script).args(args).current_dir(manifest_dir());
    for (k, _) in std::env::vars() {
        if k.starts_with("SLURM_") || k == "ESTLAB_SHARDS" || k == "JOB_COMPLETION_INDEX" {
            c.env_remove(k);
        }
    }
    c.envs(env.iter().map(|(k, v)| (k, v)));
    let out = c.output().unwrap();
    assert!(
        out.status.success(),
        "bash {} {args:?} ({env:?}) failed:\n{}{}",
        script.display(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// The lines of a batch script up to its first command: `sbatch` reads
/// `#SBATCH` directives only there, so none may come after it.
fn directives(script: &str) -> Vec<&str> {
    let first_command = script
        .lines()
        .position(|l| !l.starts_with('#'))
        .unwrap_or(0);
    let lines: Vec<&str> = script.lines().collect();
    let (head, body) = lines.split_at(first_command);
    assert!(
        body.iter().all(|l| !l.contains("#SBATCH")),
        "an #SBATCH line after the first command is ignored by sbatch:\n{script}"
    );
    head.iter()
        .filter(|l| l.starts_with("#SBATCH "))
        .copied()
        .collect()
}

/// Without Slurm: `estlab plan --slurm` writes the array of the asked size with
/// every flag as a directive, a shard command with the overrides and absolute
/// paths, an aggregate script and a submit script that chains the two; run with
/// `bash` as the array's tasks, the scripts give the single machine's tables.
#[test]
fn planned_slurm_scripts_name_the_shards_and_run_them_without_slurm() {
    let dir = scratch("plan").canonicalize().unwrap();
    let (single, out) = (dir.join("single"), dir.join("cluster"));
    let o = out.to_str().unwrap();
    let printed = ok(&[
        "plan",
        "kick",
        "--shards",
        "3",
        "--slurm",
        "--out",
        o,
        "--runs",
        "6",
        "--seed",
        "11",
        "--partition",
        "debug",
        "--time",
        "00:20:00",
        "--mem",
        "3G",
        "--threads",
        "1",
        "--record",
        "none",
    ]);
    let here = out.join("slurm/kick");
    let logs = here.join("logs");
    assert!(logs.is_dir(), "no logs directory {}", logs.display());
    let bin = Path::new(env!("CARGO_BIN_EXE_estlab"))
        .canonicalize()
        .unwrap();
    let yaml = manifest_dir()
        .join("experiments/kick.yaml")
        .canonicalize()
        .unwrap();
    let q = |p: &Path| format!("'{}'", p.display());
    assert!(
        printed.contains(&format!("run: bash {}", here.join("submit.sh").display())),
        "{printed}"
    );

    let array = fs::read_to_string(here.join("array.sbatch")).unwrap();
    assert!(array.starts_with("#!/bin/bash\n"), "{array}");
    let mut got = directives(&array);
    got.sort_unstable();
    let logs_s = logs.display().to_string();
    let mut want = vec![
        "#SBATCH --job-name=estlab-kick".to_string(),
        "#SBATCH --array=1-3".into(),
        "#SBATCH --cpus-per-task=1".into(),
        "#SBATCH --time=00:20:00".into(),
        "#SBATCH --mem=3G".into(),
        "#SBATCH --partition=debug".into(),
        format!("#SBATCH --output={logs_s}/%x-%A_%a.out"),
    ];
    want.sort_unstable();
    assert_eq!(got, want, "{array}");
    // The task id is the shard number: ESTLAB_SHARDS is the array's size.
    assert!(array.contains("\nexport ESTLAB_SHARDS=3\n"), "{array}");
    let shard_cmd = format!(
        "exec {} experiment {} --shard auto --out {} --threads 1 --record none --runs 6 --seed 11 --quiet",
        q(&bin),
        q(&yaml),
        q(&out)
    );
    assert_eq!(
        array.lines().last(),
        Some(shard_cmd.as_str()),
        "the last line of array.sbatch is its only command:\n{array}"
    );

    let aggregate = fs::read_to_string(here.join("aggregate.sbatch")).unwrap();
    let mut got = directives(&aggregate);
    got.sort_unstable();
    let mut want = vec![
        "#SBATCH --job-name=estlab-kick-aggregate".to_string(),
        "#SBATCH --cpus-per-task=1".into(),
        "#SBATCH --time=01:00:00".into(),
        "#SBATCH --mem=3G".into(),
        "#SBATCH --partition=debug".into(),
        format!("#SBATCH --output={logs_s}/%x-%j.out"),
    ];
    want.sort_unstable();
    assert_eq!(got, want, "{aggregate}");
    assert_eq!(
        aggregate.lines().last(),
        Some(
            format!(
                "exec {} aggregate {} --out {} --quiet",
                q(&bin),
                q(&yaml),
                q(&out)
            )
            .as_str()
        ),
        "{aggregate}"
    );

    // submit.sh against a stand-in `sbatch` that logs its arguments and answers
    // as `sbatch --parsable` does (`<id>;<cluster>`).
    use std::os::unix::fs::PermissionsExt as _;
    let submit = here.join("submit.sh");
    let mode = fs::metadata(&submit).unwrap().permissions().mode();
    assert_eq!(mode & 0o111, 0o111, "submit.sh is not executable: {mode:o}");
    let fake = dir.join("fake-bin");
    fs::create_dir_all(&fake).unwrap();
    let calls = dir.join("sbatch-calls");
    fs::write(
        fake.join("sbatch"),
        format!(
            "#!/bin/bash\nn=$(( $(cat '{0}.n' 2>/dev/null || echo 100) + 1 ))\necho $n > '{0}.n'\necho \"$*\" >> '{0}'\necho \"$n;test\"\n",
            calls.display()
        ),
    )
    .unwrap();
    fs::set_permissions(fake.join("sbatch"), fs::Permissions::from_mode(0o755)).unwrap();
    let path = [(
        "PATH",
        format!(
            "{}:{}",
            fake.display(),
            std::env::var("PATH").unwrap_or_default()
        ),
    )];
    let (a, g) = (here.join("array.sbatch"), here.join("aggregate.sbatch"));
    let (a, g) = (a.display(), g.display());
    let text = String::from_utf8(run_script(&submit, &[], &path).stdout).unwrap();
    assert!(text.contains("array=101 aggregate=102"), "{text}");
    assert_eq!(
        fs::read_to_string(&calls).unwrap(),
        format!("--parsable {a}\n--parsable --dependency=afterok:101 {g}\n"),
        "submit.sh submits the whole array, then the aggregate after it"
    );
    fs::write(&calls, "").unwrap();
    let text = String::from_utf8(run_script(&submit, &["2,3"], &path).stdout).unwrap();
    assert!(text.contains("array=103 aggregate=104"), "{text}");
    assert_eq!(
        fs::read_to_string(&calls).unwrap(),
        format!("--parsable --array=2,3 {a}\n--parsable --dependency=afterok:103 {g}\n"),
        "re-running shards 2 and 3 submits only those tasks, and the aggregate after them"
    );

    // The array's tasks and then the aggregate, run by hand as Slurm runs
    // them, merge to the tables of one machine with the same runs and seed.
    for task in 1..=3 {
        run_script(
            &here.join("array.sbatch"),
            &[],
            &[("SLURM_ARRAY_TASK_ID", task.to_string())],
        );
        assert!(
            out.join(format!("data/kick/shards/{task}-of-3/manifest.json"))
                .is_file(),
            "task {task} wrote no shard {task}-of-3"
        );
    }
    run_script(&here.join("aggregate.sbatch"), &[], &[]);
    ok(&[
        "experiment",
        "kick",
        "--runs",
        "6",
        "--seed",
        "11",
        "--out",
        single.to_str().unwrap(),
        "--record",
        "none",
        "--quiet",
    ]);
    assert_same_tables(
        &single,
        &out,
        "between one machine and the planned scripts run by hand",
    );
    let _ = fs::remove_dir_all(&dir);
}
