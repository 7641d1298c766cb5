//! The chains of 20 and 64 states through the whole lab on the faer filters:
//! block covariance columns, every estimator completing, the faer EKF giving the
//! nalgebra EKF's answer, and the filters told the true Q consistent before the
//! kick.

mod common;
use common::manifest_dir;
use estlab_sim::{Outcome, Registry, config, simulate_run};
use estlab_tables::collect::Collector;
use estlab_tables::{runs, summary};

fn experiment(name: &str) -> config::Experiment {
    let path = manifest_dir().join(format!("../../experiments/{name}.yaml"));
    config::load(&path, &Registry::builtin()).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn chain_20_columns_keep_each_pendulums_covariance_block() {
    let exp = experiment("chain-20");
    let cols = runs::columns(&exp);
    // 6 keys, 20 truth, 10 readings, 2·10 inputs, 20 estimates, 3·10 covariance
    // entries, nees, nis, status, run, reason.
    assert_eq!(cols.len(), 6 + 20 + 10 + 20 + 20 + 30 + 5);
    for c in [
        "theta_0_true",
        "omega_9_true",
        "z_theta_3",
        "u_cmd_0",
        "u_9",
        "omega_9_hat",
        "cov_theta_0_theta_0",
        "cov_theta_0_omega_0",
        "cov_omega_9_omega_9",
    ] {
        assert!(cols.iter().any(|x| x == c), "no column {c}");
    }
    assert!(!cols.iter().any(|x| x == "cov_theta_0_theta_1"));
    let out = simulate_run(&exp, 0);
    let frame = runs::frame(&exp, &out).unwrap();
    let names: Vec<String> = frame
        .get_column_names()
        .iter()
        .map(|s| s.to_string())
        .collect();
    assert_eq!(names, cols);
    assert_eq!(out.traces[0].cov.len(), 30);
}

#[test]
fn chain_20_faer_equals_nalgebra_and_is_consistent_before_the_kick() {
    let exp = experiment("chain-20");
    let labels: Vec<&str> = exp.estimators.iter().map(|e| e.label.as_str()).collect();
    assert_eq!(
        labels,
        ["ekf-analytic", "ekf-faer", "ukf-faer", "naive-diff"]
    );
    let mut c = Collector::new(&exp);
    for run in 0..exp.runs {
        let out = simulate_run(&exp, run);
        for tr in &out.traces {
            assert_eq!(tr.outcome, Outcome::Completed, "run {run}");
        }
        // The two EKFs see the same readings in their own closed loops; with
        // estimates equal to round-off the loops stay together.
        let (a, b) = (&out.traces[0], &out.traces[1]);
        for (ca, cb) in a.estimate.iter().zip(&b.estimate) {
            for (x, y) in ca.iter().zip(cb) {
                assert!(
                    (x - y).abs() <= 1e-9 * y.abs().max(1.0),
                    "run {run}: {x} vs {y}"
                );
            }
        }
        c.add(&exp, &out);
    }
    let kick_step = exp.scenarios[0].disturbance_step().unwrap() as usize;
    for (e, spec) in exp.estimators.iter().enumerate() {
        if !spec.model_based {
            continue;
        }
        let cons = c.consistency(0, e);
        let share = cons.anees_in_band(0..kick_step);
        assert!(
            share >= 0.9,
            "{}: ANEES in its χ²(20·100)/100 band on {:.1} % of the steps before the kick",
            spec.label,
            100.0 * share
        );
    }
    let t = summary::tables(&exp, &c);
    let md = summary::markdown_tables(&exp, &t);
    assert!(md.contains("RMSE θ₉ (rad)"), "{md}");
    assert!(
        !md.contains("RMSE θ₅"),
        "only the first and last pendulum are shown"
    );
    let frame = summary::summary_frame(&exp, &t).unwrap();
    assert!(frame.column("rmse_omega_5").is_ok());
}

#[test]
fn chain_64_runs_end_to_end_on_faer() {
    let exp = experiment("chain-64");
    assert_eq!(exp.layout().n(), 64);
    let mut c = Collector::new(&exp);
    for run in 0..2 {
        let out = simulate_run(&exp, run);
        for tr in &out.traces {
            assert_eq!(tr.outcome, Outcome::Completed, "run {run}");
            assert!(tr.nees.iter().all(|v| v.is_finite()));
        }
        c.add(&exp, &out);
    }
    let t = summary::tables(&exp, &c);
    let ekf = t
        .summary
        .iter()
        .find(|r| r.estimator == "ekf-faer")
        .unwrap();
    let naive = t
        .summary
        .iter()
        .find(|r| r.estimator == "naive-diff")
        .unwrap();
    assert!(naive.mean("rmse_omega_0") > 1.5 * ekf.mean("rmse_omega_0"));
    assert!(summary::markdown_tables(&exp, &t).contains("RMSE ω₃₁"));
}
