//! Shared helpers for the estimator tests.
#![allow(dead_code)]

use estlab_estimators::{
    Ckf, Ekf, Estimator, FaerEkf, FaerUkf, FdScheme, Iekf, IekfParams, JacobianSource, NaiveDiff,
    Ukf, UkfParams,
};
use estlab_model::Model;
use nalgebra::{Matrix1, Matrix2, Vector2};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

pub const DT: f64 = 0.02;
pub const SIGMA_Z: f64 = 0.06;

pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

pub fn prior() -> (Vector2<f64>, Matrix2<f64>) {
    (
        Vector2::new(0.1, 0.0),
        Matrix2::new(0.1 * 0.1, 0.0, 0.0, 0.5 * 0.5),
    )
}

/// The seven model-based estimators (EKF analytic and FD, UKF, the faer EKF
/// and UKF, CKF, IEKF) on `model`, with noise `(q, r)` and the prior.
pub fn model_based<Mdl: Model<2, 1> + Clone + 'static>(
    model: Mdl,
    q: Matrix2<f64>,
    r: f64,
) -> Vec<Box<dyn Estimator<2, 1>>> {
    let (x0, p0) = prior();
    let r = Matrix1::new(r);
    vec![
        Box::new(
            Ekf::new(
                "ekf-analytic",
                model.clone(),
                JacobianSource::Analytic,
                q,
                r,
                x0,
                p0,
            )
            .unwrap(),
        ),
        Box::new(
            Ekf::new(
                "ekf-fd",
                model.clone(),
                JacobianSource::FiniteDifference(FdScheme::Central),
                q,
                r,
                x0,
                p0,
            )
            .unwrap(),
        ),
        Box::new(Ukf::new(model.clone(), UkfParams::default(), q, r, x0, p0).unwrap()),
        Box::new(FaerEkf::new(model.clone(), q, r, x0, p0).unwrap()),
        Box::new(FaerUkf::new(model.clone(), UkfParams::default(), q, r, x0, p0).unwrap()),
        Box::new(Ckf::new(model.clone(), q, r, x0, p0).unwrap()),
        Box::new(Iekf::new(model, IekfParams::default(), q, r, x0, p0).unwrap()),
    ]
}

pub fn naive(r: f64) -> Box<dyn Estimator<2, 1>> {
    let (x0, p0) = prior();
    Box::new(NaiveDiff::pendulum(DT, r, x0, p0).unwrap())
}

/// `|a − b| ≤ tol · max(1, |b|)` elementwise.
pub fn assert_close(a: &[f64], b: &[f64], tol: f64, what: &str) {
    assert_eq!(a.len(), b.len());
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        let err = (x - y).abs() / y.abs().max(1.0);
        assert!(
            err <= tol,
            "{what}[{i}]: {x} vs {y} (scaled error {err:e} > {tol:e})"
        );
    }
}

/// This package's directory, from cargo at run time. A test binary reused from
/// a clone elsewhere (one target directory shared by clones, as `.ci/run` does)
/// has the other clone's `env!("CARGO_MANIFEST_DIR")` compiled in; cargo sets
/// the variable for every test it runs.
pub fn manifest_dir() -> std::path::PathBuf {
    std::env::var_os("CARGO_MANIFEST_DIR")
        .map_or_else(|| env!("CARGO_MANIFEST_DIR").into(), Into::into)
}
