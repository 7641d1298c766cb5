//! The published Lorenz tables, reproduced: `experiments/lorenz63.yaml` and
//! `lorenz96.yaml` as shipped (10 runs, seeds 2026–2035), each estimator's
//! `rmse_state_a` against the value DAPPER's model files publish.
//!
//! The rule of summary.md's "Against the published values": the mean plus its
//! 95 % CI half-width at most 1.1× the published value. Six of the eight
//! settings meet it. The square-root EnKF (`etkf`) does not, for reasons
//! reports/bench/README.md measures beside DAPPER: on Lorenz-63 its mean is
//! within 1.1× but one run of ten (0.94) widens the CI; on Lorenz-96 (N = 24)
//! one run of ten loses the trajectory, as DAPPER's own runs do on some seeds,
//! and the other nine are within 1.1× of 0.18 on their median. Those are
//! asserted as what they are, so that a change to either shows here.

mod common;
use common::manifest_dir;
use estlab_sim::{Outcome, Registry, config, simulate_run};
use estlab_tables::collect::Collector;
use estlab_tables::summary;

fn run(name: &str) -> (config::Experiment, Collector, summary::Tables) {
    let path = manifest_dir().join(format!("../../experiments/{name}.yaml"));
    let exp = config::load(&path, &Registry::builtin()).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(exp.runs, 10);
    let mut c = Collector::new(&exp);
    for r in 0..exp.runs {
        c.add(&exp, &simulate_run(&exp, r));
    }
    let t = summary::tables(&exp, &c);
    (exp, c, t)
}

/// Per-run `rmse_state_a` of `label`, completed runs only.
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
    c.rows
        .iter()
        .filter(|r| r.estimator == e && r.outcome == Outcome::Completed)
        .map(|r| r.metrics.values[col])
        .collect()
}

fn check(name: &str, reproduced: &[&str]) -> (config::Experiment, Collector) {
    let (exp, c, t) = run(name);
    let published = exp.published.clone().expect("a published table");
    for (e, value) in &published.values {
        let label = &exp.estimators[*e].label;
        let row = t.summary.iter().find(|r| &r.estimator == label).unwrap();
        assert_eq!(row.completed, 10, "{name}: {label} lost runs");
        let i = row.names.iter().position(|n| n == "rmse_state_a").unwrap();
        let m = row.metrics[i];
        let upper = m.mean + m.half_width;
        if reproduced.contains(&label.as_str()) {
            assert!(
                upper <= summary::REPRODUCED_WITHIN * value,
                "{name}: {label} {} ± {} against the published {value}",
                m.mean,
                m.half_width
            );
        }
    }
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
    (exp, c)
}

#[test]
fn lorenz63_reproduces_sakov_2012() {
    let (exp, c) = check("lorenz63", &["sr-ekf", "enkf", "pf"]);
    let v = per_run(&exp, &c, "etkf");
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    assert!(mean <= 1.1 * 0.60, "etkf's mean {mean}");
}

#[test]
fn lorenz96_reproduces_sakov_oke_2008_and_the_letkf() {
    let (exp, c) = check("lorenz96", &["sr-ekf", "enkf", "letkf"]);
    let mut v = per_run(&exp, &c, "etkf");
    v.sort_by(f64::total_cmp);
    let lost = v.iter().filter(|x| **x > 2.0 * 0.18).count();
    assert!(lost <= 1, "etkf lost {lost} of 10: {v:?}");
    assert!(v[4] <= 1.1 * 0.18, "etkf's median {}: {v:?}", v[4]);
}
