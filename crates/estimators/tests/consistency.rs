//! A statistical test of consistency on the linear-Gaussian model, where the
//! Kalman filter is optimal and its NEES is exactly χ²(2).
//!
//! Tolerance: for a consistent filter the run-averaged NEES of 200 runs lies in its
//! two-sided 95 % χ²(400)/200 band on 95 % of steps in expectation; steps are
//! correlated, so the test asks for ≥ 90 % of the 500 steps (fixed seeds, so the
//! outcome is reproducible).

mod common;
use common::{DT, SIGMA_Z, model_based, prior, rng};
use estlab_estimators::mahalanobis_sq;
use estlab_metrics::chi2::monte_carlo_band;
use estlab_model::{LinearModel, Model, PendulumParams, white_accel_q};
use nalgebra::{Cholesky, Vector1, Vector2};
use rand_distr::{Distribution, StandardNormal};

const RUNS: usize = 200;
const STEPS: usize = 500;

#[test]
#[allow(clippy::needless_range_loop)] // k indexes steps across several arrays
fn anees_of_kalman_equivalent_filters_lies_in_the_chi2_band() {
    let model = LinearModel::small_angle_pendulum(&PendulumParams::default(), DT);
    let q = white_accel_q(0.05, DT);
    let q_chol = Cholesky::new(q).unwrap().unpack();
    let r = SIGMA_Z * SIGMA_Z;
    let (x0, p0) = prior();
    let p0_chol = Cholesky::new(p0).unwrap().unpack();
    let names = [
        "ekf-analytic",
        "ekf-fd",
        "ukf",
        "ekf-faer",
        "ukf-faer",
        "ckf",
        "iekf",
    ];
    let mut sums = vec![[0.0; STEPS]; names.len()];
    for run in 0..RUNS {
        let mut rng = rng(1000 + run as u64);
        let mut normal2 = || {
            Vector2::new(
                StandardNormal.sample(&mut rng),
                StandardNormal.sample(&mut rng),
            )
        };
        let mut truth = x0 + p0_chol * normal2();
        let mut filters = model_based(model, q, r);
        let mut noise = common::rng(5000 + run as u64);
        for k in 0..STEPS {
            let v: f64 = StandardNormal.sample(&mut noise);
            if k % 5 == 0 {
                for f in filters.iter_mut() {
                    f.update(&Vector1::new(truth[0] + SIGMA_Z * v)).unwrap();
                }
            }
            for (i, f) in filters.iter().enumerate() {
                sums[i][k] += mahalanobis_sq(&(truth - f.state()), &f.covariance()).unwrap();
            }
            let est = filters[0].state();
            let u = (-30.0 * est[0] - 8.0 * est[1]).clamp(-15.0, 15.0);
            truth = model.transition(&truth, &nalgebra::Vector1::new(u)) + q_chol * normal2();
            for f in filters.iter_mut() {
                f.predict(&nalgebra::Vector1::new(u)).unwrap();
            }
        }
    }
    let band = monte_carlo_band(RUNS, 2).unwrap();
    for (name, sum) in names.iter().zip(&sums) {
        let inside = sum
            .iter()
            .filter(|s| band.contains(*s / RUNS as f64))
            .count();
        let share = inside as f64 / STEPS as f64;
        assert!(
            share >= 0.90,
            "{name}: ANEES in band on {:.1} % of steps",
            100.0 * share
        );
    }
}

#[test]
fn the_same_test_rejects_a_filter_with_the_wrong_noise() {
    // The test must be able to fail: a filter that believes R is 25× smaller is
    // overconfident and its ANEES leaves the band.
    let model = LinearModel::small_angle_pendulum(&PendulumParams::default(), DT);
    let q = white_accel_q(0.05, DT);
    let q_chol = Cholesky::new(q).unwrap().unpack();
    let (x0, p0) = prior();
    let p0_chol = Cholesky::new(p0).unwrap().unpack();
    let mut sum = [0.0; STEPS];
    for run in 0..RUNS {
        let mut rng = rng(1000 + run as u64);
        let mut normal2 = || {
            Vector2::new(
                StandardNormal.sample(&mut rng),
                StandardNormal.sample(&mut rng),
            )
        };
        let mut truth = x0 + p0_chol * normal2();
        let mut filter = model_based(model, q, SIGMA_Z * SIGMA_Z / 25.0).remove(0);
        let mut noise = common::rng(5000 + run as u64);
        for (k, s) in sum.iter_mut().enumerate() {
            let v: f64 = StandardNormal.sample(&mut noise);
            if k % 5 == 0 {
                filter
                    .update(&Vector1::new(truth[0] + SIGMA_Z * v))
                    .unwrap();
            }
            *s += mahalanobis_sq(&(truth - filter.state()), &filter.covariance()).unwrap();
            let est = filter.state();
            let u = (-30.0 * est[0] - 8.0 * est[1]).clamp(-15.0, 15.0);
            truth = model.transition(&truth, &nalgebra::Vector1::new(u)) + q_chol * normal2();
            filter.predict(&nalgebra::Vector1::new(u)).unwrap();
        }
    }
    let band = monte_carlo_band(RUNS, 2).unwrap();
    let inside = sum
        .iter()
        .filter(|s| band.contains(*s / RUNS as f64))
        .count();
    assert!(
        (inside as f64) < 0.5 * STEPS as f64,
        "overconfident filter passed on {inside} steps"
    );
}
