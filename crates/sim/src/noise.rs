//! Common random numbers: every random draw of a run comes from a named,
//! independent stream keyed by the run's seed only.
//!
//! For a given `(experiment seed, run index)` every scenario and every estimator
//! sees the same standard-normal draws for the initial truth, the process noise
//! and the measurement noise, so differences between estimators are the
//! estimators' own, and adding an estimator or a scenario changes no one else's
//! draws. Streams are ChaCha8 with the run seed as key and the stream id as
//! ChaCha's 64-bit stream parameter: independent by construction, and portable
//! (the exact generator is pinned in `Cargo.lock`).
//!
//! A tape holds *standard* draws; the scenario scales them (by `chol(P₀)`,
//! `chol(Q)`, `σ`), so a scenario with another noise level still shares them.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal, StandardUniform};

/// The named streams.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u64)]
pub enum Stream {
    /// Two normals: the initial truth's deviation from the prior mean.
    Initial = 1,
    /// Two normals per step: process noise.
    Process = 2,
    /// One normal per step: measurement noise (drawn on every step, used on
    /// measurement steps, so a dropout does not shift later draws).
    Measurement = 3,
    /// One uniform and one normal per step: outlier occurrence and size.
    Outlier = 4,
}

/// The generator of one stream of one run.
pub fn stream(run_seed: u64, which: Stream) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(run_seed);
    rng.set_stream(which as u64);
    rng
}

/// All standard draws of one run, for a plant with `n` states and `m`
/// measurement components. Per step, the draws of a stream are taken in
/// component order (`process[k·n + i]`, `measurement[k·m + j]`), so a 2-state,
/// 1-sensor plant draws exactly what the pendulum always drew.
#[derive(Debug, Clone, PartialEq)]
pub struct NoiseTape {
    /// States per step.
    pub n: usize,
    /// Measurement components per step.
    pub m: usize,
    /// Standard normals for the initial truth (`n`).
    pub initial: Vec<f64>,
    /// Standard normals for `w_k`, `n` per step.
    pub process: Vec<f64>,
    /// Standard normals for `v_k`, `m` per step.
    pub measurement: Vec<f64>,
    /// Uniform [0, 1) per step and component: an outlier occurs where it is
    /// below the probability.
    pub outlier_u: Vec<f64>,
    /// Standard normal per step and component: an outlier's size.
    pub outlier_n: Vec<f64>,
}

impl NoiseTape {
    /// Draws the tape of the run with seed `run_seed` for `steps` steps of a
    /// plant with `n` states and `m` measurement components.
    pub fn draw(run_seed: u64, steps: u64, n: usize, m: usize) -> Self {
        let k = steps as usize;
        let mut init = stream(run_seed, Stream::Initial);
        let initial = (0..n).map(|_| StandardNormal.sample(&mut init)).collect();
        let mut proc = stream(run_seed, Stream::Process);
        let process = (0..k * n)
            .map(|_| StandardNormal.sample(&mut proc))
            .collect();
        let mut meas = stream(run_seed, Stream::Measurement);
        let measurement = (0..k * m)
            .map(|_| StandardNormal.sample(&mut meas))
            .collect();
        let mut out = stream(run_seed, Stream::Outlier);
        let (mut outlier_u, mut outlier_n) = (Vec::with_capacity(k * m), Vec::with_capacity(k * m));
        for _ in 0..k * m {
            outlier_u.push(StandardUniform.sample(&mut out));
            outlier_n.push(StandardNormal.sample(&mut out));
        }
        Self {
            n,
            m,
            initial,
            process,
            measurement,
            outlier_u,
            outlier_n,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a = NoiseTape::draw(7, 100, 2, 1);
        assert_eq!(a, NoiseTape::draw(7, 100, 2, 1));
        // A longer run extends, never changes, the draws.
        let long = NoiseTape::draw(7, 200, 2, 1);
        assert_eq!(&long.measurement[..100], &a.measurement[..]);
        assert_ne!(a.measurement, NoiseTape::draw(8, 100, 2, 1).measurement);
        // Streams of one seed are not copies of each other.
        assert_ne!(
            a.process.iter().step_by(2).copied().collect::<Vec<_>>(),
            a.measurement
        );
        // A bigger plant's first components are the smaller one's draws
        // wherever the per-step layout coincides (the initial state).
        let big = NoiseTape::draw(7, 100, 4, 2);
        assert_eq!(&big.initial[..2], &a.initial[..]);
    }

    #[test]
    fn draws_are_standard_normal() {
        // 100 runs × 1000 draws: mean within 4σ/√N of 0, variance within 4·√(2/N) of 1.
        let (mut s, mut s2, mut n) = (0.0, 0.0, 0.0);
        for seed in 0..100 {
            for v in NoiseTape::draw(seed, 1000, 2, 1).measurement {
                s += v;
                s2 += v * v;
                n += 1.0;
            }
        }
        let mean = s / n;
        let var = s2 / n - mean * mean;
        assert!(mean.abs() < 4.0 / n.sqrt(), "mean {mean}");
        assert!((var - 1.0).abs() < 4.0 * (2.0 / n).sqrt(), "var {var}");
    }
}
