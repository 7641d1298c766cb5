//! Shared inputs for the benchmarks: a recorded measurement and torque sequence
//! from one closed-loop kick run, so the branch predictor and the trig functions
//! see realistic data.
#![allow(dead_code)]

use estlab_sim::{Experiment, Registry, config, simulate_run};
use std::path::Path;

pub fn kick() -> Experiment {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/kick.yaml");
    match config::load(&path, &Registry::builtin()) {
        Ok(e) => e,
        Err(e) => panic!("{e}"),
    }
}

/// `(z, u)` per step of the first estimator's loop in run 0; `z` is NaN off
/// measurement steps.
pub fn recorded_sequence() -> Vec<(f64, f64)> {
    let exp = kick();
    let out = simulate_run(&exp, 0);
    let t = &out.traces[0];
    t.z.iter()
        .zip(&t.u)
        .map(|(z, u)| (z.unwrap_or(f64::NAN), *u))
        .collect()
}
