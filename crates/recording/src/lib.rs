//! # estlab-recording — Rerun `.rrd` recordings of experiments
//!
//! One recording per (scenario, seed) with every estimator side by side, and one
//! `summary.rrd` with the across-run views. Everything is logged column-wise
//! (`send_columns` with explicit `step` and `sim_time` time columns), the
//! wall-clock `log_time` timeline is disabled and recording ids are derived from
//! (experiment, scenario, seed), so the same seed gives the same data.
//!
//! Entity layout (one entity per quantity and estimator keeps the count low):
//!
//! | entity | what |
//! |---|---|
//! | `<state>/<est>` | x̂, x̂ − 2σ, x̂ + 2σ of each state (three named series), e.g. `theta/ukf` |
//! | `<state>/truth`, `<state>/z` | the true state; readings of the sensor that measures it (points) |
//! | `<input>/<est>`, `<input>/limit` | commanded and applied input (`torque`, `force`); ±limit |
//! | `nees/<est>`, `nees/bound` | NEES; single-run χ²(n) 95 % bound |
//! | `nis/<est>` | NIS on update steps (points) |
//! | `plant/<est>`, `plant/truth`, `plant/ground` | the plant drawn in 2D from its sketch (upright is up) |
//! | `plant/key` (`key` in the summary) | the estimators' colour key: one labelled dot each (static) |
//! | `phase/<est>`, `phase/<est>/ellipse`, `phase/truth/<est>` | (upright state, focus state), e.g. (θ, ω), each axis in the units the phase view's title gives; the 2σ ellipse is one static circle and a transform per step ([`geometry`]) |
//! | `events` | a text entry when a run diverges |
//! | `about/run`, `about/experiment`, `about/config` | this run's verdict, the experiment file, the resolved config (static markdown) |
//!
//! Modules: [`blueprint`] (the viewer layout, written as blueprint archetypes
//! with numbered ids: hidden legends, framed 2D views), `stream` (opening, closing and
//! column writers), [`geometry`] (ellipses), `run` and `summary` (what each
//! recording holds), `sink` (the recording sink the driver calls), `rerun`
//! (the SDK's names as the `rerun` crate spells them).
//!
//! The files are written without the optional RRD footer (`stream.rs`), so
//! check them with `rerun rrd verify --check-footers false`.
//!
//! Not here: running anything, tables. The recording of a file stream is
//! finished (end-of-stream marker written) when its last handle is dropped; [`write_run`] and
//! [`write_summary`] drop theirs before returning, on every path.

pub mod blueprint;
pub mod geometry;
mod rerun;
mod run;
mod sink;
mod stream;
mod summary;

pub use blueprint::run_blueprint;
pub use geometry::{ELLIPSE_VERTICES, ellipse_transform, two_sigma_circle};
pub use run::write_run;
pub use sink::RecordingSink;
pub use stream::spawn_viewer;
pub use summary::{SummarySeries, write_summary};

use estlab_sim::Experiment;
use std::path::Path;

/// Errors while writing a recording.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct RecordingError {
    /// The file.
    pub path: String,
    /// What failed.
    pub message: String,
}

pub(crate) fn fail(path: &Path, e: impl std::fmt::Display) -> RecordingError {
    RecordingError {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// Which runs get a per-step recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RecordPolicy {
    /// Every run.
    #[default]
    All,
    /// The first run (one seed per scenario), for large sweeps.
    First,
    /// None.
    None,
}

impl RecordPolicy {
    /// Whether run `run` of `runs` (starting at 0) is recorded.
    pub fn records(self, run: u64) -> bool {
        match self {
            RecordPolicy::All => true,
            RecordPolicy::First => run == 0,
            RecordPolicy::None => false,
        }
    }
}

/// Application id shared by every recording of an experiment (so one viewer
/// layout serves them all).
pub fn application_id(exp: &Experiment) -> String {
    format!("estlab-{}", exp.name)
}

/// The deterministic recording id of (scenario, seed).
pub fn recording_id(exp: &Experiment, scenario: &str, seed: u64) -> String {
    format!("{}-{}-seed{:04}", exp.name, scenario, seed)
}

/// File name of a run recording.
pub fn run_file_name(scenario: &str, seed: u64) -> String {
    format!("{scenario}_seed{seed:04}.rrd")
}

pub(crate) fn rgba([r, g, b]: [u8; 3], a: u8) -> rerun::Color {
    rerun::Color::from_unmultiplied_rgba(r, g, b, a)
}

/// A lighter (translucent) version of a colour, for bands: it reads as lighter
/// on the viewer's dark background and keeps the estimator's hue.
pub(crate) fn light(c: [u8; 3]) -> rerun::Color {
    rgba(c, 110)
}

/// The estimators' colour key: one labelled dot per estimator in a column
/// from `at` downwards, `spacing` apart (scene units). It replaces the time
/// series' legends, which covered the data, and the labels on the plant
/// sketches, which sat on top of each other.
pub(crate) fn key(
    w: &stream::Writer<'_>,
    entity: &str,
    exp: &estlab_sim::Experiment,
    at: [f64; 2],
    spacing: f64,
) -> Result<(), RecordingError> {
    let n = exp.estimators.len();
    let points = (0..n).map(|i| [at[0] as f32, (at[1] + spacing * i as f64) as f32]);
    let colours = (0..n).map(|i| rgba(estlab_sim::style::estimator_color(i), 255));
    let labels = exp.estimators.iter().map(|e| e.label.clone());
    w.rec
        .log_static(
            entity,
            &rerun::Points2D::new(points)
                .with_colors(colours)
                .with_labels(labels)
                .with_radii([rerun::Radius::new_ui_points(5.0)])
                .with_show_labels(true),
        )
        .map_err(|e| fail(w.path, e))
}
