//! Model files (docs/plants/model-files.md): the shipped files reproduce the
//! built-in plants for every estimator, and a system with no built-in plant
//! is checked against an independent EKF written out by hand.

use estlab_sim::{Outcome, Registry, RunTrace, config, simulate_run};

fn plants_dir() -> String {
    format!("{}/../../plants", env!("CARGO_MANIFEST_DIR"))
}

fn every_estimator() -> String {
    Registry::builtin()
        .names()
        .iter()
        .map(|n| format!("  - {n}\n"))
        .collect()
}

/// `a` and `b` agree to `tol` relative (absolute below 1).
fn close(a: f64, b: f64, tol: f64) -> bool {
    (a.is_nan() && b.is_nan()) || (a - b).abs() <= tol * a.abs().max(b.abs()).max(1.0)
}

fn assert_same(a: &RunTrace, b: &RunTrace, tol: f64, what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: rows");
    assert_eq!(a.outcome.status(), b.outcome.status(), "{what}: outcome");
    let cols = |t: &RunTrace| {
        let mut c: Vec<(String, Vec<f64>)> = Vec::new();
        for (i, x) in t.truth.iter().enumerate() {
            c.push((format!("truth[{i}]"), x.clone()));
        }
        for (i, x) in t.estimate.iter().enumerate() {
            c.push((format!("estimate[{i}]"), x.clone()));
        }
        for (i, x) in t.cov.iter().enumerate() {
            c.push((format!("cov[{i}]"), x.clone()));
        }
        for (i, x) in t.u.iter().enumerate() {
            c.push((format!("u[{i}]"), x.clone()));
        }
        for (i, x) in t.z.iter().enumerate() {
            c.push((
                format!("z[{i}]"),
                x.iter().map(|v| v.unwrap_or(f64::NAN)).collect(),
            ));
        }
        c.push(("nees".into(), t.nees.clone()));
        c
    };
    for ((name, x), (_, y)) in cols(a).iter().zip(cols(b).iter()) {
        for (k, (p, q)) in x.iter().zip(y).enumerate() {
            assert!(close(*p, *q, tol), "{what}: {name} at step {k}: {p} vs {q}");
        }
    }
}

#[test]
fn pendulum_file_is_the_builtin_pendulum_for_every_estimator() {
    let scenario =
        "scenarios:\n  - name: kick\n    events:\n      - kick: { t: 6.0, delta_omega: 2.2 }\n";
    let builtin = format!(
        "description: built-in\nruns: 3\nestimators:\n{}{scenario}",
        every_estimator()
    );
    let file = format!(
        "description: file\nruns: 3\nplant: {{ file: {}/pendulum.yaml }}\nestimators:\n{}{scenario}",
        plants_dir(),
        every_estimator()
    );
    let reg = Registry::builtin();
    let a = config::parse("a", &builtin, &reg).unwrap();
    let b = config::parse("b", &file, &reg).unwrap_or_else(|e| panic!("{e:#?}"));
    assert_eq!(a.estimators.len(), b.estimators.len());
    assert!(b.plant.model_spec().is_some());
    for run in 0..3 {
        let (ta, tb) = (simulate_run(&a, run), simulate_run(&b, run));
        for (x, y) in ta.traces.iter().zip(&tb.traces) {
            let what = format!("run {run}, {}", a.estimators[x.estimator].label);
            assert_same(x, y, 1e-9, &what);
        }
    }
}

#[test]
fn a_mismatched_parameter_changes_the_truth_only() {
    // model_mismatch on a model file: the truth's length is 1.2 m, the filters
    // keep 1.0 m. Equal to the built-in pendulum's mismatch of the same value.
    let ev = "      - model_mismatch: { parameters: { length: 1.2 } }\n";
    let ev_builtin = "      - model_mismatch: { length: 1.2 }\n";
    let text = |plant: &str, ev: &str| {
        format!(
            "description: m\nruns: 2\n{plant}estimators: [ekf-analytic, ukf, pf]\nscenarios:\n  - name: long\n    events:\n{ev}"
        )
    };
    let reg = Registry::builtin();
    let a = config::parse("a", &text("", ev_builtin), &reg).unwrap();
    let b = config::parse(
        "b",
        &text(
            &format!("plant: {{ file: {}/pendulum.yaml }}\n", plants_dir()),
            ev,
        ),
        &reg,
    )
    .unwrap_or_else(|e| panic!("{e:#?}"));
    for run in 0..2 {
        let (ta, tb) = (simulate_run(&a, run), simulate_run(&b, run));
        for (x, y) in ta.traces.iter().zip(&tb.traces) {
            assert_same(x, y, 1e-9, &format!("mismatch run {run}"));
        }
    }
    // And it is a mismatch: the truth differs from the nominal file's.
    let nominal = config::parse(
        "n",
        &text(
            &format!("plant: {{ file: {}/pendulum.yaml }}\n", plants_dir()),
            "      - kick: { t: 9.0, delta_omega: 0.0 }\n",
        ),
        &reg,
    )
    .unwrap();
    let (tn, tb) = (simulate_run(&nominal, 0), simulate_run(&b, 0));
    let diff = tn.traces[0].truth[0]
        .iter()
        .zip(&tb.traces[0].truth[0])
        .map(|(p, q)| (p - q).abs())
        .fold(0.0, f64::max);
    assert!(
        diff > 1e-3,
        "the mismatch did not change the truth ({diff})"
    );
    assert!(matches!(tb.traces[0].outcome, Outcome::Completed));
}

/// The unicycle of `plants/unicycle.yaml`, its EKF written out by hand with
/// the Jacobians derived on paper (not through the compiled model):
///
/// ```text
/// f(x, u) = x + dt·[v cos h, v sin h, ω]     F = I + dt·[[0, 0, −v sin h], [0, 0, v cos h], [0, 0, 0]]
/// r = √((x−lx)² + (y−ly)²)                   ∂r = [(x−lx)/r, (y−ly)/r, 0]
/// b = atan2(ly−y, lx−x) − h                  ∂b = [(ly−y)/r², −(lx−x)/r², −1]
/// ```
#[test]
fn unicycle_ekf_equals_an_ekf_written_by_hand() {
    use nalgebra::{Matrix2, Matrix2x3, Matrix3, Vector2, Vector3};
    let text = format!(
        "description: u\nruns: 2\nplant: {{ file: {}/unicycle.yaml }}\nestimators: [ekf-analytic]\nscenarios:\n  - name: n\n  - name: kicked\n    events:\n      - kick: {{ t: 5.0, delta_heading: 0.3 }}\n",
        plants_dir()
    );
    let exp = config::parse("u", &text, &Registry::builtin()).unwrap_or_else(|e| panic!("{e:#?}"));
    let (lx, ly, dt) = (6.0_f64, 4.0_f64, 0.02_f64);
    let q = Matrix3::from_diagonal(&Vector3::new(1e-4, 1e-4, 1e-5)) * dt;
    let r = Matrix2::new(0.05 * 0.05, 0.0, 0.0, 0.02 * 0.02);
    let mut checked = 0;
    for run in 0..2 {
        for t in &simulate_run(&exp, run).traces {
            assert!(matches!(t.outcome, Outcome::Completed));
            let mut x = Vector3::new(0.0, 0.0, 0.0);
            let mut p = Matrix3::from_diagonal(&Vector3::new(0.01, 0.01, 0.0025));
            for k in 0..t.len() {
                if let (Some(zr), Some(zb)) = (t.z[0][k], t.z[1][k]) {
                    let (dx, dy) = (x[0] - lx, x[1] - ly);
                    let r2 = dx * dx + dy * dy;
                    let range = r2.sqrt();
                    let h = Vector2::new(range, (ly - x[1]).atan2(lx - x[0]) - x[2]);
                    let hj = Matrix2x3::new(dx / range, dy / range, 0.0, -dy / r2, dx / r2, -1.0);
                    let s = hj * p * hj.transpose() + r;
                    let gain = p * hj.transpose() * s.try_inverse().unwrap();
                    x += gain * (Vector2::new(zr, zb) - h);
                    let ikh = Matrix3::identity() - gain * hj;
                    p = ikh * p * ikh.transpose() + gain * r * gain.transpose();
                    p = (p + p.transpose()) * 0.5;
                }
                for i in 0..3 {
                    let got = t.estimate[i][k];
                    assert!(
                        close(got, x[i], 1e-9),
                        "run {run} step {k} x[{i}]: {got} vs {}",
                        x[i]
                    );
                }
                for (c, (a, b)) in [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]
                    .iter()
                    .enumerate()
                {
                    let got = t.cov[c][k];
                    assert!(
                        close(got, p[(*a, *b)], 1e-9),
                        "run {run} step {k} P[{a},{b}]: {got} vs {}",
                        p[(*a, *b)]
                    );
                }
                checked += 1;
                let (v, w) = (t.u[0][k], t.u[1][k]);
                let f = Matrix3::new(
                    1.0,
                    0.0,
                    -dt * v * x[2].sin(),
                    0.0,
                    1.0,
                    dt * v * x[2].cos(),
                    0.0,
                    0.0,
                    1.0,
                );
                x = Vector3::new(
                    x[0] + dt * v * x[2].cos(),
                    x[1] + dt * v * x[2].sin(),
                    x[2] + dt * w,
                );
                p = f * p * f.transpose() + q;
                p = (p + p.transpose()) * 0.5;
            }
        }
    }
    assert_eq!(checked, 2 * 2 * 500);
}

#[test]
fn unicycle_open_loop_is_its_formula_of_t() {
    // u_cmd(t) = [0.5 + 0.2 sin(0.5 t), 0.3 cos(0.2 t)] at t = k·dt, inside the limits.
    let text = format!(
        "description: u\nruns: 1\nplant: {{ file: {}/unicycle.yaml }}\nestimators: [ukf]\nscenarios:\n  - name: n\n",
        plants_dir()
    );
    let exp = config::parse("u", &text, &Registry::builtin()).unwrap();
    // The layout the tables and recordings read: focus and phase as the file
    // says, and readings of expressions, not of states.
    let l = exp.layout();
    assert_eq!(l.states[l.focus].name, "heading");
    assert_eq!(l.phase_states(), (0, 1));
    assert!(l.sensors.iter().all(|s| !s.direct));
    assert!(l.rate_pairs().is_empty());
    assert_eq!(
        l.input_columns(),
        (
            vec!["u_cmd_v".to_string(), "u_cmd_turn".to_string()],
            vec!["u_v".to_string(), "u_turn".to_string()]
        )
    );
    let t = &simulate_run(&exp, 0).traces[0];
    for k in 0..t.len() {
        let time = k as f64 * 0.02;
        assert!((t.u_cmd[0][k] - (0.5 + 0.2 * (0.5 * time).sin())).abs() < 1e-12);
        assert!((t.u_cmd[1][k] - 0.3 * (0.2 * time).cos()).abs() < 1e-12);
    }
}

/// `plants/pendulum.yaml` with `edits` applied, written where the test can name it.
fn edited_pendulum(tag: &str, edits: &[(&str, &str)]) -> std::path::PathBuf {
    let mut text = std::fs::read_to_string(format!("{}/pendulum.yaml", plants_dir())).unwrap();
    for (from, to) in edits {
        assert!(text.contains(from), "pendulum.yaml has no `{from}`");
        text = text.replace(from, to);
    }
    let dir = std::env::temp_dir().join(format!("estlab-model-file-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("{tag}.yaml"));
    std::fs::write(&path, text).unwrap();
    path
}

/// The built-in pendulum with `plant_extra` in its `plant:` section, against
/// a model file, on `events`, for `estimators`: equal to 1e-9.
fn assert_equivalent(plant_extra: &str, file: &std::path::Path, estimators: &str, events: &str) {
    let scenario = format!("scenarios:\n  - name: s\n    events:\n{events}");
    let a = format!(
        "description: a\nruns: 3\nplant: {{ kind: pendulum{plant_extra} }}\nestimators: {estimators}\n{scenario}"
    );
    let b = format!(
        "description: b\nruns: 3\nplant: {{ file: {} }}\nestimators: {estimators}\n{scenario}",
        file.display()
    );
    let reg = Registry::builtin();
    let a = config::parse("a", &a, &reg).unwrap_or_else(|e| panic!("{e:#?}"));
    let b = config::parse("b", &b, &reg).unwrap_or_else(|e| panic!("{e:#?}"));
    for run in 0..3 {
        let (ta, tb) = (simulate_run(&a, run), simulate_run(&b, run));
        for (x, y) in ta.traces.iter().zip(&tb.traces) {
            assert_same(
                x,
                y,
                1e-9,
                &format!("run {run}, {}", a.estimators[x.estimator].label),
            );
            assert_eq!(x.outcome, y.outcome.clone().with_reason_of(&x.outcome));
        }
    }
}

trait SameReason {
    /// `self` with `other`'s reason text (the plants word their failures differently).
    fn with_reason_of(self, other: &Outcome) -> Outcome;
}

impl SameReason for Outcome {
    fn with_reason_of(self, other: &Outcome) -> Outcome {
        match (self, other) {
            (Outcome::Diverged { step, t, cause, .. }, Outcome::Diverged { reason, .. }) => {
                Outcome::Diverged {
                    step,
                    t,
                    cause,
                    reason: reason.clone(),
                }
            }
            (o, _) => o,
        }
    }
}

#[test]
fn rk4_filters_and_state_feedback_equal_the_builtin() {
    // The filters' model by RK4 with 4 substeps (F by the chain rule through
    // the stages), and the PD law written as a state-feedback gain.
    let file = edited_pendulum(
        "rk4-gain",
        &[
            (
                "filter: euler, filter_substeps: 1",
                "filter: rk4, filter_substeps: 4",
            ),
            (
                "  law: { torque: -kp*theta_hat - kd*omega_hat }",
                "  state_feedback: { gain: [[30, 8]] }",
            ),
        ],
    );
    assert_equivalent(
        ", filter_model: rk4, filter_substeps: 4",
        &file,
        "[ekf-analytic, ekf-fd, ukf, iekf]",
        "      - kick: { t: 6.0, delta_omega: 2.2 }\n",
    );
}

#[test]
fn a_pendulum_that_falls_fails_at_the_builtins_step() {
    // A 9 rad/s kick topples it past |θ| = π/2: the same step, as a plant failure.
    let file = edited_pendulum("falls", &[]);
    assert_equivalent(
        "",
        &file,
        "[ekf-analytic, ukf]",
        "      - kick: { t: 2.0, delta_omega: 9.0 }\n",
    );
    let text = format!(
        "description: f\nruns: 1\nplant: {{ file: {} }}\nestimators: [ekf-analytic]\nscenarios:\n  - name: s\n    events:\n      - kick: {{ t: 2.0, delta_omega: 9.0 }}\n",
        file.display()
    );
    let exp = config::parse("f", &text, &Registry::builtin()).unwrap();
    let t = &simulate_run(&exp, 0).traces[0];
    match &t.outcome {
        Outcome::Diverged { cause, reason, .. } => {
            assert_eq!(*cause, estlab_sim::Cause::PlantFailure);
            assert!(reason.contains("pendulum-file fell: |θ| > π/2"), "{reason}");
            assert_eq!(
                estlab_sim::Cause::from_logged(reason),
                estlab_sim::Cause::PlantFailure
            );
        }
        other => panic!("it did not fall: {other:?}"),
    }
}

#[test]
fn an_indexed_family_is_the_oscillator_it_spells() {
    // q[i]' = s·q[i+1] with s = +1 for i = 0 and −1 for i = 1 (through sign):
    // q0' = q1, q1' = −q0, a harmonic oscillator, written as a family of 2,
    // with an angle-like reading of q0. Its undamped, noise-free truth is
    // q0(t) = q0(0)·cos t + q1(0)·sin t.
    let dir = std::env::temp_dir().join(format!("estlab-model-file-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("oscillator.yaml");
    std::fs::write(
        &path,
        "kind: model\nname: oscillator\nstates: { q: { count: 2 } }\ninputs: { force: {} }\n\
         dynamics:\n  q[i]: (1 - 2*i)*q[i+1] + i*force\n\
         discretisation: { truth_substeps: 20, filter: rk4, filter_substeps: 2 }\n\
         sensors:\n  q0: { measure: \"q[0]\", sigma: 0.01 }\n\
         process_noise: none\nprior: { mean: [1, 0], std: [0.1, 0.1] }\n",
    )
    .unwrap();
    let text = format!(
        "description: o\nruns: 2\nplant: {{ file: {} }}\nestimators: [ekf-analytic, ukf]\nscenarios:\n  - name: s\n",
        path.display()
    );
    let exp = config::parse("o", &text, &Registry::builtin()).unwrap_or_else(|e| panic!("{e:#?}"));
    let names: Vec<&str> = exp.layout().states.iter().map(|s| s.name).collect();
    assert_eq!(names, ["q_0", "q_1"]);
    // q_0 has the rate q_1 (its equation is the bare state): naive differencing applies.
    assert_eq!(exp.layout().states[0].rate, Some(1));
    for run in 0..2 {
        let t = &simulate_run(&exp, run).traces[0];
        let (a, b) = (t.truth[0][0], t.truth[1][0]);
        for k in (0..t.len()).step_by(50) {
            let time = k as f64 * 0.02;
            let want = a * time.cos() + b * time.sin();
            assert!(
                (t.truth[0][k] - want).abs() < 1e-9,
                "step {k}: {} vs {want}",
                t.truth[0][k]
            );
        }
    }
}

#[test]
fn a_mismatched_landmark_moves_the_readings_not_the_filters() {
    // landmark-offset: the truth's lx is 6.2 m. The range readings are the
    // truth's range to (6.2, 4) plus N(0, 0.05²): their residual about it has
    // mean within 4 standard errors of 0, while about (6.0, 4) it is biased.
    let text = format!(
        "description: u\nruns: 4\nplant: {{ file: {}/unicycle.yaml }}\nestimators: [ekf-analytic]\nscenarios:\n  - name: off\n    events:\n      - model_mismatch: {{ parameters: {{ lx: 6.2 }} }}\n",
        plants_dir()
    );
    let exp = config::parse("u", &text, &Registry::builtin()).unwrap();
    let (mut true_res, mut nominal_res) = (Vec::new(), Vec::new());
    for run in 0..4 {
        let t = &simulate_run(&exp, run).traces[0];
        for k in 0..t.len() {
            if let Some(z) = t.z[0][k] {
                let (x, y) = (t.truth[0][k], t.truth[1][k]);
                true_res.push(z - ((x - 6.2_f64).powi(2) + (y - 4.0_f64).powi(2)).sqrt());
                nominal_res.push(z - ((x - 6.0_f64).powi(2) + (y - 4.0_f64).powi(2)).sqrt());
            }
        }
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let se = 0.05 / (true_res.len() as f64).sqrt();
    assert!(
        mean(&true_res).abs() < 4.0 * se,
        "{} vs se {se}",
        mean(&true_res)
    );
    assert!(mean(&nominal_res) > 20.0 * se, "{}", mean(&nominal_res));
}

#[test]
fn dfki_file_replays_the_real_logs_as_the_builtin_rig_for_every_estimator() {
    // real-swingup.yaml (three logs of the real rig, replayed open loop), with
    // the built-in `dfki-pendulum` and with plants/dfki-pendulum.yaml.
    let dir = format!("{}/../../experiments", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(format!("{dir}/real-swingup.yaml")).unwrap();
    let text = text.replace("runs: 20", "runs: 2").replace(
        "estimators: [ekf-analytic, ekf-fd, ukf, naive-diff]",
        &format!("estimators:\n{}", every_estimator()),
    );
    let file = text.replace(
        "plant: { kind: dfki-pendulum }",
        "plant: { file: ../plants/dfki-pendulum.yaml }",
    );
    assert_ne!(text, file);
    let reg = Registry::builtin();
    let a = config::parse_in("a", &text, &reg, std::path::Path::new(&dir))
        .unwrap_or_else(|e| panic!("{e:#?}"));
    let b = config::parse_in("b", &file, &reg, std::path::Path::new(&dir))
        .unwrap_or_else(|e| panic!("{e:#?}"));
    assert!(b.is_replay() && b.plant.model_spec().is_some());
    for run in 0..2 {
        let (ta, tb) = (simulate_run(&a, run), simulate_run(&b, run));
        assert_eq!(ta.traces.len(), tb.traces.len());
        for (x, y) in ta.traces.iter().zip(&tb.traces) {
            let what = format!(
                "run {run}, {} on {}",
                a.estimators[x.estimator].label, a.scenarios[x.scenario].name
            );
            assert_same(x, y, 1e-9, &what);
            for (p, q) in x.reference.iter().zip(&y.reference) {
                assert_eq!(p, q, "{what}: the reference");
            }
        }
    }
}

#[test]
fn cart_pole_file_is_the_builtin_cart_pole_for_every_estimator() {
    // cart-pole-kick.yaml (LQR on the estimate, both positions read, a pole
    // kick), the filters on RK4 as there; the file's LQR gain is computed from
    // its own compiled model the same way.
    let dir = format!("{}/../../experiments", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(format!("{dir}/cart-pole-kick.yaml")).unwrap();
    let text = text.replace(
        "runs: 100",
        &format!("runs: 2\nestimators:\n{}", every_estimator()),
    );
    let mut model = std::fs::read_to_string(format!("{}/cart-pole.yaml", plants_dir())).unwrap();
    model = model.replace(
        "filter: euler, filter_substeps: 1",
        "filter: rk4, filter_substeps: 1",
    );
    let tmp = std::env::temp_dir().join(format!("estlab-model-file-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    let path = tmp.join("cart-pole-rk4.yaml");
    std::fs::write(&path, model).unwrap();
    let file = text.replace(
        "plant: { kind: cart-pole, filter_model: rk4 }",
        &format!("plant: {{ file: {} }}", path.display()),
    );
    assert_ne!(text, file);
    let reg = Registry::builtin();
    let a = config::parse_in("a", &text, &reg, std::path::Path::new(&dir))
        .unwrap_or_else(|e| panic!("{e:#?}"));
    let b = config::parse_in("b", &file, &reg, std::path::Path::new(&dir))
        .unwrap_or_else(|e| panic!("{e:#?}"));
    assert!(b.plant.model_spec().is_some());
    for run in 0..2 {
        let (ta, tb) = (simulate_run(&a, run), simulate_run(&b, run));
        for (x, y) in ta.traces.iter().zip(&tb.traces) {
            let what = format!(
                "run {run}, {} on {}",
                a.estimators[x.estimator].label, a.scenarios[x.scenario].name
            );
            assert_same(x, y, 1e-9, &what);
        }
    }
}

/// The filters' model of `exp`'s model file, for the shape `$variant`.
macro_rules! model_of {
    ($exp:expr, $variant:ident) => {{
        let estlab_sim::plants::PlantSpec::$variant(plant) = &$exp.plant else {
            panic!("{} is not a {}", $exp.name, stringify!($variant));
        };
        estlab_sim::plants::Plant::model(plant)
    }};
}

/// `transition_all` of `model` against `transition`, member by member, bit
/// for bit, for member counts around the lane width (`estlab_model::expr::LANES`).
fn assert_side_by_side<Mdl, const N: usize, const M: usize, const U: usize>(
    model: &Mdl,
    u: nalgebra::SVector<f64, U>,
    scale: f64,
    what: &str,
) where
    Mdl: estlab_model::Model<N, M, U>,
{
    let lanes = estlab_model::expr::LANES;
    for count in [1, lanes - 1, lanes, lanes + 1, 2 * lanes + 3, 100] {
        let xs: Vec<nalgebra::SVector<f64, N>> = (0..count)
            .map(|i| nalgebra::SVector::from_fn(|r, _| ((i * N + r) as f64 * 0.37).sin() * scale))
            .collect();
        let mut all = xs.clone();
        model.transition_all(&mut all, &u);
        for (i, (x, y)) in xs.iter().zip(&all).enumerate() {
            let one = model.transition(x, &u);
            for r in 0..N {
                assert_eq!(
                    one[r].to_bits(),
                    y[r].to_bits(),
                    "{what}: {count} members, member {i}, state {r}: {} vs {}",
                    one[r],
                    y[r]
                );
            }
        }
    }
}

/// A model file's members side by side (`Model::transition_all`, the
/// predict of the ensemble filters and the particle filter) are bit for bit
/// each member's own transition: Lorenz-63 and Lorenz-96 under RK4, and the
/// pendulum file, with its input, under Euler and under RK4 with 4 substeps.
#[test]
fn the_members_side_by_side_are_each_members_own_transition() {
    let reg = Registry::builtin();
    let experiments = format!("{}/../../experiments", env!("CARGO_MANIFEST_DIR"));
    let load = |name: &str| {
        config::load(
            std::path::Path::new(&format!("{experiments}/{name}.yaml")),
            &reg,
        )
        .unwrap_or_else(|e| panic!("{e}"))
    };
    let l63 = load("lorenz63");
    let l96 = load("lorenz96");
    let none = nalgebra::SVector::<f64, 0>::zeros();
    assert_side_by_side(&model_of!(l63, Model3x3x0), none, 20.0, "lorenz63");
    assert_side_by_side(&model_of!(l96, Model40x40x0), none, 8.0, "lorenz96");
    for (tag, edits) in [
        ("euler", vec![]),
        (
            "rk4",
            vec![(
                "filter: euler, filter_substeps: 1",
                "filter: rk4, filter_substeps: 4",
            )],
        ),
    ] {
        let file = edited_pendulum(&format!("lanes-{tag}"), &edits);
        let text = format!(
            "description: p\nruns: 1\nplant: {{ file: {} }}\nestimators: [enkf]\nscenarios:\n  - name: s\n",
            file.display()
        );
        let exp = config::parse("p", &text, &reg).unwrap_or_else(|e| panic!("{e:#?}"));
        let u = nalgebra::SVector::<f64, 1>::new(3.5);
        assert_side_by_side(&model_of!(exp, Model2x1x1), u, 1.0, tag);
    }
}

/// Lorenz-96's `A = ∂g/∂x` has four entries a row that can be non-zero: the
/// RK4 chain rule's products `A·B` over those alone
/// (`derivative_jacobian_times`) are the dense products' values, and the
/// discrete Jacobian `F` they build is the transition's central differences
/// to 1e-7.
#[test]
fn a_sparse_jacobians_products_are_the_dense_ones() {
    use estlab_model::{DynamicsJacobian, Model};
    let reg = Registry::builtin();
    let path = format!(
        "{}/../../experiments/lorenz96.yaml",
        env!("CARGO_MANIFEST_DIR")
    );
    let exp = config::load(std::path::Path::new(&path), &reg).unwrap_or_else(|e| panic!("{e}"));
    let model = model_of!(exp, Model40x40x0);
    assert!(
        model.sparse_jacobian(),
        "4 of 40 entries a row: the sparse products"
    );
    let none = nalgebra::SVector::<f64, 0>::zeros();
    for s in 0..20 {
        let x =
            nalgebra::SVector::<f64, 40>::from_fn(|r, _| ((s * 40 + r) as f64 * 0.61).sin() * 8.0);
        let b = nalgebra::SMatrix::<f64, 40, 40>::from_fn(|r, c| {
            ((s * 1600 + r * 40 + c) as f64 * 0.17).cos()
        });
        let dense = model.dynamics().derivative_jacobian(&x, &none) * b;
        let sparse = model.dynamics().derivative_jacobian_times(&x, &none, &b);
        assert_eq!(dense, sparse, "seed {s}");
        let f = model.transition_jacobian(&x, &none);
        for c in 0..40 {
            let h = 1e-6;
            let (mut xp, mut xm) = (x, x);
            xp[c] += h;
            xm[c] -= h;
            let col = (model.transition(&xp, &none) - model.transition(&xm, &none)) / (2.0 * h);
            for r in 0..40 {
                assert!(
                    (col[r] - f[(r, c)]).abs() <= 1e-7 * f[(r, c)].abs().max(1.0),
                    "F[{r},{c}] {} against {}",
                    f[(r, c)],
                    col[r]
                );
            }
        }
    }
}

/// Two binds of one program too large for the stack (Lorenz-96's `A`, with
/// F = 8 and F = 10) called in turn on one thread give what each gives on
/// its own: the register file a thread keeps between calls is refilled
/// from the template when another bind ran it since.
#[test]
fn two_binds_in_turn_on_one_thread_do_not_share_their_registers() {
    use estlab_model::Model;
    let reg = Registry::builtin();
    let dir = std::env::temp_dir().join(format!("estlab-binds-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let text = std::fs::read_to_string(format!("{}/lorenz96.yaml", plants_dir())).unwrap();
    assert!(text.contains("parameters: { F: 8.0 }"));
    let ten = dir.join("lorenz96-f10.yaml");
    std::fs::write(
        &ten,
        text.replace("parameters: { F: 8.0 }", "parameters: { F: 10.0 }"),
    )
    .unwrap();
    let load = |plant: String| {
        let yaml = format!(
            "description: b\nruns: 1\nrates: {{ filter_hz: 20, sensor_hz: 20 }}\nplant: {{ file: {plant} }}\nestimators: [sr-ekf]\nscenarios:\n  - name: s\n"
        );
        config::parse("b", &yaml, &reg).unwrap_or_else(|e| panic!("{e:#?}"))
    };
    let eight = load(format!("{}/lorenz96.yaml", plants_dir()));
    let ten = load(ten.display().to_string());
    let (a, b) = (model_of!(eight, Model40x40x0), model_of!(ten, Model40x40x0));
    let none = nalgebra::SVector::<f64, 0>::zeros();
    let xs: Vec<nalgebra::SVector<f64, 40>> = (0..6)
        .map(|s| nalgebra::SVector::from_fn(|r, _| ((s * 40 + r) as f64 * 0.61).sin() * 8.0))
        .collect();
    let alone_a: Vec<_> = xs.iter().map(|x| a.transition_jacobian(x, &none)).collect();
    let alone_b: Vec<_> = xs.iter().map(|x| b.transition_jacobian(x, &none)).collect();
    assert_ne!(alone_a[0], alone_b[0], "F = 8 and F = 10 differ");
    for (i, x) in xs.iter().enumerate() {
        assert_eq!(
            a.transition_jacobian(x, &none),
            alone_a[i],
            "F = 8, state {i}"
        );
        assert_eq!(
            b.transition_jacobian(x, &none),
            alone_b[i],
            "F = 10, state {i}"
        );
    }
}
