//! The closed loop against its contract.

mod common;
use common::manifest_dir;
use estlab_sim::{Outcome, Registry, config, simulate_run};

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

/// The kick lands on the truth's ω at the step of its time, and nowhere else:
/// with the same seed, a kicked and an unkicked run agree bit for bit up to
/// step 299, and at step 300 (t = 6 s at 50 Hz) the truth's ω differs by the
/// kick, 2.2 rad/s, and θ not at all. (The same noise tape drives both.)
#[test]
fn the_kick_lands_on_the_truth_at_its_step() {
    let text = |events: &str| {
        format!(
            "description: kick placement\nruns: 2\nduration_s: 6.4\nestimators: [ekf-analytic]\nscenarios:\n  - name: s\n{events}"
        )
    };
    let kicked = config::parse(
        "k",
        &text("    events:\n      - kick: { t: 6.0, delta_omega: 2.2 }\n"),
        &Registry::builtin(),
    )
    .unwrap();
    let quiet = config::parse("q", &text(""), &Registry::builtin()).unwrap();
    for run in 0..2 {
        let (a, b) = (simulate_run(&kicked, run), simulate_run(&quiet, run));
        let (a, b) = (&a.traces[0], &b.traces[0]);
        for k in 0..300 {
            assert_eq!(
                (a.truth[0][k], a.truth[1][k]),
                (b.truth[0][k], b.truth[1][k]),
                "run {run}: the truths differ at step {k}, before the kick"
            );
        }
        assert_eq!(a.truth[0][300], b.truth[0][300], "θ moved at the kick");
        let jump = a.truth[1][300] - b.truth[1][300];
        assert!(
            (jump - 2.2).abs() < 1e-12,
            "run {run}: ω jumped by {jump} at step 300"
        );
    }
}

/// x₀ is drawn from the scenario's prior: over 4,000 runs of one step the
/// initial truth's mean and covariance match the prior's within five
/// standard errors (mean: σ/√n; variance: σ²·√(2/n); covariance: √((σ₁²σ₂²+c²)/n)).
#[test]
fn the_initial_truth_is_drawn_from_the_prior() {
    let text = "description: prior draws\nruns: 4000\nduration_s: 0.02\nestimators: [naive-diff]\nprior: { mean: [0.05, -0.2], cov: [[0.01, 0.004], [0.004, 0.09]] }\nscenarios:\n  - name: s\n";
    let exp = config::parse("p", text, &Registry::builtin()).unwrap();
    let n = exp.runs as f64;
    let x0: Vec<[f64; 2]> = (0..exp.runs)
        .map(|r| {
            let t = &simulate_run(&exp, r).traces[0];
            [t.truth[0][0], t.truth[1][0]]
        })
        .collect();
    let mean = |i: usize| x0.iter().map(|x| x[i]).sum::<f64>() / n;
    let (m0, m1) = (mean(0), mean(1));
    let cov = |i: usize, j: usize, mi: f64, mj: f64| {
        x0.iter().map(|x| (x[i] - mi) * (x[j] - mj)).sum::<f64>() / (n - 1.0)
    };
    let (c00, c01, c11) = (cov(0, 0, m0, m0), cov(0, 1, m0, m1), cov(1, 1, m1, m1));
    let (s00, s01, s11) = (0.01f64, 0.004f64, 0.09f64);
    assert!((m0 - 0.05).abs() < 5.0 * (s00 / n).sqrt(), "mean θ₀ {m0}");
    assert!((m1 + 0.2).abs() < 5.0 * (s11 / n).sqrt(), "mean ω₀ {m1}");
    assert!(
        (c00 - s00).abs() < 5.0 * s00 * (2.0 / n).sqrt(),
        "var θ₀ {c00}"
    );
    assert!(
        (c11 - s11).abs() < 5.0 * s11 * (2.0 / n).sqrt(),
        "var ω₀ {c11}"
    );
    assert!(
        (c01 - s01).abs() < 5.0 * ((s00 * s11 + s01 * s01) / n).sqrt(),
        "cov θ₀ω₀ {c01}"
    );
}

/// The control law itself, from docs/plants/pendulum.md: u_cmd = −Kp·θ̂ − Kd·ω̂
/// with Kp = 30, Kd = 8 by default, on the estimate of the same step (after
/// its update), and with the gains an experiment sets.
#[test]
fn the_controller_is_the_documented_pd_law_on_the_estimate() {
    for (gains, kp, kd) in [
        ("", 30.0, 8.0),
        ("controller: { kp: 12, kd: 3 }\n", 12.0, 3.0),
    ] {
        let text = format!(
            "description: control law\nruns: 1\nduration_s: 2.0\nestimators: [ekf-analytic, naive-diff]\n{gains}scenarios:\n  - name: s\n"
        );
        let exp = config::parse("c", &text, &Registry::builtin()).unwrap();
        for t in &simulate_run(&exp, 0).traces {
            for k in 0..t.len() {
                let want = -kp * t.estimate[0][k] - kd * t.estimate[1][k];
                assert!(
                    (t.u_cmd[0][k] - want).abs() <= 1e-12 * want.abs().max(1.0),
                    "step {k}: u_cmd {} vs {want}",
                    t.u_cmd[0][k]
                );
            }
        }
    }
}

/// The cause of a divergence is typed in a run and read back from a
/// `runs.parquet`'s reason by `Cause::from_logged`: every plant's failure
/// wording reads back as a plant failure, a run that could not start as a
/// setup failure, and the estimator's wordings as the estimator's.
#[test]
fn every_divergence_wording_reads_back_as_its_cause() {
    use estlab_sim::Cause;
    use estlab_sim::plants::Plant;
    use estlab_sim::runner::SETUP_PREFIX;
    let mut plants = 0;
    for name in [
        "kick",
        "cart-pole-kick",
        "chain-20",
        "chain-64",
        "tip-camera",
    ] {
        let exp = experiment(name);
        let reason = estlab_sim::with_plant!(&exp.plant, p => p.failure(&nalgebra::SVector::from_element(3.0)));
        let reason = reason.unwrap_or_else(|| panic!("{name}: every angle at 3 rad is a fall"));
        assert_eq!(
            Cause::from_logged(&reason),
            Cause::PlantFailure,
            "{name}: {reason}"
        );
        plants += 1;
    }
    assert_eq!(plants, 5);
    for reason in [
        "ekf-analytic: NEES 1.234e7 exceeds 1e6",
        "ukf: non-finite estimate or NEES",
        "ukf: update: S is not positive definite (Cholesky failed)",
    ] {
        assert_eq!(Cause::from_logged(reason), Cause::Estimator, "{reason}");
    }
    let setup = format!("{SETUP_PREFIX}estimator: invalid estimator parameter: n + λ ≤ 0");
    assert_eq!(Cause::from_logged(&setup), Cause::Setup);
}

/// `imm`'s list and map parameters reach it structured from an experiment
/// file (the contract's example), and a bad one is refused with its field.
#[test]
fn imm_reads_its_modes_and_transition_from_the_experiment_file() {
    use estlab_estimators::ImmParams;
    let text = "description: imm\nruns: 1\nduration_s: 2\nestimators:\n  - { name: imm, modes: [ { q_scale: 1 }, { q_scale: 100, r_scale: 2 } ], transition: [[0.98, 0.02], [0.10, 0.90]], filter: ekf-analytic }\nscenarios:\n  - name: kick\n    events: [ { kick: { t: 1.0, delta_omega: 2.2 } } ]\n";
    let exp = config::parse("imm", text, &Registry::builtin()).unwrap_or_else(|p| panic!("{p:?}"));
    let p = exp.estimators[0]
        .params
        .get::<ImmParams>()
        .expect("imm's parameters");
    assert_eq!(
        p.modes
            .iter()
            .map(|m| (m.q_scale, m.r_scale))
            .collect::<Vec<_>>(),
        vec![(1.0, 1.0), (100.0, 2.0)]
    );
    assert_eq!(p.transition, vec![vec![0.98, 0.02], vec![0.1, 0.9]]);
    let out = simulate_run(&exp, 0);
    assert_eq!(out.traces[0].outcome, Outcome::Completed);
    let bad = text.replace("[0.10, 0.90]", "[0.10, 0.80]");
    let err = config::parse("imm", &bad, &Registry::builtin()).expect_err("rows must sum to 1");
    let msg = format!("{err:?}");
    assert!(msg.contains("transition[1]"), "{msg}");
}

/// The resolved configuration the recordings show is YAML holding what a run
/// uses: the kick in steps, the resolved runs and seed, the noise scales.
#[test]
fn the_resolved_configuration_is_yaml_with_the_values_a_run_uses() {
    let exp = experiment("kick").with_runs(7).unwrap().with_seed(11);
    let doc: serde_yaml::Value = serde_yaml::from_str(&exp.resolved_yaml()).unwrap();
    assert_eq!(doc["runs"].as_u64(), Some(7));
    assert_eq!(doc["seed"].as_u64(), Some(11));
    assert_eq!(doc["steps"].as_u64(), Some(exp.steps));
    let kick = &doc["scenarios"][0]["kicks"][0];
    assert_eq!(kick["step"].as_u64(), Some(exp.scenarios[0].kicks[0].step));
    assert_eq!(kick["state"].as_str(), Some("omega"));
    assert_eq!(
        kick["delta"].as_f64(),
        Some(exp.scenarios[0].kicks[0].delta)
    );
    let labels: Vec<&str> = doc["estimators"]
        .as_sequence()
        .unwrap()
        .iter()
        .map(|e| e["label"].as_str().unwrap())
        .collect();
    let want: Vec<&str> = exp.estimators.iter().map(|e| e.label.as_str()).collect();
    assert_eq!(labels, want);
    assert_eq!(
        doc["estimators"][0]["q_scale"].as_f64(),
        Some(exp.estimators[0].q_scale)
    );
}
