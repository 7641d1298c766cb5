//! The real binary, end to end, on a small kick experiment.

#[path = "common/child.rs"]
mod child;
use child::wait_or_kill;
use polars_core::prelude::*;

use polars_io::prelude::*;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const SMALL_KICK: &str = r#"
description: A small kick experiment for the integration tests.
runs: 4
seed: 77
duration_s: 3.0
scenarios:
  - name: kick
    events:
      - kick: { t: 1.5, delta_omega: 2.2 }
"#;

fn estlab(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_estlab"))
        .args(args)
        .output()
        .expect("the estlab binary runs")
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("estlab-cli-{name}-{}", std::process::id()));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).unwrap();
    dir
}

/// metrics.parquet and consistency.parquet of two output roots hold equal rows.
fn same_tables(a: &Path, b: &Path, what: &str) {
    for f in [
        "data/small-kick/metrics.parquet",
        "data/small-kick/consistency.parquet",
    ] {
        assert!(
            read(&a.join(f)).equals_missing(&read(&b.join(f))),
            "{f} differs {what}"
        );
    }
}

fn run_ok(args: &[&str]) {
    let out = estlab(args);
    assert!(
        out.status.success(),
        "estlab {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// `estlab experiment FILE --out OUT --record none --quiet` and `extra`, which
/// must succeed.
fn run_unrecorded(file: &Path, out: &Path, extra: &[&str]) {
    let (f, o) = (file.to_str().unwrap(), out.to_str().unwrap());
    let mut args = vec!["experiment", f, "--out", o, "--record", "none", "--quiet"];
    args.extend_from_slice(extra);
    run_ok(&args);
}

fn read(path: &Path) -> DataFrame {
    ParquetReader::new(fs::File::open(path).unwrap())
        .finish()
        .unwrap()
}

fn experiment_file(dir: &Path) -> PathBuf {
    let p = dir.join("small-kick.yaml");
    fs::write(&p, SMALL_KICK).unwrap();
    p
}

#[test]
fn kick_outputs_have_the_contracted_shape_and_are_reproducible() {
    let dir = scratch("shape");
    let file = experiment_file(&dir);
    let file = file.to_str().unwrap();
    let one = dir.join("one");
    let two = dir.join("two");
    run_ok(&[
        "experiment",
        file,
        "--out",
        one.to_str().unwrap(),
        "--threads",
        "1",
        "--quiet",
        "--record",
        "none",
    ]);
    run_ok(&[
        "experiment",
        file,
        "--out",
        two.to_str().unwrap(),
        "--threads",
        "2",
        "--quiet",
        "--record",
        "none",
    ]);

    let runs = read(&one.join("data/small-kick/runs.parquet"));
    let expected = [
        "experiment",
        "scenario",
        "estimator",
        "seed",
        "step",
        "t",
        "theta_true",
        "omega_true",
        "z",
        "u_cmd",
        "u",
        "theta_hat",
        "omega_hat",
        "p_tt",
        "p_to",
        "p_oo",
        "nees",
        "nis",
        "status",
    ];
    let names: Vec<String> = runs
        .get_column_names()
        .iter()
        .map(|s| s.to_string())
        .collect();
    assert_eq!(&names[..expected.len()], &expected[..], "column order");
    // 4 runs × 4 estimators × 150 steps.
    assert_eq!(runs.height(), 4 * 4 * 150);
    let step = runs.column("step").unwrap().u64().unwrap().clone();
    let z = runs.column("z").unwrap().f64().unwrap().clone();
    for (k, z) in step.iter().zip(z.iter()) {
        assert_eq!(z.is_some(), k.unwrap() % 5 == 0, "z on step {k:?}");
    }
    let nis = runs.column("nis").unwrap().f64().unwrap().clone();
    assert_eq!(
        nis.null_count(),
        z.null_count(),
        "NIS exactly on update steps"
    );
    let u = runs.column("u").unwrap().f64().unwrap().clone();
    assert!(
        u.iter().all(|u| u.unwrap().abs() <= 15.0),
        "applied torque within the limit"
    );
    let status = runs.column("status").unwrap().str().unwrap().clone();
    assert!(status.iter().all(|s| s == Some("ok")));

    // Bit-identical for 1 and 2 threads, every table.
    let other = read(&two.join("data/small-kick/runs.parquet"));
    assert!(
        runs.equals_missing(&other),
        "runs.parquet differs between 1 and 2 threads"
    );
    same_tables(&one, &two, "between 1 and 2 threads");
    for f in [
        "reports/small-kick/summary.csv",
        "reports/small-kick/paired.csv",
        "reports/small-kick/summary.md",
    ] {
        assert_eq!(
            fs::read(one.join(f)).unwrap(),
            fs::read(two.join(f)).unwrap(),
            "{f} differs between 1 and 2 threads"
        );
    }
    let metrics = read(&one.join("data/small-kick/metrics.parquet"));
    assert_eq!(metrics.height(), 4 * 4);

    // Shards + aggregate give the same rows and tables.
    let sharded = dir.join("sharded");
    let s = sharded.to_str().unwrap();
    run_ok(&[
        "experiment",
        file,
        "--out",
        s,
        "--shard",
        "1/2",
        "--quiet",
        "--record",
        "none",
    ]);
    run_ok(&[
        "experiment",
        file,
        "--out",
        s,
        "--shard",
        "2/2",
        "--quiet",
        "--record",
        "none",
    ]);
    run_ok(&["aggregate", file, "--out", s, "--quiet"]);
    assert!(
        runs.equals_missing(&read(&sharded.join("data/small-kick/runs.parquet"))),
        "sharded runs.parquet differs"
    );
    same_tables(&one, &sharded, "after sharding");
    assert_eq!(
        fs::read(one.join("reports/small-kick/summary.csv")).unwrap(),
        fs::read(sharded.join("reports/small-kick/summary.csv")).unwrap(),
        "summary.csv differs after sharding"
    );
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn summary_has_the_required_columns_and_a_verdict() {
    let dir = scratch("summary");
    let file = experiment_file(&dir);
    let out = dir.join("out");
    run_ok(&[
        "experiment",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
        "--record",
        "none",
    ]);
    let csv = fs::read_to_string(out.join("reports/small-kick/summary.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let required = [
        "scenario",
        "estimator",
        "runs",
        "rmse_theta",
        "rmse_omega",
        "anees",
        "anees_band_lo",
        "anees_band_hi",
        "anees_in_band_share",
        "anis",
        "anis_band_lo",
        "anis_band_hi",
        "anis_in_band_share",
        "diverged",
    ];
    assert_eq!(&header[..required.len()], &required[..]);
    assert_eq!(
        csv.lines().count(),
        1 + 4,
        "one row per (scenario, estimator)"
    );
    let md = fs::read_to_string(out.join("reports/small-kick/summary.md")).unwrap();
    let verdict = md.find("## Verdict").unwrap();
    let tables = md.find("## Tables").unwrap();
    let reproduce = md.find("## Reproduce").unwrap();
    assert!(
        verdict < tables && tables < reproduce,
        "verdict first, then tables, then how to reproduce"
    );
    for plot in [
        "anees_kick.svg",
        "omega_error_kick.svg",
        "rmse_omega_kick.svg",
    ] {
        assert!(md.contains(plot), "summary links {plot}");
        let svg = fs::read_to_string(out.join("reports/small-kick").join(plot)).unwrap();
        // Every plotters SVG starts with a background rect, so a rect proves
        // nothing: the bar plot draws one bar (a filled rect after the
        // background) per estimator. The time plots' axes, ticks and legend
        // keys are two-point polylines; each estimator's data is one line with
        // a point per step (150: 3 s at 50 Hz). crates/tables/tests/plots.rs
        // checks their colours and extent.
        let drawn = if plot.starts_with("rmse") {
            svg.matches("<rect ").count() - 1
        } else {
            svg.split("<polyline ")
                .skip(1)
                .filter(|p| {
                    let points = p.split("points=\"").nth(1).unwrap_or("");
                    let points = &points[..points.find('"').unwrap_or(0)];
                    points.split_whitespace().count() == 150
                })
                .count()
        };
        assert_eq!(drawn, 4, "{plot} draws {drawn} series for 4 estimators");
        let png = out
            .join("reports/small-kick")
            .join(plot.replace(".svg", ".png"));
        assert!(
            fs::read(&png).is_ok_and(|b| b.starts_with(b"\x89PNG")),
            "no PNG beside {plot}"
        );
    }
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_input_exits_2_and_names_the_file_and_field() {
    let dir = scratch("bad");
    let bad = dir.join("bad.yaml");
    fs::write(
        &bad,
        "description: x\nrates:\n  sensor_hz: 7\nscenarios:\n  - name: a\n",
    )
    .unwrap();
    let out = estlab(&["validate", bad.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(
            "bad.yaml:3:3: rates.sensor_hz: 7 Hz does not divide the filter rate of 50 Hz"
        ),
        "{err}"
    );
    let out = estlab(&["experiment", "no-such-experiment"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no experiment `no-such-experiment`"));
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn list_marks_invalid_files_instead_of_failing() {
    let dir = scratch("list");
    fs::write(dir.join("good.yaml"), SMALL_KICK).unwrap();
    fs::write(
        dir.join("broken.yaml"),
        "description: x\nestimater: []\nscenarios: []\n",
    )
    .unwrap();
    let out = estlab(&["list", "--dir", dir.to_str().unwrap()]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("good")
            && text.contains("4 runs, 1 scenario(s), 4 estimators — A small kick experiment"),
        "{text}"
    );
    assert!(
        text.contains("broken")
            && text.contains("INVALID:")
            && text.contains("unknown field `estimater`"),
        "{text}"
    );
    let out = estlab(&["validate", dir.join("good.yaml").to_str().unwrap()]);
    assert!(out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stdout)
            .contains("4 runs × 1 scenario(s) × 4 estimators × 150 steps = 2400 rows")
    );
    fs::remove_dir_all(&dir).unwrap();
}

/// `--live` with no viewer to start or reach writes what a run without it
/// writes, says so, and ends. (Before, the process hung for good at the end of
/// the first live recording: the SDK's gRPC sink never let its stream close.)
#[test]
fn live_without_a_viewer_writes_the_files_and_ends() {
    let dir = scratch("live");
    let file = experiment_file(&dir);
    let (plain, live) = (dir.join("plain"), dir.join("live"));
    run_ok(&[
        "experiment",
        file.to_str().unwrap(),
        "--out",
        plain.to_str().unwrap(),
        "--quiet",
    ]);
    let empty = dir.join("empty-path");
    fs::create_dir_all(&empty).unwrap();
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_estlab"))
        .args([
            "experiment",
            file.to_str().unwrap(),
            "--out",
            live.to_str().unwrap(),
            "--quiet",
            "--live",
        ])
        .env("PATH", &empty)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // A hang is what this test is about: give it a minute, then fail.
    let status = wait_or_kill(
        &mut child,
        std::time::Duration::from_secs(60),
        "estlab --live without a viewer",
    );
    let mut stderr = String::new();
    std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut stderr).unwrap();
    assert!(status.success(), "{stderr}");
    assert!(
        stderr.contains("writing the recordings to their files only"),
        "{stderr}"
    );
    for f in [
        "data/small-kick/runs.parquet",
        "reports/small-kick/summary.md",
        "reports/small-kick/summary.csv",
    ] {
        assert_eq!(
            fs::read(plain.join(f)).unwrap(),
            fs::read(live.join(f)).unwrap(),
            "{f} differs with --live"
        );
    }
    let names = |d: &Path| -> Vec<String> {
        let mut v: Vec<String> = fs::read_dir(d.join("reports/small-kick/recordings"))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    };
    assert_eq!(names(&plain), names(&live));
    fs::remove_dir_all(&dir).unwrap();
}

/// `aggregate` with nothing to aggregate, and with shards planned for
/// different run counts: exit 2, an error naming the folder or both
/// manifests and their run counts, and no tables written.
#[test]
fn aggregate_refuses_nothing_and_mixed_run_counts() {
    let dir = scratch("aggregate");
    let file = experiment_file(&dir);
    let f = file.to_str().unwrap();
    let out = dir.join("out");
    let o = out.to_str().unwrap();
    let nothing = estlab(&["aggregate", f, "--out", o]);
    assert_eq!(nothing.status.code(), Some(2));
    let msg = String::from_utf8_lossy(&nothing.stderr);
    assert!(
        msg.contains("nothing to aggregate") && msg.contains("--shard I/N"),
        "{msg}"
    );
    for (shard, runs) in [("1/2", "4"), ("2/2", "6")] {
        run_ok(&[
            "experiment",
            f,
            "--out",
            o,
            "--runs",
            runs,
            "--shard",
            shard,
            "--record",
            "none",
            "--quiet",
        ]);
    }
    let mixed = estlab(&["aggregate", f, "--out", o]);
    assert_eq!(mixed.status.code(), Some(2));
    let msg = String::from_utf8_lossy(&mixed.stderr);
    assert!(
        msg.contains("1-of-2/manifest.json")
            && msg.contains("2-of-2/manifest.json")
            && msg.contains("for 4 runs")
            && msg.contains("for 6 runs"),
        "{msg}"
    );
    assert!(!out.join("reports/small-kick/summary.csv").exists());
    assert!(!out.join("data/small-kick/runs.parquet").exists());
    fs::remove_dir_all(&dir).unwrap();
}

/// The other branches of `aggregate` (each with its exit code and message):
/// shards of two splits, a shard whose manifest names another shard, the
/// experiment edited after its shards ran, a replay (refused), a whole
/// runs.parquet aggregated again (the same summary), and a shard with no runs
/// (the same summary as the unsharded run).
#[test]
fn aggregate_branches_refuse_or_reproduce() {
    let dir = scratch("aggregate-branches");
    let file = experiment_file(&dir);
    let f = file.to_str().unwrap();
    let shard = |out: &Path, runs: &str, shard: &str| {
        run_unrecorded(&file, out, &["--runs", runs, "--shard", shard]);
    };
    let refused = |out: &Path, exp: &str, want: &[&str]| {
        let run = estlab(&["aggregate", exp, "--out", out.to_str().unwrap(), "--quiet"]);
        let msg = String::from_utf8_lossy(&run.stderr);
        assert_eq!(run.status.code(), Some(2), "{msg}");
        for w in want {
            assert!(msg.contains(w), "`{w}` not in: {msg}");
        }
        // No summary written, whatever the experiment's name.
        let reports = out.join("reports");
        let written = fs::read_dir(&reports).map_or(0, |d| {
            d.filter(|e| e.as_ref().unwrap().path().join("summary.csv").exists())
                .count()
        });
        assert_eq!(written, 0, "a refused aggregate wrote a summary");
    };
    let summary = |out: &Path| fs::read(out.join("reports/small-kick/summary.csv")).unwrap();

    let mixed = dir.join("mixed");
    shard(&mixed, "4", "1/2");
    shard(&mixed, "4", "1/3");
    refused(
        &mixed,
        f,
        &["shards of different splits are mixed (1-of-2, 1-of-3)"],
    );

    let renamed = dir.join("renamed");
    shard(&renamed, "4", "1/2");
    let shards = renamed.join("data/small-kick/shards");
    fs::create_dir_all(shards.join("2-of-2")).unwrap();
    for name in ["manifest.json", "runs.parquet"] {
        fs::copy(
            shards.join("1-of-2").join(name),
            shards.join("2-of-2").join(name),
        )
        .unwrap();
    }
    refused(
        &renamed,
        f,
        &["shard 2/2: its manifest says shard 1/2, not 2/2"],
    );

    let edited = dir.join("edited");
    shard(&edited, "4", "1/2");
    shard(&edited, "4", "2/2");
    let text = fs::read_to_string(&file).unwrap();
    fs::write(&file, text.replace("delta_omega: 2.2", "delta_omega: 2.3")).unwrap();
    refused(
        &edited,
        f,
        &["the shards were run from another version of this experiment"],
    );
    fs::write(&file, text).unwrap();

    let replay = root().join("experiments/real-swingup.yaml");
    refused(
        &dir.join("replay"),
        replay.to_str().unwrap(),
        &["aggregating a replayed log is not supported yet"],
    );

    // The whole runs.parquet of one machine aggregates to its own summary.
    let whole = dir.join("whole");
    run_unrecorded(&file, &whole, &[]);
    let first = summary(&whole);
    fs::remove_file(whole.join("reports/small-kick/summary.csv")).unwrap();
    run_ok(&["aggregate", f, "--out", whole.to_str().unwrap(), "--quiet"]);
    assert!(
        summary(&whole) == first,
        "re-aggregating runs.parquet changed summary.csv"
    );

    // One run in two shards: the second holds none.
    let (sharded, single) = (dir.join("zero"), dir.join("single"));
    shard(&sharded, "1", "1/2");
    shard(&sharded, "1", "2/2");
    run_ok(&[
        "aggregate",
        f,
        "--out",
        sharded.to_str().unwrap(),
        "--quiet",
    ]);
    run_unrecorded(&file, &single, &["--runs", "1"]);
    assert!(
        summary(&sharded) == summary(&single),
        "a shard with no runs changed the summary"
    );
    fs::remove_dir_all(&dir).unwrap();
}

/// paired.csv against an independent computation from metrics.parquet: the
/// runs where both estimators completed paired by run, their mean difference
/// and its 95 % t-interval (t₀.₉₇₅ with 17 degrees of freedom, 2.10982, from
/// the published tables), the baseline's mean, the relative difference and
/// whether the interval excludes 0. The large kick makes some runs diverge
/// for one estimator only, so the pairing must drop them.
#[test]
fn paired_csv_matches_an_independent_pairing_of_the_runs() {
    let dir = scratch("paired");
    let file = dir.join("pr.yaml");
    fs::write(
        &file,
        "description: paired check\nruns: 20\nseed: 5\nduration_s: 6.0\nestimators: [ekf-analytic, imm]\nbaseline: ekf-analytic\nscenarios:\n  - name: large-kick\n    events:\n      - kick: { t: 3.0, delta_omega: 3.5 }\n",
    )
    .unwrap();
    let out = dir.join("out");
    run_unrecorded(&file, &out, &[]);
    let m = read(&out.join("data/pr/metrics.parquet"));
    let col_str = |n: &str| -> Vec<String> {
        m.column(n)
            .unwrap()
            .str()
            .unwrap()
            .iter()
            .map(|v| v.unwrap().to_string())
            .collect()
    };
    let (est, status) = (col_str("estimator"), col_str("status"));
    let run: Vec<u64> = m
        .column("run")
        .unwrap()
        .u64()
        .unwrap()
        .iter()
        .map(|v| v.unwrap())
        .collect();
    let value = |name: &str| -> Vec<Option<f64>> {
        m.column(name).unwrap().f64().unwrap().iter().collect()
    };
    // Exactly one of the two diverged on some run: the case the pairing drops.
    let completed = |e: &str| -> std::collections::HashSet<u64> {
        (0..m.height())
            .filter(|&i| est[i] == e && status[i] == "completed")
            .map(|i| run[i])
            .collect()
    };
    let (ekf, imm) = (completed("ekf-analytic"), completed("imm"));
    assert!(
        ekf.symmetric_difference(&imm).count() > 0,
        "no run where only one estimator diverged"
    );
    let paired = fs::read_to_string(out.join("reports/pr/paired.csv")).unwrap();
    let header: Vec<&str> = paired.lines().next().unwrap().split(',').collect();
    let mut checked = 0;
    for line in paired.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let get = |n: &str| f[header.iter().position(|h| *h == n).unwrap()];
        let metric = get("metric");
        let values = value(metric);
        let by_run = |e: &str| -> std::collections::HashMap<u64, f64> {
            (0..m.height())
                .filter(|&i| est[i] == e && status[i] == "completed")
                .filter_map(|i| values[i].filter(|v| v.is_finite()).map(|v| (run[i], v)))
                .collect()
        };
        let (a, b) = (by_run("imm"), by_run("ekf-analytic"));
        let mut runs: Vec<u64> = a.keys().filter(|r| b.contains_key(r)).copied().collect();
        runs.sort_unstable();
        let diffs: Vec<f64> = runs.iter().map(|r| a[r] - b[r]).collect();
        let n = diffs.len();
        assert_eq!(get("pairs").parse::<usize>().unwrap(), n, "{metric}: pairs");
        if n != 18 {
            continue; // the t quantile below is for 18 pairs
        }
        let mean = diffs.iter().sum::<f64>() / n as f64;
        let sd = (diffs.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt();
        let half = 2.10982 * sd / (n as f64).sqrt();
        let base = runs.iter().map(|r| b[r]).sum::<f64>() / n as f64;
        let num = |k: &str| get(k).parse::<f64>().unwrap();
        let close = |x: f64, y: f64, tol: f64| (x - y).abs() <= tol * y.abs().max(1e-12);
        assert!(
            close(num("diff_mean"), mean, 1e-12),
            "{metric}: mean {} vs {mean}",
            num("diff_mean")
        );
        assert!(
            close(num("baseline_mean"), base, 1e-12),
            "{metric}: baseline"
        );
        // The table's t is given to 6 digits: 1e-5 of the half-width.
        assert!(
            (num("diff_ci_lo") - (mean - half)).abs() <= 1e-5 * half
                && (num("diff_ci_hi") - (mean + half)).abs() <= 1e-5 * half,
            "{metric}: [{}, {}] vs [{}, {}]",
            num("diff_ci_lo"),
            num("diff_ci_hi"),
            mean - half,
            mean + half
        );
        assert!(
            close(num("relative"), mean / base, 1e-12),
            "{metric}: relative"
        );
        let excludes_zero = mean - half > 0.0 || mean + half < 0.0;
        assert_eq!(
            get("significant") == "true",
            excludes_zero,
            "{metric}: significant"
        );
        checked += 1;
    }
    assert!(
        checked >= 4,
        "only {checked} metrics had 18 pairs:\n{paired}"
    );
    fs::remove_dir_all(&dir).unwrap();
}

/// `estlab tune`: tuning.csv has the contracted columns and one row per
/// estimator and parameter; the same seed gives the same files on 1 and 2
/// threads; bad combinations exit 2 and name the fix, writing nothing.
#[test]
fn tune_writes_its_tables_reproducibly_and_refuses_bad_combinations() {
    let dir = scratch("tune");
    let file = experiment_file(&dir);
    let f = file.to_str().unwrap();
    let (one, two) = (dir.join("one"), dir.join("two"));
    for (out, threads) in [(&one, "1"), (&two, "2")] {
        run_ok(&[
            "tune",
            f,
            "--runs",
            "6",
            "--out",
            out.to_str().unwrap(),
            "--threads",
            threads,
            "--quiet",
        ]);
    }
    let csv = fs::read_to_string(one.join("reports/small-kick/tuning.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("estimator,parameter,objective,value,lo,hi,identifiable")
    );
    // The model-based estimators of the default set (naive-diff is not tuned).
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), 3, "{csv}");
    for (row, est) in rows.iter().zip(["ekf-analytic", "ekf-fd", "ukf"]) {
        assert!(
            row.starts_with(&format!("{est},q_scale,likelihood,")),
            "{row}"
        );
    }
    assert_eq!(
        csv,
        fs::read_to_string(two.join("reports/small-kick/tuning.csv")).unwrap(),
        "tuning.csv depends on the thread count"
    );
    let md = fs::read_to_string(one.join("reports/small-kick/tuning.md")).unwrap();
    assert!(
        md.contains("```yaml") && md.contains("label: ekf-analytic-tuned"),
        "{md}"
    );
    assert!(
        one.join("reports/small-kick/tuning_ukf_q_scale.png")
            .exists()
    );

    let bad = dir.join("bad");
    let refused = estlab(&[
        "tune",
        f,
        "--objective",
        "nis",
        "--params",
        "q,r",
        "--out",
        bad.to_str().unwrap(),
    ]);
    assert_eq!(refused.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&refused.stderr)
            .contains("--params q,r needs --objective likelihood")
    );
    assert!(!bad.exists(), "a refused tune wrote files");
    fs::remove_dir_all(&dir).unwrap();
}

/// `estlab tune` on a model file: `plants/pendulum.yaml` tunes to the
/// built-in pendulum's q_scale and upper bound (their runs agree to 1e-9,
/// `crates/sim/tests/model_file.rs`). On this machine the two tuning.csv
/// agree to the last digit; the bound is Brent's tolerance in log q_scale,
/// 1e-6, as a 1e-12 change of a flat likelihood could move its last step.
#[test]
fn tune_on_a_model_file_finds_the_built_in_optimum() {
    let dir = scratch("tune-model");
    let quiet = "description: A quiet pendulum to tune.\nruns: 4\nseed: 77\nduration_s: 20.0\nscenarios:\n  - name: quiet\n";
    let pendulum = root().join("plants/pendulum.yaml");
    let mut tables = Vec::new();
    for (sub, plant) in [
        ("builtin", String::new()),
        (
            "file",
            format!("plant: {{ file: '{}' }}\n", pendulum.display()),
        ),
    ] {
        let exp = dir.join(sub).join("quiet.yaml");
        fs::create_dir_all(dir.join(sub)).unwrap();
        fs::write(&exp, format!("{plant}{quiet}")).unwrap();
        let out = dir.join(sub).join("out");
        run_ok(&[
            "tune",
            exp.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ]);
        tables.push(fs::read_to_string(out.join("reports/quiet/tuning.csv")).unwrap());
        // Each tuned the plant it names (not a stand-in).
        let md = fs::read_to_string(out.join("reports/quiet/tuning.md")).unwrap();
        let plant = md.lines().find(|l| l.starts_with("Plant: ")).unwrap_or("");
        assert_eq!(
            plant.contains("pendulum-file"),
            sub == "file",
            "{sub}: `{plant}`"
        );
    }
    // estimator,parameter,objective → value and hi (lo: the interval reaches
    // the search's lower bound on 4 runs, an empty field, in both).
    let rows = |csv: &str| -> Vec<(String, [f64; 2], String)> {
        csv.lines()
            .skip(1)
            .map(|l| {
                let f: Vec<&str> = l.split(',').collect();
                let num = |i: usize| f[i].parse::<f64>().unwrap();
                (f[..3].join(","), [num(3), num(5)], f[4].to_string())
            })
            .collect()
    };
    let (a, b) = (rows(&tables[0]), rows(&tables[1]));
    assert_eq!(a.len(), 3, "{}", tables[0]);
    assert_eq!(a.len(), b.len(), "{}\n{}", tables[0], tables[1]);
    for ((ka, va, la), (kb, vb, lb)) in a.iter().zip(&b) {
        assert_eq!(ka, kb);
        assert_eq!(la, lb, "{ka}: lower ends differ");
        assert!(
            va[0] > 0.1 && va[0] < 1.0,
            "{ka}: q_scale {} at a bound",
            va[0]
        );
        for (x, y) in va.iter().zip(vb) {
            assert!(
                (x - y).abs() <= 1e-6 * x.abs(),
                "{ka}: built-in {va:?}, model file {vb:?}"
            );
        }
    }
    fs::remove_dir_all(&dir).unwrap();
}

/// Every file under `dir` with its bytes.
fn snapshot(dir: &Path) -> std::collections::BTreeMap<PathBuf, Vec<u8>> {
    let mut out = std::collections::BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(p.clone(), fs::read(&p).unwrap());
            }
        }
    }
    out
}

/// `estlab` with a deadline: a hang fails the test instead of stalling it.
fn estlab_within(args: &[&str], secs: u64) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_estlab"))
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let start = std::time::Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed().as_secs() > secs {
            let _ = child.kill();
            panic!("estlab {args:?} still running after {secs} s");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    child.wait_with_output().unwrap()
}

/// A recording that cannot be written ends the run with exit 1 and the path
/// in the message, leaves every earlier output as it was, no staged file
/// behind, and does not hang: a file where `recordings/` goes, and a
/// directory where a recording goes. (Before, the first said only "File
/// exists (os error 17)", and the second was found midway through the
/// commit, after outputs staged before it, such as summary.rrd, had replaced
/// the earlier ones: it failed in CI, depending on the staging order. A
/// read-only directory is not tried: CI runs as root, which may write
/// anywhere.)
#[test]
fn a_recording_that_cannot_be_written_fails_cleanly() {
    let dir = scratch("record-fail");
    let file = experiment_file(&dir);
    let f = file.to_str().unwrap();
    let out = dir.join("out");
    let o = out.to_str().unwrap();
    run_ok(&["experiment", f, "--runs", "2", "--out", o, "--quiet"]);
    let recordings = out.join("reports/small-kick/recordings");
    let first = recordings.join("kick_seed0077.rrd");
    assert!(first.exists());
    type Arrange<'a> = Box<dyn Fn() + 'a>;
    let cases: [(&str, Arrange<'_>); 2] = [
        (
            "a file where recordings/ goes",
            Box::new(|| {
                fs::remove_dir_all(&recordings).unwrap();
                fs::write(&recordings, "not a folder").unwrap();
            }),
        ),
        (
            "a folder where a recording goes",
            Box::new(|| {
                fs::remove_file(&recordings).unwrap();
                fs::create_dir_all(first.join("in-the-way")).unwrap();
            }),
        ),
    ];
    for (what, arrange) in cases {
        arrange();
        let before = snapshot(&out);
        let run = estlab_within(
            &["experiment", f, "--runs", "2", "--out", o, "--quiet"],
            120,
        );
        let err = String::from_utf8_lossy(&run.stderr);
        assert_eq!(run.status.code(), Some(1), "{what}: {err}");
        assert!(
            err.contains("recordings"),
            "{what}: the message names no path: {err}"
        );
        let after = snapshot(&out);
        assert!(
            after.keys().all(|p| !p
                .file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with(".estlab-tmp-")),
            "{what}: staged files left: {:?}",
            after.keys().collect::<Vec<_>>()
        );
        assert!(before == after, "{what}: earlier outputs changed");
    }
    fs::remove_dir_all(&dir).unwrap();
}

/// `estlab replay LOG` is the experiment file it documents (docs/replay.md):
/// its tables are byte-identical to those of that file run by `estlab
/// experiment`; and a logged torque beyond the rig's limit is reported on
/// stderr and in summary.md with its count and first line.
#[test]
fn replay_is_the_experiment_it_documents_and_reports_inputs_beyond_the_limits() {
    let dir = scratch("replay-cli");
    let log = root().join("data/fixtures/dfki/ddp_swingup.csv");
    let (a, b) = (dir.join("replay"), dir.join("experiment"));
    let out = estlab(&[
        "replay",
        log.to_str().unwrap(),
        "--runs",
        "3",
        "--out",
        a.to_str().unwrap(),
        "--record",
        "none",
        "--quiet",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let beyond = "column `torque`: 619 row(s) outside the plant's limit |u| ≤ 1.5, the first at line 404 (1.507692); replayed as logged";
    assert!(err.contains(beyond), "{err}");
    let md = fs::read_to_string(a.join("reports/ddp_swingup/summary.md")).unwrap();
    assert!(md.contains(beyond), "{md}");
    let file = dir.join("ddp_swingup.yaml");
    fs::write(
        &file,
        format!(
            "description: The replay of ddp_swingup.csv as an experiment file.\nruns: 3\nseed: 2026\nrates: {{ filter_hz: 50, sensor_hz: 10 }}\nplant: {{ kind: dfki-pendulum }}\nfilter: {{ q_scale: 1 }}\nestimators: [ekf-analytic, ekf-fd, ukf, naive-diff]\nscenarios:\n  - name: ddp_swingup\n    log: {{ file: '{}' }}\n",
            log.display()
        ),
    )
    .unwrap();
    run_unrecorded(&file, &b, &[]);
    for f in [
        "data/ddp_swingup/runs.parquet",
        "data/ddp_swingup/metrics.parquet",
        "data/ddp_swingup/consistency.parquet",
        "reports/ddp_swingup/summary.csv",
    ] {
        assert!(
            fs::read(a.join(f)).unwrap() == fs::read(b.join(f)).unwrap(),
            "{f}: replay and its experiment file differ"
        );
    }
    fs::remove_dir_all(&dir).unwrap();
}

/// The repository root, as cargo gives it when it runs the test.
fn root() -> PathBuf {
    std::env::var_os("CARGO_MANIFEST_DIR")
        .map_or_else(|| env!("CARGO_MANIFEST_DIR").into(), Into::into)
}

#[test]
fn model_files_validate_print_and_replay_through_the_cli() {
    let root = root();
    let plant = |p: &str| root.join("plants").join(p).display().to_string();
    // `estlab plant`: the symbolic Jacobians, in the language itself.
    let out = estlab(&["plant", &plant("unicycle.yaml")]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for want in [
        "states (3): x [m], y [m], heading [rad]",
        "A[x, heading] = v * -sin(heading)",
        "A[y, heading] = v * cos(heading)",
        "H[bearing, heading] = -1",
        "verdict focus: heading",
    ] {
        assert!(text.contains(want), "`{want}` not in:\n{text}");
    }
    // `estlab validate` on a model file alone: ok, and a bad one with exit 2
    // and both of its problems.
    let out = estlab(&["validate", &plant("pendulum.yaml")]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let bad = root.join("tests/bad-models/two-problems.yaml");
    let out = estlab(&["validate", &bad.display().to_string()]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("sensors.theta.sigma: 0 is not allowed")
            && err.contains("sensors.theta.rate_hz: 0 Hz"),
        "{err}"
    );
    // A model file that is not valid YAML is reported as a model file, with
    // the line of its syntax error (it was once read as an experiment with
    // an unknown field `kind`).
    let dir = scratch("model-yaml-error");
    let broken = dir.join("broken.yaml");
    fs::write(
        &broken,
        "kind: model\nname: b\nstates: [x]\nsensors:\n  s: { measure: x[0], sigma: 1 }\n",
    )
    .unwrap();
    let out = estlab(&["validate", &broken.display().to_string()]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("unknown field `kind`"), "{err}");
    assert!(err.contains("broken.yaml:5:"), "{err}");
    // A replay through a model file writes its reports; a wrong column
    // mapping exits 2 and writes nothing.
    let log = root.join("data/fixtures/dfki/pd_system_identification.csv");
    let dir = scratch("model-replay");
    let d = dir.display().to_string();
    let log = log.display().to_string();
    let dfki = plant("dfki-pendulum.yaml");
    run_ok(&[
        "replay", &log, "--plant", &dfki, "--runs", "2", "--out", &d, "--record", "none", "--quiet",
    ]);
    let summary =
        fs::read_to_string(dir.join("reports/pd_system_identification/summary.md")).unwrap();
    assert!(summary.contains("dfki-pendulum-file"), "{summary}");
    let empty = scratch("model-replay-bad");
    let e = empty.display().to_string();
    let out = estlab(&[
        "replay",
        &log,
        "--plant",
        &plant("unicycle.yaml"),
        "--out",
        &e,
        "--quiet",
    ]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("give `--measure range=<column>,bearing=<column>`"),
        "{err}"
    );
    assert_eq!(
        fs::read_dir(&empty).unwrap().count(),
        0,
        "a refused replay wrote files"
    );
    // A study on a model file shards and merges like any other: two shards,
    // aggregated, give the unsharded run's summary byte for byte.
    let uni = root.join("experiments/unicycle.yaml").display().to_string();
    let (sharded, whole) = (scratch("model-shards"), scratch("model-whole"));
    let (s, w) = (sharded.display().to_string(), whole.display().to_string());
    for shard in ["1/2", "2/2"] {
        run_ok(&[
            "experiment",
            &uni,
            "--runs",
            "4",
            "--shard",
            shard,
            "--out",
            &s,
            "--record",
            "none",
            "--quiet",
        ]);
    }
    run_ok(&["aggregate", "unicycle", "--out", &s, "--quiet"]);
    run_ok(&[
        "experiment",
        &uni,
        "--runs",
        "4",
        "--out",
        &w,
        "--record",
        "none",
        "--quiet",
    ]);
    let csv = "reports/unicycle/summary.csv";
    assert_eq!(
        fs::read(sharded.join(csv)).unwrap(),
        fs::read(whole.join(csv)).unwrap(),
        "sharded and unsharded summaries differ"
    );
}
