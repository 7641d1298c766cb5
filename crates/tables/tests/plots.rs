//! What the plots show, read back from their SVG: every bar of the RMSE plot is
//! labelled once, under its own bar; tick labels are short numbers, not
//! `0.6000000000000001`; the χ² band is shaded; coinciding lines say which is
//! under which. (Each failed before: the bar chart labelled two of four bars
//! at plotters' "nice" tick positions, ticks printed raw f64s, the band was two
//! lines, and the EKF lines hid under the UKF's unannounced.)

mod common;
use common::manifest_dir;
use estlab_sim::{Experiment, Registry, config, simulate_run};
use estlab_tables::collect::Collector;
use estlab_tables::{plots, summary};

/// The kick's plots over its first `runs` runs, drawn into a fresh folder
/// named after `tag`: the experiment, the folder and the files drawn.
fn kick_plots(runs: u64, tag: &str) -> (Experiment, std::path::PathBuf, Vec<String>) {
    let path = manifest_dir().join("../../experiments/kick.yaml");
    let exp = config::load(&path, &Registry::builtin())
        .unwrap()
        .with_runs(runs)
        .unwrap();
    let mut c = Collector::new(&exp);
    for run in 0..exp.runs {
        c.add(&exp, &simulate_run(&exp, run));
    }
    let t = summary::tables(&exp, &c);
    let dir = std::env::temp_dir().join(format!("estlab-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let files = plots::draw_all(&exp, &c, &t, |name| Ok(dir.join(name))).unwrap();
    (exp, dir, files)
}

fn texts(svg: &str) -> Vec<(f64, String)> {
    let mut v = Vec::new();
    let mut rest = svg;
    while let Some(i) = rest.find("<text ") {
        rest = &rest[i..];
        let end = rest.find("</text>").unwrap();
        let elem = &rest[..end];
        let x = elem
            .split("x=\"")
            .nth(1)
            .and_then(|s| s.split('"').next())
            .and_then(|s| s.parse().ok())
            .unwrap_or(f64::NAN);
        let body = elem[elem.find('>').unwrap() + 1..].trim().to_string();
        v.push((x, body));
        rest = &rest[end..];
    }
    v
}

fn rects(svg: &str) -> Vec<(f64, f64)> {
    svg.split("<rect ")
        .skip(1)
        .map(|r| {
            let attr = |name: &str| -> f64 {
                r.split(&format!(" {name}=\""))
                    .nth(1)
                    .or_else(|| r.strip_prefix(&format!("{name}=\"")))
                    .and_then(|s| s.split('"').next())
                    .and_then(|s| s.parse().ok())
                    .unwrap_or(f64::NAN)
            };
            let x = attr("x");
            (x, x + attr("width"))
        })
        .collect()
}

#[test]
fn bars_are_labelled_under_their_bars_and_ticks_are_short() {
    let (exp, dir, files) = kick_plots(6, "plots");
    assert_eq!(files.len(), 3);
    let bar = std::fs::read_to_string(dir.join("rmse_omega_kick.svg")).unwrap();
    // The first rect is the white background; then one bar per estimator.
    let bars = &rects(&bar)[1..];
    assert_eq!(bars.len(), exp.estimators.len());
    let labels = texts(&bar);
    for (i, spec) in exp.estimators.iter().enumerate() {
        let at: Vec<f64> = labels
            .iter()
            .filter(|(_, s)| *s == spec.label)
            .map(|(x, _)| *x)
            .collect();
        assert_eq!(at.len(), 1, "{} labelled {} times", spec.label, at.len());
        let (lo, hi) = bars[i];
        assert!(
            at[0] >= lo && at[0] <= hi,
            "{}'s label at x = {} is not under its bar [{lo}, {hi}]",
            spec.label,
            at[0]
        );
    }
    for f in &files {
        let svg = std::fs::read_to_string(dir.join(f)).unwrap();
        for (_, s) in texts(&svg) {
            if s.parse::<f64>().is_ok() {
                assert!(s.len() <= 8, "{f}: tick label {s}");
            }
        }
    }
    // The ANEES plot shades its χ² band (a translucent rect, not two lines) and
    // says which coinciding series are drawn under which.
    let anees = std::fs::read_to_string(dir.join("anees_kick.svg")).unwrap();
    assert!(
        anees
            .split("<rect ")
            .skip(1)
            .any(|r| r.contains("opacity=\"0.25\"")),
        "no shaded band"
    );
    let legend: Vec<String> = texts(&anees).into_iter().map(|(_, s)| s).collect();
    assert!(
        legend.iter().any(|s| s.starts_with("ekf-analytic (under ")),
        "coinciding EKF lines not named: {legend:?}"
    );
    assert!(legend.iter().any(|s| s == "naive-diff"), "{legend:?}");
    assert_eq!(plots::tick(0.6000000000000001), "0.6");
    assert_eq!(plots::tick(2.0), "2");
    assert_eq!(plots::tick(1e-5), "1e-5");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn across_scenarios_the_paired_ratio_plot_and_the_verdict_say_where_a_filter_differs() {
    // Two kicked scenarios; `iekf` is the EKF on an angle-only sensor (a
    // linear reading: identical, ratio exactly 1), `ekf-tight` is the EKF told
    // a twentieth of the process noise (overconfident, slower to follow the
    // kick: higher RMSE ω beyond noise).
    let text = "description: two scenarios\nruns: 30\nestimators: [ekf-analytic, iekf, { name: ekf-analytic, label: ekf-tight, q_scale: 0.2 }, naive-diff]\nscenarios:\n  - name: small\n    events: [ { kick: { t: 6.0, delta_omega: 1.0 } } ]\n  - name: big\n    events: [ { kick: { t: 6.0, delta_omega: 2.2 } } ]\n";
    let exp = config::parse("two", text, &Registry::builtin()).unwrap_or_else(|p| panic!("{p:?}"));
    let mut c = Collector::new(&exp);
    for run in 0..exp.runs {
        c.add(&exp, &simulate_run(&exp, run));
    }
    let t = summary::tables(&exp, &c);
    let v = summary::verdict(&exp, &c, &t);
    assert!(v.contains("**Across the 2 scenarios**"), "{v}");
    assert!(
        v.contains("- `iekf`: lower beyond noise in 0 of 2, higher in 0, within noise in 2."),
        "{v}"
    );
    let tight = v.lines().find(|l| l.starts_with("- `ekf-tight`")).unwrap();
    assert!(
        tight.starts_with("- `ekf-tight`: lower beyond noise in 0 of 2, higher in 2 (most: +"),
        "{tight}"
    );
    // naive-diff is not model-based: not in the comparison.
    assert!(!v.lines().any(|l| l.starts_with("- `naive-diff`:")), "{v}");
    // Where each pays off: nowhere for these two, ...
    assert!(
        v.contains("within noise in 2. It pays off nowhere: its RMSE ω is never below `ekf-analytic`'s beyond noise."),
        "{v}"
    );
    assert!(
        tight.ends_with(
            "It pays off nowhere: its RMSE ω is never below `ekf-analytic`'s beyond noise."
        ),
        "{tight}"
    );
    // ... while against the overconfident filter as the baseline the nominal
    // EKF pays off in both cells, the first one named with its CI.
    let against_tight = config::parse(
        "two",
        &text.replace("runs: 30\n", "runs: 30\nbaseline: ekf-tight\n"),
        &Registry::builtin(),
    )
    .unwrap_or_else(|p| panic!("{p:?}"));
    let t2 = summary::tables(&against_tight, &c);
    let v2 = summary::verdict(&against_tight, &c, &t2);
    let nominal = v2
        .lines()
        .find(|l| l.starts_with("- `ekf-analytic`"))
        .unwrap();
    assert!(
        nominal.contains("It pays off (RMSE ω at least 1 % below `ekf-tight`'s, the whole 95 % CI) in 2 of 2: small, big; first in small, -"),
        "{nominal}"
    );

    let dir = std::env::temp_dir().join(format!("estlab-paired-plot-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let files = plots::draw_all(&exp, &c, &t, |name| Ok(dir.join(name))).unwrap();
    assert!(
        files.contains(&"paired_rmse_omega.svg".to_string()),
        "{files:?}"
    );
    let svg = std::fs::read_to_string(dir.join("paired_rmse_omega.svg")).unwrap();
    let labels: Vec<(f64, String)> = texts(&svg)
        .into_iter()
        .filter(|(_, s)| s == "small" || s == "big")
        .collect();
    assert_eq!(labels.len(), 2, "{labels:?}");
    assert!(
        labels[0].1 == "small" && labels[0].0 < labels[1].0,
        "{labels:?}"
    );
    for name in ["iekf", "ekf-tight", "baseline (ratio 1)"] {
        assert!(
            texts(&svg).iter().any(|(_, s)| s == name),
            "no legend entry {name}"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Every x coordinate of every polyline (the data) in an SVG.
fn polyline_xs(svg: &str) -> Vec<f64> {
    svg.split("<polyline ")
        .skip(1)
        .filter_map(|p| p.split("points=\"").nth(1)?.split('"').next())
        .flat_map(|pts| {
            pts.split_whitespace()
                .filter_map(|xy| xy.split(',').next()?.parse().ok())
                .collect::<Vec<f64>>()
        })
        .collect()
}

fn svg_size(svg: &str) -> (u32, u32) {
    let head = &svg[..svg.find('>').unwrap()];
    let attr = |n: &str| -> u32 {
        head.split(&format!("{n}=\""))
            .nth(1)
            .and_then(|s| s.split('"').next())
            .and_then(|s| s.parse().ok())
            .unwrap()
    };
    (attr("width"), attr("height"))
}

#[test]
fn pngs_beside_the_svgs_legends_beside_the_data_log_ticks_below_one() {
    // (Each failed before: no PNG was written, the legend sat in the plot's
    // upper right corner over the lines, and the velocity error's log axis,
    // 0.15–3 rad/s, was labelled only at 1, 2 and 3.)
    let (exp, dir, files) = kick_plots(6, "png");
    for f in &files {
        let svg = std::fs::read_to_string(dir.join(f)).unwrap();
        let png_path = dir.join(f.replace(".svg", ".png"));
        let decoder = png::Decoder::new(std::io::BufReader::new(
            std::fs::File::open(&png_path).unwrap(),
        ));
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), svg_size(&svg), "{f}");
        assert_eq!(info.color_type, png::ColorType::Rgb, "{f}");
        // The same drawing: each estimator's colour is in the PNG (its line,
        // bar or legend key), and so is black text.
        let pixels: std::collections::HashSet<[u8; 3]> =
            buf.chunks(3).map(|p| [p[0], p[1], p[2]]).collect();
        for i in 0..exp.estimators.len() {
            let colour = estlab_sim::style::estimator_color(i);
            assert!(
                pixels.contains(&colour),
                "{f}: no pixel of colour {colour:?}"
            );
        }
        assert!(pixels.contains(&[0, 0, 0]), "{f}: no black text");
    }
    for f in ["anees_kick.svg", "omega_error_kick.svg"] {
        let svg = std::fs::read_to_string(dir.join(f)).unwrap();
        let right = polyline_xs(&svg).into_iter().fold(0.0f64, f64::max);
        for spec in &exp.estimators {
            let (x, _) = texts(&svg)
                .into_iter()
                .find(|(_, s)| s.starts_with(&spec.label))
                .unwrap_or_else(|| panic!("{f}: no legend entry {}", spec.label));
            assert!(
                x > right,
                "{f}: {}'s legend entry at x = {x} lies over the data (right edge {right})",
                spec.label
            );
        }
    }
    let err = std::fs::read_to_string(dir.join("omega_error_kick.svg")).unwrap();
    let below_one: Vec<f64> = texts(&err)
        .into_iter()
        .filter_map(|(_, s)| s.parse::<f64>().ok())
        .filter(|v| *v > 0.0 && *v < 1.0)
        .collect();
    assert!(
        below_one.len() >= 2,
        "the log axis labels {below_one:?} below 1"
    );
    assert_eq!(plots::log_ticks(0.15, 3.0), [0.2, 0.5, 1.0, 2.0]);
    // A range too narrow for three of 1, 2, 5 gets every integer multiple.
    assert_eq!(plots::log_ticks(1.5, 4.5), [2.0, 3.0, 4.0]);
    // Over more than six decades, the powers of ten alone (identify's profile
    // of a parameter pushed to its lower bound: 5e-5 to 50).
    let wide = plots::log_ticks(5e-5, 50.0);
    assert_eq!(wide.len(), 6, "{wide:?}");
    for (t, d) in wide.iter().zip(-4..=1) {
        assert!((t / 10f64.powi(d) - 1.0).abs() < 1e-12, "{wide:?}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A sweep's scenario names under the paired-ratio plot: the shared prefix
/// dropped, one line per swept field, and no two labels on one line closer
/// than their width (6 px per character, a floor for the 13 px font). (Failed
/// before: the twelve `kick-delta_omegaX-rate_hzY` names were one line each in
/// 90 px slots, printed over each other.)
#[test]
fn sweep_labels_are_split_per_field_and_do_not_overlap() {
    assert_eq!(
        plots::scenario_lines(&[
            "kick-delta_omega0p5-rate_hz10".to_string(),
            "kick-delta_omega4-rate_hz2".to_string(),
        ]),
        [
            vec!["delta_omega0p5".to_string(), "rate_hz10".to_string()],
            vec!["delta_omega4".to_string(), "rate_hz2".to_string()],
        ]
    );
    assert_eq!(
        plots::scenario_lines(&["small".to_string(), "big".to_string()]),
        [vec!["small".to_string()], vec!["big".to_string()]]
    );
    let text = "description: a sweep\nruns: 3\nduration_s: 2.0\nestimators: [ekf-analytic, ukf]\nscenarios:\n  - name: kick\n    events:\n      - kick: { t: 1.0, delta_omega: 1.0 }\n      - sensor: { rate_hz: 10 }\n    sweep:\n      events[0].kick.delta_omega: [0.5, 1, 1.5, 2, 3, 4]\n      events[1].sensor.rate_hz: [10, 5]\n";
    let exp =
        config::parse("sweep", text, &Registry::builtin()).unwrap_or_else(|p| panic!("{p:?}"));
    assert_eq!(exp.scenarios.len(), 12);
    let mut c = Collector::new(&exp);
    for run in 0..exp.runs {
        c.add(&exp, &simulate_run(&exp, run));
    }
    let t = summary::tables(&exp, &c);
    let dir = std::env::temp_dir().join(format!("estlab-sweep-plot-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    plots::draw_all(&exp, &c, &t, |name| Ok(dir.join(name))).unwrap();
    let svg = std::fs::read_to_string(dir.join("paired_rmse_omega.svg")).unwrap();
    for field in ["delta_omega", "rate_hz"] {
        let mut labels: Vec<(f64, String)> = texts(&svg)
            .into_iter()
            .filter(|(_, s)| s.starts_with(field))
            .collect();
        assert_eq!(labels.len(), 12, "{field}: {labels:?}");
        labels.sort_by(|a, b| a.0.total_cmp(&b.0));
        for w in labels.windows(2) {
            let room = 3.0 * (w[0].1.len() + w[1].1.len()) as f64;
            assert!(
                w[1].0 - w[0].0 >= room,
                "{:?} and {:?} overlap ({} px apart, {room} needed)",
                w[0].1,
                w[1].1,
                w[1].0 - w[0].0
            );
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The polylines of an SVG as `(stroke colour, points)`.
fn polylines(svg: &str) -> Vec<(String, Vec<(f64, f64)>)> {
    svg.split("<polyline ")
        .skip(1)
        .map(|p| {
            let elem = &p[..p.find("/>").unwrap()];
            let attr = |name: &str| {
                elem.split(&format!("{name}=\""))
                    .nth(1)
                    .and_then(|s| s.split('"').next())
                    .unwrap_or("")
                    .to_string()
            };
            let points = attr("points")
                .split_whitespace()
                .map(|xy| {
                    let (x, y) = xy.split_once(',').unwrap();
                    (x.parse().unwrap(), y.parse().unwrap())
                })
                .collect();
            (attr("stroke"), points)
        })
        .collect()
}

/// The time plots draw each estimator's data: one line in its colour with one
/// point per filter step, its times increasing, inside the axes (the other
/// line in its colour is its two-point legend key; the black ones are axes and
/// ticks). (Before, the check counted `<polyline>`s, which the 17 axis and tick
/// lines of every plot satisfy with no data at all.)
#[test]
fn time_plots_draw_one_line_per_estimator_with_a_point_per_step() {
    let (exp, dir, _) = kick_plots(3, "lines");
    let steps = exp.steps as usize;
    // (naive-diff's covariance is what differencing implies, so it has an
    // ANEES line too: docs/estimators.md.)
    for file in ["anees_kick.svg", "omega_error_kick.svg"] {
        let svg = std::fs::read_to_string(dir.join(file)).unwrap();
        let lines = polylines(&svg);
        // The axes: the y axis is the black vertical line from the top, the x
        // axis the black horizontal one at its foot.
        let black: Vec<&Vec<(f64, f64)>> = lines
            .iter()
            .filter(|(c, p)| c == "#000000" && p.len() == 2)
            .map(|(_, p)| p)
            .collect();
        let y_axis = black
            .iter()
            .find(|p| p[0].0 == p[1].0 && (p[1].1 - p[0].1).abs() > 100.0)
            .unwrap_or_else(|| panic!("{file}: no y axis"));
        let x_axis = black
            .iter()
            .find(|p| p[0].1 == p[1].1 && (p[1].0 - p[0].0).abs() > 100.0)
            .unwrap_or_else(|| panic!("{file}: no x axis"));
        let (x_lo, x_hi) = (x_axis[0].0.min(x_axis[1].0), x_axis[0].0.max(x_axis[1].0));
        let (y_lo, y_hi) = (y_axis[0].1.min(y_axis[1].1), y_axis[0].1.max(y_axis[1].1));
        for (i, spec) in exp.estimators.iter().enumerate() {
            let [r, g, b] = estlab_sim::style::estimator_color(i);
            let colour = format!("#{r:02X}{g:02X}{b:02X}");
            let mine: Vec<&Vec<(f64, f64)>> = lines
                .iter()
                .filter(|(c, _)| *c == colour)
                .map(|(_, p)| p)
                .collect();
            let data: Vec<&&Vec<(f64, f64)>> = mine.iter().filter(|p| p.len() > 2).collect();
            assert_eq!(
                data.len(),
                1,
                "{file}: {} has {} data lines",
                spec.label,
                data.len()
            );
            let line = data[0];
            assert_eq!(
                line.len(),
                steps,
                "{file}: {}'s line has {} points for {steps} steps",
                spec.label,
                line.len()
            );
            assert!(
                line.windows(2).all(|w| w[1].0 >= w[0].0),
                "{file}: {}'s times do not increase",
                spec.label
            );
            for &(x, y) in line.iter() {
                assert!(
                    (x_lo - 1.0..=x_hi + 1.0).contains(&x)
                        && (y_lo - 1.0..=y_hi + 1.0).contains(&y),
                    "{file}: {}'s point ({x}, {y}) lies outside the axes [{x_lo}, {x_hi}] × [{y_lo}, {y_hi}]",
                    spec.label
                );
            }
            // Spread over the axis: the first point at its left, the last at its right.
            assert!(
                line[0].0 - x_lo < 5.0 && x_hi - line[steps - 1].0 < 5.0,
                "{file}: {} does not span the run",
                spec.label
            );
            // And its legend key: one two-point line in the same colour.
            assert_eq!(
                mine.len() - data.len(),
                1,
                "{file}: {}'s legend key",
                spec.label
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
