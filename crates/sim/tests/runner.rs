//! The closed loop against its contract.

use estlab_sim::{Outcome, Registry, config, simulate_run};

/// The package root as cargo gives it when it runs the test (not as it was at
/// compile time: a shared target directory may hold a build from another clone).
fn manifest_dir() -> std::path::PathBuf {
    std::env::var_os("CARGO_MANIFEST_DIR")
        .map_or_else(|| env!("CARGO_MANIFEST_DIR").into(), Into::into)
}

fn experiment(name: &str) -> config::Experiment {
    let path = manifest_dir()
        .join("../../experiments")
        .join(format!("{name}.yaml"));
    config::load(&path, &Registry::builtin()).unwrap()
}

/// `z − θ_true` is the same draw for every estimator, up to the rounding of the
/// addition and the subtraction (a few ulps of θ), and it is `σ_z` times the
/// run's measurement stream.
#[test]
fn every_estimator_sees_the_same_measurement_noise() {
    let exp = experiment("kick");
    for run in 0..3 {
        let out = simulate_run(&exp, run);
        let tape = estlab_sim::noise::NoiseTape::draw(exp.run_seed(run), exp.steps, 2, 1);
        let sigma_z = exp.scenarios[0].sensors[0].sigma;
        let mut measured = 0;
        for t in &out.traces {
            assert_eq!(t.len(), 500);
            for k in 0..t.len() {
                let Some(z) = t.z[0][k] else { continue };
                measured += 1;
                let noise = z - t.truth[0][k];
                let expected = sigma_z * tape.measurement[k];
                let ulps = 4.0 * f64::EPSILON * t.truth[0][k].abs().max(z.abs());
                assert!(
                    (noise - expected).abs() <= ulps,
                    "{} run {run} step {k}: {noise} vs {expected}",
                    exp.estimators[t.estimator].label
                );
            }
        }
        assert_eq!(measured, 100 * out.traces.len());
        // And the same initial truth, bit for bit.
        for t in &out.traces {
            assert_eq!(
                (t.truth[0][0], t.truth[1][0]),
                (out.traces[0].truth[0][0], out.traces[0].truth[1][0])
            );
        }
    }
}

#[test]
fn measurements_arrive_every_fifth_step_and_torque_is_clipped() {
    let exp = experiment("saturation");
    let out = simulate_run(&exp, 0);
    for t in &out.traces {
        assert_eq!(t.outcome, Outcome::Completed);
        assert_eq!(t.len(), 500);
        for (k, z) in t.z[0].iter().enumerate() {
            assert_eq!(z.is_some(), k % 5 == 0, "step {k}");
        }
        assert!(t.u[0].iter().all(|u| u.abs() <= 15.0));
        // The saturation scenario does saturate, and u is the clipped u_cmd.
        assert!(t.u_cmd[0].iter().any(|u| u.abs() > 15.0));
        for (u, c) in t.u[0].iter().zip(&t.u_cmd[0]) {
            assert_eq!(*u, c.clamp(-15.0, 15.0));
        }
    }
}

#[test]
fn adding_an_estimator_or_scenario_changes_no_one_elses_trace() {
    let exp = experiment("kick");
    let mut bigger = exp.clone();
    bigger.estimators.insert(0, exp.estimators[2].clone());
    bigger.estimators[0].label = "extra".into();
    bigger
        .scenarios
        .insert(0, experiment("nominal").scenarios[0].clone());
    let a = simulate_run(&exp, 4);
    let b = simulate_run(&bigger, 4);
    let ne = bigger.estimators.len();
    for t in &a.traces {
        let u = &b.traces[(t.scenario + 1) * ne + t.estimator + 1];
        assert_eq!(t.estimate, u.estimate);
        assert_eq!(t.z, u.z);
    }
}

#[test]
fn dropout_delivers_nothing_inside_its_window() {
    let exp = experiment("dropout");
    let sc = &exp.scenarios[0];
    // dropout.yaml: 3.0 s ≤ t < 3.5 s at 50 Hz.
    assert_eq!(sc.dropouts, vec![(150, 175)]);
    let out = simulate_run(&exp, 0);
    let t = &out.traces[0];
    for (k, z) in t.z[0].iter().enumerate() {
        let blind = (150..175).contains(&k);
        assert_eq!(z.is_some(), k % 5 == 0 && !blind, "step {k}");
    }
}
