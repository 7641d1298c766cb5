//! Issue #27, point 6: the EKF's log-likelihood on the DFKI logs is rough in
//! `q_scale` — it jumps by several units between neighbouring values, the
//! "cliff above q_scale ≈ 7.1" that `estlab tune --params q,r` trips over —
//! and the cause is the model's Coulomb friction `F_c·atan(100·ω)`, not a
//! failing filter. Its slope at ω = 0 is `100·F_c` = 18.4 N·m·s/rad, 390
//! times the viscous term: the EKF linearises it wherever the estimate
//! crosses zero velocity, and a small change of Q that moves that crossing
//! changes `F`, so `P` and the next `S`, by a finite amount. With the slope
//! at 10 (`coulomb_slope: 10`) the same likelihood is smooth, and so is the
//! UKF's at 100 (its sigma points average the friction over their spread).
//! So the roughness is real, not a defect to fix; tune's crossing check is
//! right to refuse an interval there (docs/tuning.md).

use estlab_sim::{Registry, config, simulate_run};

/// The RMS second difference of ℓ over `q_scale` = 6, 6.05, …, 8 (r_scale
/// 0.927, where `tune --params q,r` stops), summed over 5 seeds of the 3 logs,
/// and whether any filter failed.
fn roughness(plant: &str, estimator: &str) -> f64 {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../experiments/real-swingup.yaml");
    let text = std::fs::read_to_string(&path)
        .unwrap()
        .replace("plant: { kind: dfki-pendulum }", &format!("plant: {plant}"))
        .replace(
            "[ekf-analytic, ekf-fd, ukf, naive-diff]",
            &format!("[{estimator}]"),
        )
        .replace("runs: 20", "runs: 5");
    let exp = config::parse_in(
        "real-swingup",
        &text,
        &Registry::builtin(),
        path.parent().unwrap(),
    )
    .unwrap_or_else(|p| panic!("{p:?}"));
    let outs: Vec<_> = (0..exp.runs).map(|r| simulate_run(&exp, r)).collect();
    let traces: Vec<_> = outs.iter().flat_map(|o| o.traces.iter()).collect();
    assert_eq!(traces.len(), 15);
    let ll: Vec<f64> = (0..=40)
        .map(|i| {
            let q = 6.0 + 0.05 * f64::from(i);
            traces
                .iter()
                .map(|t| {
                    estlab_sim::refilter::refilter(&exp, t, q, 0.927, usize::MAX)
                        .unwrap_or_else(|e| panic!("{estimator} fails at q = {q}: {e}"))
                        .log_likelihood
                })
                .sum()
        })
        .collect();
    let d2: Vec<f64> = ll.windows(3).map(|w| w[2] - 2.0 * w[1] + w[0]).collect();
    (d2.iter().map(|x| x * x).sum::<f64>() / d2.len() as f64).sqrt()
}

#[test]
fn the_ekfs_likelihood_is_rough_where_the_friction_is_steep_and_smooth_elsewhere() {
    // Measured: 3.83 for the EKF at slope 100, 0.015 at slope 10, 0.011 for
    // the UKF (printed with --nocapture).
    let ekf = roughness("{ kind: dfki-pendulum }", "ekf-analytic");
    let gentle = roughness("{ kind: dfki-pendulum, coulomb_slope: 10 }", "ekf-analytic");
    let ukf = roughness("{ kind: dfki-pendulum }", "ukf");
    eprintln!(
        "RMS second difference of ℓ over q_scale 6…8: EKF {ekf:.3}, EKF with coulomb_slope 10 {gentle:.3}, UKF {ukf:.3}"
    );
    assert!(ekf > 1.0, "the EKF's ℓ is smooth after all: {ekf}");
    assert!(gentle < 0.3, "slope 10: {gentle}");
    assert!(ukf < 0.3, "UKF: {ukf}");
    assert!(ekf > 10.0 * gentle.max(ukf), "{ekf} vs {gentle}, {ukf}");
}
