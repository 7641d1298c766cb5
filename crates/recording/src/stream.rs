//! Opening and closing recording streams, and the column writers they use.

use crate::blueprint::{self, Node};
use crate::rerun;
use crate::{RecordingError, fail};
use rerun::{RecordingStream, RecordingStreamBuilder, TimeColumn};
use std::path::Path;

pub(crate) fn open(
    path: &Path,
    app: &str,
    id: &str,
    layout: Option<&Node>,
    live: bool,
) -> Result<RecordingStream, RecordingError> {
    let app_id = rerun::ApplicationId::try_new(app).map_err(|e| fail(path, e))?;
    let b = RecordingStreamBuilder::new(app_id).recording_id(id.to_string());
    // No RRD footer: it indexes a file's chunks for random access into large
    // recordings, and for a run's ~130 chunks it cost a sixth of the file
    // (about 150 kB) and a third of the CPU time spent writing it (4.7 s
    // against 3.2 s for the kick's 100 recordings). The viewer reads a
    // file without one from front to back, and `rerun rrd verify
    // --check-footers false` checks it.
    let file = rerun::sink::FileSink::with_options(
        path,
        rerun::sink::FileSinkOptions {
            write_footer: false,
        },
    )
    .map_err(|e| fail(path, e))?;
    let mut sinks: Vec<Box<dyn rerun::sink::LogSink>> = vec![Box::new(file)];
    if live && viewer_listening() {
        sinks.push(Box::new(rerun::sink::GrpcSink::default()));
    }
    let rec = b.set_sinks(sinks).map_err(|e| fail(path, e))?;
    rec.set_log_time_enabled(false);
    rec.set_log_tick_enabled(false);
    if let Some(root) = layout {
        blueprint::send(&rec, path, app, id, root)?;
    }
    Ok(rec)
}

/// Whether something listens on the viewer's port (`DEFAULT_SERVER_PORT` on
/// this machine). The SDK's gRPC sink, given no server, never lets its stream
/// be dropped (the process hung at the end of the first live recording), so a
/// live recording without a viewer is written to its file only.
pub(crate) fn viewer_listening() -> bool {
    let addr = std::net::SocketAddr::from(([127, 0, 0, 1], rerun::DEFAULT_SERVER_PORT));
    std::net::TcpStream::connect_timeout(&addr, std::time::Duration::from_millis(500)).is_ok()
}

/// Closes a stream: flush, then drop the last handle (which writes the footer).
/// A live stream waits at most 10 s for the viewer, so a missing viewer never
/// hangs the experiment; the file is complete either way.
pub(crate) fn close(rec: RecordingStream, path: &Path, live: bool) -> Result<(), RecordingError> {
    let r = if live {
        let _ = rec.flush_with_timeout(std::time::Duration::from_secs(10));
        Ok(())
    } else {
        rec.flush_blocking().map_err(|e| fail(path, e))
    };
    drop(rec);
    r
}

/// Starts a Rerun viewer for `--live` if the `rerun` binary is on PATH (one that
/// is already listening is reused). Returns what happened, for the user.
pub fn spawn_viewer() -> String {
    let spawned = rerun::spawn(&rerun::SpawnOptions::default());
    match (spawned, viewer_listening()) {
        (_, true) => format!(
            "streaming to the Rerun viewer at {}",
            rerun::DEFAULT_CONNECT_URL
        ),
        (Ok(_), false) => format!(
            "the Rerun viewer started but does not listen at {}: writing the recordings to their files only",
            rerun::DEFAULT_CONNECT_URL
        ),
        (Err(e), false) => format!(
            "could not start a Rerun viewer ({e}) and none listens at {}: writing the recordings to their files only (install one with `pip install rerun-sdk==0.36.3`)",
            rerun::DEFAULT_CONNECT_URL
        ),
    }
}

pub(crate) struct Writer<'a> {
    pub(crate) rec: &'a RecordingStream,
    pub(crate) path: &'a Path,
}

impl Writer<'_> {
    pub(crate) fn times(&self, steps: &[i64], dt: f64) -> [TimeColumn; 2] {
        [
            TimeColumn::new_sequence("step", steps.iter().copied()),
            TimeColumn::new_duration_secs("sim_time", steps.iter().map(|k| *k as f64 * dt)),
        ]
    }

    /// `values[row]` has the same width on every row; logged as multi-value scalars.
    pub(crate) fn scalars(
        &self,
        entity: &str,
        steps: &[i64],
        dt: f64,
        width: usize,
        values: Vec<f64>,
    ) -> Result<(), RecordingError> {
        let cols = rerun::Scalars::new(values)
            .columns(std::iter::repeat_n(width, steps.len()))
            .map_err(|e| fail(self.path, e))?;
        self.rec
            .send_columns(entity, self.times(steps, dt), cols)
            .map_err(|e| fail(self.path, e))
    }

    pub(crate) fn lines_style(
        &self,
        entity: &str,
        names: &[String],
        colors: Vec<rerun::Color>,
        widths: Vec<f32>,
    ) -> Result<(), RecordingError> {
        self.rec
            .log_static(
                entity,
                &rerun::SeriesLines::new()
                    .with_names(names.iter().map(String::as_str))
                    .with_colors(colors)
                    .with_widths(widths),
            )
            .map_err(|e| fail(self.path, e))
    }

    pub(crate) fn style(
        &self,
        entity: &str,
        archetype: &dyn rerun::AsComponents,
    ) -> Result<(), RecordingError> {
        self.rec
            .log_static(entity, archetype)
            .map_err(|e| fail(self.path, e))
    }

    pub(crate) fn points_style(
        &self,
        entity: &str,
        name: &str,
        color: rerun::Color,
        size: f32,
    ) -> Result<(), RecordingError> {
        self.rec
            .log_static(
                entity,
                &rerun::SeriesPoints::new()
                    .with_names([name])
                    .with_colors([color])
                    .with_marker_sizes([size]),
            )
            .map_err(|e| fail(self.path, e))
    }
}

pub(crate) fn steps_of(n: usize) -> Vec<i64> {
    (0..n as i64).collect()
}
