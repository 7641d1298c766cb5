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

/// The pooled ratio `√(Σ rmse² / Σ pcrb²)` and its jackknife interval, by
/// hand for three runs: R = √(14/6); leave-one-out ratios √(10/5), √(5/2),
/// √(13/5); pseudo-values 3R − 2R₋ᵢ, whose t₂ interval's half width is
/// t₂(0.975)·sd/√3.
#[test]
fn the_pooled_ratio_and_its_jackknife_interval_by_hand() {
    let r = summary::pooled_ratio(&[(4.0, 1.0), (9.0, 4.0), (1.0, 1.0)]);
    let big = (14.0f64 / 6.0).sqrt();
    assert!((r.mean - big).abs() < 1e-15);
    let pseudo: Vec<f64> = [10.0f64 / 5.0, 5.0 / 2.0, 13.0 / 5.0]
        .iter()
        .map(|v| 3.0 * big - 2.0 * v.sqrt())
        .collect();
    let m = pseudo.iter().sum::<f64>() / 3.0;
    let sd = (pseudo.iter().map(|p| (p - m).powi(2)).sum::<f64>() / 2.0).sqrt();
    let half = 4.302_652_729_911_275 * sd / 3.0f64.sqrt();
    assert!(
        (r.half_width - half).abs() < 1e-9,
        "{} against {half}",
        r.half_width
    );
    assert_eq!(r.n, 3);
    let one = summary::pooled_ratio(&[(4.0, 1.0)]);
    assert_eq!(one.mean, 2.0);
    assert!(one.half_width.is_nan());
}
