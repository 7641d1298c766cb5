//! The cart-pole through the whole lab: its columns come from its layout, all
//! four estimators run, and on its nominal scenario the filters told the true Q
//! are consistent.

mod common;
use common::manifest_dir;
use estlab_sim::{Outcome, Registry, config, simulate_run};
use estlab_tables::collect::Collector;
use estlab_tables::{runs, summary};

fn experiment() -> config::Experiment {
    let path = manifest_dir().join("../../experiments/cart-pole-kick.yaml");
    config::load(&path, &Registry::builtin()).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn columns_follow_the_layout() {
    let exp = experiment();
    let cols = runs::columns(&exp);
    let expected: Vec<&str> = vec![
        "experiment",
        "scenario",
        "estimator",
        "seed",
        "step",
        "t",
        "pos_true",
        "vel_true",
        "theta_true",
        "omega_true",
        "z_pos",
        "z_theta",
        "u_cmd",
        "u",
        "pos_hat",
        "vel_hat",
        "theta_hat",
        "omega_hat",
        "cov_pos_pos",
        "cov_pos_vel",
        "cov_pos_theta",
        "cov_pos_omega",
        "cov_vel_vel",
        "cov_vel_theta",
        "cov_vel_omega",
        "cov_theta_theta",
        "cov_theta_omega",
        "cov_omega_omega",
        "nees",
        "nis",
        "status",
        "run",
        "reason",
    ];
    assert_eq!(cols, expected);
    let out = simulate_run(&exp, 0);
    let frame = runs::frame(&exp, &out).unwrap();
    let names: Vec<String> = frame
        .get_column_names()
        .iter()
        .map(|s| s.to_string())
        .collect();
    assert_eq!(names, expected);
    // The recorded covariance entries are those of a symmetric P: cov_a_b for a ≤ b.
    assert_eq!(out.traces[0].cov.len(), 10);
}

fn collect(exp: &config::Experiment) -> Collector {
    let mut c = Collector::new(exp);
    for run in 0..exp.runs {
        let out = simulate_run(exp, run);
        c.add(exp, &out);
    }
    c
}

/// The twin of the consistency test: the same experiment with the filters on
/// explicit Euler, whose discretisation error is unmodelled, must fail the band
/// (ANEES above it), so the test below can tell a consistent filter from one that
/// is not.
#[test]
fn with_an_euler_model_the_filters_are_overconfident() {
    let path = manifest_dir().join("../../experiments/cart-pole-kick.yaml");
    let text = std::fs::read_to_string(path)
        .unwrap()
        .replace("filter_model: rk4", "filter_model: euler");
    let exp = config::parse("euler", &text, &Registry::builtin()).unwrap();
    assert_eq!(exp.runs, 100);
    let c = collect(&exp);
    let nominal = exp
        .scenarios
        .iter()
        .position(|s| s.name == "nominal")
        .unwrap();
    let cons = c.consistency(nominal, 0);
    let band = cons.nees_band.unwrap();
    let anees = cons.mean_anees(0..exp.steps as usize);
    assert!(anees > band.hi, "Euler: ANEES {anees} not above {band:?}");
    assert!(cons.anees_in_band(0..exp.steps as usize) < 0.9);
}

#[test]
fn nominal_anees_lies_in_its_band_and_all_four_estimators_run() {
    let exp = experiment();
    assert_eq!(exp.runs, 100);
    let c = collect(&exp);
    let t = summary::tables(&exp, &c);
    let labels: Vec<&str> = exp.estimators.iter().map(|e| e.label.as_str()).collect();
    assert_eq!(labels, ["ekf-analytic", "ekf-fd", "ukf", "naive-diff"]);
    let nominal = exp
        .scenarios
        .iter()
        .position(|s| s.name == "nominal")
        .unwrap();
    for (e, spec) in exp.estimators.iter().enumerate() {
        let label = &spec.label;
        let rows: Vec<_> = c.rows.iter().filter(|r| r.estimator == e).collect();
        assert_eq!(rows.len(), 200, "{label}: 100 runs × 2 scenarios");
        if !spec.model_based {
            // Differencing the readings in the loop topples the pole in some runs:
            // a result the tables report, not a failure of the lab.
            continue;
        }
        let cons = c.consistency(nominal, e);
        let band = cons.nees_band.unwrap();
        // χ²(4·100)/100 band: [3.46, 4.57].
        assert!(
            (band.lo - 3.46).abs() < 0.01 && (band.hi - 4.57).abs() < 0.01,
            "{band:?}"
        );
        let share = cons.anees_in_band(0..exp.steps as usize);
        assert!(
            share >= 0.9,
            "{label}: ANEES in its band on {:.1} % of the nominal steps",
            100.0 * share
        );
        for r in rows {
            assert_eq!(r.outcome, Outcome::Completed, "{label} run {}", r.run);
        }
    }
    // The tables name the cart-pole's states and its force.
    let frame = summary::summary_frame(&exp, &t).unwrap();
    for col in [
        "rmse_pos",
        "rmse_vel",
        "rmse_theta",
        "rmse_omega",
        "peak_omega_error",
        "rms_force",
    ] {
        assert!(frame.column(col).is_ok(), "summary.csv has no {col}");
    }
    let ekf = t
        .summary
        .iter()
        .find(|r| r.scenario == "kick" && r.estimator == "ekf-analytic")
        .unwrap();
    let naive = t
        .summary
        .iter()
        .find(|r| r.scenario == "kick" && r.estimator == "naive-diff")
        .unwrap();
    assert!(
        naive.mean("rmse_omega") > ekf.mean("rmse_omega"),
        "differencing noisy angles should cost pole-rate error"
    );
}
