//! `runs.parquet` is written in row groups of exactly the configured size (the
//! last one shorter) however the runs fall across them, and reads back row for
//! row, also when streamed a row group at a time. A frame stacked from many runs is one chunk per run; written as it is,
//! polars makes one row group per run, which costs memory per run and is what
//! this test guards against.

use estlab_sim::registry::Registry;
use estlab_sim::{config, simulate_run};
use estlab_tables::runs::{self, RunsWriter};
use polars_io::prelude::*;
use std::fs::File;

const FILE: &str = r#"
description: row groups
runs: 7
duration_s: 2.0
estimators: [ekf-analytic, naive-diff]
scenarios:
  - name: kick
    events:
      - kick: { t: 1.0, delta_omega: 1.0 }
"#;

#[test]
fn row_groups_have_the_configured_height_and_rows_round_trip() {
    let exp = config::parse("groups", FILE, &Registry::builtin()).unwrap();
    let outs: Vec<_> = (0..exp.runs).map(|r| simulate_run(&exp, r)).collect();
    let per_run = 2 * 100; // two estimators × 100 steps
    let total = per_run * outs.len();
    let dir = std::env::temp_dir().join(format!("estlab-row-groups-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // 330 does not divide 200: groups straddle runs, and one run spans two groups.
    for group in [330, 200, 1, 100_000] {
        let path = dir.join(format!("runs-{group}.parquet"));
        let mut w = RunsWriter::with_group_rows(&path, group).unwrap();
        for o in &outs {
            w.write(&exp, o).unwrap();
        }
        assert_eq!(w.finish(&exp).unwrap(), total as u64);
        let heights = runs::row_group_heights(&path).unwrap();
        let full = total / group;
        let mut expected = vec![group; full];
        if total % group != 0 {
            expected.push(total % group);
        }
        assert_eq!(heights, expected, "row groups of {group} rows");

        let read = ParquetReader::new(File::open(&path).unwrap())
            .finish()
            .unwrap();
        let mut want = runs::frame(&exp, &outs[0]).unwrap();
        for o in &outs[1..] {
            want.vstack_mut_owned(runs::frame(&exp, o).unwrap())
                .unwrap();
        }
        assert!(read.equals_missing(&want), "rows differ at group {group}");
        // Streamed back a row group at a time, runs and traces that straddle
        // groups come back whole and equal.
        let back = runs::read(&exp, &path).unwrap();
        assert_eq!(back.len(), outs.len());
        for (b, o) in back.iter().zip(&outs) {
            assert_eq!(
                (b.run, b.seed, b.traces.len()),
                (o.run, o.seed, o.traces.len())
            );
            let (fb, fo) = (runs::frame(&exp, b).unwrap(), runs::frame(&exp, o).unwrap());
            assert!(
                fb.equals_missing(&fo),
                "run {} differs at group {group}",
                o.run
            );
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// A pendulum kicked hard enough to fall: the runner records the plant's
/// failure as its cause, and `runs.parquet` gives back the same outcome,
/// cause included, for every trace (the estimators' divergences too).
#[test]
fn causes_of_divergence_survive_the_round_trip() {
    use estlab_sim::{Cause, Outcome};
    let text = FILE.replace("delta_omega: 1.0", "delta_omega: 40.0");
    let exp = config::parse("falls", &text, &Registry::builtin()).unwrap();
    let outs: Vec<_> = (0..exp.runs).map(|r| simulate_run(&exp, r)).collect();
    let falls = outs
        .iter()
        .flat_map(|o| &o.traces)
        .filter(|t| {
            matches!(&t.outcome, Outcome::Diverged { cause: Cause::PlantFailure, reason, .. }
                if reason.contains("pendulum fell: "))
        })
        .count();
    assert!(falls > 0, "a 40 rad/s kick fells the pendulum in some run");
    let dir = std::env::temp_dir().join(format!("estlab-causes-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("runs.parquet");
    let mut w = RunsWriter::create(&path).unwrap();
    for o in &outs {
        w.write(&exp, o).unwrap();
    }
    w.finish(&exp).unwrap();
    let back = runs::read(&exp, &path).unwrap();
    for (b, o) in back.iter().zip(&outs) {
        for (tb, to) in b.traces.iter().zip(&o.traces) {
            assert_eq!(tb.outcome, to.outcome, "run {}", o.run);
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// A null in a key column (`run`, `step`, `seed`) is a damaged file: reading
/// it back is an error naming the column and row, not run 0 or step 0.
#[test]
fn a_null_key_is_refused_on_read_back() {
    let exp = config::parse("nulls", FILE, &Registry::builtin()).unwrap();
    let out = simulate_run(&exp, 0);
    let dir = std::env::temp_dir().join(format!("estlab-null-keys-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for key in ["run", "step", "seed"] {
        let mut df = runs::frame(&exp, &out).unwrap();
        let col = df.column(key).unwrap().u64().unwrap().clone();
        let mut values: Vec<Option<u64>> = col.iter().collect();
        values[5] = None;
        let nulled = polars_core::prelude::Column::new(key.into(), values);
        df.with_column(nulled).unwrap();
        let path = dir.join(format!("null-{key}.parquet"));
        ParquetWriter::new(File::create(&path).unwrap())
            .finish(&mut df)
            .unwrap();
        let err = runs::read(&exp, &path).expect_err("a null key must not read back");
        let msg = err.to_string();
        assert!(
            msg.contains(&format!("row 5: column {key} is null")),
            "{key}: {msg}"
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// An experiment with IMMs has `mode_p_<i>` columns up to its most modes (an
/// experiment without one has none): the mode probabilities sum to 1 on every
/// row of an IMM, are null for the EKF and for the modes a two-mode IMM lacks,
/// and read back trace for trace, also across row groups.
#[test]
fn imm_mode_probabilities_round_trip() {
    let text = FILE.replace(
        "estimators: [ekf-analytic, naive-diff]",
        "estimators:\n  - ekf-analytic\n  - imm\n  - name: imm\n    label: imm3\n    \
         modes: [{ q_scale: 1 }, { q_scale: 10 }, { q_scale: 100 }]\n    \
         transition: [[0.98, 0.01, 0.01], [0.05, 0.9, 0.05], [0.05, 0.05, 0.9]]",
    );
    let exp = config::parse("modes", &text, &Registry::builtin()).unwrap();
    let plain = config::parse("groups", FILE, &Registry::builtin()).unwrap();
    assert!(
        !runs::columns(&plain)
            .iter()
            .any(|c| c.starts_with("mode_p"))
    );
    let cols = runs::columns(&exp);
    let at = cols.iter().position(|c| c == "mode_p_0").unwrap();
    assert_eq!(
        cols[at..at + 4],
        ["mode_p_0", "mode_p_1", "mode_p_2", "status"]
    );
    let outs: Vec<_> = (0..3).map(|r| simulate_run(&exp, r)).collect();
    for tr in outs.iter().flat_map(|o| &o.traces) {
        assert_eq!(tr.modes.len(), 3);
        for i in 0..tr.len() {
            let row: Vec<Option<f64>> = tr.modes.iter().map(|c| c[i]).collect();
            match tr.estimator {
                0 => assert_eq!(row, [None, None, None]),
                1 => {
                    assert!(row[2].is_none());
                    let sum = row[0].unwrap() + row[1].unwrap();
                    assert!((sum - 1.0).abs() < 1e-12, "{row:?}");
                }
                _ => {
                    let sum: f64 = row.iter().map(|v| v.unwrap()).sum();
                    assert!((sum - 1.0).abs() < 1e-12, "{row:?}");
                }
            }
        }
    }
    let dir = std::env::temp_dir().join(format!("estlab-modes-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for group in [250, 100_000] {
        let path = dir.join(format!("runs-{group}.parquet"));
        let mut w = RunsWriter::with_group_rows(&path, group).unwrap();
        for o in &outs {
            w.write(&exp, o).unwrap();
        }
        w.finish(&exp).unwrap();
        let back = runs::read(&exp, &path).unwrap();
        assert_eq!(back.len(), outs.len());
        for (b, o) in back.iter().zip(&outs) {
            for (tb, to) in b.traces.iter().zip(&o.traces) {
                assert_eq!(tb.modes, to.modes, "run {} group {group}", o.run);
            }
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}
