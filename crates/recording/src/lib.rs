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
//! | `theta/<est>` | θ̂, θ̂ − 2σ, θ̂ + 2σ (three named series) |
//! | `theta/truth`, `theta/z` | true θ; measurements (points, measurement steps only) |
//! | `omega/<est>`, `omega/truth` | the same for ω |
//! | `torque/<est>`, `torque/limit` | commanded and applied torque; ±limit |
//! | `nees/<est>`, `nees/bound` | NEES; single-run χ²(2) 95 % bound |
//! | `nis/<est>` | NIS on update steps (points) |
//! | `pendulum/<est>`, `pendulum/truth` | the rod in 2D (upright is up), with `pivot` and `ground` |
//! | `phase/<est>`, `phase/<est>/ellipse`, `phase/truth` | (θ, ω), its 2σ ellipse |
//! | `events` | a text entry when a run diverges |
//!
//! Not here: running anything, tables. The recording of a file stream is
//! finished (footer written) when its last handle is dropped; [`write_run`] and
//! [`write_summary`] drop theirs before returning, on every path.

use estlab_metrics::chi2;
use estlab_sim::style::{TRUTH, estimator_color};
use estlab_sim::{Experiment, Outcome, RunOutput, RunTrace};
use rerun::blueprint::{Blueprint, Horizontal, Spatial2DView, TimeSeriesView, Vertical};
use rerun::{RecordingStream, RecordingStreamBuilder, TimeColumn};
use std::path::Path;

/// Vertices of a sampled covariance ellipse.
pub const ELLIPSE_VERTICES: usize = 36;

/// Errors while writing a recording.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct RecordingError {
    /// The file.
    pub path: String,
    /// What failed.
    pub message: String,
}

fn fail(path: &Path, e: impl std::fmt::Display) -> RecordingError {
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

fn rgba([r, g, b]: [u8; 3], a: u8) -> rerun::Color {
    rerun::Color::from_unmultiplied_rgba(r, g, b, a)
}

/// A lighter (translucent) version of a colour, for bands: it reads as lighter
/// on the viewer's dark background and keeps the estimator's hue.
fn light(c: [u8; 3]) -> rerun::Color {
    rgba(c, 110)
}

/// The layout every run recording opens on: the states, the input and NEES
/// stacked on the left, the phase-space and plant views on the right.
pub fn run_blueprint(exp: &Experiment) -> Blueprint {
    let l = exp.layout();
    let mut left: Vec<rerun::blueprint::ContainerLike> = l
        .states
        .iter()
        .map(|s| {
            TimeSeriesView::new(format!("{} ({}), ±2σ", s.symbol, s.unit))
                .with_origin(format!("/{}", s.name))
                .into()
        })
        .collect();
    for i in &l.inputs {
        left.push(
            TimeSeriesView::new(format!("{} ({})", i.name, i.unit))
                .with_origin(format!("/{}", i.name))
                .into(),
        );
    }
    left.push(TimeSeriesView::new("NEES").with_origin("/nees").into());
    let (up, fo) = (&l.states[l.upright], &l.states[l.focus]);
    Blueprint::new(Horizontal::new([
        Vertical::new(left).into(),
        Vertical::new([
            Spatial2DView::new(format!(
                "phase space ({} →, {} ↓) with 2σ ellipses",
                up.symbol, fo.symbol
            ))
            .with_origin("/phase")
            .into(),
            Spatial2DView::new(l.plant).with_origin("/plant").into(),
        ])
        .into(),
    ]))
}

fn open(
    path: &Path,
    app: &str,
    id: &str,
    blueprint: Option<Blueprint>,
    live: bool,
) -> Result<RecordingStream, RecordingError> {
    let app = rerun::ApplicationId::try_new(app).map_err(|e| fail(path, e))?;
    let mut b = RecordingStreamBuilder::new(app).recording_id(id.to_string());
    if let Some(bp) = blueprint {
        b = b.with_blueprint(bp);
    }
    let rec = if live {
        let file = rerun::sink::FileSink::new(path).map_err(|e| fail(path, e))?;
        let sinks: Vec<Box<dyn rerun::sink::LogSink>> =
            vec![Box::new(file), Box::new(rerun::sink::GrpcSink::default())];
        b.set_sinks(sinks).map_err(|e| fail(path, e))?
    } else {
        b.save(path).map_err(|e| fail(path, e))?
    };
    rec.set_log_time_enabled(false);
    rec.set_log_tick_enabled(false);
    Ok(rec)
}

/// Closes a stream: flush, then drop the last handle (which writes the footer).
/// A live stream waits at most 10 s for the viewer, so a missing viewer never
/// hangs the experiment; the file is complete either way.
fn close(rec: RecordingStream, path: &Path, live: bool) -> Result<(), RecordingError> {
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
    match rerun::spawn(&rerun::SpawnOptions::default()) {
        Ok(_) => format!(
            "streaming to the Rerun viewer at {}",
            rerun::DEFAULT_CONNECT_URL
        ),
        Err(e) => format!(
            "could not start a Rerun viewer ({e}); streaming to {} in case one is running (install one with `pip install rerun-sdk==0.36.3`)",
            rerun::DEFAULT_CONNECT_URL
        ),
    }
}

struct Writer<'a> {
    rec: &'a RecordingStream,
    path: &'a Path,
}

impl Writer<'_> {
    fn times(&self, steps: &[i64], dt: f64) -> [TimeColumn; 2] {
        [
            TimeColumn::new_sequence("step", steps.iter().copied()),
            TimeColumn::new_duration_secs("sim_time", steps.iter().map(|k| *k as f64 * dt)),
        ]
    }

    /// `values[row]` has the same width on every row; logged as multi-value scalars.
    fn scalars(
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

    fn lines_style(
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

    fn style(
        &self,
        entity: &str,
        archetype: &dyn rerun::AsComponents,
    ) -> Result<(), RecordingError> {
        self.rec
            .log_static(entity, archetype)
            .map_err(|e| fail(self.path, e))
    }

    fn points_style(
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

fn steps_of(n: usize) -> Vec<i64> {
    (0..n as i64).collect()
}

/// A sampled 2σ ellipse of the covariance `[[a, b], [b, c]]` around `(x, y)`:
/// `x + 2·L·[cos φ, sin φ]` with `L` the Cholesky factor.
pub fn ellipse(x: f64, y: f64, a: f64, b: f64, c: f64) -> Vec<[f32; 2]> {
    let positive_definite = a > 0.0 && a * c - b * b > 0.0;
    if !positive_definite {
        return Vec::new();
    }
    let l11 = a.sqrt();
    let l21 = b / l11;
    let l22 = (c - l21 * l21).sqrt();
    (0..=ELLIPSE_VERTICES)
        .map(|i| {
            let phi = std::f64::consts::TAU * i as f64 / ELLIPSE_VERTICES as f64;
            let (u, v) = (2.0 * phi.cos(), 2.0 * phi.sin());
            [(x + l11 * u) as f32, (y + l21 * u + l22 * v) as f32]
        })
        .collect()
}

/// Writes the recording of one (scenario, seed) with all its estimators to `path`,
/// and streams it to a viewer as well when `live`.
pub fn write_run(
    exp: &Experiment,
    out: &RunOutput,
    scenario: usize,
    path: &Path,
    live: bool,
) -> Result<(), RecordingError> {
    let sc = &exp.scenarios[scenario];
    let rec = open(
        path,
        &application_id(exp),
        &recording_id(exp, &sc.name, out.seed),
        Some(run_blueprint(exp)),
        live,
    )?;
    let result = log_run(&rec, path, exp, out, scenario);
    let closed = close(rec, path, live);
    result.and(closed)
}

fn log_run(
    rec: &RecordingStream,
    path: &Path,
    exp: &Experiment,
    out: &RunOutput,
    scenario: usize,
) -> Result<(), RecordingError> {
    let w = Writer { rec, path };
    let dt = exp.dt;
    let traces: Vec<&RunTrace> = out
        .traces
        .iter()
        .filter(|t| t.scenario == scenario)
        .collect();
    let Some(first) = traces.first() else {
        return Ok(());
    };
    // Truth and measurements (the same z for every estimator; the truth differs
    // per estimator in closed loop, so the truth shown is that of the first
    // estimator's loop, and each estimator's own truth is in its phase view).
    let layout = exp.layout();
    let n0 = first.len();
    let steps = steps_of(n0);
    for (st, col) in layout.states.iter().zip(&first.truth) {
        let path = format!("{}/truth", st.name);
        w.lines_style(&path, &["truth".into()], vec![rgba(TRUTH, 255)], vec![1.5])?;
        w.scalars(&path, &steps, dt, 1, col.clone())?;
    }
    for (sensor, col) in layout.sensors.iter().zip(&first.z) {
        let z_steps: Vec<i64> = col
            .iter()
            .enumerate()
            .filter(|(_, z)| z.is_some())
            .map(|(k, _)| k as i64)
            .collect();
        let path = format!("{}/z", layout.states[sensor.state].name);
        w.points_style(&path, "measurement z", rgba([90, 90, 90], 255), 3.0)?;
        w.scalars(
            &path,
            &z_steps,
            dt,
            1,
            col.iter().flatten().copied().collect(),
        )?;
    }
    for (input, lim) in layout.inputs.iter().zip(exp.plant.limits()) {
        let path = format!("{}/limit", input.name);
        w.lines_style(
            &path,
            &["+limit".into(), "−limit".into()],
            vec![rgba([120, 120, 120], 255); 2],
            vec![1.0, 1.0],
        )?;
        w.scalars(
            &path,
            &steps,
            dt,
            2,
            steps.iter().flat_map(|_| [lim, -lim]).collect(),
        )?;
    }
    let bound = chi2::single_run_upper(layout.n()).unwrap_or(f64::NAN);
    w.lines_style(
        "nees/bound",
        &[format!("χ²({}) 95 % bound", layout.n())],
        vec![rgba([120, 120, 120], 255)],
        vec![1.0],
    )?;
    w.scalars("nees/bound", &steps, dt, 1, vec![bound; n0])?;
    // The 2D view's y axis points down: the plant's sketch (y up) is mirrored.
    let mirror = |strips: Vec<Vec<[f32; 2]>>| -> Vec<Vec<[f32; 2]>> {
        strips
            .into_iter()
            .map(|s| s.into_iter().map(|[x, y]| [x, -y]).collect())
            .collect()
    };
    let state_at =
        |cols: &[Vec<f64>], i: usize| -> Vec<f64> { cols.iter().map(|c| c[i]).collect() };
    w.style(
        "plant/ground",
        &rerun::LineStrips2D::new(mirror(exp.plant.scenery()))
            .with_colors([rgba([120, 120, 120], 255)])
            .with_radii([0.01f32]),
    )?;
    w.style(
        "plant/truth",
        &rerun::LineStrips2D::update_fields()
            .with_colors([rgba(TRUTH, 255)])
            .with_radii([0.02f32]),
    )?;
    // One batch of strips per step.
    let sketches = |cols: &[Vec<f64>], rows: &[usize]| -> Vec<Vec<Vec<[f32; 2]>>> {
        rows.iter()
            .map(|&i| mirror(exp.plant.sketch(&state_at(cols, i))))
            .collect()
    };
    let send_sketch = |entity: &str, times: [TimeColumn; 2], batches: Vec<Vec<Vec<[f32; 2]>>>| {
        let lens: Vec<usize> = batches.iter().map(Vec::len).collect();
        let flat: Vec<Vec<[f32; 2]>> = batches.into_iter().flatten().collect();
        rec.send_columns(
            entity,
            times,
            rerun::LineStrips2D::new(flat)
                .columns(lens)
                .map_err(|e| fail(path, e))?,
        )
        .map_err(|e| fail(path, e))
    };
    let all: Vec<usize> = (0..n0).collect();
    send_sketch(
        "plant/truth",
        w.times(&steps, dt),
        sketches(&first.truth, &all),
    )?;
    let (up, fo) = (layout.upright, layout.focus);
    let cov_index = |a: usize, b: usize| {
        let (a, b) = (a.min(b), a.max(b));
        layout
            .cov_entries()
            .iter()
            .position(|&e| e == (a, b))
            .unwrap_or(0)
    };
    for tr in &traces {
        let e = tr.estimator;
        let label = &exp.estimators[e].label;
        let c = estimator_color(e);
        // Rows with a defined estimate (a divergence row has none).
        let rows: Vec<usize> = (0..tr.len()).filter(|&i| tr.has_estimate(i)).collect();
        let st: Vec<i64> = rows.iter().map(|&i| i as i64).collect();
        let band = |v: &[f64], p: &[f64]| {
            rows.iter()
                .flat_map(|&i| [v[i], v[i] - 2.0 * p[i].sqrt(), v[i] + 2.0 * p[i].sqrt()])
                .collect::<Vec<f64>>()
        };
        let names = |q: &str| {
            vec![
                label.clone(),
                format!("{label} {q} −2σ"),
                format!("{label} {q} +2σ"),
            ]
        };
        for (si, sdef) in layout.states.iter().enumerate() {
            let entity = format!("{}/{label}", sdef.name);
            w.lines_style(
                &entity,
                &names(sdef.symbol),
                vec![rgba(c, 255), light(c), light(c)],
                vec![2.0, 1.0, 1.0],
            )?;
            w.scalars(
                &entity,
                &st,
                dt,
                3,
                band(&tr.estimate[si], &tr.cov[layout.variance_entry(si)]),
            )?;
        }
        for (ui, input) in layout.inputs.iter().enumerate() {
            let entity = format!("{}/{label}", input.name);
            w.lines_style(
                &entity,
                &[format!("{label} commanded"), format!("{label} applied")],
                vec![light(c), rgba(c, 255)],
                vec![1.0, 2.0],
            )?;
            w.scalars(
                &entity,
                &st,
                dt,
                2,
                rows.iter()
                    .flat_map(|&i| [tr.u_cmd[ui][i], tr.u[ui][i]])
                    .collect(),
            )?;
        }
        w.lines_style(
            &format!("nees/{label}"),
            std::slice::from_ref(label),
            vec![rgba(c, 255)],
            vec![1.5],
        )?;
        w.scalars(
            &format!("nees/{label}"),
            &st,
            dt,
            1,
            rows.iter().map(|&i| tr.nees[i]).collect(),
        )?;
        let nis_rows: Vec<usize> = (0..tr.len()).filter(|&i| tr.nis[i].is_some()).collect();
        w.points_style(&format!("nis/{label}"), label, rgba(c, 255), 3.0)?;
        w.scalars(
            &format!("nis/{label}"),
            &nis_rows.iter().map(|&i| i as i64).collect::<Vec<_>>(),
            dt,
            1,
            nis_rows.iter().filter_map(|&i| tr.nis[i]).collect(),
        )?;
        let times = w.times(&st, dt);
        let plant = format!("plant/{label}");
        w.style(
            &plant,
            &rerun::LineStrips2D::update_fields()
                .with_colors([rgba(c, 200)])
                .with_radii([0.012f32])
                .with_labels([label.as_str()]),
        )?;
        send_sketch(&plant, times.clone(), sketches(&tr.estimate, &rows))?;
        let phase = format!("phase/{label}");
        w.style(
            &phase,
            &rerun::Points2D::update_fields()
                .with_colors([rgba(c, 255)])
                .with_radii([0.01f32]),
        )?;
        let (xu, xf) = (&tr.estimate[up], &tr.estimate[fo]);
        rec.send_columns(
            phase,
            times.clone(),
            rerun::Points2D::new(rows.iter().map(|&i| [xu[i] as f32, xf[i] as f32]))
                .columns_of_unit_batches()
                .map_err(|e| fail(path, e))?,
        )
        .map_err(|e| fail(path, e))?;
        let ell = format!("phase/{label}/ellipse");
        w.style(
            &ell,
            &rerun::LineStrips2D::update_fields()
                .with_colors([light(c)])
                .with_radii([0.004f32]),
        )?;
        let (puu, puf, pff) = (
            &tr.cov[cov_index(up, up)],
            &tr.cov[cov_index(up, fo)],
            &tr.cov[cov_index(fo, fo)],
        );
        rec.send_columns(
            ell,
            times.clone(),
            rerun::LineStrips2D::new(
                rows.iter()
                    .map(|&i| ellipse(xu[i], xf[i], puu[i], puf[i], pff[i])),
            )
            .columns_of_unit_batches()
            .map_err(|e| fail(path, e))?,
        )
        .map_err(|e| fail(path, e))?;
        let truth = format!("phase/truth/{label}");
        w.style(
            &truth,
            &rerun::Points2D::update_fields()
                .with_colors([rgba(TRUTH, 255)])
                .with_radii([0.012f32]),
        )?;
        rec.send_columns(
            truth,
            w.times(&steps_of(tr.len()), dt),
            rerun::Points2D::new(
                tr.truth[up]
                    .iter()
                    .zip(&tr.truth[fo])
                    .map(|(a, b)| [*a as f32, *b as f32]),
            )
            .columns_of_unit_batches()
            .map_err(|e| fail(path, e))?,
        )
        .map_err(|e| fail(path, e))?;
        if let Outcome::Diverged { step, reason, .. } = &tr.outcome {
            rec.set_time_sequence("step", *step as i64);
            rec.set_duration_secs("sim_time", *step as f64 * dt);
            rec.log(
                "events",
                &rerun::TextLog::new(format!(
                    "{label} diverged at t = {:.2} s: {reason}",
                    *step as f64 * dt
                ))
                .with_level(rerun::TextLogLevel::ERROR),
            )
            .map_err(|e| fail(path, e))?;
            rec.reset_time();
        }
    }
    Ok(())
}

/// Per-step across-run series of one (scenario, estimator) for the summary.
#[derive(Debug, Clone)]
pub struct SummarySeries {
    /// Estimator index.
    pub estimator: usize,
    /// ANEES per step.
    pub anees: Vec<f64>,
    /// ANIS per step (update steps).
    pub anis: Vec<Option<f64>>,
    /// RMS ω error per step across runs.
    pub rmse_omega: Vec<f64>,
    /// Mean RMSE(ω) over runs.
    pub rmse_omega_mean: f64,
    /// Mean RMSE(θ) over runs.
    pub rmse_theta_mean: f64,
}

/// Writes `summary.rrd`: per scenario, ANEES and ANIS with their bands for `runs`
/// runs, the RMS ω error across runs, and the per-estimator RMSE as bar charts.
pub fn write_summary(
    exp: &Experiment,
    per_scenario: &[(String, usize, Vec<SummarySeries>)],
    path: &Path,
    live: bool,
) -> Result<(), RecordingError> {
    let mut views = Vec::new();
    for (name, _, _) in per_scenario {
        views.push(
            Vertical::new([
                TimeSeriesView::new(format!("{name}: ANEES, 95 % band"))
                    .with_origin(format!("/{name}/anees"))
                    .into(),
                TimeSeriesView::new(format!("{name}: ANIS, 95 % band"))
                    .with_origin(format!("/{name}/anis"))
                    .into(),
                TimeSeriesView::new(format!("{name}: RMS ω error across runs"))
                    .with_origin(format!("/{name}/rmse_omega"))
                    .into(),
            ])
            .into(),
        );
    }
    let bp = Blueprint::new(Horizontal::new(views));
    let rec = open(
        path,
        &application_id(exp),
        &format!("{}-summary", exp.name),
        Some(bp),
        live,
    )?;
    let result = (|| {
        let w = Writer { rec: &rec, path };
        let dt = exp.dt;
        for (name, runs, series) in per_scenario {
            let Some(n) = series.first().map(|s| s.anees.len()) else {
                continue;
            };
            let steps = steps_of(n);
            if let (Some(nb), Some(ib)) = (
                chi2::monte_carlo_band(*runs, 2),
                chi2::monte_carlo_band(*runs, 1),
            ) {
                let grey = vec![rgba([120, 120, 120], 255); 2];
                w.lines_style(
                    &format!("{name}/anees/band"),
                    &["band lo".into(), "band hi".into()],
                    grey.clone(),
                    vec![1.0, 1.0],
                )?;
                w.scalars(
                    &format!("{name}/anees/band"),
                    &steps,
                    dt,
                    2,
                    steps.iter().flat_map(|_| [nb.lo, nb.hi]).collect(),
                )?;
                w.lines_style(
                    &format!("{name}/anis/band"),
                    &["band lo".into(), "band hi".into()],
                    grey,
                    vec![1.0, 1.0],
                )?;
                w.scalars(
                    &format!("{name}/anis/band"),
                    &steps,
                    dt,
                    2,
                    steps.iter().flat_map(|_| [ib.lo, ib.hi]).collect(),
                )?;
            }
            for s in series {
                let label = &exp.estimators[s.estimator].label;
                let c = rgba(estimator_color(s.estimator), 255);
                w.lines_style(
                    &format!("{name}/anees/{label}"),
                    std::slice::from_ref(label),
                    vec![c],
                    vec![2.0],
                )?;
                w.scalars(
                    &format!("{name}/anees/{label}"),
                    &steps,
                    dt,
                    1,
                    s.anees.clone(),
                )?;
                let nis_steps: Vec<i64> = s
                    .anis
                    .iter()
                    .enumerate()
                    .filter(|(_, v)| v.is_some())
                    .map(|(k, _)| k as i64)
                    .collect();
                w.points_style(&format!("{name}/anis/{label}"), label, c, 3.0)?;
                w.scalars(
                    &format!("{name}/anis/{label}"),
                    &nis_steps,
                    dt,
                    1,
                    s.anis.iter().flatten().copied().collect(),
                )?;
                w.lines_style(
                    &format!("{name}/rmse_omega/{label}"),
                    std::slice::from_ref(label),
                    vec![c],
                    vec![2.0],
                )?;
                w.scalars(
                    &format!("{name}/rmse_omega/{label}"),
                    &steps,
                    dt,
                    1,
                    s.rmse_omega.clone(),
                )?;
            }
            rec.log_static(
                format!("{name}/rmse_omega_per_estimator"),
                &rerun::BarChart::new(
                    series
                        .iter()
                        .map(|s| s.rmse_omega_mean)
                        .collect::<Vec<f64>>()
                        .as_slice(),
                ),
            )
            .map_err(|e| fail(path, e))?;
            rec.log_static(
                format!("{name}/rmse_theta_per_estimator"),
                &rerun::BarChart::new(
                    series
                        .iter()
                        .map(|s| s.rmse_theta_mean)
                        .collect::<Vec<f64>>()
                        .as_slice(),
                ),
            )
            .map_err(|e| fail(path, e))?;
        }
        Ok(())
    })();
    let closed = close(rec, path, live);
    result.and(closed)
}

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
