//! The recording of one (scenario, seed) with all its estimators.

use crate::stream::{Writer, close, open, steps_of};
use crate::{
    RecordingError, application_id, ellipse, fail, light, recording_id, rgba, run_blueprint,
};
use estlab_metrics::chi2;
use estlab_sim::Layout;
use estlab_sim::style::{TRUTH, estimator_color};
use estlab_sim::{Experiment, Outcome, RunOutput, RunTrace};
use rerun::{RecordingStream, TimeColumn};
use std::path::Path;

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
    let result = describe(&rec, path, exp, &sc.name, out.seed)
        .and_then(|()| log_run(&rec, path, exp, out, scenario));
    let closed = close(rec, path, live);
    result.and(closed)
}

/// The recording's name (the viewer lists it by that, not as `<unknown>`) and
/// its properties: experiment, scenario, seed, estimators, plant, estlab version.
fn describe(
    rec: &RecordingStream,
    path: &Path,
    exp: &Experiment,
    scenario: &str,
    seed: u64,
) -> Result<(), RecordingError> {
    rec.send_recording_name(format!("{} · {scenario} · seed {seed}", exp.name))
        .map_err(|e| fail(path, e))?;
    let labels: Vec<&str> = exp.estimators.iter().map(|e| e.label.as_str()).collect();
    for (key, value) in [
        ("experiment", exp.name.clone()),
        ("scenario", scenario.to_string()),
        ("seed", seed.to_string()),
        ("estimators", labels.join(", ")),
        ("plant", exp.plant.describe()),
        ("estlab", env!("CARGO_PKG_VERSION").to_string()),
    ] {
        rec.send_property(key, &rerun::TextDocument::new(value))
            .map_err(|e| fail(path, e))?;
    }
    Ok(())
}

/// Strips of a 2D sketch, one batch per step.
type Sketches = Vec<Vec<Vec<[f32; 2]>>>;

fn log_run(
    rec: &RecordingStream,
    path: &Path,
    exp: &Experiment,
    out: &RunOutput,
    scenario: usize,
) -> Result<(), RecordingError> {
    let traces: Vec<&RunTrace> = out
        .traces
        .iter()
        .filter(|t| t.scenario == scenario)
        .collect();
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
    };
    // Truth and measurements (the same z for every estimator; the truth differs
    // per estimator in closed loop, so the truth shown is that of the first
    // estimator's loop, and each estimator's own truth is in its phase view).
    log.truth_and_readings(first)?;
    log.scenery(first)?;
    for tr in &traces {
        log.estimator_series(tr)?;
        log.estimator_views(tr)?;
        log.divergence(tr)?;
    }
    Ok(())
}

/// What every part of one run's recording needs.
struct RunLog<'a> {
    w: Writer<'a>,
    exp: &'a Experiment,
    layout: &'a Layout,
    dt: f64,
    shown: Vec<usize>,
    shown_inputs: Vec<usize>,
}

impl RunLog<'_> {
    /// The first loop's truth of every shown state, the readings of the shown
    /// states, the input limits and NEES's single-run χ² bound.
    fn truth_and_readings(&self, first: &RunTrace) -> Result<(), RecordingError> {
        let (w, layout, dt) = (&self.w, self.layout, self.dt);
        let n0 = first.len();
        let steps = steps_of(n0);
        for &si in &self.shown {
            let (st, col) = (&layout.states[si], &first.truth[si]);
            let path = format!("{}/truth", st.name);
            w.lines_style(&path, &["truth".into()], vec![rgba(TRUTH, 255)], vec![1.5])?;
            w.scalars(&path, &steps, dt, 1, col.clone())?;
        }
        for (sensor, col) in layout.sensors.iter().zip(&first.z) {
            // A reading in another unit than its state (a camera's metres for
            // an angle) is not drawn on the state's plot.
            if !self.shown.contains(&sensor.state)
                || sensor.unit != layout.states[sensor.state].unit
            {
                continue;
            }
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
                &steps,
                dt,
                2,
                steps.iter().flat_map(|_| [lim, -lim]).collect(),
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
            w.scalars("nis/bound", &steps, dt, 1, vec![bound; n0])?;
        }
        let bound = chi2::single_run_upper(layout.n()).unwrap_or(f64::NAN);
        w.lines_style(
            "nees/bound",
            &[format!("χ²({}) 95 % bound", layout.n())],
            vec![rgba([120, 120, 120], 255)],
            vec![1.0],
        )?;
        w.scalars("nees/bound", &steps, dt, 1, vec![bound; n0])
    }

    /// The plant's sketch at the rows of a trace's state columns, mirrored:
    /// the 2D view's y axis points down, the sketch's up.
    fn sketches(&self, cols: &[Vec<f64>], rows: &[usize]) -> Sketches {
        rows.iter()
            .map(|&i| {
                let x: Vec<f64> = cols.iter().map(|c| c[i]).collect();
                mirror(self.exp.plant.sketch(&x))
            })
            .collect()
    }

    fn send_sketch(
        &self,
        entity: &str,
        times: [TimeColumn; 2],
        batches: Sketches,
    ) -> Result<(), RecordingError> {
        let lens: Vec<usize> = batches.iter().map(Vec::len).collect();
        let flat: Vec<Vec<[f32; 2]>> = batches.into_iter().flatten().collect();
        let path = self.w.path;
        self.w
            .rec
            .send_columns(
                entity,
                times,
                rerun::LineStrips2D::new(flat)
                    .columns(lens)
                    .map_err(|e| fail(path, e))?,
            )
            .map_err(|e| fail(path, e))
    }

    /// The ground and the first loop's true plant, every step.
    fn scenery(&self, first: &RunTrace) -> Result<(), RecordingError> {
        let w = &self.w;
        w.style(
            "plant/ground",
            &rerun::LineStrips2D::new(mirror(self.exp.plant.scenery()))
                .with_colors([rgba([120, 120, 120], 255)])
                .with_radii([0.01f32]),
        )?;
        w.style(
            "plant/truth",
            &rerun::LineStrips2D::update_fields()
                .with_colors([rgba(TRUTH, 255)])
                .with_radii([0.02f32]),
        )?;
        let all: Vec<usize> = (0..first.len()).collect();
        self.send_sketch(
            "plant/truth",
            w.times(&steps_of(first.len()), self.dt),
            self.sketches(&first.truth, &all),
        )
    }

    /// One estimator's time series: each shown state with ±2σ, the shown inputs
    /// (commanded and applied), NEES and NIS.
    fn estimator_series(&self, tr: &RunTrace) -> Result<(), RecordingError> {
        let (w, layout, dt) = (&self.w, self.layout, self.dt);
        let e = tr.estimator;
        let label = &self.exp.estimators[e].label;
        let c = estimator_color(e);
        // Rows with a defined estimate (a divergence row has none).
        let rows: Vec<usize> = (0..tr.len()).filter(|&i| tr.has_estimate(i)).collect();
        let st: Vec<i64> = rows.iter().map(|&i| i as i64).collect();
        for &si in &self.shown {
            let sdef = &layout.states[si];
            let entity = format!("{}/{label}", sdef.name);
            w.lines_style(
                &entity,
                &[
                    label.clone(),
                    format!("{label} {} −2σ", sdef.symbol),
                    format!("{label} {} +2σ", sdef.symbol),
                ],
                vec![rgba(c, 255), light(c), light(c)],
                vec![2.0, 1.0, 1.0],
            )?;
            let (v, p) = (&tr.estimate[si], &tr.cov[layout.variance_entry(si)]);
            let band = rows
                .iter()
                .flat_map(|&i| [v[i], v[i] - 2.0 * p[i].sqrt(), v[i] + 2.0 * p[i].sqrt()])
                .collect();
            w.scalars(&entity, &st, dt, 3, band)?;
        }
        for &ui in &self.shown_inputs {
            let input = &layout.inputs[ui];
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
        self.adapted_noise(tr)
    }

    /// An adaptive filter's current R, one series per entry (`r_<sensor>`),
    /// under `adapted/<entry>/<label>`; nothing for the other estimators.
    fn adapted_noise(&self, tr: &RunTrace) -> Result<(), RecordingError> {
        let (w, dt) = (&self.w, self.dt);
        let e = tr.estimator;
        let label = &self.exp.estimators[e].label;
        let c = estimator_color(e);
        for ((name, _), col) in self.exp.noise_entries().iter().zip(&tr.noise) {
            if !name.starts_with("r_") {
                continue;
            }
            let rows: Vec<usize> = (0..col.len()).filter(|&i| col[i].is_some()).collect();
            if rows.is_empty() {
                continue;
            }
            let entity = format!("adapted/{name}/{label}");
            w.lines_style(
                &entity,
                &[format!("{label} {name}")],
                vec![rgba(c, 255)],
                vec![1.5],
            )?;
            w.scalars(
                &entity,
                &rows.iter().map(|&i| i as i64).collect::<Vec<_>>(),
                dt,
                1,
                rows.iter().filter_map(|&i| col[i]).collect(),
            )?;
        }
        Ok(())
    }

    /// One estimator's 2D views: the plant drawn from its estimate, and in
    /// phase space (upright state →, focus state ↓) its estimate with the 2σ
    /// ellipse and its own loop's truth.
    fn estimator_views(&self, tr: &RunTrace) -> Result<(), RecordingError> {
        let (w, layout, dt, path) = (&self.w, self.layout, self.dt, self.w.path);
        let e = tr.estimator;
        let label = &self.exp.estimators[e].label;
        let c = estimator_color(e);
        let rows: Vec<usize> = (0..tr.len()).filter(|&i| tr.has_estimate(i)).collect();
        let st: Vec<i64> = rows.iter().map(|&i| i as i64).collect();
        let times = w.times(&st, dt);
        let plant = format!("plant/{label}");
        w.style(
            &plant,
            &rerun::LineStrips2D::update_fields()
                .with_colors([rgba(c, 200)])
                .with_radii([0.012f32])
                .with_labels([label.as_str()]),
        )?;
        self.send_sketch(&plant, times.clone(), self.sketches(&tr.estimate, &rows))?;
        let (up, fo) = (layout.upright, layout.focus);
        let phase = format!("phase/{label}");
        w.style(
            &phase,
            &rerun::Points2D::update_fields()
                .with_colors([rgba(c, 255)])
                .with_radii([0.01f32]),
        )?;
        let (xu, xf) = (&tr.estimate[up], &tr.estimate[fo]);
        w.rec
            .send_columns(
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
        let (puu, pff) = (
            &tr.cov[layout.variance_entry(up)],
            &tr.cov[layout.variance_entry(fo)],
        );
        // A layout that does not keep P[up, fo] (`cov_block`) gets the
        // axis-aligned ellipse of the two variances.
        let puf = layout.cov_entry(up, fo).map(|k| &tr.cov[k]);
        w.rec
            .send_columns(
                ell,
                times,
                rerun::LineStrips2D::new(
                    rows.iter()
                        .map(|&i| ellipse(xu[i], xf[i], puu[i], puf.map_or(0.0, |c| c[i]), pff[i])),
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
        w.rec
            .send_columns(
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
            .map_err(|e| fail(path, e))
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
