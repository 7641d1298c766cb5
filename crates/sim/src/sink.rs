//! Sinks observe the runs of an experiment: a Parquet writer, the metrics
//! collector, a recorder. The driver calls them; the binary only picks which.
//!
//! A sink has two halves, because its work has two kinds:
//! * [`Prepare`] runs on the worker threads, once per run, in any order and in
//!   parallel (a recording, a Parquet frame, a run's metrics): `&self`, `Sync`;
//! * [`Accept`] runs on the calling thread **in run order** with what its
//!   `prepare` returned (appending rows, adding to sums), so that outputs do not
//!   depend on the thread count or on scheduling: `&mut self`.
//!
//! [`Sink::parts`] lends both halves at once (disjoint fields of the sink), and
//! [`drive_sinks`] runs an experiment through any number of sinks.

use crate::config::Experiment;
use crate::runner::{RunError, RunOutput, drive};
use std::any::Any;
use std::ops::Range;
use std::sync::atomic::AtomicBool;

/// What a sink reports when it fails; its `source()` chain reaches the user.
pub type SinkError = Box<dyn std::error::Error + Send + Sync>;

/// What a sink's `prepare` hands to its `accept`.
pub type Prepared = Box<dyn Any + Send>;

/// The worker-side half of a sink.
pub trait Prepare: Sync {
    /// Work on one run, on a worker thread.
    fn prepare(&self, out: &RunOutput) -> Result<Prepared, SinkError>;
}

/// The ordered half of a sink.
pub trait Accept {
    /// Takes one run and what [`Prepare::prepare`] made of it, in run order.
    fn accept(&mut self, out: &RunOutput, prepared: Prepared) -> Result<(), SinkError>;
}

/// A sink: both halves, lent together.
pub trait Sink {
    /// The worker half and the ordered half.
    fn parts(&mut self) -> (&dyn Prepare, &mut dyn Accept);
}

/// Nothing to do on the workers.
#[derive(Debug, Default, Clone, Copy)]
pub struct NoPrepare;

impl Prepare for NoPrepare {
    fn prepare(&self, _out: &RunOutput) -> Result<Prepared, SinkError> {
        Ok(Box::new(()))
    }
}

/// Downcasts what a sink's own `prepare` returned; an error names the sink if it
/// is not (a bug in the sink, reported rather than panicking).
pub fn prepared<T: 'static>(p: Prepared, sink: &str) -> Result<T, SinkError> {
    p.downcast::<T>()
        .map(|b| *b)
        .map_err(|_| format!("{sink}: received another sink's prepared data").into())
}

/// Runs `runs` of `exp` on `threads` workers (0: all cores) through `sinks`:
/// every sink's `prepare` on the workers, then every sink's `accept` on the
/// calling thread in run order (sinks in the order given). See [`drive`] for the
/// ordering, the window and cancellation.
pub fn drive_sinks(
    exp: &Experiment,
    runs: Range<u64>,
    threads: usize,
    cancel: &AtomicBool,
    sinks: &mut [&mut dyn Sink],
) -> Result<(), RunError> {
    let (preps, mut accepts): (Vec<&dyn Prepare>, Vec<&mut dyn Accept>) =
        sinks.iter_mut().map(|s| s.parts()).unzip();
    drive(
        exp,
        runs,
        threads,
        cancel,
        |out| {
            preps
                .iter()
                .map(|p| p.prepare(out))
                .collect::<Result<Vec<_>, _>>()
        },
        |out, prepared| {
            for (a, p) in accepts.iter_mut().zip(prepared) {
                a.accept(&out, p)?;
            }
            Ok(())
        },
    )
}

/// Nothing to do in run order.
#[derive(Debug, Default, Clone, Copy)]
pub struct NoAccept;

impl Accept for NoAccept {
    fn accept(&mut self, _out: &RunOutput, _prepared: Prepared) -> Result<(), SinkError> {
        Ok(())
    }
}
