//! Naive differencing on a hand-built measurement sequence.

mod common;
use common::{DT, prior};
use estlab_estimators::{Estimator, NaiveDiff};
use nalgebra::Vector1;

#[test]
fn reproduces_the_difference_quotient_exactly() {
    let r = 0.0036;
    let (x0, p0) = prior();
    let mut est = NaiveDiff::pendulum(DT, r, x0, p0).unwrap();
    // Measurements every 5 steps (T_s = 0.1 s), then a dropout of 10 steps (0.3 s).
    let sequence = [(0, 0.10), (5, 0.13), (10, 0.19), (15, 0.17), (30, 0.05)];
    let mut prev: Option<(usize, f64)> = None;
    let mut step = 0;
    for &(k, z) in &sequence {
        while step < k {
            est.predict(&nalgebra::Vector1::new(1.0)).unwrap();
            step += 1;
        }
        let held = est.state();
        let innov = est.update(&Vector1::new(z)).unwrap();
        assert_eq!(innov.nu[0], z - held[0]);
        let x = est.state();
        let p = est.covariance();
        assert_eq!(x[0], z);
        match prev {
            None => {
                assert_eq!(x[1], x0[1]);
                assert_eq!((p[(0, 0)], p[(0, 1)], p[(1, 1)]), (r, 0.0, p0[(1, 1)]));
            }
            Some((kp, zp)) => {
                let ts = (k - kp) as f64 * DT;
                assert_eq!(x[1], (z - zp) / ts);
                assert_eq!(
                    (p[(0, 0)], p[(0, 1)], p[(1, 1)]),
                    (r, r / ts, 2.0 * r / (ts * ts))
                );
            }
        }
        // Held between measurements.
        est.predict(&nalgebra::Vector1::new(0.0)).unwrap();
        step += 1;
        assert_eq!(est.state(), x);
        assert_eq!(est.covariance(), p);
        prev = Some((k, z));
    }
}
