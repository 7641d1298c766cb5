//! The plots of `summary.md`, each as an SVG and a PNG beside it: ANEES against time with its χ² band, the RMS
//! velocity error against time (recovery after the disturbance), RMSE(ω) per
//! estimator with its confidence interval, and, for an experiment with several
//! scenarios, each estimator's paired RMSE(ω) ratio to the baseline per scenario.

use crate::TableError;
use crate::collect::Collector;
use crate::summary::Tables;
use estlab_sim::Experiment;
use estlab_sim::style::estimator_color;
use plotters::coord::Shift;
use plotters::coord::combinators::BindKeyPoints;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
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

/// The font of every plot's text. The SVGs name the family (`sans-serif`) and
/// the viewer draws it; the PNGs are rasterised with DejaVu Sans, shipped in
/// `crates/tables/fonts/` with its licence. Text is measured with the same
/// font for both, so both have the same layout.
const FONT: &[u8] = include_bytes!("../fonts/DejaVuSans.ttf");

/// Registers the plots' font with plotters (once). estlab's plots call it;
/// so must anything else in the process that draws text with plotters, such
/// as criterion's benchmark plots: with the `ab_glyph` text backend plotters
/// knows no font it was not given, and criterion's plots would fail with
/// `FontUnavailable`.
pub fn register_font() -> Result<(), TableError> {
    fonts()
}

fn fonts() -> Result<(), TableError> {
    static REGISTERED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(TableError::Mismatch(
            "the plots' font (fonts/DejaVuSans.ttf) could not be read".into(),
        ))
    }
}

/// A plot that draws on any plotters backend, so that the SVG and the PNG
/// beside it are the same drawing.
trait Plot {
    /// Width and height in pixels.
    fn size(&self) -> (u32, u32);
    /// Draws the plot on `root`; `path` only names the file in errors.
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        path: &Path,
    ) -> Result<(), TableError>;
}

/// Writes `plot` as an SVG to `svg` and as a PNG (8-bit RGB) to `png`.
fn write(plot: &impl Plot, svg: &Path, png: &Path) -> Result<(), TableError> {
    fonts()?;
    let (w, h) = plot.size();
    {
        let root = SVGBackend::new(svg, (w, h)).into_drawing_area();
        plot.draw(&root, svg)?;
        root.present().map_err(|e| err(svg, e))?;
    }
    let mut pixels = vec![0u8; w as usize * h as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut pixels, (w, h)).into_drawing_area();
        plot.draw(&root, png)?;
        root.present().map_err(|e| err(png, e))?;
    }
    let file = std::fs::File::create(png).map_err(|e| err(png, e))?;
    let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), w, h);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header().map_err(|e| err(png, e))?;
    writer.write_image_data(&pixels).map_err(|e| err(png, e))?;
    writer.finish().map_err(|e| err(png, e))
}

const LEGEND_FONT: u32 = 14;
const LEGEND_ROW: i32 = 22;

/// How one legend entry is drawn: a line of a width, a filled box, or a dot.
#[derive(Clone, Copy)]
enum Key {
    Line(RGBColor, u32),
    Fill(RGBAColor),
    Dot(RGBColor),
}

/// The width of a legend panel that fits `entries` (key, gap, text, margins).
fn legend_width(entries: &[(Key, String)]) -> u32 {
    let font = ("sans-serif", LEGEND_FONT).into_font();
    let text = entries
        .iter()
        .map(|(_, s)| {
            font.box_size(s)
                .map_or(8 * s.chars().count() as u32, |b| b.0)
        })
        .max()
        .unwrap_or(0);
    text + 60
}

/// The legend in its own panel beside the plot, so that it never covers data.
fn legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    path: &Path,
    top: i32,
    entries: &[(Key, String)],
) -> Result<(), TableError> {
    let style = ("sans-serif", LEGEND_FONT)
        .into_font()
        .color(&BLACK)
        .pos(Pos::new(HPos::Left, VPos::Center));
    for (i, (key, text)) in entries.iter().enumerate() {
        let y = top + LEGEND_ROW * i as i32;
        let (x0, x1) = (10, 36);
        match *key {
            Key::Line(c, w) => {
                area.draw(&PathElement::new(vec![(x0, y), (x1, y)], c.stroke_width(w)))
            }
            Key::Fill(c) => area.draw(&Rectangle::new([(x0, y - 6), (x1, y + 6)], c.filled())),
            Key::Dot(c) => area.draw(&Circle::new(((x0 + x1) / 2, y), 4, c.filled())),
        }
        .map_err(|e| err(path, e))?;
        area.draw(&Text::new(text.clone(), (x1 + 10, y), style.clone()))
            .map_err(|e| err(path, e))?;
    }
    Ok(())
}

/// A set of per-step series (one per estimator) on a log-scale y axis, with an
/// optional shaded band and a vertical marker (the disturbance).
struct TimeSeries<'a> {
    title: String,
    y_label: String,
    exp: &'a Experiment,
    series: Vec<(String, Vec<f64>)>,
    band: Option<(f64, f64)>,
    marker_t: Option<f64>,
}

const PLOT_W: u32 = 900;

impl TimeSeries<'_> {
    fn range(&self) -> (f64, f64) {
        let finite = self
            .series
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
        if let Some((a, b)) = self.band {
            lo = lo.min(a);
            hi = hi.max(b);
        }
        (lo * 0.8, hi * 1.25)
    }

    /// Each series with the series drawn over it that coincide with it (to 1 %
    /// of the plot's log range everywhere): those are drawn wider, so that they
    /// show as a rim, and the legend says under which.
    fn covered(&self) -> Vec<Vec<&str>> {
        let (lo, hi) = self.range();
        let span = (hi.ln() - lo.ln()).abs().max(1e-12);
        let s = &self.series;
        (0..s.len())
            .map(|i| {
                s[i + 1..]
                    .iter()
                    .filter(|(_, w)| {
                        s[i].1.iter().zip(w).all(|(a, b)| {
                            !(a.is_finite() && b.is_finite() && *a > 0.0 && *b > 0.0)
                                || (a.ln() - b.ln()).abs() <= 0.01 * span
                        })
                    })
                    .map(|(n, _)| n.as_str())
                    .collect()
            })
            .collect()
    }

    fn entries(&self) -> Vec<(Key, String)> {
        let mut out = Vec::new();
        if self.band.is_some() {
            out.push((Key::Fill(band_fill()), "95 % χ² band".to_string()));
        }
        for (i, ((name, _), over)) in self.series.iter().zip(self.covered()).enumerate() {
            let label = if over.is_empty() {
                name.clone()
            } else {
                format!("{name} (under {})", over.join(", "))
            };
            out.push((Key::Line(rgb(i), line_width(over.len())), label));
        }
        out
    }
}

/// The labelled ticks of a log axis over `[lo, hi]`: 1, 2 and 5 times each
/// power of ten inside it, or every integer multiple when that gives fewer
/// than three (plotters' own log ticks leave a range below 1 unlabelled);
/// over five decades or more the powers of ten alone, whose labels would
/// otherwise run into each other.
pub fn log_ticks(lo: f64, hi: f64) -> Vec<f64> {
    let pick = |mantissas: &[f64]| -> Vec<f64> {
        let (a, b) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
        (a..=b)
            .flat_map(|d| mantissas.iter().map(move |m| m * 10f64.powi(d)))
            .filter(|v| (lo..=hi).contains(v))
            .collect()
    };
    if lo > 0.0 && hi / lo >= 1e5 {
        return pick(&[1.0]);
    }
    let ticks = pick(&[1.0, 2.0, 5.0]);
    if ticks.len() >= 3 || !(lo > 0.0 && hi > lo) {
        ticks
    } else {
        pick(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0])
    }
}

/// The unlabelled grid lines of a log axis: every integer multiple of each
/// power of ten inside `[lo, hi]`.
fn log_ticks_light(lo: f64, hi: f64) -> Vec<f64> {
    if !(lo > 0.0 && hi > lo) {
        return Vec::new();
    }
    let (a, b) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
    (a..=b)
        .flat_map(|d| (1..10).map(move |m| m as f64 * 10f64.powi(d)))
        .filter(|v| (lo..=hi).contains(v))
        .collect()
}

/// Each series drawn over a line adds 3 px, so every rim stays visible.
fn line_width(covering: usize) -> u32 {
    2 + 3 * covering as u32
}

fn band_fill() -> RGBAColor {
    RGBColor(150, 150, 150).mix(0.25)
}

impl Plot for TimeSeries<'_> {
    fn size(&self) -> (u32, u32) {
        (PLOT_W + legend_width(&self.entries()), 480)
    }

    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        path: &Path,
    ) -> Result<(), TableError> {
        let tmax = self.exp.steps as f64 * self.exp.dt;
        let (lo, hi) = self.range();
        root.fill(&WHITE).map_err(|e| err(path, e))?;
        let (plot, side) = root.split_horizontally(PLOT_W);
        let mut chart = ChartBuilder::on(&plot)
            .caption(&self.title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(44)
            .y_label_area_size(76)
            .build_cartesian_2d(
                0f64..tmax,
                (lo..hi)
                    .log_scale()
                    .with_key_points(log_ticks(lo, hi))
                    .with_light_points(log_ticks_light(lo, hi)),
            )
            .map_err(|e| err(path, e))?;
        chart
            .configure_mesh()
            .x_desc("t (s)")
            .y_desc(&self.y_label)
            .label_style(("sans-serif", 14))
            .axis_desc_style(("sans-serif", 15))
            .x_label_formatter(&|v| tick(*v))
            .y_label_formatter(&|v| tick(*v))
            .draw()
            .map_err(|e| err(path, e))?;
        if let Some((a, b)) = self.band {
            chart
                .draw_series([Rectangle::new([(0.0, a), (tmax, b)], band_fill().filled())])
                .map_err(|e| err(path, e))?;
        }
        if let Some(t) = self.marker_t {
            chart
                .draw_series(LineSeries::new(
                    [(t, lo), (t, hi)],
                    RGBColor(200, 200, 200).stroke_width(1),
                ))
                .map_err(|e| err(path, e))?;
        }
        for (i, ((_, v), over)) in self.series.iter().zip(self.covered()).enumerate() {
            let pts = v
                .iter()
                .enumerate()
                .filter(|(_, y)| y.is_finite() && **y > 0.0)
                .map(|(k, y)| (k as f64 * self.exp.dt, *y));
            chart
                .draw_series(LineSeries::new(
                    pts,
                    rgb(i).stroke_width(line_width(over.len())),
                ))
                .map_err(|e| err(path, e))?;
        }
        legend(&side, path, 60, &self.entries())
    }
}

/// Labels slot `i` (x from `i` to `i + 1`) of a categorical axis with
/// `names[i]`, centred under it at height `y`, one line per entry: the axis is
/// continuous, so its own "nice" tick positions would not sit under the slots.
fn slot_labels<DB: DrawingBackend>(
    path: &Path,
    root: &DrawingArea<DB, Shift>,
    chart: &ChartContext<'_, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    names: &[Vec<String>],
    y: f64,
    size: u32,
) -> Result<(), TableError> {
    let style = ("sans-serif", size)
        .into_font()
        .color(&BLACK)
        .pos(Pos::new(HPos::Center, VPos::Top));
    let line = (size as f64 * 1.25).round() as i32;
    for (i, lines) in names.iter().enumerate() {
        let (px, py) = chart.backend_coord(&(i as f64 + 0.5, y));
        for (j, text) in lines.iter().enumerate() {
            root.draw(&Text::new(
                text.clone(),
                (px, py + 8 + line * j as i32),
                style.clone(),
            ))
            .map_err(|e| err(path, e))?;
        }
    }
    Ok(())
}

/// Scenario names as slot labels: the prefix every name shares (a sweep's
/// scenario name and its `-`) dropped, the rest one line per swept field
/// (`kick-delta_omega0p5-rate_hz10` → `delta_omega0p5`, `rate_hz10`).
pub fn scenario_lines(names: &[String]) -> Vec<Vec<String>> {
    let shared = match names {
        [first, rest @ ..] if !rest.is_empty() => {
            let mut n = first.len();
            for other in rest {
                n = first
                    .char_indices()
                    .zip(other.chars())
                    .take_while(|((_, a), b)| a == b)
                    .last()
                    .map_or(0, |((i, a), _)| i + a.len_utf8())
                    .min(n);
            }
            // Cut after the last `-` inside the shared part.
            first[..n].rfind('-').map_or(0, |i| i + 1)
        }
        _ => 0,
    };
    names
        .iter()
        .map(|n| n[shared..].split('-').map(str::to_string).collect())
        .collect()
}

/// The widest of `lines` in pixels at `size`.
fn widest(lines: &[Vec<String>], size: u32) -> u32 {
    let font = ("sans-serif", size).into_font();
    lines
        .iter()
        .flatten()
        .map(|s| {
            font.box_size(s)
                .map_or(8 * s.chars().count() as u32, |b| b.0)
        })
        .max()
        .unwrap_or(0)
}

/// One bar per estimator (mean) with its whisker (± half-width of its CI).
struct Bars {
    title: String,
    y_label: String,
    items: Vec<(String, f64, f64)>,
}

impl Plot for Bars {
    fn size(&self) -> (u32, u32) {
        ((160 + 130 * self.items.len()).max(720) as u32, 420)
    }

    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        path: &Path,
    ) -> Result<(), TableError> {
        let items = &self.items;
        let hi = items
            .iter()
            .map(|(_, m, h)| m + if h.is_finite() { *h } else { 0.0 })
            .filter(|v| v.is_finite())
            .fold(0.0f64, f64::max);
        let hi = if hi > 0.0 { hi * 1.15 } else { 1.0 };
        root.fill(&WHITE).map_err(|e| err(path, e))?;
        let n = items.len().max(1);
        let mut chart = ChartBuilder::on(root)
            .caption(&self.title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(76)
            .build_cartesian_2d(0f64..n as f64, 0f64..hi)
            .map_err(|e| err(path, e))?;
        // No x ticks: the axis is continuous, so its "nice" tick positions are
        // not the bars' centres. Each bar is labelled under its centre instead.
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(0)
            .label_style(("sans-serif", 14))
            .axis_desc_style(("sans-serif", 15))
            .y_label_formatter(&|v| tick(*v))
            .y_desc(&self.y_label)
            .draw()
            .map_err(|e| err(path, e))?;
        let names: Vec<Vec<String>> = items
            .iter()
            .map(|(name, _, _)| vec![name.clone()])
            .collect();
        slot_labels(path, root, &chart, &names, 0.0, 15)?;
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
        Ok(())
    }
}

/// One estimator's series for [`Ratios`]: its colour index, label, and
/// `(ratio, half-width of its 95 % CI)` per scenario.
type RatioSeries = (usize, String, Vec<(f64, f64)>);

/// One series per estimator of `(ratio, half-width of its 95 % CI)` per
/// scenario, drawn as points with whiskers over the scenarios (x: one slot
/// each, labelled under it), and the line `ratio = 1` (the baseline).
struct Ratios {
    title: String,
    y_label: String,
    scenarios: Vec<String>,
    series: Vec<RatioSeries>,
}

impl Ratios {
    fn entries(&self) -> Vec<(Key, String)> {
        let mut out = vec![(Key::Line(BLACK, 1), "baseline (ratio 1)".to_string())];
        for (colour, label, _) in &self.series {
            out.push((Key::Dot(rgb(*colour)), label.clone()));
        }
        out
    }

    /// Each slot as wide as its widest label line (and at least 90 px).
    fn plot_width(&self) -> u32 {
        let slot = (widest(&scenario_lines(&self.scenarios), 13) + 14).max(90);
        (160 + slot * self.scenarios.len() as u32).max(720)
    }

    /// Room under the axis for the most label lines.
    fn label_area(&self) -> u32 {
        let lines = scenario_lines(&self.scenarios)
            .iter()
            .map(Vec::len)
            .max()
            .unwrap_or(1) as u32;
        24 + 17 * lines
    }
}

impl Plot for Ratios {
    fn size(&self) -> (u32, u32) {
        (
            self.plot_width() + legend_width(&self.entries()),
            420 + self.label_area(),
        )
    }

    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        path: &Path,
    ) -> Result<(), TableError> {
        let values = self
            .series
            .iter()
            .flat_map(|(_, _, v)| v.iter().flat_map(|(r, h)| [r - h, r + h]))
            .filter(|v| v.is_finite());
        let (lo, hi) = values.fold((1.0f64, 1.0f64), |(a, b), v| (a.min(v), b.max(v)));
        let pad = ((hi - lo) * 0.08).max(1e-3);
        let (lo, hi) = (lo - pad, hi + pad);
        let n = self.scenarios.len().max(1);
        root.fill(&WHITE).map_err(|e| err(path, e))?;
        let (plot, side) = root.split_horizontally(self.plot_width());
        let mut chart = ChartBuilder::on(&plot)
            .caption(&self.title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(self.label_area())
            .y_label_area_size(80)
            .build_cartesian_2d(0f64..n as f64, lo..hi)
            .map_err(|e| err(path, e))?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(0)
            .label_style(("sans-serif", 14))
            .axis_desc_style(("sans-serif", 15))
            .y_label_formatter(&|v| tick(*v))
            .y_desc(&self.y_label)
            .draw()
            .map_err(|e| err(path, e))?;
        slot_labels(
            path,
            &plot,
            &chart,
            &scenario_lines(&self.scenarios),
            lo,
            13,
        )?;
        // A scenario where no run was completed by an estimator and the
        // baseline both has no ratio to draw:
        // it says so instead of staying blank.
        let note = ("sans-serif", 13)
            .into_font()
            .color(&RGBColor(110, 110, 110))
            .pos(Pos::new(HPos::Center, VPos::Center));
        for i in 0..n {
            if self
                .series
                .iter()
                .all(|(_, _, p)| p.get(i).is_none_or(|(r, _)| !r.is_finite()))
            {
                for (j, text) in ["no ratio:", "no run both", "completed"].iter().enumerate() {
                    let (px, py) = chart.backend_coord(&(i as f64 + 0.5, lo + 0.8 * (hi - lo)));
                    plot.draw(&Text::new(
                        *text,
                        (px, py + 16 * (j as i32 - 1)),
                        note.clone(),
                    ))
                    .map_err(|e| err(path, e))?;
                }
            }
        }
        chart
            .draw_series(LineSeries::new(
                [(0.0, 1.0), (n as f64, 1.0)],
                BLACK.stroke_width(1),
            ))
            .map_err(|e| err(path, e))?;
        let k = self.series.len().max(1) as f64;
        for (j, (colour, _, points)) in self.series.iter().enumerate() {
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
                .map_err(|e| err(path, e))?;
        }
        legend(&side, path, 60, &self.entries())
    }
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
        let plot = TimeSeries {
            title: format!("{}: ANEES against time (95 % χ² band)", sc.name),
            y_label: "ANEES".into(),
            exp,
            series: anees,
            band,
            marker_t: marker,
        };
        files.push(both(&plot, &format!("anees_{}", sc.name), &mut stage)?);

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
        let plot = TimeSeries {
            title: format!("{}: RMS {} error across runs", sc.name, fs.symbol),
            y_label: with_unit(format!("RMS {} error", fs.symbol), fs.unit),
            exp,
            series: err_focus,
            band: None,
            marker_t: marker,
        };
        let name = format!("{}_error_{}", fs.name, sc.name);
        files.push(both(&plot, &name, &mut stage)?);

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
        let plot = Bars {
            title: format!(
                "{}: RMSE {} per estimator (mean ± 95 % CI)",
                sc.name, fs.symbol
            ),
            y_label: with_unit(format!("RMSE {}", fs.symbol), fs.unit),
            items,
        };
        let name = format!("rmse_{}_{}", fs.name, sc.name);
        files.push(both(&plot, &name, &mut stage)?);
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
            let plot = Ratios {
                title: format!(
                    "RMSE {} ÷ {baseline}'s on the same runs (95 % CI), per scenario",
                    fs.symbol
                ),
                y_label: format!("RMSE {} ratio", fs.symbol),
                scenarios: names,
                series,
            };
            let name = format!("paired_rmse_{}", fs.name);
            files.push(both(&plot, &name, &mut stage)?);
        }
    }
    Ok(files)
}

/// Writes `plot` as `<stem>.svg` and `<stem>.png` (each path chosen by
/// `stage`); returns the SVG's file name.
fn both(
    plot: &impl Plot,
    stem: &str,
    stage: &mut impl FnMut(&str) -> Result<std::path::PathBuf, TableError>,
) -> Result<String, TableError> {
    let (svg, png) = (format!("{stem}.svg"), format!("{stem}.png"));
    write(plot, &stage(&svg)?, &stage(&png)?)?;
    Ok(svg)
}

/// The objective of `estlab tune` against one scale (log x axis): the curve,
/// the threshold lines (`χ²₁(0.95)` for the likelihood, the band's ends for
/// NIS/NEES), the chosen value and the interval shaded.
pub struct ProfilePlot {
    /// The plot's title.
    pub title: String,
    /// The x axis' label (the scale).
    pub x_label: String,
    /// The y axis' label (the objective).
    pub y_label: String,
    /// `(scale, objective)` along the curve.
    pub points: Vec<(f64, f64)>,
    /// Horizontal threshold lines.
    pub thresholds: Vec<f64>,
    /// The chosen scale, marked.
    pub value: f64,
    /// The interval's ends, shaded (`None`: unbounded on that side).
    pub interval: (Option<f64>, Option<f64>),
    /// A log x axis (a scale, or a positive parameter); linear otherwise.
    pub log_x: bool,
}

impl ProfilePlot {
    fn entries(&self) -> Vec<(Key, String)> {
        vec![
            (Key::Line(rgb(0), 2), "objective".to_string()),
            (Key::Line(BLACK, 1), "threshold".to_string()),
            (Key::Line(rgb(3), 2), "chosen value".to_string()),
            (Key::Fill(band_fill()), "95 % interval".to_string()),
        ]
    }
}

impl Plot for ProfilePlot {
    fn size(&self) -> (u32, u32) {
        (PLOT_W + legend_width(&self.entries()), 440)
    }

    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        path: &Path,
    ) -> Result<(), TableError> {
        let xs = self
            .points
            .iter()
            .map(|p| p.0)
            .filter(|v| v.is_finite() && (!self.log_x || *v > 0.0));
        let (x0, x1) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
        let (x0, x1) = if x0.is_finite() && x1 > x0 {
            (x0, x1)
        } else if self.log_x {
            (self.value / 10.0, self.value * 10.0)
        } else {
            (self.value - 1.0, self.value + 1.0)
        };
        let ys = self
            .points
            .iter()
            .map(|p| p.1)
            .chain(self.thresholds.iter().copied())
            .filter(|v| v.is_finite());
        let (y0, y1) = ys.fold((0.0f64, 1.0f64), |(a, b), v| (a.min(v), b.max(v)));
        let y1 = y1.min(8.0 * self.thresholds.iter().copied().fold(1.0, f64::max));
        let (y0, y1) = (y0, y1 * 1.05);
        root.fill(&WHITE).map_err(|e| err(path, e))?;
        let (plot, side) = root.split_horizontally(PLOT_W);
        let mut builder = ChartBuilder::on(&plot);
        builder
            .caption(&self.title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(44)
            .y_label_area_size(76);
        // The same drawing on either x axis.
        macro_rules! draw_on {
            ($x:expr) => {{
                let mut chart = builder
                    .build_cartesian_2d($x, y0..y1)
                    .map_err(|e| err(path, e))?;
                chart
                    .configure_mesh()
                    .x_desc(&self.x_label)
                    .y_desc(&self.y_label)
                    .label_style(("sans-serif", 14))
                    .axis_desc_style(("sans-serif", 15))
                    .x_label_formatter(&|v| tick(*v))
                    .y_label_formatter(&|v| tick(*v))
                    .draw()
                    .map_err(|e| err(path, e))?;
                let (lo, hi) = (
                    self.interval.0.unwrap_or(x0).max(x0),
                    self.interval.1.unwrap_or(x1).min(x1),
                );
                chart
                    .draw_series([Rectangle::new([(lo, y0), (hi, y1)], band_fill().filled())])
                    .map_err(|e| err(path, e))?;
                for &t in &self.thresholds {
                    chart
                        .draw_series(LineSeries::new([(x0, t), (x1, t)], BLACK.stroke_width(1)))
                        .map_err(|e| err(path, e))?;
                }
                chart
                    .draw_series(LineSeries::new(
                        [(self.value, y0), (self.value, y1)],
                        rgb(3).stroke_width(2),
                    ))
                    .map_err(|e| err(path, e))?;
                chart
                    .draw_series(LineSeries::new(
                        self.points
                            .iter()
                            .filter(|p| p.1.is_finite() && p.1 <= y1)
                            .copied(),
                        rgb(0).stroke_width(2),
                    ))
                    .map_err(|e| err(path, e))?;
            }};
        }
        if self.log_x {
            draw_on!(
                (x0..x1)
                    .log_scale()
                    .with_key_points(log_ticks(x0, x1))
                    .with_light_points(log_ticks_light(x0, x1))
            );
        } else {
            draw_on!(x0..x1);
        }
        legend(&side, path, 60, &self.entries())
    }
}

/// The normalised innovations' sample autocorrelation against the lag, one
/// line per series (before and after a fit), with the white-noise band
/// `±1.96/√k` shaded.
pub struct AutocorrelationPlot {
    /// The plot's title.
    pub title: String,
    /// `(label, r_1 … r_L)` per line.
    pub series: Vec<(String, Vec<f64>)>,
    /// The band's half-width, `1.96/√k` for the shortest series' `k`.
    pub band: f64,
}

impl AutocorrelationPlot {
    fn entries(&self) -> Vec<(Key, String)> {
        let mut v: Vec<(Key, String)> = self
            .series
            .iter()
            .enumerate()
            .map(|(i, (l, _))| (Key::Line(rgb(i), 2), l.clone()))
            .collect();
        v.push((Key::Fill(band_fill()), "white-noise 95 % band".to_string()));
        v
    }
}

impl Plot for AutocorrelationPlot {
    fn size(&self) -> (u32, u32) {
        (PLOT_W + legend_width(&self.entries()), 440)
    }

    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        path: &Path,
    ) -> Result<(), TableError> {
        let lags = self
            .series
            .iter()
            .map(|s| s.1.len())
            .max()
            .unwrap_or(1)
            .max(1);
        let m = self
            .series
            .iter()
            .flat_map(|s| s.1.iter().copied())
            .chain([self.band])
            .filter(|v| v.is_finite())
            .fold(0.0f64, |a, v| a.max(v.abs()));
        let y = (m * 1.15).clamp(0.05, 1.0);
        root.fill(&WHITE).map_err(|e| err(path, e))?;
        let (plot, side) = root.split_horizontally(PLOT_W);
        let mut chart = ChartBuilder::on(&plot)
            .caption(&self.title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(44)
            .y_label_area_size(76)
            .build_cartesian_2d(0.5f64..lags as f64 + 0.5, -y..y)
            .map_err(|e| err(path, e))?;
        chart
            .configure_mesh()
            .x_desc("lag (updates)")
            .y_desc("autocorrelation of ν/√S")
            .label_style(("sans-serif", 14))
            .axis_desc_style(("sans-serif", 15))
            .x_label_formatter(&|v| tick(*v))
            // The symmetric range puts a tick a rounding error off 0.
            .y_label_formatter(&|v| tick(if v.abs() < 1e-9 * y { 0.0 } else { *v }))
            .draw()
            .map_err(|e| err(path, e))?;
        chart
            .draw_series([Rectangle::new(
                [(0.5, -self.band), (lags as f64 + 0.5, self.band)],
                band_fill().filled(),
            )])
            .map_err(|e| err(path, e))?;
        chart
            .draw_series(LineSeries::new(
                [(0.5, 0.0), (lags as f64 + 0.5, 0.0)],
                BLACK.stroke_width(1),
            ))
            .map_err(|e| err(path, e))?;
        for (i, (_, r)) in self.series.iter().enumerate() {
            chart
                .draw_series(LineSeries::new(
                    r.iter()
                        .enumerate()
                        .filter(|(_, v)| v.is_finite())
                        .map(|(k, v)| ((k + 1) as f64, *v)),
                    rgb(i).stroke_width(2),
                ))
                .map_err(|e| err(path, e))?;
        }
        legend(&side, path, 60, &self.entries())
    }
}

/// Writes an [`AutocorrelationPlot`] as `<stem>.svg` and `<stem>.png`;
/// returns the SVG's file name.
pub fn draw_autocorrelation(
    plot: &AutocorrelationPlot,
    stem: &str,
    mut stage: impl FnMut(&str) -> Result<std::path::PathBuf, TableError>,
) -> Result<String, TableError> {
    both(plot, stem, &mut stage)
}

/// Writes a [`ProfilePlot`] as `<stem>.svg` and `<stem>.png`; returns the
/// SVG's file name.
pub fn draw_profile(
    plot: &ProfilePlot,
    stem: &str,
    mut stage: impl FnMut(&str) -> Result<std::path::PathBuf, TableError>,
) -> Result<String, TableError> {
    both(plot, stem, &mut stage)
}

/// `label (unit)`, or the label alone for a dimensionless quantity.
fn with_unit(label: String, unit: &str) -> String {
    if unit.is_empty() {
        label
    } else {
        format!("{label} ({unit})")
    }
}
