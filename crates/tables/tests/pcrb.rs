//! The posterior Cramér–Rao bound in the shipped experiments' tables: no
//! estimator's RMSE is below it beyond noise, the EKF comes close to it on
//! the pendulum, and summary.md says so.

mod common;
use common::manifest_dir;
use estlab_sim::{Registry, config, simulate_run};
use estlab_tables::collect::Collector;
use estlab_tables::summary;

fn run(name: &str) -> (config::Experiment, Collector, summary::Tables) {
    let path = manifest_dir().join(format!("../../experiments/{name}.yaml"));
    let exp = config::load(&path, &Registry::builtin()).unwrap_or_else(|e| panic!("{e}"));
    let mut c = Collector::new(&exp);
    for r in 0..exp.runs {
        c.add(&exp, &simulate_run(&exp, r));
    }
    let t = summary::tables(&exp, &c);
    (exp, c, t)
}

fn index(exp: &config::Experiment, label: &str) -> usize {
    exp.estimators
        .iter()
        .position(|e| e.label == label)
        .unwrap()
}

/// `nominal` (100 runs): the EKF's RMSE ω is at least the bound within its
/// 95 % CI, and within 10 % of it; so are θ's. Naive differencing, which
/// throws the model away, is far above it.
#[test]
fn on_nominal_the_ekf_is_at_the_bound_and_not_below_it() {
    let (exp, c, t) = run("nominal");
    let ekf = index(&exp, "ekf-analytic");
    for state in ["theta", "omega"] {
        let r = summary::bound_ratio(&exp, &c, 0, ekf, state, "");
        assert_eq!(r.n, exp.runs as usize);
        assert!(r.hi() >= 1.0, "{state}: RMSE ÷ bound {r:?} below 1");
        assert!(r.mean <= 1.1, "{state}: RMSE ÷ bound {r:?}");
    }
    let naive = index(&exp, "naive-diff");
    let r = summary::bound_ratio(&exp, &c, 0, naive, "omega", "");
    assert!(r.lo() > 3.0, "naive-diff ω: {r:?}");
    // The bound is in summary.csv's frame, per estimator and window.
    let row = &t.summary[ekf];
    assert!(row.mean("pcrb_omega") > 0.0 && row.mean("pcrb_theta") > 0.0);
    let md = summary::summary_markdown(&exp, &c, &t, "estlab experiment nominal", &[]);
    assert!(md.contains("### Against the Cramér–Rao bound"), "{md}");
    assert!(md.contains("no estimator can do much better here"), "{md}");
}

/// `kick`: before the kick every model-based filter is at the bound within
/// its CI; over the whole run, with the kick the bound knows nothing of,
/// the RMSE ω is well above it. The verdict names the window.
#[test]
fn on_the_kick_the_bound_holds_before_it_and_is_far_after() {
    let (exp, c, t) = run("kick");
    for label in ["ekf-analytic", "ukf"] {
        let e = index(&exp, label);
        let pre = summary::bound_ratio(&exp, &c, 0, e, "omega", "_pre");
        assert!(
            pre.hi() >= 1.0 && pre.mean <= 1.1,
            "{label} before: {pre:?}"
        );
        let all = summary::bound_ratio(&exp, &c, 0, e, "omega", "");
        assert!(all.lo() > 1.5, "{label} over the run: {all:?}");
    }
    let v = summary::verdict(&exp, &c, &t);
    assert!(v.contains("on ω before the disturbance (t < 6 s)"), "{v}");
}
