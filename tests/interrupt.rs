//! Interruptions and concurrency: Ctrl-C or SIGTERM mid-experiment keeps the
//! previous outputs byte for byte and leaves no temporary file; two experiments
//! on one folder do not corrupt each other. Event-driven: the signal is sent
//! once the experiment has staged its first file, and each experiment runs on
//! one thread, so the tests do not depend on the machine's speed or load.

#[path = "common/child.rs"]
mod child;
use child::wait_or_kill;
use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const FILE: &str = r#"
description: interruption test
runs: 4
duration_s: 2.0
scenarios:
  - name: kick
    events:
      - kick: { t: 1.0, delta_omega: 2.2 }
"#;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("estlab-int-{name}-{}", std::process::id()));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).unwrap();
    dir
}

/// Every file below `dir` with its bytes.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.file_name().is_some_and(|n| n != ".estlab.lock") {
                out.insert(
                    p.strip_prefix(dir).unwrap().to_path_buf(),
                    fs::read(&p).unwrap(),
                );
            }
        }
    }
    out
}

/// Whether a staged (temporary) output file exists below `dir`.
fn staged(dir: &Path) -> bool {
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if p
                .file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with(".estlab-tmp-"))
            {
                return true;
            }
        }
    }
    false
}

/// Polls `ready` until it holds; fails (and kills `child`) if the child exits
/// first or nothing happens for a minute (a hang, not a timing assumption).
fn wait_for(ready: impl Fn() -> bool, child: &mut Child, what: &str) {
    let deadline = Instant::now() + Duration::from_secs(60);
    while !ready() {
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the experiment ended ({status}) before {what} appeared");
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("no {what} within a minute");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn estlab(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_estlab"));
    c.args(args);
    c
}

fn interrupt_with(signal: &str) {
    let dir = scratch(signal);
    let file = dir.join("int.yaml");
    fs::write(&file, FILE).unwrap();
    let (f, out) = (file.to_str().unwrap(), dir.join("out"));
    let o = out.to_str().unwrap();
    assert!(
        estlab(&["experiment", f, "--out", o, "--quiet"])
            .status()
            .unwrap()
            .success()
    );
    let before = snapshot(&out);
    assert!(
        before.keys().any(|p| p.ends_with("runs.parquet"))
            && before
                .keys()
                .any(|p| p.extension().is_some_and(|e| e == "rrd"))
    );

    // A long run of the same experiment into the same folder, signalled once
    // it is under way: when its first staged file exists (no sleep, no timing).
    let mut child = estlab(&[
        "experiment",
        f,
        "--out",
        o,
        "--runs",
        "200000",
        "--quiet",
        "--threads",
        "1",
    ])
    .stderr(Stdio::piped())
    .spawn()
    .unwrap();
    wait_for(|| staged(&out), &mut child, "its first staged file");
    assert!(
        Command::new("kill")
            .args([signal, &child.id().to_string()])
            .status()
            .unwrap()
            .success()
    );
    let status = wait_or_kill(
        &mut child,
        Duration::from_secs(60),
        &format!("the run sent {signal}"),
    );
    let mut stderr = String::new();
    std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut stderr).unwrap();
    assert_eq!(status.code(), Some(130), "{signal}: {stderr}");
    assert!(
        stderr.contains("interrupted") && stderr.contains("untouched"),
        "{stderr}"
    );
    let after = snapshot(&out);
    assert_eq!(
        before.keys().collect::<Vec<_>>(),
        after.keys().collect::<Vec<_>>(),
        "{signal}: files added or removed"
    );
    assert!(before == after, "{signal}: previous outputs changed");
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn ctrl_c_keeps_previous_outputs_intact() {
    interrupt_with("-INT");
}

#[test]
fn sigterm_keeps_previous_outputs_intact() {
    interrupt_with("-TERM");
}

#[test]
fn two_experiments_on_one_folder_do_not_corrupt_each_other() {
    let dir = scratch("concurrent");
    let file = dir.join("conc.yaml");
    fs::write(&file, FILE).unwrap();
    let (f, out) = (file.to_str().unwrap(), dir.join("out"));
    let o = out.to_str().unwrap();
    let a = estlab(&[
        "experiment",
        f,
        "--out",
        o,
        "--seed",
        "1000",
        "--runs",
        "40",
        "--quiet",
        "--record",
        "first",
        "--threads",
        "1",
    ])
    .spawn()
    .unwrap();
    let b = estlab(&[
        "experiment",
        f,
        "--out",
        o,
        "--seed",
        "5000",
        "--runs",
        "40",
        "--quiet",
        "--record",
        "first",
        "--threads",
        "1",
    ])
    .spawn()
    .unwrap();
    for mut c in [a, b] {
        assert!(c.wait().unwrap().success());
    }
    // Whichever committed last, every table comes from that one run.
    let read =
        |p: &str| polars_io::prelude::ParquetReader::new(fs::File::open(out.join(p)).unwrap());
    use polars_io::prelude::SerReader;
    let seeds = |p: &str| -> Vec<u64> {
        let df = read(p).finish().unwrap();
        let mut v: Vec<u64> = df
            .column("seed")
            .unwrap()
            .u64()
            .unwrap()
            .iter()
            .flatten()
            .collect();
        v.sort();
        v.dedup();
        v
    };
    let runs = seeds("data/conc/runs.parquet");
    assert_eq!(runs, seeds("data/conc/metrics.parquet"));
    assert!(
        runs == (1000..1040).collect::<Vec<_>>() || runs == (5000..5040).collect::<Vec<_>>(),
        "mixed seeds: {runs:?}"
    );
    let summary = fs::read_to_string(out.join("reports/conc/summary.md")).unwrap();
    assert!(
        summary.contains(&format!("seed {}", runs[0])),
        "summary.md from another run"
    );
    let temps: Vec<_> = snapshot(&out)
        .into_keys()
        .filter(|p| p.to_string_lossy().contains(".estlab-tmp-"))
        .collect();
    assert!(temps.is_empty(), "temporary files left: {temps:?}");
    fs::remove_dir_all(&dir).unwrap();
}
