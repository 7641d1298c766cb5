//! A second, independent aggregation: polars (eager) group-bys over the per-run and
//! per-step frames must give what the tables' fixed-order Rust sums give, to
//! ≤ 1e-12 relative. (The tables keep the Rust sums because their order, and so
//! every bit of the result, does not depend on the thread count or on how polars
//! partitions a group-by; ARCHITECTURE.md, "Why each dependency is there".)

mod common;
use common::manifest_dir;
use estlab_sim::{Registry, config, simulate_run};
use estlab_tables::collect::Collector;
use estlab_tables::{runs, summary};
use polars_core::prelude::*;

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

/// The mean of each of `values` per group of `keys`, groups in the order of
/// their first row, named as the value columns. Polars' eager group-by
/// (`GroupBy::mean`, deprecated in favour of its lazy engine, which estlab
/// does not build) is a grouped mean all the same, and independent of the
/// tables' sums.
fn group_means(df: DataFrame, keys: &[&str], values: &[String]) -> DataFrame {
    #[allow(deprecated)]
    let mut by = df
        .group_by_stable(keys.iter().copied())
        .unwrap()
        .select(values.iter().map(String::as_str))
        .mean()
        .unwrap();
    for v in values {
        by.rename(&format!("{v}_mean"), v.as_str().into()).unwrap();
    }
    by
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
    // Non-finite per-run values are left out of a mean, as `mean_ci` does:
    // they become nulls, which polars' mean skips.
    let completed = metrics
        .column("status")
        .unwrap()
        .str()
        .unwrap()
        .equal("completed");
    let completed = metrics.filter(&completed).unwrap();
    let mut cols = vec![
        completed.column("scenario").unwrap().clone(),
        completed.column("estimator").unwrap().clone(),
    ];
    for m in &names {
        let v: Float64Chunked = floats(&completed, m)
            .into_iter()
            .map(|v| Some(v).filter(|v| !v.is_nan()))
            .collect();
        cols.push(v.with_name(m.as_str().into()).into_column());
    }
    let by = group_means(
        DataFrame::new_infer_height(cols).unwrap(),
        &["scenario", "estimator"],
        &names,
    );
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
        frames.push(runs::frame(&exp, &out).unwrap());
        c.add(&exp, &out);
    }
    let mut rows = frames.remove(0);
    for f in &frames {
        rows.vstack_mut(f).unwrap();
    }
    let squared_error = |hat: &str, truth: &str| {
        let e = (rows.column(hat).unwrap().as_materialized_series()
            - rows.column(truth).unwrap().as_materialized_series())
        .unwrap();
        (&e * &e).unwrap()
    };
    let (se_theta, se_omega) = (
        squared_error("theta_hat", "theta_true"),
        squared_error("omega_hat", "omega_true"),
    );
    rows.with_column(se_theta.with_name("se_theta".into()).into_column())
        .unwrap();
    rows.with_column(se_omega.with_name("se_omega".into()).into_column())
        .unwrap();
    let mut by = group_means(
        rows,
        &["scenario", "estimator", "step"],
        &["nees", "se_theta", "se_omega"].map(String::from),
    );
    by.rename("nees", "anees".into()).unwrap();
    for (se, rmse) in [("se_theta", "rmse_theta"), ("se_omega", "rmse_omega")] {
        let v: Float64Chunked = floats(&by, se)
            .into_iter()
            .map(|v| Some(v.sqrt()))
            .collect();
        by.with_column(v.with_name(rmse.into()).into_column())
            .unwrap();
    }
    let cons = summary::consistency_frame(&exp, &c).unwrap();
    assert_eq!(by.height(), cons.height());
    for name in ["anees", "rmse_theta", "rmse_omega"] {
        let (a, b) = (floats(&by, name), floats(&cons, name));
        for (k, (x, y)) in a.iter().zip(&b).enumerate() {
            assert!(close(*x, *y), "{name} row {k}: polars {x} vs tables {y}");
        }
    }
}
