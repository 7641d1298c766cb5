//! # estlab-tables — the data and tables of an experiment, with polars
//!
//! Observes runs and turns them into files:
//!
//! * [`runs`] — `data/<exp>/runs.parquet`, every step of every run, streamed in
//!   row groups of 2¹⁶ rows (memory stays flat however many runs), and the reader
//!   that replays it a row group at a time (for `estlab aggregate`).
//! * [`collect`] — per-run metrics and the Monte-Carlo accumulators, fed in run
//!   order, so the result does not depend on scheduling or sharding.
//! * [`summary`] — `metrics.parquet`, `consistency.parquet`, the across-run
//!   summary (`summary.csv`, `summary.md` with the verdict first), the paired
//!   comparisons, and the plots.
//!
//! The statistics themselves are `estlab-metrics`' plain functions; polars is used
//! for frames, Parquet and CSV. (Group-by aggregation is done in Rust in a fixed
//! order rather than by polars' parallel group-by, so that sums are bit-identical
//! for any thread count.)

pub mod collect;
pub mod logs;
pub mod plots;
pub mod replay;
pub mod runs;
pub mod summary;

/// Errors while writing or reading tables.
#[derive(Debug, thiserror::Error)]
pub enum TableError {
    /// polars failed.
    #[error("{context}: {source}")]
    Polars {
        /// What was being done.
        context: String,
        /// The polars error.
        source: polars_core::prelude::PolarsError,
    },
    /// The filesystem failed.
    #[error("{context}: {source}")]
    Io {
        /// What was being done.
        context: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A file does not match the experiment.
    #[error("{0}")]
    Mismatch(String),
}

pub(crate) trait Context<T> {
    fn ctx(self, what: impl FnOnce() -> String) -> Result<T, TableError>;
}

impl<T> Context<T> for Result<T, polars_core::prelude::PolarsError> {
    fn ctx(self, what: impl FnOnce() -> String) -> Result<T, TableError> {
        self.map_err(|source| TableError::Polars {
            context: what(),
            source,
        })
    }
}

impl<T> Context<T> for Result<T, std::io::Error> {
    fn ctx(self, what: impl FnOnce() -> String) -> Result<T, TableError> {
        self.map_err(|source| TableError::Io {
            context: what(),
            source,
        })
    }
}

/// `Some(v)` for finite `v`, else `None` (a null in the tables).
pub(crate) fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}
