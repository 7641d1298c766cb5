//! Studies on a cluster: `estlab plan kick --shards 4 --slurm` submitted to a
//! real (single-node) Slurm, a failed shard and its re-run, shards of two
//! configs refused. Without Slurm (`sbatch` and a responding controller) the
//! Slurm test says that it is skipped, unless `ESTLAB_REQUIRE_SLURM=1` (set by
//! `.ci/run`, which starts Slurm with `tools/slurm/start.sh`), when it fails.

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
fn a_study_on_slurm_merges_to_the_single_machine_tables_and_recovers_from_a_failed_shard() {
    if !slurm_available() {
        assert!(
            std::env::var("ESTLAB_REQUIRE_SLURM").is_err(),
            "ESTLAB_REQUIRE_SLURM is set but Slurm is not up (start it: bash tools/slurm/start.sh)"
        );
        println!("skipped: no Slurm here (start one with `bash tools/slurm/start.sh`)");
        return;
    }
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
