//! A fuzz target of the CSV log reader (`estlab_sim::log::load`): a valid log
//! mutated byte by byte (inserted separators, signs, exponents, `nan`, `inf`,
//! byte-order marks, carriage returns; deleted and duplicated lines; cut
//! short), and arbitrary text. The reader never panics; what it accepts keeps
//! the contract `docs/replay.md` states (strictly increasing finite time, no
//! gap above `max_gap_s`, at least one sensor period, every channel finite
//! and as long as the time column); what it refuses names a field and says
//! why. A fixed seed keeps CI's cases the same; a failure is saved in
//! `log_fuzz.proptest-regressions` beside this file (commit it) and replayed
//! first ever after. With the time check loosened to `<` (a deliberate break),
//! this fails within a few cases on a duplicated row.

use estlab_sim::log::{LogCfg, Needs, load};
use proptest::prelude::*;
use std::path::Path;

/// A small valid log: 0.5 s at 100 Hz, `time,position,velocity,torque`.
fn valid_log() -> String {
    let mut s = String::from("time,position,velocity,torque\n");
    for k in 0..=50 {
        let t = f64::from(k) * 0.01;
        s.push_str(&format!(
            "{t},{},{},{}\n",
            0.1 * (3.0 * t).sin(),
            0.3 * (3.0 * t).cos(),
            -2.0 + 0.1 * f64::from(k)
        ));
    }
    s
}

/// One edit of a text, at a position given as a fraction of its length.
#[derive(Debug, Clone)]
enum Edit {
    Insert(f64, &'static str),
    Delete(f64, usize),
    DuplicateLine(f64),
    DeleteLine(f64),
    Truncate(f64),
}

fn edit() -> impl Strategy<Value = Edit> {
    let pieces = prop::sample::select(vec![
        ",", "\n", "\r", "\r\n", " ", "\t", "-", "+", "e", "E", ".", "0", "9", "nan", "inf",
        "-inf", "1e308", "1e-320", "\u{feff}", "\"", "time", "x", ",,", "\u{e9}",
    ]);
    prop_oneof![
        (0.0..1.0f64, pieces).prop_map(|(at, p)| Edit::Insert(at, p)),
        (0.0..1.0f64, 1usize..8).prop_map(|(at, n)| Edit::Delete(at, n)),
        (0.0..1.0f64).prop_map(Edit::DuplicateLine),
        (0.0..1.0f64).prop_map(Edit::DeleteLine),
        (0.0..1.0f64).prop_map(Edit::Truncate),
    ]
}

/// The char boundary nearest below `at · len`.
fn boundary(s: &str, at: f64) -> usize {
    let mut i = ((s.len() as f64) * at) as usize;
    while !s.is_char_boundary(i) {
        i -= 1;
    }
    i
}

fn apply(mut s: String, edits: &[Edit]) -> String {
    for e in edits {
        match *e {
            Edit::Insert(at, p) => {
                let i = boundary(&s, at);
                s.insert_str(i, p);
            }
            Edit::Delete(at, n) => {
                let i = boundary(&s, at);
                let j = s[i..].char_indices().nth(n).map_or(s.len(), |(k, _)| i + k);
                s.replace_range(i..j, "");
            }
            Edit::DuplicateLine(at) | Edit::DeleteLine(at) => {
                let mut lines: Vec<&str> = s.split('\n').collect();
                let k = ((lines.len() as f64) * at) as usize % lines.len();
                let line = lines[k];
                if matches!(e, Edit::DuplicateLine(_)) {
                    lines.insert(k, line);
                } else {
                    lines.remove(k);
                }
                s = lines.join("\n");
            }
            Edit::Truncate(at) => {
                let i = boundary(&s, at);
                s.truncate(i);
            }
        }
    }
    s
}

fn log_text() -> impl Strategy<Value = String> {
    prop_oneof![
        4 => prop::collection::vec(edit(), 1..6).prop_map(|edits| apply(valid_log(), &edits)),
        1 => "\\PC{0,200}",
    ]
}

fn cfg(file: &Path) -> LogCfg {
    serde_yaml::from_str(&format!(
        "{{ file: '{}', reference: {{ omega: velocity }} }}",
        file.display()
    ))
    .unwrap()
}

/// Reads `text` as a log of the pendulum's shape; checks the contract either
/// way; whether it was accepted.
fn check(text: &str, path: &Path) -> Result<bool, TestCaseError> {
    std::fs::write(path, text).unwrap();
    let cfg = cfg(path);
    let needs = Needs {
        sensors: 1,
        inputs: 1,
        states: &["theta", "omega"],
        sensor_period: 0.1,
        limits: &[15.0],
    };
    match load(&cfg, Path::new("."), &needs) {
        Ok(log) => {
            let n = log.t.len();
            prop_assert!(n >= 2, "accepted a log of {n} rows");
            prop_assert!(log.t.iter().all(|t| t.is_finite()));
            for w in log.t.windows(2) {
                prop_assert!(
                    w[1] > w[0],
                    "time does not increase: {} then {}",
                    w[0],
                    w[1]
                );
                prop_assert!(w[1] - w[0] <= cfg.max_gap_s, "gap {} s", w[1] - w[0]);
            }
            prop_assert!(log.t[n - 1] - log.t[0] >= needs.sensor_period * (1.0 - 1e-9));
            let channels = log
                .measured
                .iter()
                .chain(&log.input)
                .chain(log.reference.iter().map(|r| &r.2));
            for c in channels {
                prop_assert_eq!(c.len(), n);
                prop_assert!(c.iter().all(|v| v.is_finite()));
            }
        }
        Err(problems) => {
            prop_assert!(!problems.is_empty(), "refused with no problem");
            for (field, message) in &problems {
                prop_assert!(!field.is_empty() && !message.trim().is_empty());
            }
            return Ok(false);
        }
    }
    Ok(true)
}

/// 3,000 cases (a fixed seed) through [`check`]; a failure is shrunk to a
/// minimal text and saved. Both branches must be exercised: at least 5 % of
/// the cases are accepted logs and 5 % refused ones, so the contract checks on
/// an accepted log do run.
#[test]
fn the_log_reader_never_panics_and_keeps_its_contract() {
    use proptest::test_runner::{Config, FileFailurePersistence, RngSeed, TestRunner};
    use std::sync::atomic::{AtomicUsize, Ordering};
    let cases = 3000;
    let mut runner = TestRunner::new(Config {
        cases,
        rng_seed: RngSeed::Fixed(20_261_220),
        failure_persistence: Some(Box::new(FileFailurePersistence::Direct(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/log_fuzz.proptest-regressions"
        )))),
        source_file: Some(file!()),
        ..Config::default()
    });
    let path = std::env::temp_dir().join(format!("estlab-log-fuzz-{}.csv", std::process::id()));
    let accepted = AtomicUsize::new(0);
    let total = AtomicUsize::new(0);
    let result = runner.run(&log_text(), |text| {
        total.fetch_add(1, Ordering::Relaxed);
        if check(&text, &path)? {
            accepted.fetch_add(1, Ordering::Relaxed);
        }
        Ok(())
    });
    let _ = std::fs::remove_file(&path);
    if let Err(e) = result {
        panic!("{e}");
    }
    let (a, n) = (accepted.into_inner(), total.into_inner());
    assert!(
        a * 20 >= n && (n - a) * 20 >= n,
        "{a} of {n} cases accepted: the fuzz must exercise both branches"
    );
}

/// The unmutated log is accepted (so the fuzz's mutations start from a log
/// the reader reads, and the acceptance branch is exercised).
#[test]
fn the_fuzz_starts_from_a_log_that_is_read() {
    let path =
        std::env::temp_dir().join(format!("estlab-log-fuzz-valid-{}.csv", std::process::id()));
    std::fs::write(&path, valid_log()).unwrap();
    let log = load(
        &cfg(&path),
        Path::new("."),
        &Needs {
            sensors: 1,
            inputs: 1,
            states: &["theta", "omega"],
            sensor_period: 0.1,
            limits: &[15.0],
        },
    )
    .unwrap();
    assert_eq!(log.t.len(), 51);
    assert_eq!(log.reference.len(), 1);
    let _ = std::fs::remove_file(&path);
}
