//! Fuzzes the experiment-file loader: any text gives a checked experiment or a
//! list of problems, never a panic. Seed corpus: `experiments/*.yaml` and
//! `tests/bad-inputs/*.yaml`
//! (`cargo fuzz run load_experiment ../experiments ../tests/bad-inputs`).
#![no_main]

use estlab_sim::{Registry, config};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        match config::parse("fuzz", text, &Registry::builtin()) {
            Ok(e) => assert!(e.steps > 0 && e.runs > 0),
            Err(problems) => assert!(!problems.is_empty()),
        }
    }
});
