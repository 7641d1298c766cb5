//! The tables against what `data/README.md` says they hold, and their χ² band
//! columns and in-band shares against an independent computation.
//!
//! Columns: the README's row for `metrics.parquet` and `consistency.parquet`
//! and its `summary.csv` section are parsed (every backticked name, with
//! `<s>`, `<focus>`, `<upright>`, `<input>` and `<metric>` expanded for the
//! plant and the window suffixes `_pre`, `_post`, `_rest` applied), and must be
//! exactly the frames' columns: a column added, renamed or dropped without the
//! README, or the README naming one that is not there, fails.

mod common;
use common::manifest_dir;
use estlab_sim::{Registry, config, simulate_run};
use estlab_tables::collect::Collector;
use estlab_tables::summary;
use polars_core::prelude::*;
use std::collections::BTreeSet;

fn readme() -> String {
    std::fs::read_to_string(manifest_dir().join("../../data/README.md")).unwrap()
}

/// The backticked names of `text`, split at commas, placeholders expanded.
fn documented(text: &str, exp: &config::Experiment) -> BTreeSet<String> {
    let l = exp.layout();
    let states: Vec<&str> = l.states.iter().map(|s| s.name).collect();
    let metrics: Vec<String> = summary::metric_defs(exp)
        .into_iter()
        .map(|m| m.name)
        .collect();
    let mut out: Vec<String> = Vec::new();
    // The names the last window suffix applies to.
    let mut last: Vec<String> = Vec::new();
    for (i, chunk) in text.split('`').enumerate() {
        if i % 2 == 0 {
            continue;
        }
        for tok in chunk.split(',').map(str::trim).filter(|t| !t.is_empty()) {
            if let Some(sfx) = tok.strip_prefix('_') {
                // `_post` after `x_pre`: x_post; after `rmse_<s>`: rmse_<s>_post.
                let names: Vec<String> = last
                    .iter()
                    .map(|n| match n.strip_suffix("_pre") {
                        Some(stem) => format!("{stem}_{sfx}"),
                        None => format!("{n}_{sfx}"),
                    })
                    .collect();
                out.extend(names);
                continue;
            }
            let mut names = vec![tok.to_string()];
            let expand = |names: Vec<String>, key: &str, with: &[String]| -> Vec<String> {
                names
                    .into_iter()
                    .flat_map(|n| {
                        if n.contains(key) {
                            with.iter().map(|w| n.replace(key, w)).collect()
                        } else {
                            vec![n]
                        }
                    })
                    .collect()
            };
            let s: Vec<String> = states.iter().map(|s| s.to_string()).collect();
            names = expand(names, "<s>", &s);
            names = expand(names, "<focus>", &[l.states[l.focus].name.to_string()]);
            names = expand(names, "<upright>", &[l.states[l.upright].name.to_string()]);
            names = expand(names, "<input>", &[l.inputs[0].name.to_string()]);
            names = expand(names, "<metric>", &metrics);
            if tok.ends_with("_pre") || tok.contains("<s>") {
                if !last.iter().any(|n| n.ends_with("_pre")) || !tok.ends_with("_pre") {
                    last.clear();
                }
                last.extend(names.iter().cloned());
            }
            out.extend(names);
        }
    }
    out.into_iter().collect()
}

/// The README's table row for `file` (its columns cell).
fn row<'a>(readme: &'a str, file: &str) -> &'a str {
    let line = readme
        .lines()
        .find(|l| l.starts_with(&format!("| `<exp>/{file}`")))
        .unwrap_or_else(|| panic!("data/README.md has no row for {file}"));
    line.rsplit('|').nth(1).unwrap()
}

fn columns(df: &DataFrame) -> BTreeSet<String> {
    df.get_column_names()
        .into_iter()
        .map(|c| c.to_string())
        .collect()
}

fn kick(runs: u64) -> (config::Experiment, Collector) {
    let path = manifest_dir().join("../../experiments/kick.yaml");
    let mut exp = config::load(&path, &Registry::builtin()).unwrap();
    exp.runs = runs;
    let mut c = Collector::new(&exp);
    for run in 0..exp.runs {
        c.add(&exp, &simulate_run(&exp, run));
    }
    (exp, c)
}

#[test]
fn the_tables_hold_the_columns_data_readme_documents() {
    let (exp, c) = kick(4);
    let t = summary::tables(&exp, &c);
    let text = readme();
    let metrics = summary::metrics_frame(&exp, &c).unwrap();
    assert_eq!(
        columns(&metrics),
        documented(row(&text, "metrics.parquet"), &exp),
        "metrics.parquet against data/README.md"
    );
    let cons = summary::consistency_frame(&exp, &c).unwrap();
    assert_eq!(
        columns(&cons),
        documented(row(&text, "consistency.parquet"), &exp),
        "consistency.parquet against data/README.md"
    );
    let section = text
        .split("## reports/<exp>/summary.csv")
        .nth(1)
        .and_then(|s| s.split("`paired.csv`").next())
        .expect("data/README.md describes summary.csv");
    let sum = summary::summary_frame(&exp, &t).unwrap();
    assert_eq!(
        columns(&sum),
        documented(section, &exp),
        "summary.csv against data/README.md"
    );
}

/// `P(χ²_k ≤ x)` for even `k`, in closed form: `1 − e^{−x/2} Σ_{i<k/2} (x/2)^i / i!`.
fn chi2_cdf_even(k: usize, x: f64) -> f64 {
    let h = x / 2.0;
    let (mut term, mut sum) = (1.0, 1.0);
    for i in 1..k / 2 {
        term *= h / i as f64;
        sum += term;
    }
    1.0 - (-h).exp() * sum
}

/// The quantile by bisection on the closed-form CDF.
fn chi2_quantile_even(k: usize, p: f64) -> f64 {
    let (mut lo, mut hi) = (0.0, 10.0 * k as f64 + 100.0);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if chi2_cdf_even(k, mid) < p {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// The `estimator` column.
fn estimators(df: &DataFrame) -> Vec<String> {
    df.column("estimator")
        .unwrap()
        .str()
        .unwrap()
        .iter()
        .map(|v| v.unwrap().to_string())
        .collect()
}

fn floats(df: &DataFrame, name: &str) -> Vec<Option<f64>> {
    df.column(name)
        .unwrap_or_else(|e| panic!("{name}: {e}"))
        .cast(&DataType::Float64)
        .unwrap()
        .f64()
        .unwrap()
        .iter()
        .collect()
}

/// The band columns are the two-sided 95 % band of `χ²_{R·n}/R` (ANEES, n = 2
/// states, R = 4 runs) and of `χ²_{R·m}/R` (ANIS, m = 1 reading, on update
/// steps); `summary.csv`'s in-band shares are the shares of steps inside them,
/// over the run and per window (the kick at step 300).
#[test]
fn band_columns_and_in_band_shares_are_the_chi2_band_and_its_share() {
    let (exp, c) = kick(4);
    let t = summary::tables(&exp, &c);
    let r = exp.runs as f64;
    let (nl, nh) = (
        chi2_quantile_even(8, 0.025) / r,
        chi2_quantile_even(8, 0.975) / r,
    );
    let (il, ih) = (
        chi2_quantile_even(4, 0.025) / r,
        chi2_quantile_even(4, 0.975) / r,
    );
    let cons = summary::consistency_frame(&exp, &c).unwrap();
    let est = estimators(&cons);
    let col = |n: &str| floats(&cons, n);
    let (anees, alo, ahi) = (col("anees"), col("anees_band_lo"), col("anees_band_hi"));
    let (anis, ilo, ihi) = (col("anis"), col("anis_band_lo"), col("anis_band_hi"));
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b;
    for i in 0..est.len() {
        assert!(
            close(alo[i].unwrap(), nl) && close(ahi[i].unwrap(), nh),
            "row {i}: ANEES band"
        );
        // One reading per update here, so every step's band is the m = 1
        // band (a step without readings carries the common band, to draw).
        assert!(
            close(ilo[i].unwrap(), il) && close(ihi[i].unwrap(), ih),
            "row {i}: ANIS band {:?} {:?} vs {il} {ih}",
            ilo[i],
            ihi[i]
        );
    }
    let sum = summary::summary_frame(&exp, &t).unwrap();
    let sum_est = estimators(&sum);
    let share = |v: &[Option<f64>], lo: f64, hi: f64, rows: &[usize]| {
        let vals: Vec<f64> = rows.iter().filter_map(|&i| v[i]).collect();
        vals.iter().filter(|x| **x >= lo && **x <= hi).count() as f64 / vals.len() as f64
    };
    for (j, e) in sum_est.iter().enumerate() {
        let rows: Vec<usize> = (0..est.len()).filter(|&i| est[i] == *e).collect();
        assert_eq!(rows.len(), exp.steps as usize);
        let windows: [(&str, Vec<usize>); 4] = [
            ("_share", rows.clone()),
            ("_pre", rows[..300].to_vec()),
            ("_post", rows[300..350].to_vec()),
            ("_rest", rows[350..].to_vec()),
        ];
        for (w, r) in &windows {
            for (stat, v, lo, hi) in [("anees", &anees, nl, nh), ("anis", &anis, il, ih)] {
                let name = format!("{stat}_in_band{w}");
                let got = floats(&sum, &name)[j].unwrap();
                let want = share(v, lo, hi, r);
                assert!((got - want).abs() < 1e-12, "{e} {name}: {got} vs {want}");
            }
        }
        let band = |n: &str| floats(&sum, n)[j].unwrap();
        assert!(close(band("anees_band_lo"), nl) && close(band("anees_band_hi"), nh));
        assert!(close(band("anis_band_lo"), il) && close(band("anis_band_hi"), ih));
    }
}
