//! A recording decoded in Rust with the SDK's own decoder
//! (`re_log_encoding`'s `DecoderApp`), compared with runs.parquet, so that the
//! README's plain `cargo test` checks what the recordings hold. The Python
//! reader (`tests/read_rrd.py`, run by the ignored `tests/recording.rs`)
//! checks the same and more, when it is installed.

use polars_core::prelude::*;
use polars_io::prelude::*;
use re_chunk::{Chunk, TimelineName};
use re_log_encoding::rrd::DecoderApp;
use re_log_types::{LogMsg, StoreKind};
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::fs;
use std::io::BufReader;
use std::path::{Path, PathBuf};
use std::process::Command;

const SMALL: &str = r#"
description: Two scenarios, two runs, for the Rust-side recording decode.
runs: 2
seed: 70
duration_s: 2.0
estimators: [ekf-analytic, ukf, naive-diff, imm]
scenarios:
  - name: kick
    events:
      - kick: { t: 1.0, delta_omega: 2.2 }
  - name: blind
    events:
      - dropout: { start: 0.5, end: 1.2 }
"#;

/// Steps between readings in SMALL (10 Hz sensor, 50 Hz filter).
const SENSOR_EVERY: i64 = 5;

/// One entity of a recording: its static components' strings (names,
/// labels, documents) and, per step, its sim_time (s) and its scalars.
#[derive(Default, Debug)]
struct Entity {
    names: Vec<String>,
    rows: BTreeMap<i64, (f64, Vec<f64>)>,
    timelines: BTreeSet<String>,
}

/// The recording store's id and its entities.
struct Decoded {
    recording_id: String,
    entities: HashMap<String, Entity>,
}

fn decode(path: &Path) -> Decoded {
    let file = fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut ids = BTreeSet::new();
    let mut entities: HashMap<String, Entity> = HashMap::new();
    let scalars = "Scalars:scalars".into();
    let names = "SeriesLines:names".into();
    let (step, sim_time) = (
        TimelineName::from_static_str("step"),
        TimelineName::from_static_str("sim_time"),
    );
    for msg in DecoderApp::decode_lazy(BufReader::new(file)) {
        let msg = msg.unwrap_or_else(|e| panic!("{}: undecodable: {e}", path.display()));
        let LogMsg::ArrowMsg(store, arrow) = msg else {
            continue;
        };
        if store.kind() != StoreKind::Recording {
            continue;
        }
        ids.insert(store.recording_id().to_string());
        let chunk = Chunk::from_arrow_msg(&arrow).unwrap();
        let ent = entities.entry(chunk.entity_path().to_string()).or_default();
        if chunk.is_static() {
            if let Some(v) = chunk.iter_slices::<String>(names).last() {
                ent.names = v.iter().map(|s| s.to_string()).collect();
            }
            continue;
        }
        ent.timelines
            .extend(chunk.timelines().keys().map(|t| t.to_string()));
        let steps: Vec<i64> = chunk
            .timelines()
            .get(&step)
            .map(|c| c.times().map(|t| t.as_i64()).collect())
            .unwrap_or_default();
        let secs: Vec<f64> = chunk
            .timelines()
            .get(&sim_time)
            .map(|c| c.times().map(|t| t.as_i64() as f64 * 1e-9).collect())
            .unwrap_or_default();
        for (i, v) in chunk.iter_slices::<f64>(scalars).enumerate() {
            let row = ent.rows.entry(steps[i]).or_default();
            row.0 = secs[i];
            row.1 = v.to_vec();
        }
    }
    assert_eq!(ids.len(), 1, "{}: recording stores {ids:?}", path.display());
    Decoded {
        recording_id: ids.into_iter().next().unwrap(),
        entities,
    }
}

fn col(df: &DataFrame, name: &str) -> Vec<Option<f64>> {
    df.column(name)
        .unwrap()
        .cast(&DataType::Float64)
        .unwrap()
        .f64()
        .unwrap()
        .iter()
        .collect()
}

fn strings(df: &DataFrame, name: &str) -> Vec<String> {
    df.column(name)
        .unwrap()
        .str()
        .unwrap()
        .iter()
        .map(|s| s.unwrap().to_string())
        .collect()
}

/// Equal as recorded: the same f64, or both undefined (NaN in the recording,
/// null or NaN in runs.parquet).
fn same(got: f64, want: Option<f64>) -> bool {
    match want {
        Some(w) if !w.is_nan() => got == w,
        _ => got.is_nan(),
    }
}

fn scratch() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("estlab-rrd-decode-{}", std::process::id()));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn every_recording_decodes_in_rust_and_holds_runs_parquet_values() {
    let dir = scratch();
    let file = dir.join("rrd-decode.yaml");
    fs::write(&file, SMALL).unwrap();
    let out = dir.join("out");
    let status = Command::new(env!("CARGO_BIN_EXE_estlab"))
        .args(["experiment", file.to_str().unwrap()])
        .args(["--out", out.to_str().unwrap(), "--quiet", "--record", "all"])
        .status()
        .unwrap();
    assert!(status.success());
    let df = ParquetReader::new(fs::File::open(out.join("data/rrd-decode/runs.parquet")).unwrap())
        .finish()
        .unwrap();
    let (scenario, estimator) = (strings(&df, "scenario"), strings(&df, "estimator"));
    let (seed, step) = (col(&df, "seed"), col(&df, "step"));
    let (t, truth, hat, p_tt, omega, z) = (
        col(&df, "t"),
        col(&df, "theta_true"),
        col(&df, "theta_hat"),
        col(&df, "p_tt"),
        col(&df, "omega_hat"),
        col(&df, "z"),
    );
    let modes = [col(&df, "mode_p_0"), col(&df, "mode_p_1")];
    // Rows of runs.parquet per (scenario, seed) and estimator, in order.
    let mut by: BTreeMap<(String, i64), BTreeMap<String, Vec<usize>>> = BTreeMap::new();
    for i in 0..df.height() {
        by.entry((scenario[i].clone(), seed[i].unwrap() as i64))
            .or_default()
            .entry(estimator[i].clone())
            .or_default()
            .push(i);
    }
    let files: BTreeSet<String> = fs::read_dir(out.join("reports/rrd-decode/recordings"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    let expected: BTreeSet<String> = by
        .keys()
        .map(|(s, seed)| format!("{s}_seed{seed:04}.rrd"))
        .collect();
    assert_eq!(files, expected);
    assert_eq!(files.len(), 4);
    let mut checked = 0usize;
    for ((sc, sd), rows_of) in &by {
        let path = out.join(format!(
            "reports/rrd-decode/recordings/{sc}_seed{sd:04}.rrd"
        ));
        let rec = decode(&path);
        let at = path.display();
        assert_eq!(
            rec.recording_id,
            format!("rrd-decode-{sc}-seed{sd:04}"),
            "{at}"
        );
        for (name, e) in &rec.entities {
            if !e.rows.is_empty() {
                assert_eq!(
                    e.timelines,
                    BTreeSet::from(["sim_time".to_string(), "step".to_string()]),
                    "{at}{name}"
                );
            }
        }
        let theta = &rec.entities["/theta"];
        let om = &rec.entities["/omega"];
        let labels: Vec<&String> = theta.names.iter().skip(1).step_by(3).collect();
        assert_eq!(
            theta.names[0], "truth",
            "{at}: /theta series {:?}",
            theta.names
        );
        assert_eq!(
            labels.iter().map(|s| s.as_str()).collect::<BTreeSet<_>>(),
            rows_of.keys().map(String::as_str).collect::<BTreeSet<_>>(),
            "{at}: /theta series {:?}",
            theta.names
        );
        assert_eq!(theta.names.len(), 1 + 3 * labels.len(), "{at}");
        // One row per step of the run, the truth of the first loop shown.
        let first = &rows_of[labels[0].as_str()];
        assert_eq!(theta.rows.len(), first.len(), "{at}: /theta rows");
        for &i in first {
            let k = step[i].unwrap() as i64;
            let (secs, v) = &theta.rows[&k];
            assert!(
                (secs - t[i].unwrap()).abs() < 1e-9,
                "{at}: step {k} at {secs} s"
            );
            assert!(same(v[0], truth[i]), "{at}: truth at step {k}: {}", v[0]);
        }
        for (j, label) in labels.iter().enumerate() {
            let c = 1 + 3 * j;
            for &i in &rows_of[label.as_str()] {
                let k = step[i].unwrap() as i64;
                let v = &theta.rows[&k].1;
                let (x, p) = (hat[i], p_tt[i]);
                let band = x
                    .zip(p)
                    .map(|(x, p)| (x - 2.0 * p.sqrt(), x + 2.0 * p.sqrt()));
                assert!(
                    same(v[c], x),
                    "{at}: {label} θ̂ at step {k}: {} vs {x:?}",
                    v[c]
                );
                assert!(
                    same(v[c + 1], band.map(|b| b.0)),
                    "{at}: {label} θ̂ − 2σ at {k}"
                );
                assert!(
                    same(v[c + 2], band.map(|b| b.1)),
                    "{at}: {label} θ̂ + 2σ at {k}"
                );
                let w = om.rows[&k].1[c];
                assert!(
                    same(w, omega[i]),
                    "{at}: {label} ω̂ at step {k}: {w} vs {:?}",
                    omega[i]
                );
                checked += 1;
            }
        }
        // The readings: a point at each step with one, and none elsewhere.
        let zs = &rec.entities["/theta/z"];
        let want: BTreeMap<i64, f64> = first
            .iter()
            .filter_map(|&i| z[i].map(|v| (step[i].unwrap() as i64, v)))
            .collect();
        assert!(!want.is_empty() && want.keys().all(|k| k % SENSOR_EVERY == 0));
        let got: BTreeMap<i64, f64> = zs.rows.iter().map(|(k, (_, v))| (*k, v[0])).collect();
        assert_eq!(got, want, "{at}: readings");
        // The IMM's mode probabilities, a series per mode.
        let mp = &rec.entities["/imm/mode_p"];
        for (m, mode) in modes.iter().enumerate() {
            let a = mp
                .names
                .iter()
                .position(|n| *n == format!("imm μ{m}"))
                .unwrap_or_else(|| panic!("{at}: /imm/mode_p series {:?}", mp.names));
            for &i in &rows_of["imm"] {
                let k = step[i].unwrap() as i64;
                assert!(
                    same(mp.rows[&k].1[a], mode[i]),
                    "{at}: imm μ{m} at step {k}"
                );
            }
        }
    }
    // Every row of runs.parquet was found in its recording.
    assert_eq!(checked, df.height());
    let _ = fs::remove_dir_all(&dir);
}
