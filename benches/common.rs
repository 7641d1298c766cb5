//! Shared inputs for the benchmarks: a recorded measurement and torque sequence
//! from one closed-loop kick run, so the branch predictor and the trig functions
//! see realistic data.
#![allow(dead_code)]

use estlab_sim::{Experiment, Registry, config, simulate_run};

/// `criterion_main!` with the plots' font registered first: estlab-tables
/// builds plotters with `ab_glyph` text, which knows only the fonts it is
/// given, and criterion draws its report's plots with the same plotters (they
/// failed with `FontUnavailable` without this).
macro_rules! criterion_main_with_font {
    ( $( $group:path ),+ $(,)? ) => {
        fn main() {
            if let Err(e) = estlab_tables::plots::register_font() {
                eprintln!("criterion's plots will have no font: {e}");
            }
            $( $group(); )+
            criterion::Criterion::default()
                .configure_from_args()
                .final_summary();
        }
    };
}

/// The package root as cargo gives it when it runs the test (not as it was at
/// compile time: a shared target directory may hold a build from another clone).
pub fn manifest_dir() -> std::path::PathBuf {
    std::env::var_os("CARGO_MANIFEST_DIR")
        .map_or_else(|| env!("CARGO_MANIFEST_DIR").into(), Into::into)
}

pub fn kick() -> Experiment {
    let path = manifest_dir().join("experiments/kick.yaml");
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
    t.z[0]
        .iter()
        .zip(&t.u[0])
        .map(|(z, u)| (z.unwrap_or(f64::NAN), *u))
        .collect()
}
