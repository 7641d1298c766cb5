//! SVG plots for `summary.md`: ANEES against time with its χ² band, the RMS
//! velocity error against time (recovery after the disturbance), RMSE(ω) per
//! estimator with its confidence interval, and, for an experiment with several
//! scenarios, each estimator's paired RMSE(ω) ratio to the baseline per scenario.

use crate::TableError;
use crate::collect::Collector;
use crate::summary::Tables;
use estlab_sim::Experiment;
use estlab_sim::style::estimator_color;
use plotters::prelude::*;
use std::path::Path;

fn err(path: &Path, e: impl std::fmt::Display) -> TableError {
    TableError::Mismatch(format!("drawing {}: {e}", path.display()))
}

fn rgb(i: usize) -> RGBColor {
    let [r, g, b] = estimator_color(i);
    RGBColor(r, g, b)
}

/// A tick label: at most 6 decimals, trailing zeros dropped (`0.6`, not
/// `0.6000000000000001`).
pub fn tick(v: f64) -> String {
    if v != 0.0 && v.abs() < 1e-4 {
        return format!("{v:.0e}");
    }
    let s = format!("{v:.6}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".into() } else { s.to_string() }
}

/// Plots a set of per-step series (one per estimator) on a log-scale y axis.
#[allow(clippy::too_many_arguments)]
fn time_series(
    path: &Path,
    title: &str,
    y_label: &str,
    exp: &Experiment,
    series: &[(String, Vec<f64>)],
    band: Option<(f64, f64)>,
    marker_t: Option<f64>,
) -> Result<(), TableError> {
    let tmax = exp.steps as f64 * exp.dt;
    let finite = series
        .iter()
        .flat_map(|(_, v)| v.iter().copied())
        .filter(|v| v.is_finite() && *v > 0.0);
    let (lo, hi) = finite.fold((f64::INFINITY, 0.0f64), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    let (mut lo, mut hi) = if lo.is_finite() {
        (lo, hi)
    } else {
        (0.1, 10.0)
    };
    if let Some((a, b)) = band {
        lo = lo.min(a);
        hi = hi.max(b);
    }
    let (lo, hi) = (lo * 0.8, hi * 1.25);
    let root = SVGBackend::new(path, (960, 480)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0f64..tmax, (lo..hi).log_scale())
        .map_err(|e| err(path, e))?;
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_desc(y_label)
        .x_label_formatter(&|v| tick(*v))
        .y_labels(12)
        .y_label_formatter(&|v| tick(*v))
        .draw()
        .map_err(|e| err(path, e))?;
    if let Some((a, b)) = band {
        // The χ² band shaded.
        let fill = RGBColor(150, 150, 150).mix(0.25);
        chart
            .draw_series([Rectangle::new([(0.0, a), (tmax, b)], fill.filled())])
            .map_err(|e| err(path, e))?
            .label("95 % χ² band")
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], fill.filled()));
    }
    if let Some(t) = marker_t {
        chart
            .draw_series(LineSeries::new(
                [(t, lo), (t, hi)],
                RGBColor(200, 200, 200).stroke_width(1),
            ))
            .map_err(|e| err(path, e))?;
    }
    // A series drawn over by a later one that coincides with it (to 1 % of the
    // plot's range everywhere) is drawn wider, so that it shows as a rim, and
    // says so in the legend.
    let span = (hi.ln() - lo.ln()).abs().max(1e-12);
    let covered_by = |i: usize| -> Vec<&str> {
        series[i + 1..]
            .iter()
            .filter(|(_, w)| {
                series[i].1.iter().zip(w).all(|(a, b)| {
                    !(a.is_finite() && b.is_finite() && *a > 0.0 && *b > 0.0)
                        || (a.ln() - b.ln()).abs() <= 0.01 * span
                })
            })
            .map(|(n, _)| n.as_str())
            .collect()
    };
    for (i, (name, v)) in series.iter().enumerate() {
        let c = rgb(i);
        let over = covered_by(i);
        // Each series drawn over it adds 3 px, so every rim stays visible.
        let (width, label) = if over.is_empty() {
            (2, name.clone())
        } else {
            (
                2 + 3 * over.len() as u32,
                format!("{name} (under {})", over.join(", ")),
            )
        };
        let pts = v
            .iter()
            .enumerate()
            .filter(|(_, y)| y.is_finite() && **y > 0.0)
            .map(|(k, y)| (k as f64 * exp.dt, *y));
        chart
            .draw_series(LineSeries::new(pts, c.stroke_width(width)))
            .map_err(|e| err(path, e))?
            .label(label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(width))
            });
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| err(path, e))?;
    root.present().map_err(|e| err(path, e))?;
    Ok(())
}

/// Labels slot `i` (x from `i` to `i + 1`) of a categorical axis with
/// `names[i]`, centred under it at height `y`: the axis is continuous, so its
/// own "nice" tick positions would not sit under the slots.
fn slot_labels(
    path: &Path,
    root: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>,
    chart: &ChartContext<
        '_,
        SVGBackend<'_>,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    names: &[String],
    y: f64,
    size: u32,
) -> Result<(), TableError> {
    let style =
        ("sans-serif", size)
            .into_font()
            .color(&BLACK)
            .pos(plotters::style::text_anchor::Pos::new(
                plotters::style::text_anchor::HPos::Center,
                plotters::style::text_anchor::VPos::Top,
            ));
    for (i, name) in names.iter().enumerate() {
        let (px, py) = chart.backend_coord(&(i as f64 + 0.5, y));
        root.draw(&Text::new(name.clone(), (px, py + 8), style.clone()))
            .map_err(|e| err(path, e))?;
    }
    Ok(())
}

fn bars(
    path: &Path,
    title: &str,
    y_label: &str,
    items: &[(String, f64, f64)],
) -> Result<(), TableError> {
    let hi = items
        .iter()
        .map(|(_, m, h)| m + if h.is_finite() { *h } else { 0.0 })
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max);
    let hi = if hi > 0.0 { hi * 1.15 } else { 1.0 };
    let root = SVGBackend::new(path, (720, 420)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let n = items.len().max(1);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0f64..n as f64, 0f64..hi)
        .map_err(|e| err(path, e))?;
    // No x ticks: the axis is continuous, so its "nice" tick positions are not
    // the bars' centres. Each bar is labelled under its centre below instead.
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(0)
        .y_label_formatter(&|v| tick(*v))
        .y_desc(y_label)
        .draw()
        .map_err(|e| err(path, e))?;
    let names: Vec<String> = items.iter().map(|(name, _, _)| name.clone()).collect();
    slot_labels(path, &root, &chart, &names, 0.0, 15)?;
    for (i, (_, m, h)) in items.iter().enumerate() {
        if !m.is_finite() {
            continue;
        }
        let x = i as f64;
        chart
            .draw_series([Rectangle::new(
                [(x + 0.2, 0.0), (x + 0.8, *m)],
                rgb(i).filled(),
            )])
            .map_err(|e| err(path, e))?;
        if h.is_finite() {
            chart
                .draw_series(LineSeries::new(
                    [(x + 0.5, m - h), (x + 0.5, m + h)],
                    BLACK.stroke_width(2),
                ))
                .map_err(|e| err(path, e))?;
        }
    }
    root.present().map_err(|e| err(path, e))?;
    Ok(())
}

/// One estimator's series for [`ratios`]: its colour index, label, and
/// `(ratio, half-width of its 95 % CI)` per scenario.
type RatioSeries = (usize, String, Vec<(f64, f64)>);

/// One series per estimator of `(ratio, half-width of its 95 % CI)` per
/// scenario, drawn as points with whiskers over the scenarios (x: one slot
/// each, labelled under it), and the line `ratio = 1` (the baseline).
fn ratios(
    path: &Path,
    title: &str,
    y_label: &str,
    scenarios: &[String],
    series: &[RatioSeries],
) -> Result<(), TableError> {
    let values = series
        .iter()
        .flat_map(|(_, _, v)| v.iter().flat_map(|(r, h)| [r - h, r + h]))
        .filter(|v| v.is_finite());
    let (lo, hi) = values.fold((1.0f64, 1.0f64), |(a, b), v| (a.min(v), b.max(v)));
    let pad = ((hi - lo) * 0.08).max(1e-3);
    let (lo, hi) = (lo - pad, hi + pad);
    let n = scenarios.len().max(1);
    let width = (160 + 90 * n).max(720) as u32;
    let root = SVGBackend::new(path, (width, 460)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(80)
        .build_cartesian_2d(0f64..n as f64, lo..hi)
        .map_err(|e| err(path, e))?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(0)
        .y_label_formatter(&|v| tick(*v))
        .y_desc(y_label)
        .draw()
        .map_err(|e| err(path, e))?;
    slot_labels(path, &root, &chart, scenarios, lo, 13)?;
    chart
        .draw_series(LineSeries::new(
            [(0.0, 1.0), (n as f64, 1.0)],
            BLACK.stroke_width(1),
        ))
        .map_err(|e| err(path, e))?
        .label("baseline (ratio 1)")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLACK));
    let k = series.len().max(1) as f64;
    for (j, (colour, label, points)) in series.iter().enumerate() {
        let colour = rgb(*colour);
        // Side by side within a scenario's slot, so that whiskers do not overlap.
        let x = |i: usize| i as f64 + (j as f64 + 1.0) / (k + 1.0);
        for (i, (r, h)) in points.iter().enumerate() {
            if r.is_finite() && h.is_finite() {
                chart
                    .draw_series(LineSeries::new(
                        [(x(i), r - h), (x(i), r + h)],
                        colour.stroke_width(2),
                    ))
                    .map_err(|e| err(path, e))?;
            }
        }
        chart
            .draw_series(
                points
                    .iter()
                    .enumerate()
                    .filter(|(_, (r, _))| r.is_finite())
                    .map(|(i, (r, _))| Circle::new((x(i), *r), 4, colour.filled())),
            )
            .map_err(|e| err(path, e))?
            .label(label.clone())
            .legend(move |(x, y)| Circle::new((x + 9, y), 4, colour.filled()));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| err(path, e))?;
    root.present().map_err(|e| err(path, e))?;
    Ok(())
}

/// The plots of one experiment: `(file name, path to write)` pairs are chosen by
/// `stage`, which returns the (temporary) path to draw into.
pub fn draw_all(
    exp: &Experiment,
    c: &Collector,
    t: &Tables,
    mut stage: impl FnMut(&str) -> Result<std::path::PathBuf, TableError>,
) -> Result<Vec<String>, TableError> {
    let mut files = Vec::new();
    for (s, sc) in exp.scenarios.iter().enumerate() {
        let marker = sc.disturbance_step().map(|d| d as f64 * exp.dt);
        let anees: Vec<(String, Vec<f64>)> = exp
            .estimators
            .iter()
            .enumerate()
            .map(|(e, es)| (es.label.clone(), c.consistency(s, e).anees))
            .collect();
        let band = c.consistency(s, 0).nees_band.map(|b| (b.lo, b.hi));
        let name = format!("anees_{}.svg", sc.name);
        time_series(
            &stage(&name)?,
            &format!("{}: ANEES against time (95 % χ² band)", sc.name),
            "ANEES",
            exp,
            &anees,
            band,
            marker,
        )?;
        files.push(name);

        let layout = exp.layout();
        let fs = &layout.states[layout.focus];
        let err_focus: Vec<(String, Vec<f64>)> = exp
            .estimators
            .iter()
            .enumerate()
            .map(|(e, es)| {
                let mut per_state = c.rmse_per_step(s, e);
                (es.label.clone(), per_state.swap_remove(layout.focus))
            })
            .collect();
        let name = format!("{}_error_{}.svg", fs.name, sc.name);
        time_series(
            &stage(&name)?,
            &format!("{}: RMS {} error across runs", sc.name, fs.symbol),
            &format!("RMS {} error ({})", fs.symbol, fs.unit),
            exp,
            &err_focus,
            None,
            marker,
        )?;
        files.push(name);

        let items: Vec<(String, f64, f64)> = t
            .summary
            .iter()
            .filter(|r| r.scenario == sc.name)
            .map(|r| {
                let i = r
                    .names
                    .iter()
                    .position(|n| *n == format!("rmse_{}", fs.name))
                    .unwrap_or(0);
                let m = r.metrics[i];
                (r.estimator.clone(), m.mean, m.half_width)
            })
            .collect();
        let name = format!("rmse_{}_{}.svg", fs.name, sc.name);
        bars(
            &stage(&name)?,
            &format!(
                "{}: RMSE {} per estimator (mean ± 95 % CI)",
                sc.name, fs.symbol
            ),
            &format!("RMSE {} ({})", fs.symbol, fs.unit),
            &items,
        )?;
        files.push(name);
    }
    // Across scenarios: each estimator's RMSE of the focus state as a ratio to
    // the baseline's on the same runs (paired), with its 95 % CI.
    if exp.scenarios.len() > 1 {
        let layout = exp.layout();
        let fs = &layout.states[layout.focus];
        let metric = format!("rmse_{}", fs.name);
        let names: Vec<String> = exp.scenarios.iter().map(|s| s.name.clone()).collect();
        let baseline = &exp.estimators[t.baseline].label;
        let series: Vec<RatioSeries> = exp
            .estimators
            .iter()
            .enumerate()
            .filter(|(e, es)| *e != t.baseline && es.model_based)
            .map(|(e, es)| {
                let points = names
                    .iter()
                    .map(|sc| {
                        t.paired
                            .iter()
                            .find(|p| {
                                p.scenario == *sc && p.estimator == es.label && p.metric == metric
                            })
                            .map_or((f64::NAN, f64::NAN), |p| {
                                (
                                    1.0 + p.diff.mean / p.baseline_mean,
                                    p.diff.half_width / p.baseline_mean,
                                )
                            })
                    })
                    .collect();
                (e, es.label.clone(), points)
            })
            .collect();
        if !series.is_empty() {
            let name = format!("paired_rmse_{}.svg", fs.name);
            ratios(
                &stage(&name)?,
                &format!(
                    "RMSE {} ÷ {baseline}'s on the same runs (95 % CI), per scenario",
                    fs.symbol
                ),
                &format!("RMSE {} ratio", fs.symbol),
                &names,
                &series,
            )?;
            files.push(name);
        }
    }
    Ok(files)
}
