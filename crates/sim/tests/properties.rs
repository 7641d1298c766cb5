//! Property tests: for random finite parameters inside their validated ranges,
//! nothing panics, and every recorded covariance is symmetric positive definite
//! or the run is marked diverged. And the loader survives arbitrary text.

mod common;
use common::manifest_dir;
use estlab_sim::{Outcome, Registry, config, simulate_run};
use nalgebra::{Cholesky, Matrix2};
use proptest::prelude::*;

#[allow(clippy::too_many_arguments)]
fn yaml(
    filter_hz: f64,
    every: u32,
    q: f64,
    sigma: f64,
    q_scale: f64,
    kick: f64,
    theta0: f64,
    std: (f64, f64),
    alpha: f64,
    kappa: f64,
    length: f64,
    damping: f64,
    kp: f64,
    kd: f64,
) -> String {
    format!(
        r#"
description: property test
runs: 1
duration_s: 1.0
rates: {{ filter_hz: {filter_hz}, sensor_hz: {sensor} }}
noise: {{ q: {q}, sigma_z: {sigma} }}
filter: {{ q_scale: {q_scale} }}
prior: {{ mean: [{theta0}, 0.0], std: [{s0}, {s1}] }}
controller: {{ kp: {kp}, kd: {kd} }}
estimators:
  - ekf-analytic
  - {{ name: ekf-fd, scheme: forward }}
  - {{ name: ukf, alpha: {alpha}, kappa: {kappa} }}
  - naive-diff
scenarios:
  - name: p
    events:
      - kick: {{ t: 0.5, delta_omega: {kick} }}
      - model_mismatch: {{ length: {length}, damping: {damping} }}
"#,
        sensor = filter_hz / f64::from(every),
        s0 = std.0,
        s1 = std.1,
    )
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 48,
        // A fixed seed: the same cases on every run and in CI; a failure is
        // still saved beside this file (proptest-regressions/) and replayed first.
        rng_seed: proptest::test_runner::RngSeed::Fixed(20_261_214),
        failure_persistence: Some(Box::new(
            proptest::test_runner::FileFailurePersistence::SourceParallel("proptest-regressions"),
        )),
        ..ProptestConfig::default()
    })]

    #[test]
    fn runs_never_panic_and_covariances_stay_valid_or_diverge(
        filter_hz in prop::sample::select(vec![10.0, 20.0, 50.0, 100.0]),
        every in 1u32..6,
        q in 0.0f64..2.0,
        sigma in 1e-3f64..1.0,
        q_scale in 1e-2f64..100.0,
        kick in -30.0f64..30.0,
        theta0 in -1.5f64..1.5,
        std in (1e-3f64..1.0, 1e-3f64..5.0),
        alpha in 1e-3f64..1.0,
        kappa in 0.0f64..3.0,
        length in 0.1f64..5.0,
        damping in 0.0f64..5.0,
        kp in -100.0f64..100.0,
        kd in -30.0f64..30.0,
    ) {
        let text = yaml(filter_hz, every, q, sigma, q_scale, kick, theta0, std, alpha, kappa, length, damping, kp, kd);
        let exp = match config::parse("prop", &text, &Registry::builtin()) {
            Ok(e) => e,
            Err(problems) => return Err(TestCaseError::fail(format!("valid parameters rejected: {problems:?}"))),
        };
        let out = simulate_run(&exp, 0);
        for t in &out.traces {
            let complete_rows = match t.outcome {
                Outcome::Completed => t.len(),
                Outcome::Diverged { .. } => t.len() - 1,
            };
            if t.outcome == Outcome::Completed {
                prop_assert_eq!(t.len() as u64, exp.steps);
            }
            for i in 0..complete_rows {
                let (tt, to, oo) = (t.cov[0][i], t.cov[1][i], t.cov[2][i]);
                let p = Matrix2::new(tt, to, to, oo);
                prop_assert!(p.iter().all(|v| v.is_finite()), "{}: non-finite P at {}", t.estimator, i);
                prop_assert!(Cholesky::new(p).is_some(), "estimator {} step {}: P not PD: {}", t.estimator, i, p);
                prop_assert!(t.u[0][i].abs() <= exp.plant.limits()[0]);
            }
        }
    }

    #[test]
    fn the_loader_never_panics_on_mutated_files(
        which in 0usize..7,
        edits in prop::collection::vec((0usize..4000, any::<u8>()), 1..12),
    ) {
        let names = ["kick", "nominal", "saturation", "dropout", "mismatch", "large-kick", "q-sweep"];
        let path = manifest_dir().join("../../experiments").join(format!("{}.yaml", names[which]));
        let mut bytes = std::fs::read(path).unwrap();
        for (pos, byte) in edits {
            let i = pos % bytes.len();
            bytes[i] = byte;
        }
        let text = String::from_utf8_lossy(&bytes);
        // Either a checked experiment or a list of problems; never a panic.
        match config::parse("mutated", &text, &Registry::builtin()) {
            Ok(e) => prop_assert!(e.steps > 0 && e.runs > 0 && !e.scenarios.is_empty()),
            Err(problems) => prop_assert!(!problems.is_empty()),
        }
    }
}
