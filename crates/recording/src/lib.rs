//! # estlab-recording — Rerun `.rrd` recordings of experiments
//!
//! One recording per (scenario, seed) with every estimator side by side, and one
//! `summary.rrd` with the across-run views. Everything is logged column-wise
//! (explicit `step` and `sim_time` time columns), without the wall-clock
//! `log_time` timeline, and recording ids are derived from (experiment,
//! scenario, seed), so the same seed gives the same data.
//!
//! Entity layout: one entity per quantity, with a series (or strip, or
//! point) per estimator, so that a run is a few large chunks rather than
//! many small ones. An estimator without an estimate at a step (after it
//! diverged) has NaN there: the viewer breaks its line.
//!
//! | entity | what |
//! |---|---|
//! | `<state>` | the first loop's truth, then each estimator's x̂, x̂ − 2σ, x̂ + 2σ (`1 + 3·estimators` named series), e.g. `theta` |
//! | `<state>/z`, `<state>/reference` | readings of the sensor that measures the state (points); a replay's held-out reference |
//! | `readings/<sensor>` | a model file's readings of an expression of the state (a range, a bearing), points |
//! | `<input>`, `<input>/limit` | each estimator's commanded and applied input (`torque`, `force`); ±limit |
//! | `nees`, `nees/bound` | each estimator's NEES; single-run χ²(n) 95 % bound |
//! | `nis` (and `nis/bound` for a replay) | each estimator's NIS on update steps (points) |
//! | `adapted/<entry>` | an adaptive filter's current R entry, a series per filter that adapts it |
//! | `imm/mode_p` | each multiple-model filter's mode probabilities, a series per (filter, mode) |
//! | `plant`, `plant/ground` | the first loop's true plant and each estimator's, drawn in 2D from its sketch (upright is up), strips of one entity; the ground |
//! | `plant/key` (`key` in the summary) | the estimators' colour key: one labelled dot each (static) |
//! | `phase` | each loop's truth in the phase plane (upright state, focus state; a model file's `phase: [a, b]`), e.g. (θ, ω), each axis in the units the phase view's title gives |
//! | `phase/<est>` | the estimator's estimate and 2σ ellipse there: a static dot at the origin and unit circle ([`geometry`]), placed by a transform per step |
//! | `events` | a text entry when a run diverges |
//! | `about/run`, `about/experiment`, `about/config` | this run's verdict, the experiment file, the resolved config (static markdown) |
//!
//! Modules: [`blueprint`] (the viewer layout, written as blueprint archetypes
//! with numbered ids: hidden legends, framed 2D views), `stream` (the
//! recording's chunks, encoded into the file in one pass, and the column
//! writers), `footer` (the RRD footer's manifests, with what the recordings
//! of an experiment share encoded once), `columns` (the largest component
//! columns built from flat
//! buffers), [`geometry`] (ellipses), `run` and `summary` (what each
//! recording holds), `sink` (the recording sink the driver calls, with its
//! writer threads), `rerun` (the SDK's names as the `rerun` crate spells
//! them).
//!
//! The files are standard `.rrd` files with the RRD footer and its manifests
//! (`stream.rs`, `footer.rs`): `rerun rrd verify` passes with its defaults.
//!
//! Not here: running anything, tables. [`write_run`] and [`write_summary`]
//! write their file completely (end-of-stream marker included) before they
//! return.

pub mod blueprint;
mod columns;
mod footer;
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
pub use stream::{EncodedChunks, spawn_viewer};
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
