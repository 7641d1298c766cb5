//! The recordings as a sink of the driver, written in the background.

use crate::{EncodedChunks, RecordPolicy, RecordingError, run_file_name, write_run};
use estlab_sim::{Experiment, RunOutput};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, Sender, channel};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;

/// How many bytes of run traces may wait for their recordings: past it, a
/// worker that finished a run waits for the writers before it goes on.
const QUEUE_BYTES: usize = 256 << 20;

/// The recordings as a sink. Each recorded run is copied into a queue on
/// its worker and its `.rrd` files (staged under `staging`) are written by
/// writer threads of this sink's own, so that they go on writing while the
/// rest of the experiment (the Parquet file, the tables, the plots; mostly
/// on one core) runs. [`finish`](Self::finish) waits for them.
pub struct RecordingSink<'a> {
    recorder: Recorder<'a>,
    ordered: estlab_sim::sink::NoAccept,
    writers: Vec<JoinHandle<()>>,
    shared: Arc<Shared>,
}

/// A run to record: its traces and the staged file of each scenario.
struct Job {
    out: RunOutput,
    files: Vec<(usize, PathBuf)>,
    live: bool,
    bytes: usize,
}

/// What the workers and the writers share.
struct Shared {
    exp: Experiment,
    /// `exp.resolved_yaml()`, the same in each of its recordings.
    resolved: String,
    cache: EncodedChunks,
    /// Bytes of the traces waiting, and the writers' signal that some left.
    queued: Mutex<usize>,
    left: Condvar,
    /// Set when the sink is dropped unfinished: the writers skip the rest.
    abandon: AtomicBool,
    nanos: AtomicU64,
    bytes: AtomicU64,
    /// The first error, if any.
    error: Mutex<Option<RecordingError>>,
}

struct Recorder<'a> {
    policy: RecordPolicy,
    dir: PathBuf,
    staging: &'a estlab_sim::output::Staging,
    live_run: Option<u64>,
    shared: Arc<Shared>,
    queue: Mutex<Option<Sender<Job>>>,
}

/// The size of a run's traces, for the queue's budget.
fn trace_bytes(out: &RunOutput) -> usize {
    let cols = |c: &[Vec<f64>]| c.iter().map(Vec::len).sum::<usize>();
    out.traces
        .iter()
        .map(|t| {
            8 * (cols(&t.truth)
                + cols(&t.estimate)
                + cols(&t.cov)
                + cols(&t.u)
                + cols(&t.u_cmd)
                + cols(&t.reference)
                + 3 * t.nees.len())
                + 16 * t
                    .z
                    .iter()
                    .chain(&t.noise)
                    .chain(&t.modes)
                    .map(Vec::len)
                    .sum::<usize>()
        })
        .sum()
}

impl estlab_sim::sink::Prepare for Recorder<'_> {
    fn prepare(
        &self,
        out: &RunOutput,
    ) -> Result<estlab_sim::sink::Prepared, estlab_sim::sink::SinkError> {
        if !self.policy.records(out.run) {
            return Ok(Box::new(()));
        }
        // A writer failed: stop the experiment with its error.
        if let Some(e) = &*self.shared.error.lock().unwrap_or_else(|p| p.into_inner()) {
            return Err(e.to_string().into());
        }
        let mut files = Vec::new();
        for (s, sc) in self.shared.exp.scenarios.iter().enumerate() {
            let path = self.dir.join(run_file_name(&sc.name, out.seed));
            let staged = self.staging.stage(&path).map_err(|e| {
                format!(
                    "{}: cannot write the recording: {e} (is `{}` a file, or not writable?)",
                    path.display(),
                    self.dir.display()
                )
            })?;
            files.push((s, staged));
        }
        let bytes = trace_bytes(out);
        {
            let mut queued = self.shared.queued.lock().unwrap_or_else(|p| p.into_inner());
            while *queued > 0 && *queued + bytes > QUEUE_BYTES {
                queued = self
                    .shared
                    .left
                    .wait(queued)
                    .unwrap_or_else(|p| p.into_inner());
            }
            *queued += bytes;
        }
        let job = Job {
            out: out.clone(),
            files,
            live: self.live_run == Some(out.run),
            bytes,
        };
        let sent = self
            .queue
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .as_ref()
            .is_some_and(|q| q.send(job).is_ok());
        if !sent {
            drop(Budget(&self.shared, bytes));
            return Err("the recording writers have stopped".into());
        }
        Ok(Box::new(()))
    }
}

/// Gives a job's bytes back to the queue's budget when dropped, also if
/// writing it panicked, so that no worker waits for them forever.
struct Budget<'a>(&'a Shared, usize);

impl Drop for Budget<'_> {
    fn drop(&mut self) {
        *self.0.queued.lock().unwrap_or_else(|p| p.into_inner()) -= self.1;
        self.0.left.notify_all();
    }
}

impl Shared {
    /// Keeps the first error and stops the rest of the writing.
    fn fail(&self, e: RecordingError) {
        self.error
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .get_or_insert(e);
        self.abandon.store(true, Ordering::Relaxed);
    }

    /// Writes one run's files.
    fn record(&self, job: &Job) {
        let t = std::time::Instant::now();
        for (s, tmp) in &job.files {
            let written = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                write_run(
                    &self.exp,
                    &self.resolved,
                    &job.out,
                    *s,
                    tmp,
                    job.live,
                    &self.cache,
                )
            }))
            .unwrap_or_else(|_| {
                Err(RecordingError {
                    path: tmp.display().to_string(),
                    message: "the recording writer panicked (a bug: please report it)".into(),
                })
            });
            match written {
                Ok(()) => {
                    let n = std::fs::metadata(tmp).map(|m| m.len()).unwrap_or(0);
                    self.bytes.fetch_add(n, Ordering::Relaxed);
                }
                Err(e) => {
                    self.fail(e);
                    break;
                }
            }
        }
        self.nanos
            .fetch_add(t.elapsed().as_nanos() as u64, Ordering::Relaxed);
    }
}

/// One writer: records queued runs until the queue closes.
fn writer(shared: Arc<Shared>, jobs: Arc<Mutex<Receiver<Job>>>) {
    loop {
        let job = {
            let rx = jobs.lock().unwrap_or_else(|p| p.into_inner());
            rx.recv()
        };
        let Ok(job) = job else { return };
        let _budget = Budget(&shared, job.bytes);
        if !shared.abandon.load(Ordering::Relaxed) {
            shared.record(&job);
        }
    }
}

impl<'a> RecordingSink<'a> {
    /// Records the runs `policy` selects into `dir` (staged), streaming run
    /// `live_run` to a viewer as well, with `threads` writers.
    pub fn new(
        exp: &Experiment,
        policy: RecordPolicy,
        dir: PathBuf,
        staging: &'a estlab_sim::output::Staging,
        live_run: Option<u64>,
        threads: usize,
    ) -> Self {
        let shared = Arc::new(Shared {
            exp: exp.clone(),
            resolved: exp.resolved_yaml(),
            cache: EncodedChunks::default(),
            queued: Mutex::new(0),
            left: Condvar::new(),
            abandon: AtomicBool::new(false),
            nanos: AtomicU64::new(0),
            bytes: AtomicU64::new(0),
            error: Mutex::new(None),
        });
        let (tx, rx) = channel();
        let rx = Arc::new(Mutex::new(rx));
        let writers = if policy == RecordPolicy::None {
            Vec::new()
        } else {
            (0..threads.max(1))
                .map(|_| {
                    let (shared, rx) = (shared.clone(), rx.clone());
                    std::thread::spawn(move || writer(shared, rx))
                })
                .collect()
        };
        Self {
            recorder: Recorder {
                policy,
                dir,
                staging,
                live_run,
                shared: shared.clone(),
                queue: Mutex::new(Some(tx)),
            },
            ordered: estlab_sim::sink::NoAccept,
            writers,
            shared,
        }
    }

    /// Waits for every queued recording; returns how long the writers were
    /// busy writing (summed over them: the wall time of each recording,
    /// which on a loaded machine is more than its CPU time) and the bytes
    /// written, or the first error.
    pub fn finish(mut self) -> Result<(std::time::Duration, u64), RecordingError> {
        self.join();
        if let Some(e) = self
            .shared
            .error
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .take()
        {
            return Err(e);
        }
        Ok((
            std::time::Duration::from_nanos(self.shared.nanos.load(Ordering::Relaxed)),
            self.shared.bytes.load(Ordering::Relaxed),
        ))
    }

    fn join(&mut self) {
        self.recorder
            .queue
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .take();
        for w in self.writers.drain(..) {
            let _ = w.join();
        }
    }
}

impl Drop for RecordingSink<'_> {
    /// Unfinished (an error or an interrupt elsewhere): the writers skip what
    /// is queued, and are waited for, so that no file is written after the
    /// staging area that would remove it is gone.
    fn drop(&mut self) {
        self.shared.abandon.store(true, Ordering::Relaxed);
        self.join();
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
