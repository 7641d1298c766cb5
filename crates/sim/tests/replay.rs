//! Replaying logs (`docs/replay.md`): a simulated run written as a log replays
//! to the same estimates bit for bit, and every bad log in `tests/bad-logs/`
//! is refused with its file, row and column.

mod common;
use common::manifest_dir;
use estlab_sim::{Registry, config, simulate_run};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("estlab-replay-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn experiment_on(log: &Path, extra: &str) -> Result<config::Experiment, String> {
    let text = format!(
        "description: replay\nruns: 1\nestimators: [ekf-analytic]\nscenarios:\n  - name: log\n    log: {{ file: {}{extra} }}\n",
        log.display()
    );
    config::parse_in("replay", &text, &Registry::builtin(), Path::new(".")).map_err(|p| {
        p.iter()
            .map(|p| format!("{}: {}", p.path, p.message))
            .collect::<Vec<_>>()
            .join("\n")
    })
}

#[test]
fn a_simulated_run_replayed_open_loop_gives_its_estimates_bit_for_bit() {
    // One kick run of every estimator; each estimator's own loop (its readings
    // and the torque it applied) written as a log and replayed.
    let kick = config::load(
        &manifest_dir().join("../../experiments/kick.yaml"),
        &Registry::builtin(),
    )
    .unwrap();
    let out = simulate_run(&kick, 0);
    let dir = scratch("kick");
    for (e, spec) in kick.estimators.iter().enumerate() {
        let tr = &out.traces[e];
        let mut csv = String::from("time,position,torque\n");
        let mut last = f64::NAN;
        for k in 0..tr.len() {
            if let Some(z) = tr.z[0][k] {
                last = z;
            }
            // Between readings the position column holds the last one: the
            // replay reads it only on reading steps, where it is exact.
            writeln!(csv, "{:?},{:?},{:?}", kick.time(k as u64), last, tr.u[0][k]).unwrap();
        }
        let log = dir.join(format!("{}.csv", spec.label));
        std::fs::write(&log, csv).unwrap();
        let text = format!(
            "description: replay of a kick run\nruns: 1\nestimators: [{}]\nscenarios:\n  - name: log\n    log: {{ file: {}, reference: {{}}, noise: as-logged, start: prior }}\n",
            spec.name,
            log.display()
        );
        let replay = config::parse_in("replay", &text, &Registry::builtin(), Path::new("."))
            .unwrap_or_else(|p| panic!("{p:?}"));
        assert_eq!(replay.scenarios[0].steps, kick.steps);
        let got = &simulate_run(&replay, 0).traces[0];
        assert_eq!(got.len(), tr.len(), "{}", spec.label);
        for s in 0..2 {
            assert_eq!(
                got.estimate[s], tr.estimate[s],
                "{}: estimate {s}",
                spec.label
            );
        }
        assert_eq!(got.cov, tr.cov, "{}: covariance", spec.label);
        assert_eq!(got.nis, tr.nis, "{}: NIS", spec.label);
        assert_eq!(got.z, tr.z, "{}: readings", spec.label);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_log_is_decimated_dropped_out_and_quantised_as_configured() {
    let log = manifest_dir().join("../../data/fixtures/dfki/ddp_swingup.csv");
    let text = format!(
        "description: emulated sensor\nruns: 1\nrates: {{ filter_hz: 50, sensor_hz: 5 }}\nplant: {{ kind: dfki-pendulum }}\nestimators: [ekf-analytic]\nscenarios:\n  - name: log\n    log: {{ file: {}, quantum: 0.01 }}\n    events:\n      - dropout: {{ start: 2.0, end: 3.0 }}\n",
        log.display()
    );
    let exp = config::parse_in("emulated", &text, &Registry::builtin(), Path::new("."))
        .unwrap_or_else(|p| panic!("{p:?}"));
    let tr = &simulate_run(&exp, 0).traces[0];
    let readings: Vec<usize> = (0..tr.len()).filter(|&k| tr.z[0][k].is_some()).collect();
    // 5 Hz at 50 Hz: every 10th step, none in [2 s, 3 s) = steps 100..150.
    assert!(
        readings
            .iter()
            .all(|k| k % 10 == 0 && !(100..150).contains(k))
    );
    assert_eq!(
        readings.len(),
        (0..tr.len())
            .filter(|k| k % 10 == 0 && !(100..150).contains(k))
            .count()
    );
    for &k in &readings {
        let z = tr.z[0][k].unwrap();
        assert!(
            ((z / 0.01).round() * 0.01 - z).abs() < 1e-12,
            "step {k}: {z} not on the 0.01 grid"
        );
    }
    // The reference and the logged input are there on every step.
    assert_eq!(tr.reference.len(), 1);
    assert!(tr.reference[0].iter().all(|v| v.is_finite()));
}

#[test]
fn every_bad_log_is_refused_with_file_row_and_column() {
    let dir = manifest_dir().join("../../tests/bad-logs");
    let cases: &[(&str, &str, &str)] = &[
        (
            "missing-column.csv",
            "",
            "no column `torque` (the header has: time, position, velocity)",
        ),
        (
            "missing-column.csv",
            ", measure: [angle]",
            "no column `angle`",
        ),
        (
            "time-backwards.csv",
            "",
            "row 4, column `time`: 0.05 is before the previous row's 0.1",
        ),
        (
            "time-duplicated.csv",
            "",
            "row 4, column `time`: 0.1 duplicates the previous row's 0.1",
        ),
        ("nan.csv", "", "row 3, column `position`: NaN is not finite"),
        ("inf.csv", "", "row 3, column `torque`: inf is not finite"),
        (
            "gap.csv",
            "",
            "row 4, column `time`: a gap of 0.9500 s after t = 0.05 s exceeds max_gap_s = 0.1 s",
        ),
        ("empty.csv", "", "is empty"),
        ("header-only.csv", "", "has a header but no data rows"),
        ("truncated.csv", "", "row 4 has 3 field(s), the header 4"),
        ("too-short.csv", "", "less than one sensor period (0.1 s)"),
        (
            "not-a-number.csv",
            "",
            "row 3, column `position`: `0.1x` is not a number",
        ),
        (
            "time-backwards.csv",
            ", noise: loud",
            "unknown `loud` (allowed: emulated, as-logged)",
        ),
    ];
    let mut failures = Vec::new();
    for (file, extra, want) in cases {
        let path = dir.join(file);
        match experiment_on(&path, extra) {
            Ok(_) => failures.push(format!("{file}{extra}: loaded")),
            Err(msg) => {
                if !msg.contains(want) || (!extra.contains("noise") && !msg.contains(file)) {
                    failures.push(format!(
                        "{file}{extra}:\n  expected: {want}\n  got:      {msg}"
                    ));
                }
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    assert_eq!(
        std::fs::read_dir(&dir).unwrap().count(),
        11,
        "every file of the corpus is a case above"
    );
}

/// One kick run's `ekf-analytic` loop written as a CSV log (as in the
/// bit-for-bit test): the header, then `time,position,torque` rows.
fn kick_log_rows() -> (String, Vec<String>) {
    let kick = config::load(
        &manifest_dir().join("../../experiments/kick.yaml"),
        &Registry::builtin(),
    )
    .unwrap();
    let out = simulate_run(&kick, 0);
    let tr = &out.traces[0];
    let mut last = f64::NAN;
    let rows = (0..tr.len())
        .map(|k| {
            if let Some(z) = tr.z[0][k] {
                last = z;
            }
            format!("{:?},{:?},{:?}", kick.time(k as u64), last, tr.u[0][k])
        })
        .collect();
    ("time,position,torque".to_string(), rows)
}

fn replay_text(log: &Path, extra: &str) -> String {
    format!(
        "description: replay\nruns: 2\nestimators: [ekf-analytic]\nscenarios:\n  - name: log\n    log: {{ file: {}{extra} }}\n",
        log.display()
    )
}

#[test]
fn crlf_whitespace_and_a_byte_order_mark_read_as_the_plain_log() {
    let (header, rows) = kick_log_rows();
    let dir = scratch("spellings");
    let plain = format!("{header}\n{}\n", rows.join("\n"));
    let variants = [
        ("plain", plain.clone()),
        ("crlf", plain.replace('\n', "\r\n")),
        ("bom", format!("\u{feff}{plain}")),
        (
            "bom-crlf",
            format!("\u{feff}{}", plain.replace('\n', "\r\n")),
        ),
        (
            "spaces",
            format!(
                " time , position,torque \n{}\n",
                rows.iter()
                    .map(|r| r.replace(',', " ,\t"))
                    .collect::<Vec<_>>()
                    .join("\n")
            ),
        ),
        (
            "blank-lines",
            format!("{header}\n\n{}\n\n", rows.join("\n")),
        ),
    ];
    let mut want = None;
    for (name, text) in variants {
        let log = dir.join(format!("{name}.csv"));
        std::fs::write(&log, text).unwrap();
        let exp = config::parse_in(
            "spelling",
            &replay_text(&log, ", noise: as-logged"),
            &Registry::builtin(),
            Path::new("."),
        )
        .unwrap_or_else(|p| panic!("{name}: {p:?}"));
        let tr = simulate_run(&exp, 0).traces.remove(0);
        let got = (tr.estimate, tr.cov, tr.nis, tr.z);
        match &want {
            None => want = Some(got),
            Some(w) => assert_eq!(&got, w, "{name} replays differently from the plain log"),
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// `start: first-reading` starts the measured state's prior mean at the first
/// reading the filters get, noise included (docs/replay.md): the update at
/// step 0 then has a zero innovation, whatever the seed; `start: prior` keeps
/// the prior as written. (Before, the mean was the log's raw position: with
/// emulated noise the first innovation was the noise itself.)
#[test]
fn the_prior_starts_from_the_first_reading_the_filters_see() {
    let (header, rows) = kick_log_rows();
    let dir = scratch("first-reading");
    let log = dir.join("log.csv");
    std::fs::write(&log, format!("{header}\n{}\n", rows.join("\n"))).unwrap();
    let load = |extra: &str| {
        config::parse_in(
            "start",
            &replay_text(&log, extra),
            &Registry::builtin(),
            Path::new("."),
        )
        .unwrap_or_else(|p| panic!("{p:?}"))
    };
    for extra in ["", ", start: first-reading", ", quantum: 0.01"] {
        let exp = load(extra);
        for run in 0..exp.runs {
            let tr = &simulate_run(&exp, run).traces[0];
            let z0 = tr.z[0][0].expect("a reading at step 0");
            let raw: f64 = rows[0].split(',').nth(1).unwrap().parse().unwrap();
            assert_ne!(z0, raw, "{extra}: emulated noise moves the first reading");
            assert_eq!(
                tr.estimate[0][0], z0,
                "{extra} run {run}: x̂(0) is the first reading"
            );
            assert_eq!(
                tr.nis[0],
                Some(0.0),
                "{extra} run {run}: a zero first innovation"
            );
        }
    }
    let exp = load(", start: prior");
    let tr = &simulate_run(&exp, 0).traces[0];
    assert_ne!(tr.nis[0], Some(0.0), "start: prior keeps the prior's mean");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A logged input beyond the plant's actuator limits is counted, with its
/// first row, and replayed as logged.
#[test]
fn a_logged_input_beyond_the_limits_is_reported() {
    let (header, mut rows) = kick_log_rows();
    // The pendulum's motor gives ±15 N·m: rows 10 and 30 (file lines 12 and
    // 32) ask for more.
    for (i, u) in [(10, 20.0), (30, -16.5)] {
        let mut f: Vec<String> = rows[i].split(',').map(str::to_string).collect();
        f[2] = format!("{u:?}");
        rows[i] = f.join(",");
    }
    let dir = scratch("limits");
    let log = dir.join("log.csv");
    std::fs::write(&log, format!("{header}\n{}\n", rows.join("\n"))).unwrap();
    let exp = config::parse_in(
        "limits",
        &replay_text(&log, ""),
        &Registry::builtin(),
        Path::new("."),
    )
    .unwrap_or_else(|p| panic!("{p:?}"));
    let l = exp.scenarios[0].log.as_ref().unwrap();
    assert_eq!(l.beyond_limits.len(), 1);
    let b = &l.beyond_limits[0];
    assert_eq!(
        (
            b.column.as_str(),
            b.limit,
            b.rows,
            b.first_line,
            b.first_value
        ),
        ("torque", 15.0, 2, 12, 20.0)
    );
    assert!(
        b.to_string()
            .contains("2 row(s) outside the plant's limit |u| ≤ 15, the first at line 12 (20)"),
        "{b}"
    );
    // Replayed as logged: the filters' input on row 10 is the logged 20 N·m.
    let tr = &simulate_run(&exp, 0).traces[0];
    assert_eq!(tr.u[0][10], 20.0);
    let _ = std::fs::remove_dir_all(&dir);
}
