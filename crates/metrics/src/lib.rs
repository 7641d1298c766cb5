//! # estlab-metrics — the statistics estlab reports, as plain functions
//!
//! Everything that turns numbers from runs into the numbers in a table, with no
//! I/O and no dataframe: RMSE, NEES/NIS bookkeeping, χ² consistency bands,
//! confidence intervals, recovery times, coverage. Each function is small enough
//! to check by hand, and the tests do.
//!
//! * [`chi2`] — χ² quantiles (from `statrs`, never a typed table) and the
//!   single-run and Monte-Carlo consistency bands of Bar-Shalom, Li & Kirubarajan
//!   §5.4.
//! * [`stats`] — mean with a Student-t 95 % confidence interval, RMSE.
//! * [`consistency`] — ANEES/ANIS per step over Monte-Carlo runs, shares in band.
//! * [`run`] — the per-run metrics of one trace ([`run::RunMetrics`]).
//!
//! Not here: reading or writing tables (`estlab-tables`), running anything.

pub mod chi2;
pub mod consistency;
pub mod run;
pub mod stats;
pub mod whiteness;
