//! The recordings as a sink of the driver.

use crate::{RecordPolicy, run_file_name, write_run};
use estlab_sim::{Experiment, RunOutput};

/// The recordings as a sink: each recorded run's `.rrd` files are written on the
/// workers (staged under `staging`), nothing happens in run order.
pub struct RecordingSink<'a> {
    recorder: Recorder<'a>,
    ordered: estlab_sim::sink::NoAccept,
}

struct Recorder<'a> {
    exp: &'a Experiment,
    policy: RecordPolicy,
    dir: std::path::PathBuf,
    staging: &'a estlab_sim::output::Staging,
    live_run: Option<u64>,
    nanos: std::sync::atomic::AtomicU64,
    bytes: std::sync::atomic::AtomicU64,
}

impl estlab_sim::sink::Prepare for Recorder<'_> {
    fn prepare(
        &self,
        out: &RunOutput,
    ) -> Result<estlab_sim::sink::Prepared, estlab_sim::sink::SinkError> {
        use std::sync::atomic::Ordering;
        if self.policy.records(out.run) {
            let t = std::time::Instant::now();
            for (s, sc) in self.exp.scenarios.iter().enumerate() {
                let path = self.dir.join(run_file_name(&sc.name, out.seed));
                let tmp = self.staging.stage(&path)?;
                write_run(self.exp, out, s, &tmp, self.live_run == Some(out.run))?;
                self.bytes.fetch_add(
                    std::fs::metadata(&tmp).map(|m| m.len()).unwrap_or(0),
                    Ordering::Relaxed,
                );
            }
            self.nanos
                .fetch_add(t.elapsed().as_nanos() as u64, Ordering::Relaxed);
        }
        Ok(Box::new(()))
    }
}

impl<'a> RecordingSink<'a> {
    /// Records the runs `policy` selects into `dir` (staged), streaming run
    /// `live_run` to a viewer as well.
    pub fn new(
        exp: &'a Experiment,
        policy: RecordPolicy,
        dir: std::path::PathBuf,
        staging: &'a estlab_sim::output::Staging,
        live_run: Option<u64>,
    ) -> Self {
        Self {
            recorder: Recorder {
                exp,
                policy,
                dir,
                staging,
                live_run,
                nanos: Default::default(),
                bytes: Default::default(),
            },
            ordered: estlab_sim::sink::NoAccept,
        }
    }

    /// CPU time spent writing recordings (summed over the workers) and bytes written.
    pub fn cost(&self) -> (std::time::Duration, u64) {
        use std::sync::atomic::Ordering;
        (
            std::time::Duration::from_nanos(self.recorder.nanos.load(Ordering::Relaxed)),
            self.recorder.bytes.load(Ordering::Relaxed),
        )
    }
}

impl estlab_sim::sink::Sink for RecordingSink<'_> {
    fn parts(
        &mut self,
    ) -> (
        &dyn estlab_sim::sink::Prepare,
        &mut dyn estlab_sim::sink::Accept,
    ) {
        (&self.recorder, &mut self.ordered)
    }
}
