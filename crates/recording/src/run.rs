//! The recording of one (scenario, seed) with all its estimators.

use crate::geometry::two_sigma_circle;
use crate::rerun;
use crate::stream::{Writer, close, open, steps_of};
use crate::{
    RecordingError, application_id, ellipse_transform, fail, light, recording_id, rgba,
    run_blueprint,
};
use estlab_metrics::chi2;
use estlab_metrics::stats::{mean, rmse};
use estlab_sim::Layout;
use estlab_sim::style::{TRUTH, estimator_color};
use estlab_sim::{Experiment, Outcome, RunOutput, RunTrace};
use rerun::AsComponents;

/// The radius of an estimate's dot in the phase view, in UI points.
const PHASE_DOT: f32 = 1.5;
use crate::stream::{EncodedChunks, Rec};
use std::path::Path;

/// Writes the recording of one (scenario, seed) with all its estimators to `path`,
/// and streams it to a viewer as well when `live`. The recordings of one
/// experiment share `cache`: the chunks that are the same in each of them
/// are encoded once ([`EncodedChunks`]). `resolved` is
/// `exp.resolved_yaml()` (every field of the experiment, its defaults
/// filled in, as the shards' config fingerprint reads it), which the
/// caller makes once for all of the experiment's recordings.
pub fn write_run(
    exp: &Experiment,
    resolved: &str,
    out: &RunOutput,
    scenario: usize,
    path: &Path,
    live: bool,
    cache: &EncodedChunks,
) -> Result<(), RecordingError> {
    let sc = &exp.scenarios[scenario];
    let traces: Vec<&RunTrace> = out
        .traces
        .iter()
        .filter(|t| t.scenario == scenario)
        .collect();
    let frame = Frame::of(exp, &traces);
    let layout = run_blueprint(exp, frame.units, frame.phase, frame.plant);
    let rec = open(
        path,
        &application_id(exp),
        &recording_id(exp, &sc.name, out.seed),
        Some(&layout),
    )?;
    let result = describe(
        &rec,
        path,
        exp,
        resolved,
        format!("{} · {} · seed {}", exp.name, sc.name, out.seed),
        vec![
            ("scenario", sc.name.clone()),
            ("seed", out.seed.to_string()),
        ],
    )
    .and_then(|()| log_run(&rec, path, exp, &traces, &frame));
    let closed = close(rec, path, live, cache);
    result.and(closed)
}

/// Where the 2D views are framed: the phase space on the truths of the run
/// (every estimator's loop), the plant on its scenery and the first loop's
/// truth with room on the left for the estimators' colour key.
struct Frame {
    /// The phase view's units: a point is drawn at `(x_up / units[0],
    /// x_focus / units[1])`. The 2D view scales both axes alike, so a run's
    /// θ of ±0.3 rad against ω of ±3 rad/s drawn as is would be a thin
    /// vertical sliver; in these units the run fills a box twice as wide as
    /// tall, like the view.
    units: [f64; 2],
    /// How each phase axis maps its state (an angle that winds is wrapped).
    axes: [PhaseAxis; 2],
    phase: Option<[f64; 4]>,
    plant: Option<[f64; 4]>,
    /// Where the key's first entry sits and how far apart the entries are.
    key: Option<([f64; 2], f64)>,
}

/// `[min, max]` of the finite values, or `None`.
fn extent(values: impl Iterator<Item = f64>) -> Option<[f64; 2]> {
    values
        .filter(|v| v.is_finite())
        .fold(None, |acc: Option<[f64; 2]>, v| {
            Some(acc.map_or([v, v], |[a, b]| [a.min(v), b.max(v)]))
        })
}

/// `v` rounded to two significant digits (a positive scale; 1 otherwise).
fn round2(v: f64) -> f64 {
    if !(v.is_finite() && v > 0.0) {
        return 1.0;
    }
    let p = 10f64.powi(v.log10().floor() as i32 - 1);
    (v / p).round() * p
}

/// `[lo, hi]` widened by `pad` of its span on each side (at least `min_half`
/// from its centre, so a constant series still gets a frame).
fn padded([lo, hi]: [f64; 2], pad: f64, min_half: f64) -> [f64; 2] {
    let (c, half) = (
        (lo + hi) / 2.0,
        ((hi - lo) / 2.0 * (1.0 + 2.0 * pad)).max(min_half),
    );
    [c - half, c + half]
}

impl Frame {
    fn of(exp: &Experiment, traces: &[&RunTrace]) -> Self {
        let l = exp.layout();
        let (up, fo) = l.phase_states();
        // A replay's truth is NaN: its phase view is framed on the estimates.
        let col = |t: &&RunTrace, s: usize| -> Vec<f64> {
            if t.truth[s].iter().any(|v| v.is_finite()) {
                t.truth[s].clone()
            } else {
                t.estimate[s].clone()
            }
        };
        let values = |s: usize| -> Vec<f64> { traces.iter().flat_map(|t| col(t, s)).collect() };
        let (vu, vf) = (values(up), values(fo));
        let axes = [
            PhaseAxis::of(l.states[up].unit, &vu),
            PhaseAxis::of(l.states[fo].unit, &vf),
        ];
        let xs = extent(vu.iter().map(|&v| axes[0].map(v)));
        let ys = extent(vf.iter().map(|&v| axes[1].map(v)));
        let (x, y) = (
            xs.map(|x| padded(x, 0.15, 0.05)),
            ys.map(|y| padded(y, 0.15, 0.05)),
        );
        let half = |r: Option<[f64; 2]>| r.map_or(1.0, |[a, b]| a.abs().max(b.abs()));
        let units = [round2(half(x) / 2.0), round2(half(y))];
        let phase = x.zip(y).map(|([x0, x1], [y0, y1])| {
            [x0 / units[0], x1 / units[0], y0 / units[1], y1 / units[1]]
        });
        let Some(first) = traces.first() else {
            return Frame {
                units,
                axes,
                phase,
                plant: None,
                key: None,
            };
        };
        let scene: Vec<[f32; 2]> = mirror(exp.plant.scenery())
            .into_iter()
            .chain((0..first.len()).flat_map(|i| {
                let x: Vec<f64> = first
                    .truth
                    .iter()
                    .zip(&first.estimate)
                    .map(|(t, e)| if t[i].is_finite() { t[i] } else { e[i] })
                    .collect();
                mirror(exp.plant.sketch(&x))
            }))
            .flatten()
            .collect();
        let px = extent(scene.iter().map(|p| p[0] as f64));
        let py = extent(scene.iter().map(|p| p[1] as f64));
        let (Some(px), Some(py)) = (px, py) else {
            return Frame {
                units,
                axes,
                phase,
                plant: None,
                key: None,
            };
        };
        let ([x0, x1], [y0, y1]) = (padded(px, 0.08, 0.1), padded(py, 0.15, 0.1));
        // The key takes a column as wide as 60 % of the scene on its left, one
        // row per estimator over the frame's height.
        let (w, h) = (x1 - x0, y1 - y0);
        let n = exp.estimators.len().max(4) as f64;
        let left = x0 - 0.6 * w;
        // Labels are centred under their dots: the dots sit mid-column.
        Frame {
            units,
            axes,
            phase,
            plant: Some([left, x1, y0, y1]),
            key: Some(([left + 0.3 * w, y0 + h / (n + 1.0)], h / (n + 1.0))),
        }
    }
}

/// The recording's name (the viewer lists it by that, not as `<unknown>`),
/// its properties (experiment, estimators, plant, estlab version, the
/// resolved configuration, then `extra`: scenario and seed, or the run
/// count), and the experiment file and resolved configuration as documents.
pub(crate) fn describe(
    rec: &Rec,
    path: &Path,
    exp: &Experiment,
    resolved: &str,
    name: String,
    extra: Vec<(&str, String)>,
) -> Result<(), RecordingError> {
    rec.send_recording_name(name).map_err(|e| fail(path, e))?;
    let labels: Vec<&str> = exp.estimators.iter().map(|e| e.label.as_str()).collect();
    let common = [
        ("experiment", exp.name.clone()),
        ("estimators", labels.join(", ")),
        ("plant", exp.plant.describe()),
        ("estlab", env!("CARGO_PKG_VERSION").to_string()),
        ("config", resolved.to_string()),
    ];
    for (key, value) in common.into_iter().chain(extra) {
        rec.send_property(key, &rerun::TextDocument::new(value))
            .map_err(|e| fail(path, e))?;
    }
    let file = if exp.source.0.is_empty() {
        "(this experiment was not read from a file)".to_string()
    } else {
        format!("```yaml\n{}\n```", exp.source.0.trim_end())
    };
    for (entity, text) in [
        ("about/experiment", file),
        ("about/config", format!("```yaml\n{resolved}```")),
    ] {
        rec.log_static(entity, &rerun::TextDocument::from_markdown(text))
            .map_err(|e| fail(path, e))?;
    }
    Ok(())
}

fn log_run(
    rec: &Rec,
    path: &Path,
    exp: &Experiment,
    traces: &[&RunTrace],
    frame: &Frame,
) -> Result<(), RecordingError> {
    let Some(first) = traces.first() else {
        return Ok(());
    };
    let layout = exp.layout();
    let log = RunLog {
        w: Writer { rec, path },
        exp,
        layout,
        dt: exp.dt,
        shown: layout.shown_states(),
        shown_inputs: layout.shown_inputs(),
        units: frame.units,
        axes: frame.axes,
        rows: traces.iter().map(|t| t.len()).max().unwrap_or(0),
    };
    // The readings are the same for every estimator; the truth differs per
    // estimator in closed loop, so the truth on the time series is that of
    // the first estimator's loop, and each loop's own truth is in the phase
    // view.
    log.readings(first)?;
    for &si in &log.shown {
        log.state(traces, si)?;
    }
    for &ui in &log.shown_inputs {
        log.input(traces, ui)?;
    }
    log.consistency(traces)?;
    log.adapted_noise(traces)?;
    log.mode_probabilities(traces)?;
    log.plant(traces)?;
    if let Some((at, spacing)) = frame.key {
        crate::key(&log.w, "plant/key", exp, at, spacing)?;
    }
    log.phase(traces)?;
    for tr in traces {
        log.divergence(tr)?;
    }
    log.verdict(traces, first.seed)
}

/// What every part of one run's recording needs.
struct RunLog<'a> {
    w: Writer<'a>,
    exp: &'a Experiment,
    layout: &'a Layout,
    dt: f64,
    shown: Vec<usize>,
    shown_inputs: Vec<usize>,
    /// The phase view's units (see [`Frame::units`]).
    units: [f64; 2],
    /// The phase view's axes (see [`Frame::axes`]).
    axes: [PhaseAxis; 2],
    /// The longest trace's length: the rows of the per-quantity entities.
    rows: usize,
}

/// `col[i]` where the trace has an estimate at row `i`, NaN elsewhere (the
/// viewer draws no point there and breaks the line).
fn defined(tr: &RunTrace, col: &[f64], i: usize) -> f64 {
    if i < tr.len() && tr.has_estimate(i) {
        col[i]
    } else {
        f64::NAN
    }
}

/// The rows (steps) at which any of `cols` has a value, and each column's
/// value there (NaN where it has none).
fn sparse_rows(cols: &[&[Option<f64>]]) -> (Vec<i64>, Vec<f64>) {
    let n = cols.iter().map(|c| c.len()).max().unwrap_or(0);
    let rows: Vec<usize> = (0..n)
        .filter(|&i| cols.iter().any(|c| c.get(i).copied().flatten().is_some()))
        .collect();
    let values = rows
        .iter()
        .flat_map(|&i| {
            cols.iter()
                .map(move |c| c.get(i).copied().flatten().unwrap_or(f64::NAN))
        })
        .collect();
    (rows.into_iter().map(|i| i as i64).collect(), values)
}

impl RunLog<'_> {
    /// The readings of the shown states, the input limits, a replay's
    /// held-out references and the consistency views' χ² bounds.
    fn readings(&self, first: &RunTrace) -> Result<(), RecordingError> {
        let (w, layout, dt) = (&self.w, self.layout, self.dt);
        let n0 = first.len();
        let steps = steps_of(n0);
        for (sensor, col) in layout.sensors.iter().zip(&first.z) {
            // A reading in another unit than its state (a camera's metres for
            // an angle) is not drawn on the state's plot.
            // A model file's reading of an expression (a range, a bearing) has
            // a plot of its own under `readings/`.
            let path = if !sensor.direct {
                format!("readings/{}", sensor.name)
            } else if !self.shown.contains(&sensor.state)
                || sensor.unit != layout.states[sensor.state].unit
            {
                continue;
            } else {
                format!("{}/z", layout.states[sensor.state].name)
            };
            let z_steps: Vec<i64> = col
                .iter()
                .enumerate()
                .filter(|(_, z)| z.is_some())
                .map(|(k, _)| k as i64)
                .collect();
            let label = if sensor.direct {
                "measurement z".to_string()
            } else {
                format!("{} ({})", sensor.name, sensor.unit)
            };
            w.points_style(&path, &[label], vec![rgba([90, 90, 90], 255)], vec![3.0])?;
            w.scalars(
                &path,
                &z_steps,
                dt,
                1,
                col.iter().flatten().copied().collect(),
            )?;
        }
        // Constant lines (input limits, χ² bounds) need only their two ends:
        // the viewer draws the same line through the run.
        let ends: Vec<i64> = if n0 > 1 {
            vec![0, n0 as i64 - 1]
        } else {
            steps.clone()
        };
        let limits = self.exp.plant.limits();
        for &ui in &self.shown_inputs {
            let (input, lim) = (&layout.inputs[ui], limits[ui]);
            let path = format!("{}/limit", input.name);
            w.lines_style(
                &path,
                &["+limit".into(), "−limit".into()],
                vec![rgba([120, 120, 120], 255); 2],
                vec![1.0, 1.0],
            )?;
            w.scalars(
                &path,
                &ends,
                dt,
                2,
                ends.iter().flat_map(|_| [lim, -lim]).collect(),
            )?;
        }
        // A replay's held-out references (the logged velocity, …).
        for (col, &si) in first.reference.iter().zip(&self.exp.reference_states()) {
            if !self.shown.contains(&si) {
                continue;
            }
            let path = format!("{}/reference", layout.states[si].name);
            w.lines_style(
                &path,
                &["reference (logged, held out)".into()],
                vec![rgba([90, 90, 90], 255)],
                vec![1.0],
            )?;
            w.scalars(&path, &steps, dt, 1, col.clone())?;
        }
        if self.exp.is_replay() {
            // A log's consistency view is NIS: its single-run 95 % bound χ²_m(0.95).
            let m = layout.m();
            let bound = chi2::single_run_upper(m).unwrap_or(f64::NAN);
            w.lines_style(
                "nis/bound",
                &[format!("χ²({m}) 95 % bound")],
                vec![rgba([120, 120, 120], 255)],
                vec![1.0],
            )?;
            w.scalars("nis/bound", &ends, dt, 1, vec![bound; ends.len()])?;
        }
        let bound = chi2::single_run_upper(layout.n()).unwrap_or(f64::NAN);
        w.lines_style(
            "nees/bound",
            &[format!("χ²({}) 95 % bound", layout.n())],
            vec![rgba([120, 120, 120], 255)],
            vec![1.0],
        )?;
        w.scalars("nees/bound", &ends, dt, 1, vec![bound; ends.len()])
    }

    /// One shown state: the first loop's truth, then each estimator's x̂,
    /// x̂ − 2σ and x̂ + 2σ, as one entity with `1 + 3·estimators` series.
    fn state(&self, traces: &[&RunTrace], si: usize) -> Result<(), RecordingError> {
        let (w, layout) = (&self.w, self.layout);
        let sdef = &layout.states[si];
        let mut names = vec!["truth".to_string()];
        let mut colors = vec![rgba(TRUTH, 255)];
        let mut widths = vec![1.5];
        for tr in traces {
            let (label, c) = self.style_of(tr);
            names.extend([
                label.clone(),
                format!("{label} {} −2σ", sdef.symbol),
                format!("{label} {} +2σ", sdef.symbol),
            ]);
            colors.extend([rgba(c, 255), light(c), light(c)]);
            widths.extend([2.0, 1.0, 1.0]);
        }
        w.lines_style(sdef.name, &names, colors, widths)?;
        let width = 1 + 3 * traces.len();
        let truth = &traces[0].truth[si];
        let mut values = Vec::with_capacity(self.rows * width);
        for i in 0..self.rows {
            values.push(truth.get(i).copied().unwrap_or(f64::NAN));
            for tr in traces {
                let (v, p) = (
                    defined(tr, &tr.estimate[si], i),
                    defined(tr, &tr.cov[layout.variance_entry(si)], i),
                );
                values.extend([v, v - 2.0 * p.sqrt(), v + 2.0 * p.sqrt()]);
            }
        }
        w.scalars(sdef.name, &steps_of(self.rows), self.dt, width, values)
    }

    /// One shown input, commanded and applied, every estimator's loop in one
    /// entity.
    fn input(&self, traces: &[&RunTrace], ui: usize) -> Result<(), RecordingError> {
        let w = &self.w;
        let name = &self.layout.inputs[ui].name;
        let (mut names, mut colors, mut widths) = (Vec::new(), Vec::new(), Vec::new());
        for tr in traces {
            let (label, c) = self.style_of(tr);
            names.extend([format!("{label} commanded"), format!("{label} applied")]);
            colors.extend([light(c), rgba(c, 255)]);
            widths.extend([1.0, 2.0]);
        }
        w.lines_style(name, &names, colors, widths)?;
        let values = (0..self.rows)
            .flat_map(|i| {
                traces
                    .iter()
                    .flat_map(move |tr| [defined(tr, &tr.u_cmd[ui], i), defined(tr, &tr.u[ui], i)])
            })
            .collect();
        w.scalars(
            name,
            &steps_of(self.rows),
            self.dt,
            2 * traces.len(),
            values,
        )
    }

    /// NEES (a line per estimator) and NIS (points on update steps).
    fn consistency(&self, traces: &[&RunTrace]) -> Result<(), RecordingError> {
        let w = &self.w;
        let (labels, colors): (Vec<String>, Vec<rerun::Color>) = traces
            .iter()
            .map(|tr| {
                let (label, c) = self.style_of(tr);
                (label.clone(), rgba(c, 255))
            })
            .unzip();
        w.lines_style("nees", &labels, colors.clone(), vec![1.5; traces.len()])?;
        let values = (0..self.rows)
            .flat_map(|i| traces.iter().map(move |tr| defined(tr, &tr.nees, i)))
            .collect();
        w.scalars("nees", &steps_of(self.rows), self.dt, traces.len(), values)?;
        w.points_style("nis", &labels, colors, vec![3.0; traces.len()])?;
        let cols: Vec<&[Option<f64>]> = traces.iter().map(|tr| tr.nis.as_slice()).collect();
        let (rows, values) = sparse_rows(&cols);
        w.scalars("nis", &rows, self.dt, traces.len(), values)
    }

    /// The adaptive filters' current R, one entity per entry
    /// (`adapted/r_<sensor>`) with a series per filter that adapts it.
    fn adapted_noise(&self, traces: &[&RunTrace]) -> Result<(), RecordingError> {
        let w = &self.w;
        for (k, (name, _)) in self.exp.noise_entries().iter().enumerate() {
            if !name.starts_with("r_") {
                continue;
            }
            let adapters: Vec<(&RunTrace, &[Option<f64>])> = traces
                .iter()
                .filter_map(|tr| {
                    let col = tr.noise.get(k)?;
                    col.iter()
                        .any(Option::is_some)
                        .then_some((*tr, col.as_slice()))
                })
                .collect();
            if adapters.is_empty() {
                continue;
            }
            let entity = format!("adapted/{name}");
            let (names, colors): (Vec<String>, Vec<rerun::Color>) = adapters
                .iter()
                .map(|(tr, _)| {
                    let (label, c) = self.style_of(tr);
                    (format!("{label} {name}"), rgba(c, 255))
                })
                .unzip();
            w.lines_style(&entity, &names, colors, vec![1.5; adapters.len()])?;
            let cols: Vec<&[Option<f64>]> = adapters.iter().map(|(_, c)| *c).collect();
            let (rows, values) = sparse_rows(&cols);
            w.scalars(&entity, &rows, self.dt, adapters.len(), values)?;
        }
        Ok(())
    }

    /// A multiple-model filter's mode probabilities: one entity
    /// (`imm/mode_p`) with a series per (filter, mode), only when the run has
    /// such a filter.
    fn mode_probabilities(&self, traces: &[&RunTrace]) -> Result<(), RecordingError> {
        let w = &self.w;
        let (mut names, mut colors, mut cols) = (Vec::new(), Vec::new(), Vec::new());
        for tr in traces {
            let (label, c) = self.style_of(tr);
            for (i, col) in tr.modes.iter().enumerate() {
                if col.iter().all(Option::is_none) {
                    continue;
                }
                names.push(format!("{label} μ{i}"));
                // The first (quiet) mode in the estimator's colour, the others lighter.
                colors.push(if i == 0 { rgba(c, 255) } else { light(c) });
                cols.push(col.as_slice());
            }
        }
        if cols.is_empty() {
            return Ok(());
        }
        let entity = "imm/mode_p";
        w.lines_style(entity, &names, colors, vec![1.5; cols.len()])?;
        let (rows, values) = sparse_rows(&cols);
        w.scalars(entity, &rows, self.dt, cols.len(), values)
    }

    /// An estimator's label and colour.
    fn style_of(&self, tr: &RunTrace) -> (&String, [u8; 3]) {
        (
            &self.exp.estimators[tr.estimator].label,
            estimator_color(tr.estimator),
        )
    }

    /// The plant's sketch of a trace's state columns at row `i` (y up);
    /// `None` where a value is undefined.
    fn sketch(&self, cols: &[Vec<f64>], i: usize) -> Option<Vec<Vec<[f32; 2]>>> {
        let x: Vec<f64> = cols
            .iter()
            .map(|c| c.get(i).copied())
            .collect::<Option<_>>()?;
        x.iter()
            .all(|v| v.is_finite())
            .then(|| self.exp.plant.sketch(&x))
    }

    /// The plant: the ground (static), and at every step the first loop's
    /// true plant and each estimator's, drawn from its estimate, as the
    /// strips of one entity (an estimator without an estimate at a step
    /// draws empty strips there, so each strip keeps its colour). Mirrored:
    /// the 2D view's y axis points down, the sketch's up.
    fn plant(&self, traces: &[&RunTrace]) -> Result<(), RecordingError> {
        let (w, path) = (&self.w, self.w.path);
        w.style(
            "plant/ground",
            &rerun::LineStrips2D::new(mirror(self.exp.plant.scenery()))
                .with_colors([rgba([120, 120, 120], 255)])
                .with_radii([0.01f32]),
        )?;
        let first = traces[0];
        let per = self.exp.plant.sketch(&vec![0.0; first.truth.len()]).len();
        let mut radii = vec![0.02f32; per];
        for _ in traces {
            radii.extend(std::iter::repeat_n(0.012f32, per));
        }
        let palette: Vec<[u8; 3]> = traces.iter().map(|tr| self.style_of(tr).1).collect();
        // A multiple-model filter's sketch is tinted by its mode: its colour
        // while the first (quiet) mode holds, towards MANOEUVRE as the others
        // take over. Its colours are then a column over the steps (a static
        // colour would shadow them); without one they are static.
        let tinted = traces.iter().any(|tr| has_modes(tr));
        let style = rerun::LineStrips2D::update_fields().with_radii(radii);
        let style = if tinted {
            style
        } else {
            style.with_colors(strip_colors(traces, &palette, per, None))
        };
        w.style("plant", &style)?;
        let strips_per_row = per * (1 + traces.len());
        let mut points = Vec::with_capacity(self.rows * strips_per_row * 4);
        let mut lens = Vec::with_capacity(self.rows * strips_per_row);
        let mut push = |sketch: Option<Vec<Vec<[f32; 2]>>>| {
            let sketch = sketch.unwrap_or_default();
            for k in 0..per {
                let strip = sketch.get(k).map_or(&[][..], Vec::as_slice);
                points.extend(strip.iter().flat_map(|&[x, y]| [x, -y]));
                lens.push(strip.len());
            }
        };
        for i in 0..self.rows {
            push(self.sketch(&first.truth, i));
            for tr in traces {
                let has = i < tr.len() && tr.has_estimate(i);
                push(has.then(|| self.sketch(&tr.estimate, i)).flatten());
            }
        }
        let row_lens = vec![strips_per_row; self.rows];
        let column = crate::columns::strips(points, &lens, &row_lens).map_err(|e| fail(path, e))?;
        let mut columns = vec![column];
        if tinted {
            let colors: Vec<rerun::Color> = (0..self.rows)
                .flat_map(|i| strip_colors(traces, &palette, per, Some(i)))
                .collect();
            columns.extend(
                rerun::LineStrips2D::update_fields()
                    .with_colors(colors)
                    .columns(row_lens)
                    .map_err(|e| fail(path, e))?,
            );
        }
        self.w
            .rec
            .send_columns("plant", w.times(&steps_of(self.rows), self.dt), columns)
            .map_err(|e| fail(path, e))
    }

    /// The phase space (upright state →, focus state ↓): each loop's truth
    /// (points of one entity, `phase`), and per estimator (`phase/<est>`)
    /// its estimate with the 2σ ellipse. Those two are static, a dot at
    /// the origin and the unit circle of [`geometry`](crate::geometry),
    /// placed by the entity's transform at each step: translated to the
    /// estimate, the circle mapped onto the ellipse. The dot's radius and
    /// the circle's line width are in UI points, which the transform does
    /// not scale.
    fn phase(&self, traces: &[&RunTrace]) -> Result<(), RecordingError> {
        let (w, layout, dt, path) = (&self.w, self.layout, self.dt, self.w.path);
        let (up, fo) = layout.phase_states();
        let [a, b] = self.units;
        w.style(
            "phase",
            &rerun::Points2D::update_fields()
                .with_colors([rgba(TRUTH, 255)])
                .with_radii([0.012f32]),
        )?;
        let mut xy = Vec::with_capacity(2 * self.rows * traces.len());
        let lens: Vec<usize> = (0..self.rows)
            .map(|i| {
                let here = traces.iter().filter(|tr| i < tr.len());
                let [ax, ay] = self.axes;
                xy.extend(here.clone().flat_map(|tr| {
                    [
                        (ax.map(tr.truth[up][i]) / a) as f32,
                        (ay.map(tr.truth[fo][i]) / b) as f32,
                    ]
                }));
                here.count()
            })
            .collect();
        let column = crate::columns::positions(xy, &lens).map_err(|e| fail(path, e))?;
        w.rec
            .send_columns("phase", w.times(&steps_of(self.rows), dt), [column])
            .map_err(|e| fail(path, e))?;
        for tr in traces {
            let (label, c) = self.style_of(tr);
            let entity = format!("phase/{label}");
            let dot = rerun::Points2D::new([[0.0f32, 0.0]])
                .with_colors([rgba(c, 255)])
                .with_radii([rerun::Radius::new_ui_points(PHASE_DOT)]);
            let ellipse = rerun::LineStrips2D::new([two_sigma_circle()])
                .with_colors([light(c)])
                .with_radii([rerun::Radius::new_ui_points(0.7)]);
            w.rec
                .log_serialized_batches(
                    entity.as_str(),
                    true,
                    dot.as_serialized_batches()
                        .into_iter()
                        .chain(ellipse.as_serialized_batches()),
                )
                .map_err(|e| fail(path, e))?;
            let rows: Vec<usize> = (0..tr.len()).filter(|&i| tr.has_estimate(i)).collect();
            let st: Vec<i64> = rows.iter().map(|&i| i as i64).collect();
            let (xu, xf) = (&tr.estimate[up], &tr.estimate[fo]);
            let (puu, pff) = (
                &tr.cov[layout.variance_entry(up)],
                &tr.cov[layout.variance_entry(fo)],
            );
            // A layout that does not keep P[up, fo] (`cov_block`) gets the
            // axis-aligned ellipse of the two variances.
            let puf = layout.cov_entry(up, fo).map(|k| &tr.cov[k]);
            let mut translations = Vec::with_capacity(3 * rows.len());
            let mut matrices = Vec::with_capacity(9 * rows.len());
            for &i in &rows {
                let (t, m) = ellipse_transform(
                    self.axes[0].map(xu[i]) / a,
                    self.axes[1].map(xf[i]) / b,
                    puu[i] / (a * a),
                    puf.map_or(0.0, |c| c[i]) / (a * b),
                    pff[i] / (b * b),
                );
                translations.extend(t);
                matrices.extend(m);
            }
            let columns = [
                crate::columns::translations(translations),
                crate::columns::matrices(matrices),
            ]
            .into_iter()
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| fail(path, e))?;
            w.rec
                .send_columns(entity, w.times(&st, dt), columns)
                .map_err(|e| fail(path, e))?;
        }
        Ok(())
    }

    /// This run's verdict as a text document: the lowest error of the focus
    /// state, then each estimator's RMSE of every shown state, mean NEES and
    /// outcome in this run.
    fn verdict(&self, traces: &[&RunTrace], seed: u64) -> Result<(), RecordingError> {
        let (layout, exp) = (self.layout, self.exp);
        let replay = exp.is_replay();
        let refs = exp.reference_states();
        // In a log there is no truth: a held-out reference where the log has
        // one, the logged channel of a measured state otherwise.
        let rms = |tr: &RunTrace, s: usize| {
            let against = match refs.iter().position(|&r| r == s) {
                Some(k) if replay => &tr.reference[k],
                _ => &tr.truth[s],
            };
            let e = (0..tr.len())
                .filter(|&i| tr.has_estimate(i))
                .map(|i| against[i] - tr.estimate[s][i])
                .filter(|e| e.is_finite());
            rmse(e)
        };
        let fs = &layout.states[layout.focus];
        let mut text = String::new();
        let best = traces
            .iter()
            .map(|t| (t, rms(t, layout.focus)))
            .filter(|(_, r)| r.is_finite())
            .min_by(|a, b| a.1.total_cmp(&b.1));
        let against = if replay {
            " against the log's held-out reference"
        } else {
            ""
        };
        text.push_str(&match best {
            Some((t, r)) => format!(
                "**Seed {seed}**: the lowest RMSE {}{against} in this run is `{}`'s, {} {}.\n\n",
                fs.symbol,
                exp.estimators[t.estimator].label,
                sig(r),
                fs.unit
            ),
            None => format!(
                "**Seed {seed}**: nothing to compare {} with in this run (a log without a reference).\n\n",
                fs.symbol
            ),
        });
        let (stat, dof) = if replay {
            ("mean NIS", layout.m())
        } else {
            ("mean NEES", layout.n())
        };
        text.push_str("| estimator |");
        for &si in &self.shown {
            let s = &layout.states[si];
            text.push_str(&format!(" RMSE {} ({}) |", s.symbol, s.unit));
        }
        text.push_str(&format!(" {stat} | outcome |\n|---|"));
        text.push_str(&"---|".repeat(self.shown.len() + 2));
        text.push('\n');
        for tr in traces {
            let consistency = if replay {
                mean(tr.nis.iter().flatten().copied().filter(|v| v.is_finite()))
            } else {
                mean(
                    (0..tr.len())
                        .filter(|&i| tr.has_estimate(i))
                        .map(|i| tr.nees[i])
                        .filter(|v| v.is_finite()),
                )
            };
            text.push_str(&format!("| `{}` |", exp.estimators[tr.estimator].label));
            for &si in &self.shown {
                text.push_str(&format!(" {} |", sig(rms(tr, si))));
            }
            let outcome = match &tr.outcome {
                Outcome::Completed => "completed".to_string(),
                Outcome::Diverged { t, reason, .. } => {
                    format!("diverged at t = {t:.2} s: {reason}")
                }
            };
            text.push_str(&format!(" {} | {outcome} |\n", sig(consistency)));
        }
        if replay {
            text.push_str("\nA log has no truth: a state with a held-out reference is compared with it, a measured state with its logged reading, and the rest not at all (—).");
        }
        text.push_str(&format!(
            "\nA consistent filter's {stat} is {dof} (the {} dimension); the tables over all runs are in `summary.md`.\n",
            if replay { "reading's" } else { "state's" }
        ));
        self.w
            .rec
            .log_static("about/run", &rerun::TextDocument::from_markdown(text))
            .map_err(|e| fail(self.w.path, e))
    }

    /// A text event at the step where the estimator diverged, if it did.
    fn divergence(&self, tr: &RunTrace) -> Result<(), RecordingError> {
        let Outcome::Diverged { step, reason, .. } = &tr.outcome else {
            return Ok(());
        };
        let (rec, dt) = (self.w.rec, self.dt);
        let label = &self.exp.estimators[tr.estimator].label;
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
        .map_err(|e| fail(self.w.path, e))?;
        rec.reset_time();
        Ok(())
    }
}

/// Mirrors strips in y.
fn mirror(strips: Vec<Vec<[f32; 2]>>) -> Vec<Vec<[f32; 2]>> {
    strips
        .into_iter()
        .map(|s| s.into_iter().map(|[x, y]| [x, -y]).collect())
        .collect()
}

/// Three significant digits, `—` for an undefined value.
fn sig(v: f64) -> String {
    if !v.is_finite() {
        return "—".into();
    }
    if v == 0.0 {
        return "0".into();
    }
    let digits = (2 - v.abs().log10().floor() as i32).max(0) as usize;
    format!("{v:.digits$}")
}

/// How the phase view places a state on its axis: as it is, or, for an angle
/// (unit `rad`) whose values in the recording span more than a full turn (a
/// swing-up winding through several), wrapped into one turn
/// `[seam, seam + 2π)`, of the congruent ones the one whose centre is nearest
/// 0. The seam is put where the run spends the fewest of its steps: at the 5°
/// bin (of 72) with the fewest steps within 45° either side (then the fewest
/// in the bin itself, then the first), so the wrapped orbit is cut where it is
/// thinnest. A run within one turn, as every balancing run, is drawn as
/// before.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct PhaseAxis {
    /// The seam, when the axis wraps.
    seam: Option<f64>,
}

impl PhaseAxis {
    const TURN: f64 = std::f64::consts::TAU;
    const BINS: usize = 72;
    /// Bins on each side of a candidate seam that count against it (45°).
    const SPAN: usize = 9;

    /// The axis of a state with unit `unit` whose values are `values`.
    pub(crate) fn of(unit: &str, values: &[f64]) -> Self {
        let winds = unit == "rad"
            && extent(values.iter().copied()).is_some_and(|[lo, hi]| hi - lo > Self::TURN);
        if !winds {
            return Self { seam: None };
        }
        let mut count = [0usize; Self::BINS];
        for v in values.iter().filter(|v| v.is_finite()) {
            let k = (v.rem_euclid(Self::TURN) / Self::TURN * Self::BINS as f64) as usize;
            count[k.min(Self::BINS - 1)] += 1;
        }
        // The steps within a quarter turn of each bin (circularly), so that
        // among the sparse bins the seam goes to the middle of the sparse arc,
        // away from where the run crowds.
        let near = |k: usize| -> usize {
            (0..=2 * Self::SPAN)
                .map(|d| count[(k + Self::BINS + d - Self::SPAN) % Self::BINS])
                .sum()
        };
        let emptiest = (0..Self::BINS)
            .min_by_key(|&k| (near(k), count[k]))
            .unwrap_or(0);
        // The seam, as the start of the turn whose centre is nearest 0 (so a
        // wrapped value lies in [−2π, 2π) and keeps the sign it reads with).
        let seam = (emptiest as f64 + 0.5) * Self::TURN / Self::BINS as f64;
        let centre = seam + Self::TURN / 2.0;
        let centre = centre - Self::TURN * (centre / Self::TURN).round();
        Self {
            seam: Some(centre - Self::TURN / 2.0),
        }
    }

    /// `v` on this axis.
    pub(crate) fn map(self, v: f64) -> f64 {
        match self.seam {
            Some(seam) => seam + (v - seam).rem_euclid(Self::TURN),
            None => v,
        }
    }
}

/// The colour a multiple-model filter's sketch takes when its other modes
/// hold all the probability: a saturated magenta, unlike every colour of the
/// palette (its pink, 227 119 194, is the nearest).
pub(crate) const MANOEUVRE: [u8; 3] = [255, 0, 255];

/// Whether a trace logged mode probabilities (a multiple-model filter's).
fn has_modes(tr: &RunTrace) -> bool {
    tr.modes.iter().any(|col| col.iter().any(Option::is_some))
}

/// The colours of one row of the plant's strips, `per` strips each: the
/// truth's, then each trace's (`palette[k]`, alpha 200). With `row` given, a
/// trace with mode probabilities there is tinted from its colour (first mode
/// certain, μ₀ = 1) to [`MANOEUVRE`] (μ₀ = 0), linearly in 1 − μ₀. The first
/// mode is taken to be the quiet one, as in `imm`'s defaults; an experiment
/// that lists its manoeuvre mode first sees the tint reversed.
pub(crate) fn strip_colors(
    traces: &[&RunTrace],
    palette: &[[u8; 3]],
    per: usize,
    row: Option<usize>,
) -> Vec<rerun::Color> {
    let mut colors = vec![rgba(TRUTH, 255); per];
    for (tr, &c) in traces.iter().zip(palette) {
        let mu0 = row.and_then(|i| {
            tr.modes
                .first()
                .and_then(|col| col.get(i).copied().flatten())
        });
        let c = match mu0 {
            Some(mu0) if mu0.is_finite() => {
                let w = (1.0 - mu0).clamp(0.0, 1.0);
                std::array::from_fn(|k| {
                    (f64::from(c[k]) * (1.0 - w) + f64::from(MANOEUVRE[k]) * w).round() as u8
                })
            }
            _ => c,
        };
        colors.extend(std::iter::repeat_n(rgba(c, 200), per));
    }
    colors
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A filter with mode probabilities is tinted by them, row by row, from
    /// its colour (μ₀ = 1) to MANOEUVRE (μ₀ = 0); the truth and a filter
    /// without modes keep their colours; without a row nothing is tinted.
    #[test]
    fn the_sketch_is_tinted_by_the_first_modes_probability() {
        let plain = RunTrace::default();
        let imm = RunTrace {
            modes: vec![
                vec![Some(1.0), Some(0.25), Some(0.0), None],
                vec![Some(0.0), Some(0.75), Some(1.0), None],
            ],
            ..RunTrace::default()
        };
        let palette = [[31, 119, 180], [255, 127, 14]];
        let traces = [&plain, &imm];
        assert!(has_modes(&imm) && !has_modes(&plain));
        let plain_colors = vec![
            rgba(TRUTH, 255),
            rgba(TRUTH, 255),
            rgba(palette[0], 200),
            rgba(palette[0], 200),
            rgba(palette[1], 200),
            rgba(palette[1], 200),
        ];
        assert_eq!(strip_colors(&traces, &palette, 2, None), plain_colors);
        // μ₀ = 1, and undefined: the filter's own colour.
        assert_eq!(strip_colors(&traces, &palette, 2, Some(0)), plain_colors);
        assert_eq!(strip_colors(&traces, &palette, 2, Some(3)), plain_colors);
        // μ₀ = 0: MANOEUVRE; μ₀ = 0.25: three quarters of the way there.
        let at = |i| strip_colors(&traces, &palette, 2, Some(i));
        assert_eq!(at(2)[4], rgba(MANOEUVRE, 200));
        assert_eq!(at(2)[..4], plain_colors[..4]);
        let mix = |c: u8, m: u8| (0.25 * f64::from(c) + 0.75 * f64::from(m)).round() as u8;
        let want = [mix(255, 255), mix(127, 0), mix(14, 255)];
        assert_eq!(at(1)[4], rgba(want, 200));
        assert_eq!(at(1)[5], rgba(want, 200));
    }

    /// An angle within one turn is drawn as it is (every balancing run); one
    /// that winds through several is wrapped into one turn, cut where the run
    /// spends the fewest steps, and keeps its value modulo 2π.
    #[test]
    fn a_winding_angle_is_wrapped_into_one_turn_cut_where_the_run_is_thinnest() {
        let small = [0.1, -0.3, 0.25, 2.0, -2.9];
        let axis = PhaseAxis::of("rad", &small);
        assert_eq!(axis, PhaseAxis { seam: None });
        assert_eq!(axis.map(-2.9), -2.9);
        // Not an angle: never wrapped, whatever its span.
        let fast = [-12.0, 0.0, 12.0];
        assert_eq!(PhaseAxis::of("rad/s", &fast).seam, None);
        // A swing-up that winds to −5π: many steps near the bottom (0) and near
        // upright (−π, −3π, −5π ≡ π), few in between; a NaN is ignored.
        let mut winding: Vec<f64> = Vec::new();
        for (at, n) in [
            (0.0, 400),
            (-std::f64::consts::PI, 300),
            (-3.0 * std::f64::consts::PI, 300),
            (-5.0 * std::f64::consts::PI, 300),
        ] {
            winding.extend((0..n).map(|k| at + 0.05 * ((k % 7) as f64 - 3.0)));
        }
        winding.extend((0..400).map(|k| -5.0 * std::f64::consts::PI * k as f64 / 400.0));
        winding.push(f64::NAN);
        let axis = PhaseAxis::of("rad", &winding);
        let seam = axis.seam.expect("a winding angle wraps");
        assert!(
            (-std::f64::consts::TAU..=0.0).contains(&seam),
            "seam {seam}: centre not nearest 0"
        );
        for &v in winding.iter().filter(|v| v.is_finite()) {
            let w = axis.map(v);
            assert!(
                (seam..seam + std::f64::consts::TAU).contains(&w),
                "{v} -> {w}"
            );
            let turns = (v - w) / std::f64::consts::TAU;
            assert!(
                (turns - turns.round()).abs() < 1e-9,
                "{v} -> {w} is not the same angle"
            );
        }
        // The seam is in neither crowded place: away from 0 and from ±π.
        let from = |c: f64| {
            ((seam - c).rem_euclid(std::f64::consts::TAU))
                .min((c - seam).rem_euclid(std::f64::consts::TAU))
        };
        assert!(
            from(0.0) > 0.3 && from(std::f64::consts::PI) > 0.3,
            "seam {seam}"
        );
    }
}
