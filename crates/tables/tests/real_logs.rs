//! `experiments/real-swingup.yaml` end to end on the three shipped DFKI logs
//! (4 noise seeds here; the experiment has 20): every estimator completes on
//! every log, the tables name the reference, and what the measurements of
//! the real-logs issue found holds — the ranking changes from log to log
//! (naive differencing wins on the DDP swing-up) and every filter is
//! overconfident there (time-averaged NIS above its band).

mod common;
use common::manifest_dir;
use estlab_sim::{Registry, config, simulate_run};
use estlab_tables::replay::{self, ReplayCollector, RunStats};

fn experiment() -> config::Experiment {
    let path = manifest_dir().join("../../experiments/real-swingup.yaml");
    let mut exp = config::load(&path, &Registry::builtin()).unwrap_or_else(|e| panic!("{e}"));
    exp.runs = 4;
    exp
}

#[test]
fn the_three_logs_replay_through_every_estimator() {
    let exp = experiment();
    assert!(exp.is_replay());
    assert_eq!(exp.scenarios.len(), 3);
    let mut c = ReplayCollector::new(&exp);
    for run in 0..exp.runs {
        let out = simulate_run(&exp, run);
        let stats: Vec<RunStats> = out.traces.iter().map(|t| RunStats::of(&exp, t)).collect();
        c.add(&out, stats);
    }
    let rows = replay::rows(&exp, &c);
    assert_eq!(rows.len(), 12);
    let get = |sc: &str, est: &str| {
        rows.iter()
            .find(|r| r.scenario == sc && r.estimator == est)
            .unwrap()
    };
    for r in &rows {
        assert_eq!(r.diverged, 0, "{} on {}", r.estimator, r.scenario);
        assert!(r.rmse_ref[0].mean.is_finite() && r.rmse_ref[0].mean > 0.0);
        assert!(r.anis_band.is_some());
    }
    // On the DDP swing-up naive differencing beats the EKF; on the energy-shaping
    // one the EKF beats it.
    assert!(
        get("ddp", "naive-diff").rmse_ref[0].mean < get("ddp", "ekf-analytic").rmse_ref[0].mean
    );
    assert!(
        get("energy-shaping", "ekf-analytic").rmse_ref[0].mean
            < get("energy-shaping", "naive-diff").rmse_ref[0].mean
    );
    for sc in ["energy-shaping", "ddp", "pd-identification"] {
        let r = get(sc, "ekf-analytic");
        assert!(r.anis > r.anis_band.unwrap().hi, "{sc}: ANIS {}", r.anis);
    }
    // One reading a step (m = 1): ℓ per reading = −½·(ln 2π + mean ln S +
    // mean NIS), so w = ℓ + ½·ANIS + ½·ln 2π is −½·(mean ln S). Each update's
    // S = R + H·P·Hᵀ ≥ R bounds it above by −½·ln R (2.81 for σ = 0.06 rad);
    // a filter whose S stays below e⁻² rad² puts it above 1. Without the
    // ln det S term w would be 0; with its sign flipped, negative.
    for r in &rows {
        if r.estimator == "naive-diff" {
            continue;
        }
        let (s, e) = (
            exp.scenarios
                .iter()
                .position(|s| s.name == r.scenario)
                .unwrap(),
            exp.estimators
                .iter()
                .position(|e| e.label == r.estimator)
                .unwrap(),
        );
        let big_r = exp.estimators[e].r_scale * exp.scenarios[s].sensors[0].sigma.powi(2);
        let w = r.loglik_per_reading + 0.5 * r.anis + 0.5 * (2.0 * std::f64::consts::PI).ln();
        assert!(
            w > 1.0 && w <= -0.5 * big_r.ln() + 1e-9,
            "{} on {}: ℓ per reading {}, ANIS {}: −½·mean ln S = {w}",
            r.estimator,
            r.scenario,
            r.loglik_per_reading,
            r.anis
        );
    }
    let facts = replay::log_facts(&exp);
    assert_eq!(facts.len(), 3);
    for f in &facts {
        let (rms, n) = f.model_fit.unwrap();
        assert!(rms.is_finite() && n > 10, "{}: {rms} over {n}", f.scenario);
        assert_eq!(f.reference_noise[0].1, "velocity");
    }
    let md = replay::markdown(&exp, &rows, &facts);
    assert!(
        md.contains("Reference for omega: the log's `velocity` column"),
        "{md}"
    );
    let frame = replay::summary_frame(&exp, &rows, &facts).unwrap();
    for col in [
        "rmse_omega_ref",
        "rmse_omega_ref_ci95",
        "anis",
        "anis_band_lo",
        "anis_band_hi",
        "ljung_box_q",
        "ljung_box_p",
        "whiteness_reject_share",
        "loglik_per_reading",
    ] {
        assert!(frame.column(col).is_ok(), "summary.csv has no {col}");
    }
}

/// A Parquet log replays exactly as the CSV it was made from, and a null in it
/// is refused with its row and column.
#[test]
fn a_parquet_log_replays_as_its_csv() {
    use polars_core::prelude::*;
    use polars_io::prelude::*;
    estlab_sim::log::set_parquet_reader(estlab_tables::logs::read_parquet_columns);
    let dir = std::env::temp_dir().join(format!("estlab-parquet-log-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv = manifest_dir().join("../../data/fixtures/dfki/ddp_swingup.csv");
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut cols: Vec<Vec<f64>> = vec![Vec::new(); 4];
    for line in text.lines().skip(1) {
        for (c, v) in line.split(',').enumerate() {
            cols[c].push(v.trim().parse().unwrap());
        }
    }
    let names = ["time", "position", "velocity", "torque"];
    let write = |path: &std::path::Path, cols: &[Vec<Option<f64>>]| {
        let columns: Vec<Column> = names
            .iter()
            .zip(cols)
            .map(|(n, c)| Column::new((*n).into(), c.clone()))
            .collect();
        let mut df = DataFrame::new(cols[0].len(), columns).unwrap();
        ParquetWriter::new(std::fs::File::create(path).unwrap())
            .finish(&mut df)
            .unwrap();
    };
    let some: Vec<Vec<Option<f64>>> = cols
        .iter()
        .map(|c| c.iter().map(|v| Some(*v)).collect())
        .collect();
    let pq = dir.join("ddp.parquet");
    write(&pq, &some);
    let exp_on = |file: &std::path::Path| {
        let yaml = format!(
            "description: parquet\nruns: 2\nrates: {{ filter_hz: 50, sensor_hz: 10 }}\nplant: {{ kind: dfki-pendulum }}\nfilter: {{ q_scale: 1 }}\nestimators: [ekf-analytic, ukf]\nscenarios:\n  - name: ddp\n    log: {{ file: {} }}\n",
            file.display()
        );
        config::parse_in(
            "parquet",
            &yaml,
            &Registry::builtin(),
            std::path::Path::new("."),
        )
    };
    let (a, b) = (exp_on(&csv).unwrap(), exp_on(&pq).unwrap());
    for run in 0..2 {
        let (x, y) = (simulate_run(&a, run), simulate_run(&b, run));
        for (tx, ty) in x.traces.iter().zip(&y.traces) {
            assert_eq!(tx.estimate, ty.estimate);
            assert_eq!(tx.reference, ty.reference);
        }
    }
    let mut holes = some.clone();
    holes[1][7] = None;
    let bad = dir.join("holes.parquet");
    write(&bad, &holes);
    let err = exp_on(&bad).unwrap_err();
    let msg = format!("{err:?}");
    assert!(
        msg.contains("holes.parquet: row 8, column `position`"),
        "{msg}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A replay with an adaptive filter gets the "Adapted noise" table: one row
/// per log and entry, each the mean over the noise seeds of the trace's
/// last-third average (read here independently), and no truth (the rig's
/// noise is not known).
#[test]
fn a_replay_tables_what_an_adaptive_filter_made_of_the_rigs_noise() {
    // real-swingup.yaml with the adaptive EKF alone and the logs' paths
    // absolute, read from a temporary file.
    let root = manifest_dir().join("../..");
    let text = std::fs::read_to_string(root.join("experiments/real-swingup.yaml"))
        .unwrap()
        .replace(
            "estimators: [ekf-analytic, ekf-fd, ukf, naive-diff]",
            "estimators: [ekf-sage-husa]",
        )
        .replace("../data/", &format!("{}/data/", root.display()));
    let dir = std::env::temp_dir().join(format!("estlab-adaptive-replay-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("real-swingup-adaptive.yaml");
    std::fs::write(&path, text).unwrap();
    let mut exp = config::load(&path, &Registry::builtin()).unwrap_or_else(|e| panic!("{e}"));
    std::fs::remove_dir_all(&dir).unwrap();
    exp.runs = 3;
    assert!(exp.adapts_noise());
    let mut c = ReplayCollector::new(&exp);
    let mut outs = Vec::new();
    for run in 0..exp.runs {
        let out = simulate_run(&exp, run);
        let stats: Vec<RunStats> = out.traces.iter().map(|t| RunStats::of(&exp, t)).collect();
        c.add(&out, stats);
        outs.push(out);
    }
    let rows = c.adapted(&exp);
    let names: Vec<String> = exp.noise_entries().into_iter().map(|e| e.0).collect();
    assert_eq!(rows.len(), 3 * names.len());
    for a in &rows {
        let s = exp
            .scenarios
            .iter()
            .position(|sc| sc.name == a.scenario)
            .unwrap();
        let col = names.iter().position(|n| *n == a.entry).unwrap();
        let per_run: Vec<f64> = outs
            .iter()
            .map(|o| {
                let tr = &o.traces[s];
                let from = tr.len() * 2 / 3;
                let v: Vec<f64> = tr.noise[col][from..].iter().flatten().copied().collect();
                v.iter().sum::<f64>() / v.len() as f64
            })
            .collect();
        let mean = per_run.iter().sum::<f64>() / per_run.len() as f64;
        assert_eq!(a.adapted.n, 3, "{a:?}");
        assert!(
            (a.adapted.mean - mean).abs() <= 1e-12 * mean.abs(),
            "{a:?} vs {mean}"
        );
        assert!(a.truth.is_none(), "{a:?}");
    }
    let md = estlab_tables::summary::adapted_markdown(&exp, &rows);
    assert!(md.contains("unknown for a replayed log"), "{md}");
}
