//! What the plots show, read back from their SVG: every bar of the RMSE plot is
//! labelled once, under its own bar; tick labels are short numbers, not
//! `0.6000000000000001`; the χ² band is shaded; coinciding lines say which is
//! under which. (Each failed before: the bar chart labelled two of four bars
//! at plotters' "nice" tick positions, ticks printed raw f64s, the band was two
//! lines, and the EKF lines hid under the UKF's unannounced.)

use estlab_sim::{Registry, config, simulate_run};
use estlab_tables::collect::Collector;
use estlab_tables::{plots, summary};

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
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../experiments/kick.yaml");
    let mut exp = config::load(&path, &Registry::builtin()).unwrap();
    exp.runs = 6;
    let mut c = Collector::new(&exp);
    for run in 0..exp.runs {
        c.add(&exp, &simulate_run(&exp, run));
    }
    let t = summary::tables(&exp, &c);
    let dir = std::env::temp_dir().join(format!("estlab-plots-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let files = plots::draw_all(&exp, &c, &t, |name| Ok(dir.join(name))).unwrap();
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
