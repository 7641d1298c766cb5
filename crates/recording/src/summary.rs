//! `summary.rrd`: the across-run views of an experiment.

use crate::blueprint::Node;
use crate::rerun;
use crate::stream::{Writer, close, open, steps_of};
use crate::{RecordingError, application_id, fail, rgba};
use estlab_metrics::chi2;
use estlab_sim::Experiment;
use estlab_sim::style::estimator_color;
use std::path::Path;

/// Per-step across-run series of one (scenario, estimator) for the summary.
#[derive(Debug, Clone)]
pub struct SummarySeries {
    /// Estimator index.
    pub estimator: usize,
    /// ANEES per step.
    pub anees: Vec<f64>,
    /// ANIS per step (update steps).
    pub anis: Vec<Option<f64>>,
    /// RMS error of the focus state (ω for the shipped plants) per step across runs.
    pub rmse_omega: Vec<f64>,
    /// Mean RMSE of the focus state over runs.
    pub rmse_omega_mean: f64,
    /// Mean RMSE of the upright state (θ) over runs.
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
    let focus = exp.layout().states[exp.layout().focus].symbol;
    let views = per_scenario
        .iter()
        .map(|(name, _, _)| {
            Node::vertical(vec![
                Node::time_series(
                    format!("{name}: ANEES, 95 % band (grey)"),
                    format!("/{name}/anees"),
                ),
                Node::time_series(
                    format!("{name}: ANIS, 95 % band (grey)"),
                    format!("/{name}/anis"),
                ),
                Node::time_series(
                    format!("{name}: RMS {focus} error across runs"),
                    format!("/{name}/rmse_omega"),
                ),
            ])
        })
        .collect();
    let mut views: Vec<Node> = views;
    let mut shares = vec![4.0f32; views.len()];
    shares.push(1.5);
    // The estimators' colour key (the time series show no legend).
    let rows = exp.estimators.len().max(4) as f64;
    views.push(Node::vertical(vec![
        Node::spatial_2d("estimators", "/key", Some([-0.5, 6.0, -1.0, rows])),
        Node::tabs(vec![
            Node::text("experiment file", "/about/experiment"),
            Node::text("resolved config", "/about/config"),
        ]),
    ]));
    let layout = Node::columns(views, shares);
    let rec = open(
        path,
        &application_id(exp),
        &format!("{}-summary", exp.name),
        Some(&layout),
    )?;
    let result = (|| {
        let w = Writer { rec: &rec, path };
        let runs = per_scenario.first().map_or(0, |(_, r, _)| *r);
        crate::run::describe(
            &rec,
            path,
            exp,
            &exp.resolved_yaml(),
            format!("{} · summary of {runs} runs per scenario", exp.name),
            vec![("runs", runs.to_string())],
        )?;
        crate::key(&w, "key", exp, [2.75, 0.0], 1.0)?;
        let dt = exp.dt;
        for (name, runs, series) in per_scenario {
            let Some(n) = series.first().map(|s| s.anees.len()) else {
                continue;
            };
            let steps = steps_of(n);
            if let (Some(nb), Some(ib)) = (
                chi2::monte_carlo_band(*runs, exp.layout().n()),
                chi2::monte_carlo_band(*runs, exp.layout().m()),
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
                w.points_style(
                    &format!("{name}/anis/{label}"),
                    std::slice::from_ref(label),
                    vec![c],
                    vec![3.0],
                )?;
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
    let closed = close(rec, path, live, &Default::default());
    result.and(closed)
}
