//! Recordings read back by an independent reader: the pinned `rerun-sdk`
//! Python package (`rerun.experimental.RrdReader`) and `rerun rrd verify`.
//!
//! The test needs that package and the `rerun` CLI, so the README's test
//! command lists it as ignored, with the reason; `.ci/run` installs both and
//! runs it (`-- --ignored`). Run by hand without them, it fails saying what
//! to install.

mod common;
use common::manifest_dir;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

const SMALL: &str = r#"
description: Two scenarios, three runs, for the recording tests.
runs: 3
seed: 40
duration_s: 2.0
estimators: [ekf-analytic, ekf-fd, ukf, naive-diff, ekf-sage-husa, imm]
scenarios:
  - name: kick
    events:
      - kick: { t: 1.0, delta_omega: 2.2 }
  - name: blind
    events:
      - dropout: { start: 0.5, end: 1.2 }
"#;

/// Fails with what to install when the reader or the CLI is missing.
fn require_reader() {
    let python = Command::new("python3")
        .args([
            "-c",
            "import rerun, rerun.experimental; assert rerun.__version__ == '0.36.3'",
        ])
        .output()
        .is_ok_and(|o| o.status.success());
    let cli = Command::new("rerun")
        .arg("--version")
        .env("RERUN_ANALYTICS", "false")
        .output()
        .is_ok_and(|o| o.status.success() && String::from_utf8_lossy(&o.stdout).contains("0.36.3"));
    assert!(
        python && cli,
        "the recording test needs rerun-sdk 0.36.3 (Python module {}, `rerun` CLI {}): pip install \"rerun-sdk[catalog]==0.36.3\"",
        if python { "found" } else { "missing" },
        if cli { "found" } else { "missing" },
    );
}

fn run(dir: &Path, out: &Path) {
    let file = dir.join("rec-small.yaml");
    fs::write(&file, SMALL).unwrap();
    let status = Command::new(env!("CARGO_BIN_EXE_estlab"))
        .args([
            "experiment",
            file.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--quiet",
            "--record",
            "all",
        ])
        .status()
        .unwrap();
    assert!(status.success());
}

fn python(args: &[&str]) {
    let script = manifest_dir().join("tests/read_rrd.py");
    let out = Command::new("python3")
        .arg(script)
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "read_rrd.py {args:?} failed:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
#[ignore = "needs the rerun-sdk 0.36.3 reader: pip install \"rerun-sdk[catalog]==0.36.3\", then cargo test --workspace --release -- --ignored"]
fn recordings_read_back_match_the_parquet_data_and_are_reproducible() {
    require_reader();
    let dir: PathBuf = std::env::temp_dir().join(format!("estlab-rec-{}", std::process::id()));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).unwrap();
    let (a, b) = (dir.join("a"), dir.join("b"));
    run(&dir, &a);
    run(&dir, &b);
    let reports = a.join("reports/rec-small");
    let runs = a.join("data/rec-small/runs.parquet");
    python(&[
        "check",
        reports.to_str().unwrap(),
        runs.to_str().unwrap(),
        "rec-small",
        "5",
    ]);
    python(&[
        "compare",
        reports.to_str().unwrap(),
        b.join("reports/rec-small").to_str().unwrap(),
    ]);
    let mut files: Vec<PathBuf> = fs::read_dir(reports.join("recordings"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.push(reports.join("summary.rrd"));
    assert_eq!(files.len(), 2 * 3 + 1);
    let verify = Command::new("rerun")
        .arg("rrd")
        .arg("verify")
        // With its defaults: the footer and its manifests are checked too.
        .args(&files)
        .env("RERUN_ANALYTICS", "false")
        .output()
        .unwrap();
    assert!(
        verify.status.success(),
        "rerun rrd verify failed: {}",
        String::from_utf8_lossy(&verify.stderr)
    );
    fs::remove_dir_all(&dir).unwrap();
}
