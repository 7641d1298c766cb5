//! # estlab-sim — experiments, scenarios and the closed-loop runner
//!
//! * [`config`] — the YAML experiment schema, its validation with file/line/field
//!   messages, and the checked [`config::Experiment`].
//! * [`registry`] — estimator names → estimators ([`registry::Registry`]).
//! * [`noise`] — common random numbers: named, independent, seeded streams.
//! * [`output`] — staged writes: temporary names, then atomic renames under a lock.
//! * [`runner`] — one step in the order `docs/runner.md` fixes, one run, and a
//!   parallel driver whose output does not depend on the thread count.
//! * [`style`] — one colour per estimator, for plots and recordings.
//!
//! Not here: what is done with a run's trace (tables: `estlab-tables`,
//! recordings: `estlab-recording`).

pub mod config;
pub mod log;
pub mod noise;
pub mod output;
pub mod plants;
pub mod problems;
pub mod refilter;
pub mod registry;
pub mod replay;
pub mod runner;
pub mod sink;
pub mod style;

pub use config::{ConfigError, Experiment, Problem, Scenario, load, parse};
pub use estlab_model::Layout;
pub use registry::Registry;
pub use runner::{Cause, Outcome, RunOutput, RunTrace, drive, simulate, simulate_run};
