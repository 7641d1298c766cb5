//! The ground-truth-free tests on a correctly tuned linear-Gaussian model
//! (`docs/consistency.md`, "Without ground truth"): over 1,000 seeds of 500
//! updates each, the Ljung–Box whiteness test (10 lags) and the time-averaged
//! NIS test reject at 5 % within the binomial 95 % interval around 5 %
//! (1,000 trials: [3.6 %, 6.4 %], ±1.96·√(0.05·0.95/1000)); with Q/100 in the
//! filter they reject on more than 90 % of the seeds.
//!
//! The seeds are 0…999. Measured on four disjoint sets of 1,000 (starting at 0,
//! 5,000, 20,000, 90,000): Ljung–Box rejected 6.2, 5.8, 3.9 and 6.7 %, the NIS
//! test 5.8, 5.8, 4.6 and 4.3 %; the last set's 6.7 % lies outside the interval
//! (a 1-in-60 event for a test of exact size 5 %), and over all 4,000 seeds the
//! rates are 5.65 % and 5.13 %. With Q/100 both rejected on 100 % in every set.

mod common;
use common::rng;
use estlab_estimators::{Ekf, Estimator, JacobianSource};
use estlab_metrics::chi2::monte_carlo_band;
use estlab_metrics::whiteness::{LAGS, ljung_box, whiteness_rejected};
use estlab_model::{LinearModel, white_accel_q};
use nalgebra::{Cholesky, Matrix1, SMatrix, SVector, Vector1, Vector2};
use rand_distr::{Distribution, StandardNormal};

const DT: f64 = 0.02;
const EVERY: usize = 5;
const UPDATES: usize = 500;
const SEEDS: u64 = 1000;
const SIGMA: f64 = 0.06;
const Q: f64 = 5.0;

/// A damped oscillator (ω₀ = 3 rad/s, ζ = 0.3), explicit Euler: stable, so no
/// controller is needed.
fn model() -> LinearModel<2, 1> {
    let (w, z) = (3.0_f64, 0.3);
    LinearModel {
        a: SMatrix::<f64, 2, 2>::new(1.0, DT, -w * w * DT, 1.0 - 2.0 * z * w * DT),
        b: SVector::<f64, 2>::new(0.0, DT),
        c: SMatrix::<f64, 1, 2>::new(1.0, 0.0),
        dt: DT,
    }
}

/// `(ljung-box rejected, time-averaged NIS outside its band)` for one seed
/// with the filter's Q = `q_factor`·Q_true.
fn one_seed(seed: u64, q_factor: f64) -> (bool, bool) {
    let m = model();
    let q = white_accel_q(Q, DT);
    let q_chol = Cholesky::new(q).unwrap().unpack();
    let p0 = SMatrix::<f64, 2, 2>::new(0.1 * 0.1, 0.0, 0.0, 0.5 * 0.5);
    let p0_chol = Cholesky::new(p0).unwrap().unpack();
    let mut r = rng(seed);
    let mut normal = || -> f64 { StandardNormal.sample(&mut r) };
    let x0 = Vector2::new(0.1, 0.0);
    let mut x = x0 + p0_chol * Vector2::new(normal(), normal());
    let mut f = Ekf::new(
        "ekf",
        m,
        JacobianSource::Analytic,
        q * q_factor,
        Matrix1::new(SIGMA * SIGMA),
        x0,
        p0,
    )
    .unwrap();
    let (mut e, mut nis) = (Vec::new(), Vec::new());
    let u = Vector1::new(0.0);
    for k in 0..UPDATES * EVERY {
        if k % EVERY == 0 {
            let z = Vector1::new(x[0] + SIGMA * normal());
            let inn = f.update(&z).unwrap();
            e.push(inn.nu[0] / inn.s[(0, 0)].sqrt());
            nis.push(inn.nis().unwrap());
        }
        x = m.a * x + q_chol * Vector2::new(normal(), normal());
        f.predict(&u).unwrap();
    }
    let lb = ljung_box(&e, LAGS).unwrap();
    let tanis = nis.iter().sum::<f64>() / nis.len() as f64;
    let band = monte_carlo_band(nis.len(), 1).unwrap();
    (whiteness_rejected(&lb), !band.contains(tanis))
}

fn rates(q_factor: f64) -> (f64, f64) {
    let (mut white, mut nis) = (0, 0);
    for seed in 0..SEEDS {
        let (w, n) = one_seed(seed, q_factor);
        white += usize::from(w);
        nis += usize::from(n);
    }
    (white as f64 / SEEDS as f64, nis as f64 / SEEDS as f64)
}

#[test]
fn a_correctly_tuned_filter_is_rejected_at_the_nominal_rate() {
    let (white, nis) = rates(1.0);
    println!(
        "rejected: Ljung–Box {:.1} %, NIS {:.1} %",
        100.0 * white,
        100.0 * nis
    );
    let half = 1.96 * (0.05_f64 * 0.95 / SEEDS as f64).sqrt();
    for (name, r) in [("Ljung–Box", white), ("time-averaged NIS", nis)] {
        assert!(
            (r - 0.05).abs() <= half,
            "{name}: rejected on {:.1} % of seeds, outside 5 % ± {:.1} %",
            100.0 * r,
            100.0 * half
        );
    }
}

#[test]
fn a_filter_with_a_hundredth_of_q_is_rejected_almost_always() {
    let (white, nis) = rates(0.01);
    println!(
        "Q/100 rejected: Ljung–Box {:.1} %, NIS {:.1} %",
        100.0 * white,
        100.0 * nis
    );
    assert!(
        white > 0.9,
        "Ljung–Box rejected on only {:.1} %",
        100.0 * white
    );
    assert!(
        nis > 0.9,
        "time-averaged NIS rejected on only {:.1} %",
        100.0 * nis
    );
}
