//! The published Lorenz tables, reproduced: `experiments/lorenz63.yaml` and
//! `lorenz96.yaml` as shipped (100 runs, seeds 2026–2125), each estimator's
//! `rmse_state_a` against the value DAPPER's model files publish.
//!
//! The rule of summary.md's "Against the published values": the mean plus its
//! 95 % CI half-width at most 1.1× the published value. Six of the eight
//! settings meet it. Two do not, for a reason reports/bench/README.md measures
//! beside DAPPER on 100 seeds: the particle filter on Lorenz-63 and the N = 24
//! square-root EnKF on Lorenz-96 lose the trajectory in a few runs, in DAPPER
//! 1.7.1 as in estlab, and those runs take the mean far above the published
//! value, DAPPER's too. Their typical run is the published value: the median's
//! distribution-free 95 % interval is within 1.1× of it. Those two are asserted
//! as what they are, so that a change to either shows here.

mod common;
use common::manifest_dir;
use estlab_sim::{Outcome, Registry, config, simulate_run};
use estlab_tables::collect::Collector;
use estlab_tables::summary;
use rayon::prelude::*;

fn run(name: &str) -> (config::Experiment, Collector, summary::Tables) {
    let path = manifest_dir().join(format!("../../experiments/{name}.yaml"));
    let exp = config::load(&path, &Registry::builtin()).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(exp.runs, 100);
    // Eight runs at a time, in parallel, collected in run order: a run's trace
    // holds every step's covariance (tens of MB on Lorenz-96), so not all 100.
    let mut c = Collector::new(&exp);
    let runs: Vec<u64> = (0..exp.runs).collect();
    for batch in runs.chunks(8) {
        let traces: Vec<_> = batch.par_iter().map(|&r| simulate_run(&exp, r)).collect();
        for t in &traces {
            c.add(&exp, t);
        }
    }
    let t = summary::tables(&exp, &c);
    (exp, c, t)
}

/// Per-run `rmse_state_a` of `label`, completed runs only, sorted (every one
/// finite: a completed run has an analysis error).
fn per_run(exp: &config::Experiment, c: &Collector, label: &str) -> Vec<f64> {
    let e = exp
        .estimators
        .iter()
        .position(|s| s.label == label)
        .unwrap();
    let col = summary::metric_defs(exp)
        .iter()
        .position(|d| d.name == "rmse_state_a")
        .unwrap();
    let mut v: Vec<f64> = c
        .rows
        .iter()
        .filter(|r| r.estimator == e && r.outcome == Outcome::Completed)
        .map(|r| r.metrics.values[col])
        .collect();
    assert!(v.iter().all(|x| x.is_finite()), "{label}: {v:?}");
    v.sort_by(f64::total_cmp);
    v
}

/// The median of sorted `v` and its 95 % order-statistic interval, with the
/// binomial tail summed here term by term (independent of the tables' statrs).
fn median_interval(v: &[f64]) -> (f64, f64, f64) {
    let n = v.len();
    assert!(n >= 6, "{n} runs are too few for a 95 % interval");
    let median = if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    };
    // P(B ≤ k) for B ~ Binomial(n, ½), from log C(n, k).
    let ln_choose = |k: usize| -> f64 {
        (1..=k)
            .map(|i| ((n + 1 - i) as f64).ln() - (i as f64).ln())
            .sum()
    };
    let mut tail = 0.0;
    let mut j = 0;
    while j < n / 2 {
        tail += (ln_choose(j) - n as f64 * 2f64.ln()).exp();
        if tail > 0.025 {
            break;
        }
        j += 1;
    }
    (median, v[j - 1], v[n - j])
}

struct Expect<'a> {
    /// Reproduced by the mean's rule.
    by_mean: &'a [&'a str],
    /// Not by the mean, but by the median's upper end; at most this many
    /// runs above twice the published value, and this many completed.
    by_median: &'a [(&'a str, usize, usize)],
}

fn check(name: &str, want: Expect<'_>) {
    let (exp, c, t) = run(name);
    let published = exp.published.clone().expect("a published table");
    let section = summary::published_section(&exp, &c, &t);
    let mut seen = 0;
    for (e, value) in &published.values {
        let label = exp.estimators[*e].label.as_str();
        let row = t.summary.iter().find(|r| r.estimator == label).unwrap();
        let i = row.names.iter().position(|n| n == "rmse_state_a").unwrap();
        let m = row.metrics[i];
        let upper = m.mean + m.half_width;
        let v = per_run(&exp, &c, label);
        let (median, lo, hi) = median_interval(&v);
        // summary.md prints the same median and interval.
        let shown = format!(
            "{} [{}, {}]",
            summary::num(median),
            summary::num(lo),
            summary::num(hi)
        );
        let line = section
            .lines()
            .find(|l| l.starts_with(&format!("| `{label}` |")))
            .unwrap_or_else(|| panic!("{name}: no row for {label}:\n{section}"));
        assert!(
            line.contains(&format!("| {shown} |")),
            "{name}: {label}'s median {shown} is not in its row: {line}"
        );
        let far = v.iter().filter(|x| **x > 2.0 * value).count();
        if want.by_mean.contains(&label) {
            seen += 1;
            assert_eq!(row.completed, 100, "{name}: {label} lost runs");
            assert!(
                upper <= summary::REPRODUCED_WITHIN * value,
                "{name}: {label} {} ± {} against the published {value}",
                m.mean,
                m.half_width
            );
            assert!(hi <= summary::REPRODUCED_WITHIN * value, "{name}: {label}");
        } else if let Some((_, most_far, least_done)) =
            want.by_median.iter().find(|(l, ..)| *l == label)
        {
            seen += 1;
            assert!(
                upper > summary::REPRODUCED_WITHIN * value,
                "{name}: {label} is reproduced on its mean now ({} ± {}): say so in the docs",
                m.mean,
                m.half_width
            );
            assert!(
                hi <= summary::REPRODUCED_WITHIN * value,
                "{name}: {label}'s median {median} [{lo}, {hi}] against {value}"
            );
            assert!(
                far <= *most_far,
                "{name}: {label} far off in {far} runs: {v:?}"
            );
            assert!(
                row.completed >= *least_done,
                "{name}: {label} {}",
                row.completed
            );
        }
    }
    assert_eq!(seen, want.by_mean.len() + want.by_median.len());
    // The plain EKF breaks on both (no process noise: its covariance loses
    // positive definiteness); its square-root form is the table's EKF. This
    // backs what README.md and docs/estimators.md say: a change that lets
    // ekf-analytic run here must say so there too.
    let ekf = exp
        .estimators
        .iter()
        .position(|s| s.label == "ekf-analytic")
        .unwrap();
    assert!(
        c.rows
            .iter()
            .filter(|r| r.estimator == ekf)
            .all(|r| r.outcome != Outcome::Completed),
        "{name}: ekf-analytic completed a run"
    );
}

#[test]
fn lorenz63_reproduces_sakov_2012() {
    check(
        "lorenz63",
        Expect {
            by_mean: &["sr-ekf", "etkf", "enkf"],
            by_median: &[("pf", 6, 95)],
        },
    );
}

#[test]
fn lorenz96_reproduces_sakov_oke_2008_and_the_letkf() {
    check(
        "lorenz96",
        Expect {
            by_mean: &["sr-ekf", "enkf", "letkf"],
            by_median: &[("etkf", 6, 100)],
        },
    );
}
