//! A second, independent aggregation: polars group-bys over the per-run and
//! per-step frames must give what the tables' fixed-order Rust sums give, to
//! ≤ 1e-12 relative. (The tables keep the Rust sums because their order, and so
//! every bit of the result, does not depend on the thread count or on how polars
//! partitions a group-by; ARCHITECTURE.md, "Why each dependency is there".)

use estlab_sim::{Registry, config, simulate_run};
use estlab_tables::collect::Collector;
use estlab_tables::{runs, summary};
use polars::prelude::*;

fn manifest_dir() -> std::path::PathBuf {
    std::env::var_os("CARGO_MANIFEST_DIR")
        .map_or_else(|| env!("CARGO_MANIFEST_DIR").into(), Into::into)
}

fn experiment(name: &str, runs: u64) -> config::Experiment {
    let path = manifest_dir().join(format!("../../experiments/{name}.yaml"));
    let text = std::fs::read_to_string(path).unwrap();
    let text = text.replace("runs: 100", &format!("runs: {runs}"));
    let exp = config::parse(name, &text, &Registry::builtin()).unwrap_or_else(|e| panic!("{e:?}"));
    assert_eq!(exp.runs, runs);
    exp
}

fn close(a: f64, b: f64) -> bool {
    (a.is_nan() && b.is_nan()) || (a - b).abs() <= 1e-12 * b.abs().max(1e-300)
}

fn floats(df: &DataFrame, name: &str) -> Vec<f64> {
    df.column(name)
        .unwrap_or_else(|e| panic!("{name}: {e}"))
        .cast(&DataType::Float64)
        .unwrap()
        .f64()
        .unwrap()
        .iter()
        .map(|v| v.unwrap_or(f64::NAN))
        .collect()
}

fn strings(df: &DataFrame, name: &str) -> Vec<String> {
    df.column(name)
        .unwrap()
        .str()
        .unwrap()
        .iter()
        .map(|v| v.unwrap_or("").to_string())
        .collect()
}

/// `summary.csv`'s per-metric means equal a polars group-by mean over the
/// completed runs of `metrics.parquet`.
fn summary_means_equal_a_polars_group_by(name: &str, runs: u64) {
    let exp = experiment(name, runs);
    let mut c = Collector::new(&exp);
    for run in 0..exp.runs {
        c.add(&exp, &simulate_run(&exp, run));
    }
    let t = summary::tables(&exp, &c);
    let sum = summary::summary_frame(&exp, &t).unwrap();
    let metrics = summary::metrics_frame(&exp, &c).unwrap();
    let names: Vec<String> = summary::metric_defs(&exp)
        .into_iter()
        .map(|m| m.name)
        .collect();
    // Non-finite per-run values are left out of a mean, as `mean_ci` does.
    let aggs: Vec<Expr> = names
        .iter()
        .map(|m| {
            let v = col(m.as_str()).cast(DataType::Float64);
            v.clone().filter(v.is_not_nan()).mean().alias(m.as_str())
        })
        .collect();
    let by = metrics
        .lazy()
        .filter(col("status").eq(lit("completed")))
        .group_by_stable([col("scenario"), col("estimator")])
        .agg(aggs)
        .collect()
        .unwrap();
    let (bs, be) = (strings(&by, "scenario"), strings(&by, "estimator"));
    let (ss, se) = (strings(&sum, "scenario"), strings(&sum, "estimator"));
    let mut compared = 0;
    for m in &names {
        let (a, b) = (floats(&by, m), floats(&sum, m));
        for i in 0..by.height() {
            let j = (0..sum.height())
                .find(|&j| ss[j] == bs[i] && se[j] == be[i])
                .unwrap();
            assert!(
                close(a[i], b[j]),
                "{name}: {m} of ({}, {}): polars {} vs tables {}",
                bs[i],
                be[i],
                a[i],
                b[j]
            );
            compared += 1;
        }
    }
    assert!(compared >= names.len() * exp.estimators.len());
}

#[test]
fn kick_summary_means_equal_a_polars_group_by() {
    summary_means_equal_a_polars_group_by("kick", 30);
}

#[test]
fn large_kick_summary_means_equal_a_polars_group_by() {
    // 6 to 8 of the 30 runs fall here, so the group-by's `completed` filter matters.
    summary_means_equal_a_polars_group_by("large-kick", 30);
}

#[test]
fn per_step_anees_and_rmse_equal_a_polars_group_by_over_runs_parquet() {
    let exp = experiment("kick", 20);
    let mut c = Collector::new(&exp);
    let mut frames = Vec::new();
    for run in 0..exp.runs {
        let out = simulate_run(&exp, run);
        frames.push(runs::frame(&exp, &out).unwrap().lazy());
        c.add(&exp, &out);
    }
    let rows = concat(frames, UnionArgs::default()).unwrap();
    let by = rows
        .with_columns([
            (col("theta_hat") - col("theta_true"))
                .pow(2)
                .alias("se_theta"),
            (col("omega_hat") - col("omega_true"))
                .pow(2)
                .alias("se_omega"),
        ])
        .group_by_stable([col("scenario"), col("estimator"), col("step")])
        .agg([
            col("nees").mean().alias("anees"),
            col("se_theta").mean().sqrt().alias("rmse_theta"),
            col("se_omega").mean().sqrt().alias("rmse_omega"),
        ])
        .collect()
        .unwrap();
    let cons = summary::consistency_frame(&exp, &c).unwrap();
    assert_eq!(by.height(), cons.height());
    for name in ["anees", "rmse_theta", "rmse_omega"] {
        let (a, b) = (floats(&by, name), floats(&cons, name));
        for (k, (x, y)) in a.iter().zip(&b).enumerate() {
            assert!(close(*x, *y), "{name} row {k}: polars {x} vs tables {y}");
        }
    }
}
