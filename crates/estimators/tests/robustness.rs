//! Extreme but finite inputs: the covariance stays symmetric positive definite or
//! the step says why not. Nothing panics.

mod common;
use common::{DT, model_based, naive, rng};
use estlab_estimators::Estimator;
use estlab_model::{Pendulum, PendulumParams, white_accel_q};
use nalgebra::{Cholesky, Vector1};
use rand::RngExt;

fn fresh() -> Vec<Box<dyn Estimator<2, 1>>> {
    let model = Pendulum::new(PendulumParams::default(), DT);
    let mut all = model_based(model, white_accel_q(0.2, DT), 0.0036);
    all.push(naive(0.0036));
    all
}

/// The most errors each estimator may report in the 10,000 extreme steps below,
/// by name.
///
/// Measured on 2026-12-20 (at 21ab70a): no estimator reports a single error;
/// the seeded steps are the same on every machine. A filter may still refuse
/// a step its arithmetic cannot represent (the contract allows it), so each
/// model-based filter gets 10, one step in 1,000: room for a new guard that
/// trips on a handful of these extreme steps, while a filter that refuses
/// extreme-but-finite input routinely (a check made too strict, a
/// factorisation that fails at large scale) exceeds it by far — such a bug
/// hits a share of the 3,334 updates or 6,666 predicts, not a few of them.
/// naive-diff gets 0: it has no matrix to factorise and finite readings give
/// finite differences.
const MAX_ERRORS: [(&str, usize); 8] = [
    ("ekf-analytic", 10),
    ("ekf-fd", 10),
    ("ukf", 10),
    ("ekf-faer", 10),
    ("ukf-faer", 10),
    ("ckf", 10),
    ("iekf", 10),
    ("naive-diff", 0),
];

#[test]
fn ten_thousand_extreme_steps_keep_covariances_valid_or_error() {
    let mut rng = rng(10_000);
    let mut estimators = fresh();
    // Looked up by name, not by position: `fresh` grows as filters are added.
    let names: Vec<String> = estimators.iter().map(|e| e.name().to_string()).collect();
    let mut sorted = names.clone();
    sorted.sort();
    let mut bounded: Vec<String> = MAX_ERRORS.iter().map(|(n, _)| n.to_string()).collect();
    bounded.sort();
    assert_eq!(
        sorted, bounded,
        "every estimator of `fresh()` needs a stated bound in MAX_ERRORS, and only those"
    );
    let mut errors = vec![0usize; estimators.len()];
    for step in 0..10_000 {
        let scale = 10f64.powi(rng.random_range(-3..=6));
        let u = rng.random_range(-1.0..1.0) * scale;
        let z = rng.random_range(-1.0..1.0) * scale;
        for (i, est) in estimators.iter_mut().enumerate() {
            let result = if step % 3 == 0 {
                est.update(&Vector1::new(z)).map(|_| ())
            } else {
                est.predict(&nalgebra::Vector1::new(u))
            };
            match result {
                Ok(()) => {
                    let p = est.covariance();
                    assert!(
                        p.iter().all(|v| v.is_finite()),
                        "{} step {step}: {p}",
                        est.name()
                    );
                    assert_eq!(p, p.transpose(), "{} step {step}: asymmetric", est.name());
                    assert!(
                        Cholesky::new(p).is_some(),
                        "{} step {step}: not PD: {p}",
                        est.name()
                    );
                    assert!(est.state().iter().all(|v| v.is_finite()));
                }
                Err(_) => errors[i] += 1,
            }
        }
        // After an error the estimator is unusable by contract: start afresh.
        if estimators
            .iter()
            .any(|e| !e.covariance().iter().all(|v| v.is_finite()))
            || step % 500 == 499
        {
            estimators = fresh();
        }
    }
    let count = |name: &str| errors[names.iter().position(|n| n == name).unwrap()];
    let counts: Vec<(&str, usize)> = MAX_ERRORS.iter().map(|&(n, _)| (n, count(n))).collect();
    println!("errors in 10,000 extreme steps: {counts:?}");
    // The model-free baseline never has a reason for an error.
    assert_eq!(count("naive-diff"), 0, "naive-diff errored on finite input");
    for (name, max) in MAX_ERRORS {
        assert!(
            count(name) <= max,
            "{name}: {} errors in 10,000 extreme steps, more than the {max} allowed (all: {counts:?})",
            count(name)
        );
    }
}

#[test]
fn closed_form_definiteness_agrees_with_cholesky() {
    use estlab_estimators::is_positive_definite;
    use nalgebra::{Matrix2, Matrix3};
    let mut rng = rng(22);
    let mut both = [0usize; 2];
    for _ in 0..20_000 {
        let (a, b, c) = (
            rng.random_range(-2.0..2.0),
            rng.random_range(-2.0..2.0),
            rng.random_range(-2.0..2.0),
        );
        let p = Matrix2::new(a, b, b, c);
        let pd = is_positive_definite(&p);
        assert_eq!(pd, Cholesky::new(p).is_some(), "{p}");
        both[usize::from(pd)] += 1;
        let q = Matrix3::new(a, b, 0.1, b, c, 0.2, 0.1, 0.2, a.abs());
        assert_eq!(is_positive_definite(&q), Cholesky::new(q).is_some());
    }
    assert!(
        both[0] > 1000 && both[1] > 1000,
        "both outcomes exercised: {both:?}"
    );
    assert!(!is_positive_definite(&Matrix2::new(
        f64::NAN,
        0.0,
        0.0,
        1.0
    )));
}
