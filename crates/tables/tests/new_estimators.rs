//! The sampling and adaptive filters on the kick (20 runs, seed 2026, the
//! experiment file's q_scale 4): they fall in at most 1 run (EnKF, PF) or none
//! (adaptive), their RMSE ω stays within 10 % (EnKF, PF) or 15 % (adaptive)
//! of the EKF's, and the sampling filters' pre-kick ANEES within [0.7, 1.4]×
//! the EKF's. The bootstrap particle filter loses runs there: that is the
//! impoverishment the regularised scheme avoids (`docs/estimators/pf.md`).

mod common;
use common::manifest_dir;
use estlab_sim::{Registry, config, simulate_run};
use estlab_tables::collect::Collector;
use estlab_tables::summary::{self, SummaryRow};

fn kick(estimators: &str, runs: u64) -> Vec<SummaryRow> {
    let path = manifest_dir().join("../../experiments/kick.yaml");
    let text = std::fs::read_to_string(path).unwrap().replace(
        "runs: 100",
        &format!("runs: {runs}\nestimators: {estimators}"),
    );
    let exp =
        config::parse("kick", &text, &Registry::builtin()).unwrap_or_else(|p| panic!("{p:?}"));
    let mut c = Collector::new(&exp);
    for run in 0..exp.runs {
        c.add(&exp, &simulate_run(&exp, run));
    }
    summary::tables(&exp, &c).summary
}

fn row<'a>(rows: &'a [SummaryRow], label: &str) -> &'a SummaryRow {
    rows.iter().find(|r| r.estimator == label).unwrap()
}

#[test]
fn enkf_and_pf_track_the_ekf_on_the_kick() {
    let rows = kick("[ekf-analytic, enkf, pf]", 20);
    let ekf = row(&rows, "ekf-analytic");
    assert_eq!(ekf.diverged, 0);
    for label in ["enkf", "pf"] {
        let r = row(&rows, label);
        let rmse = r.mean("rmse_omega") / ekf.mean("rmse_omega");
        let pre = r.anees_windows[1] / ekf.anees_windows[1];
        println!(
            "{label}: diverged {} of 20, RMSE ω {:.4} ({rmse:.3}× EKF), pre-kick ANEES {:.3} ({pre:.3}× EKF {:.3})",
            r.diverged,
            r.mean("rmse_omega"),
            r.anees_windows[1],
            ekf.anees_windows[1]
        );
        assert!(r.diverged <= 1, "{label} fell in {} runs", r.diverged);
        assert!(
            (rmse - 1.0).abs() <= 0.10,
            "{label}: RMSE ω {rmse:.3}× the EKF's"
        );
        assert!(
            (0.7..=1.4).contains(&pre),
            "{label}: pre-kick ANEES {pre:.3}× the EKF's"
        );
    }
}

#[test]
fn the_bootstrap_particle_filter_collapses_after_the_kick() {
    let rows = kick(
        "[ekf-analytic, { name: pf, scheme: bootstrap, label: pf-bootstrap }, pf]",
        20,
    );
    let boot = row(&rows, "pf-bootstrap");
    let reg = row(&rows, "pf");
    println!(
        "bootstrap diverged in {} of 20, regularised in {}",
        boot.diverged, reg.diverged
    );
    assert!(
        boot.diverged >= 5,
        "bootstrap fell in only {} of 20",
        boot.diverged
    );
    assert!(reg.diverged <= 1);
}

#[test]
fn adaptive_filters_track_the_ekf_on_the_kick() {
    let rows = kick("[ekf-analytic, ekf-sage-husa, ekf-akhlaghi]", 20);
    let ekf = row(&rows, "ekf-analytic");
    for label in ["ekf-sage-husa", "ekf-akhlaghi"] {
        let r = row(&rows, label);
        let rmse = r.mean("rmse_omega") / ekf.mean("rmse_omega");
        println!(
            "{label}: diverged {} of 20, RMSE ω {:.4} ({rmse:.3}× EKF), pre-kick ANEES {:.3}",
            r.diverged,
            r.mean("rmse_omega"),
            r.anees_windows[1]
        );
        assert_eq!(r.diverged, 0, "{label} fell in {} runs", r.diverged);
        assert!(
            (rmse - 1.0).abs() <= 0.15,
            "{label}: RMSE ω {rmse:.3}× the EKF's"
        );
    }
}

#[test]
fn the_smoothers_see_the_ekfs_and_ukfs_runs_and_beat_them_offline() {
    let path = manifest_dir().join("../../experiments/kick.yaml");
    let text = std::fs::read_to_string(path).unwrap().replace(
        "runs: 100",
        "runs: 10\nestimators: [ekf-analytic, rts-ekf, ukf, rts-ukf]",
    );
    let exp = config::parse("kick", &text, &Registry::builtin()).unwrap();
    let out = simulate_run(&exp, 0);
    // The forward pass drives the controller: the same truth and readings.
    assert_eq!(out.traces[0].truth, out.traces[1].truth);
    assert_eq!(out.traces[0].z, out.traces[1].z);
    assert_eq!(out.traces[2].truth, out.traces[3].truth);
    // The final step is the filter's own; earlier ones are smoothed.
    let last = out.traces[0].len() - 1;
    assert_eq!(
        out.traces[0].estimate[1][last],
        out.traces[1].estimate[1][last]
    );
    assert_ne!(out.traces[0].estimate[1][10], out.traces[1].estimate[1][10]);
    let mut c = Collector::new(&exp);
    for run in 0..exp.runs {
        c.add(&exp, &simulate_run(&exp, run));
    }
    let rows = summary::tables(&exp, &c).summary;
    for (filter, smoother) in [("ekf-analytic", "rts-ekf"), ("ukf", "rts-ukf")] {
        let (f, s) = (row(&rows, filter), row(&rows, smoother));
        println!(
            "{smoother}: RMSE ω {:.4} against {filter}'s {:.4}",
            s.mean("rmse_omega"),
            f.mean("rmse_omega")
        );
        assert!(s.mean("rmse_omega") < 0.9 * f.mean("rmse_omega"));
        assert!(s.mean("rmse_theta") < f.mean("rmse_theta"));
    }
}

#[test]
fn sampling_filters_give_the_same_runs_on_one_and_two_threads() {
    let path = manifest_dir().join("../../experiments/kick.yaml");
    let text = std::fs::read_to_string(path).unwrap().replace(
        "runs: 100",
        "runs: 6\nestimators: [{ name: enkf, members: 50 }, { name: pf, particles: 200 }, { name: pf, particles: 200, label: pf-2 }]",
    );
    let exp = config::parse("kick", &text, &Registry::builtin()).unwrap();
    let cancel = std::sync::atomic::AtomicBool::new(false);
    let on = |threads: usize| {
        let mut outs = Vec::new();
        estlab_sim::drive(
            &exp,
            0..exp.runs,
            threads,
            &cancel,
            |_| Ok(()),
            |out, ()| {
                outs.push(out);
                Ok(())
            },
        )
        .unwrap();
        outs
    };
    let (one, two) = (on(1), on(2));
    assert_eq!(one, two);
    // Two labels, two streams: the same filter draws differently.
    assert_ne!(one[0].traces[1].estimate, one[0].traces[2].estimate);
    // And a sampling filter leaves the plant's draws alone: the truth before
    // the first update is the same for every estimator.
    assert_eq!(one[0].traces[0].truth[0][0], one[0].traces[1].truth[0][0]);
}
