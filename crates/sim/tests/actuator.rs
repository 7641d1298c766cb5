//! Actuator models (docs/actuator.md) against independent formulations: an
//! ideal actuator is no actuator, bit for bit; the truth's lag is the
//! Runge–Kutta solution of the system with the lag's state appended, which
//! plants/pendulum-motor-lag.yaml writes as a model file; the filters get the
//! inputs the section says; `refilter` replays what the runner's filters did.

mod common;
use common::manifest_dir;
use estlab_model::{Dynamics, rk4, rk4_varying};
use estlab_sim::actuator::{Actuator, ActuatorState};
use estlab_sim::plants::{Plant, PlantSpec, Truth};
use estlab_sim::{Registry, config, simulate_run};
use nalgebra::SVector;

fn parse(text: &str) -> config::Experiment {
    config::parse_in(
        "a",
        text,
        &Registry::builtin(),
        &manifest_dir().join("../../experiments"),
    )
    .unwrap_or_else(|e| panic!("{e:?}"))
}

const KICK: &str = "      - kick: { t: 6.0, delta_omega: 2.2 }\n";

fn with_scenarios(head: &str, scenarios: &[(&str, &str)]) -> String {
    let mut t = format!("description: d\nruns: 3\n{head}scenarios:\n");
    for (name, actuator) in scenarios {
        t += &format!("  - name: {name}\n");
        if !actuator.is_empty() {
            t += &format!("    actuator: {actuator}\n");
        }
        t += &format!("    events:\n{KICK}");
    }
    t
}

/// `actuator: {}` is the clip alone: every trace is the same as without a
/// section, bit for bit.
#[test]
fn an_ideal_actuator_changes_nothing() {
    let exp = parse(&with_scenarios("", &[("none", ""), ("ideal", "{}")]));
    assert_eq!(exp.scenarios[1].actuator, Some(Actuator::IDEAL));
    let e = exp.estimators.len();
    for run in 0..3 {
        let out = simulate_run(&exp, run);
        for i in 0..e {
            let (a, b) = (&out.traces[i], &out.traces[e + i]);
            assert_eq!(a.truth, b.truth);
            assert_eq!(a.estimate, b.estimate);
            assert_eq!(a.cov, b.cov);
            assert_eq!(a.u, b.u);
            assert_eq!(a.u_cmd, b.u_cmd);
        }
    }
}

/// The pendulum with the lag's state appended, written out by hand:
/// `θ̇ = ω`, `ω̇ = g/L·sin θ − b·ω + τ/(mL²)`, `τ̇ = (a − τ)/T`.
struct Augmented {
    t: f64,
}

impl Dynamics<3, 1> for Augmented {
    fn derivative(&self, x: &SVector<f64, 3>, u: &SVector<f64, 1>) -> SVector<f64, 3> {
        let p = estlab_model::PendulumParams::default();
        SVector::<f64, 3>::new(
            x[1],
            p.g / p.length * x[0].sin() - p.damping * x[1] + x[2] / (p.mass * p.length * p.length),
            (u[0] - x[2]) / self.t,
        )
    }
}

/// The truth's lag — the exact first-order response fed to the pendulum's
/// Runge–Kutta stages — against Runge–Kutta on the augmented system (the lag
/// integrated numerically), and plants/pendulum-motor-lag.yaml's own truth
/// against that augmented system, over 10 s of commands that saturate,
/// reverse and rest. The model file is the hand-written system to 1e-12; the
/// exact lag and the integrated one differ by Runge–Kutta's error alone: below
/// 1e-6 at the truth's 10 substeps, and 16 times smaller (fourth order) at 20.
#[test]
fn the_lag_in_the_truth_is_the_augmented_systems_solution() {
    let lag = 0.04;
    let a = Actuator {
        lag,
        ..Actuator::IDEAL
    };
    let file = parse(
        "description: d\nruns: 1\nplant: { file: ../plants/pendulum-motor-lag.yaml }\nscenarios:\n  - name: a\n",
    );
    let PlantSpec::Model3x1x1(plant) = &file.plant else {
        panic!("plants/pendulum-motor-lag.yaml is a model file of 3 states, 1 reading, 1 input");
    };
    assert!(matches!(file.scenarios[0].truth, Truth::Model(_)));
    let file_truth = plant.truth(&file.scenarios[0].truth).unwrap();
    let pendulum = estlab_model::PendulumParams::default();
    let dt = 0.02;
    let limits = SVector::<f64, 1>::new(15.0);
    // (exact lag vs integrated, model file vs hand-written), largest relative.
    let run = |substeps: u32| {
        let mut state = ActuatorState::<1>::default();
        let mut x2 = SVector::<f64, 2>::new(0.3, -0.2);
        let mut x3 = SVector::<f64, 3>::new(0.3, -0.2, 0.0);
        let mut xf = x3;
        let (mut exact, mut by_file) = (0.0f64, 0.0f64);
        let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(1.0);
        for k in 0..500 {
            let t = k as f64 * dt;
            // Commands from the exact-lag run's own state, so the three see
            // the same commands.
            let c = SVector::<f64, 1>::new(if t < 1.0 {
                40.0
            } else if t < 2.0 {
                -8.0 * (3.0 * t).sin()
            } else if t < 4.0 {
                -30.0 * x3[0] - 8.0 * x3[1]
            } else {
                0.0
            });
            let out = state.step(&a, &c, &limits, dt);
            x2 = rk4_varying(&pendulum, &x2, |s| out.at(s), dt, substeps);
            x3 = rk4(&Augmented { t: lag }, &x3, &out.held, dt, substeps);
            xf = rk4(&file_truth, &xf, &out.held, dt, substeps);
            for (got, want) in [(x2[0], x3[0]), (x2[1], x3[1]), (out.at(dt)[0], x3[2])] {
                exact = exact.max(rel(got, want));
            }
            for i in 0..3 {
                by_file = by_file.max(rel(xf[i], x3[i]));
            }
        }
        (exact, by_file)
    };
    let (d10, f10) = run(10);
    let (d20, f20) = run(20);
    assert!(
        f10 < 1e-12 && f20 < 1e-12,
        "the model file is off the hand-written system: {f10:.3e}, {f20:.3e}"
    );
    assert!(
        d10 < 1e-6,
        "exact lag vs integrated at 10 substeps: {d10:.3e}"
    );
    let order = d10 / d20;
    assert!(
        (10.0..25.0).contains(&order),
        "halving the substep divides the difference by {order:.2} ({d10:.3e} → {d20:.3e}), not ≈ 16"
    );
    // The check can fail: a lag fed to the stages as the step's start value
    // (held over the step) misses by far more.
    let (substeps, mut state) = (10, ActuatorState::<1>::default());
    let (mut x2, mut x3) = (
        SVector::<f64, 2>::new(0.3, -0.2),
        SVector::<f64, 3>::new(0.3, -0.2, 0.0),
    );
    let mut off = 0.0f64;
    for _ in 0..50 {
        let c = SVector::<f64, 1>::new(10.0);
        let out = state.step(&a, &c, &limits, dt);
        x2 = rk4(&pendulum, &x2, &out.start, dt, substeps);
        x3 = rk4(&Augmented { t: lag }, &x3, &out.held, dt, substeps);
        off = off.max((x2[1] - x3[1]).abs());
    }
    assert!(off > 1e-3, "{off}");
}

/// The filters predict with the step mean of the applied input when they know
/// the actuator, else with the clipped command; the recorded `u` is what the
/// truth feels. And `refilter` — the replay `tune` and `identify` score —
/// gives the runner's NIS sum over the run, for both.
#[test]
fn filters_get_what_the_section_says_and_refilter_replays_them() {
    let exp = parse(&with_scenarios(
        "estimators: [ekf-analytic, ukf]\n",
        &[
            (
                "known",
                "{ gain: 0.8, dead_zone: 0.5, rate_limit: 200, lag: 0.04 }",
            ),
            (
                "unknown",
                "{ gain: 0.8, dead_zone: 0.5, rate_limit: 200, lag: 0.04, filters_know_actuator: false }",
            ),
        ],
    ));
    let out = simulate_run(&exp, 1);
    let dt = exp.dt;
    for tr in &out.traces {
        let a = exp.scenarios[tr.scenario].actuator.unwrap();
        // `u` is the actuator's step mean of the commands.
        let mut s = ActuatorState::<1>::default();
        for k in 0..tr.len() {
            let c = SVector::<f64, 1>::new(tr.u_cmd[0][k]);
            let m = s.step(&a, &c, &SVector::<f64, 1>::new(15.0), dt).mean(dt)[0];
            assert_eq!(tr.u[0][k], m, "step {k}");
        }
        let spec = &exp.estimators[tr.estimator];
        let (scores, _) = estlab_sim::refilter::refilter_innovations(
            &exp,
            tr,
            spec.q_scale,
            spec.r_scale,
            usize::MAX,
        )
        .unwrap();
        let nis: f64 = tr.nis.iter().flatten().sum();
        assert!(
            (scores.nis_sum - nis).abs() <= 1e-12 * nis,
            "{}: refilter NIS {} vs the run's {nis}",
            exp.scenarios[tr.scenario].name,
            scores.nis_sum
        );
    }
    // The two scenarios' filters differ (one knows), and the knowing one
    // follows the truth better on ω.
    let rmse = |s: usize| {
        let tr = &out.traces[s * 2];
        let n = tr.len() as f64;
        (tr.truth[1]
            .iter()
            .zip(&tr.estimate[1])
            .map(|(a, b)| (a - b).powi(2))
            .sum::<f64>()
            / n)
            .sqrt()
    };
    assert!(rmse(0) < rmse(1), "{} vs {}", rmse(0), rmse(1));
}

#[test]
fn bad_actuator_fields_are_named() {
    for (section, path, words) in [
        ("{ gain: -1 }", "scenarios[0].actuator.gain", "positive"),
        (
            "{ dead_zone: -0.1 }",
            "scenarios[0].actuator.dead_zone",
            "≥ 0",
        ),
        (
            "{ rate_limit: 0 }",
            "scenarios[0].actuator.rate_limit",
            "positive",
        ),
        ("{ lag: -0.04 }", "scenarios[0].actuator.lag", "≥ 0"),
        (
            "{ gian: 0.8 }",
            "scenarios[0].actuator",
            "unknown field `gian`",
        ),
    ] {
        let text = with_scenarios("", &[("a", section)]);
        let err = config::parse("a", &text, &Registry::builtin()).unwrap_err();
        assert!(
            err.iter()
                .any(|p| p.path.starts_with(path) && p.message.contains(words)),
            "{section}: {err:?}"
        );
    }
    // In the plant section too.
    let err = config::parse(
        "a",
        "description: d\nplant: { kind: pendulum, actuator: { lag: .nan } }\nscenarios:\n  - name: a\n",
        &Registry::builtin(),
    )
    .unwrap_err();
    assert!(
        err.iter().any(|p| p.path == "plant.actuator.lag"),
        "{err:?}"
    );
}

/// On a replayed log a known actuator acts on the logged torques without the
/// clip (a log is replayed as logged, beyond the plant's limits too): an
/// ideal one changes nothing, bit for bit, and a gain scales every torque,
/// the DFKI logs' up to 17.6 N·m against the rig's 1.5 N·m limit included.
#[test]
fn a_known_actuator_on_a_log_scales_the_logged_torques_without_the_clip() {
    let log = |actuator: &str| {
        parse(&format!(
            "description: d\nruns: 1\nplant: {{ kind: dfki-pendulum{actuator} }}\nfilter: {{ q_scale: 1 }}\nestimators: [ekf-analytic]\nscenarios:\n  - name: pd\n    log: {{ file: ../data/fixtures/dfki/pd_system_identification.csv }}\n"
        ))
    };
    let (none, ideal, gain) = (
        log(""),
        log(", actuator: {}"),
        log(", actuator: { gain: 0.8 }"),
    );
    let (a, b, c) = (
        &simulate_run(&none, 0).traces[0],
        &simulate_run(&ideal, 0).traces[0],
        &simulate_run(&gain, 0).traces[0],
    );
    assert_eq!(a.estimate, b.estimate);
    assert_eq!(a.u, b.u);
    let beyond = a.u_cmd[0].iter().filter(|u| u.abs() > 1.5).count();
    assert!(beyond > 10, "{beyond}");
    for k in 0..a.len() {
        assert_eq!(c.u_cmd[0][k], a.u[0][k]);
        assert_eq!(c.u[0][k], 0.8 * a.u[0][k], "step {k}");
    }
    assert_ne!(a.estimate, c.estimate);
    // refilter replays the gain the same way.
    let spec = &gain.estimators[0];
    let s =
        estlab_sim::refilter::refilter(&gain, c, spec.q_scale, spec.r_scale, usize::MAX).unwrap();
    let nis: f64 = c.nis.iter().flatten().sum();
    assert!(
        (s.nis_sum - nis).abs() <= 1e-12 * nis,
        "{} vs {nis}",
        s.nis_sum
    );
}

/// What `estlab identify` sets for a fitted actuator field: a model file's own
/// `actuator:` is kept (its lag stays while the gain is fitted), and a
/// scenario's actuator the filters do not know — the truth's — gives way to
/// the filters' instead of lending them its fields.
#[test]
fn fitted_actuator_fields_go_over_the_filters_actuator() {
    let dir = std::env::temp_dir().join(format!("estlab-actuator-set-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let model = std::fs::read_to_string(manifest_dir().join("../../plants/pendulum.yaml")).unwrap()
        + "actuator: { lag: 0.04 }\n";
    std::fs::write(dir.join("motor.yaml"), model).unwrap();
    let text = "description: d\nruns: 1\nplant: { file: motor.yaml }\nscenarios:\n  - name: own\n  - name: truth\n    actuator: { gain: 0.5, dead_zone: 1.0, filters_know_actuator: false }\n";
    let exp = config::parse_in("a", text, &Registry::builtin(), &dir).unwrap();
    assert_eq!(exp.scenarios[0].actuator.unwrap().lag, 0.04);
    let mut doc: serde_yaml::Value = serde_yaml::from_str(text).unwrap();
    config::set_actuator_values(&mut doc, &dir, &[("gain".into(), 0.9)]).unwrap();
    let exp = config::parse_in(
        "a",
        &serde_yaml::to_string(&doc).unwrap(),
        &Registry::builtin(),
        &dir,
    )
    .unwrap_or_else(|p| panic!("{p:?}"));
    let want = Actuator {
        gain: 0.9,
        lag: 0.04,
        ..Actuator::IDEAL
    };
    for sc in &exp.scenarios {
        assert_eq!(sc.actuator, Some(want), "{}", sc.name);
    }
    // A plant without inputs refuses an actuator.
    let err = config::parse_in(
        "a",
        "description: d\nplant: { file: ../plants/lorenz63.yaml, actuator: { gain: 2 } }\nscenarios:\n  - name: a\n",
        &Registry::builtin(),
        &manifest_dir().join("../../experiments"),
    )
    .unwrap_err();
    assert!(
        err.iter()
            .any(|p| p.path == "plant.actuator" && p.message.contains("no inputs")),
        "{err:?}"
    );
}
