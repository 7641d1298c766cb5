//! The adaptive filters' noise estimates (`ekf-sage-husa`, `ekf-akhlaghi`):
//!
//! - On stationary runs (no kick, the filters told the true Q: q_scale 1),
//!   Sage–Husa adapting R alone (`adapt: r`) converges to the true
//!   σ_z² = 0.0036 rad²: each run's estimate is the time average of `r_theta`
//!   over t ≥ 5 s, and the mean of 100 runs' estimates has a 95 % CI
//!   (±1.96·s/√100) that contains σ_z². Adapting Q and R together (the
//!   defaults) they do not: Q rises above the true Q and R falls below σ_z²
//!   (Sage–Husa about 0.79·σ_z², Akhlaghi 0.46·σ_z²), which the test asserts as
//!   the measured behaviour it is.
//! - After the angle sensor's σ doubles at t = 6 s (`experiments/sigma-step.yaml`,
//!   100 runs, 20 s), the run-averaged NIS over 1-s windows (10 updates ×
//!   100 runs: band χ²(1000)/1000 = [0.915, 1.089]) returns inside its band
//!   within 4 s of the step, at least 70 % of the later windows are inside, and
//!   the average over t ≥ 14 s is within 6 % of 1; the fixed-R EKF's stays
//!   above the band (about 3×: (H·P·Hᵀ + 4R)/(H·P·Hᵀ + R)).

mod common;
use common::manifest_dir;
use estlab_metrics::chi2::chi2_quantile;
use estlab_sim::{Experiment, Registry, RunOutput, config, simulate_run};

fn experiment(name: &str, edit: impl Fn(String) -> String) -> Experiment {
    let path = manifest_dir().join(format!("../../experiments/{name}.yaml"));
    let text = edit(std::fs::read_to_string(path).unwrap());
    config::parse(name, &text, &Registry::builtin()).unwrap_or_else(|p| panic!("{p:?}"))
}

fn runs(exp: &Experiment) -> Vec<RunOutput> {
    (0..exp.runs).map(|r| simulate_run(exp, r)).collect()
}

fn label_index(exp: &Experiment, label: &str) -> usize {
    exp.estimators
        .iter()
        .position(|e| e.label == label)
        .unwrap()
}

#[test]
fn adapted_r_converges_to_the_true_variance_on_stationary_runs() {
    let exp = experiment("kick", |s| {
        s.replace(
            "runs: 100",
            "runs: 100\nfilter: { q_scale: 1 }\nestimators: [ekf-analytic, { name: ekf-sage-husa, adapt: r, label: sage-husa-r }, ekf-sage-husa, ekf-akhlaghi]",
        )
        .replace("      - kick: { t: 6.0, delta_omega: 2.2 }\n", "")
        .replace("    events:\n", "")
    });
    assert!(exp.scenarios[0].kicks.is_empty());
    let names: Vec<String> = exp.noise_entries().into_iter().map(|e| e.0).collect();
    let col = |n: &str| names.iter().position(|c| c == n).unwrap();
    let (r_col, q_col) = (col("r_theta"), col("q_omega_omega"));
    let outs = runs(&exp);
    let first = (5.0 / exp.dt).round() as usize;
    // Each run's time average over t ≥ 5 s of column `c`, then mean ± 1.96·s/√n.
    let estimate = |e: usize, c: usize| {
        let per_run: Vec<f64> = outs
            .iter()
            .map(|o| {
                let tr = &o.traces[e];
                assert_eq!(
                    tr.outcome,
                    estlab_sim::Outcome::Completed,
                    "{} run {}",
                    exp.estimators[e].label,
                    o.run
                );
                let v: Vec<f64> = tr.noise[c][first..].iter().map(|x| x.unwrap()).collect();
                v.iter().sum::<f64>() / v.len() as f64
            })
            .collect();
        let n = per_run.len() as f64;
        let mean = per_run.iter().sum::<f64>() / n;
        let sd = (per_run.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        (mean, 1.96 * sd / n.sqrt())
    };
    // R alone adapting, Q the true one: R converges to σ_z².
    let (mean, half) = estimate(label_index(&exp, "sage-husa-r"), r_col);
    println!("sage-husa-r: adapted R {mean:.6} ± {half:.6} (true 0.0036)");
    assert!(
        (mean - 0.0036).abs() <= half,
        "{mean} ± {half} misses 0.0036"
    );
    // Q and R adapting together: Q grows above the true Q, and R falls below
    // σ_z² to compensate (the innovations cannot tell the two apart at this
    // rate). Measured; stated in docs/estimators.md.
    for label in ["ekf-sage-husa", "ekf-akhlaghi"] {
        let e = label_index(&exp, label);
        let (r, r_half) = estimate(e, r_col);
        let (q, _) = estimate(e, q_col);
        let q_true = outs[0].traces[e].noise[q_col][0].unwrap();
        println!(
            "{label}: adapted R {r:.6} ± {r_half:.6} (true 0.0036); Q_ωω {q:.3e} against the true {q_true:.3e}"
        );
        assert!(
            r + r_half < 0.0036 && q > q_true,
            "{label}: R {r} ± {r_half}, Q_ωω {q} vs {q_true}"
        );
    }
    // The filters that do not adapt report nothing.
    let ekf = label_index(&exp, "ekf-analytic");
    assert!(outs[0].traces[ekf].noise[r_col].iter().all(Option::is_none));
}

/// Run-averaged NIS per update step of estimator `e` (scalar NIS, all runs).
fn anis(exp: &Experiment, outs: &[RunOutput], e: usize) -> Vec<(f64, f64)> {
    let sc = &exp.scenarios[0];
    (0..exp.steps)
        .filter(|&k| sc.measures_at(k))
        .map(|k| {
            let v: f64 = outs
                .iter()
                .map(|o| o.traces[e].nis[k as usize].unwrap())
                .sum::<f64>()
                / outs.len() as f64;
            (exp.time(k), v)
        })
        .collect()
}

#[test]
fn after_the_sigma_step_adaptive_nis_returns_to_its_band_fixed_r_does_not() {
    let exp = experiment("sigma-step", |s| s);
    let outs = runs(&exp);
    let runs_n = outs.len() as f64;
    let window_band = |k: f64| {
        let dof = k * runs_n;
        (
            chi2_quantile(dof, 0.025).unwrap() / dof,
            chi2_quantile(dof, 0.975).unwrap() / dof,
        )
    };
    let report = |label: &str| {
        let series = anis(&exp, &outs, label_index(&exp, label));
        // 1-s windows after the step.
        let windows: Vec<(f64, f64)> = series
            .chunks(10)
            .map(|c| (c[0].0, c.iter().map(|x| x.1).sum::<f64>() / c.len() as f64))
            .filter(|(t, _)| *t >= 6.0 - 1e-9)
            .collect();
        let (lo, hi) = window_band(10.0);
        let first = windows.iter().position(|(_, v)| (lo..=hi).contains(v));
        let back = first.map(|i| windows[i].0 - 6.0);
        let after = first.map_or(0.0, |i| {
            let rest = &windows[i..];
            rest.iter().filter(|(_, v)| (lo..=hi).contains(v)).count() as f64 / rest.len() as f64
        });
        println!(
            "{label}: windows {:?}; share in band after the return {after:.2}",
            windows
                .iter()
                .map(|w| (w.0, (w.1 * 1000.0).round() / 1000.0))
                .collect::<Vec<_>>()
        );
        let late: Vec<f64> = series
            .iter()
            .filter(|(t, _)| *t >= 14.0)
            .map(|x| x.1)
            .collect();
        let late_mean = late.iter().sum::<f64>() / late.len() as f64;
        let band = window_band(late.len() as f64);
        println!(
            "{label}: 1-s window ANIS back in [{lo:.3}, {hi:.3}] after {back:?} s; ANIS over t ≥ 14 s {late_mean:.3} (band [{:.3}, {:.3}])",
            band.0, band.1
        );
        (back, after, late_mean, band)
    };
    for label in ["ekf-sage-husa", "ekf-akhlaghi"] {
        let (back, after, late, band) = report(label);
        assert!(
            back.is_some_and(|t| t <= 4.0),
            "{label}: not back within 4 s ({back:?})"
        );
        assert!(
            after >= 0.7,
            "{label}: only {after} of the later windows in band"
        );
        // Within 6 % of 1 late on (Akhlaghi's noisy R makes E[ν²/S] > 1).
        assert!(
            (late - 1.0).abs() <= 0.06,
            "{label}: late ANIS {late} ({band:?})"
        );
    }
    let (back, _, late, band) = report("ekf-analytic");
    assert!(back.is_none(), "the fixed-R EKF came back at {back:?}");
    assert!(late > 2.0 * band.1, "fixed-R EKF late ANIS {late}");
}

/// The "Adapted noise" table: its values against an independent reading of
/// the same runs' traces, what the filters were told against the plant's own
/// numbers (σ_z = 0.06 rad, Q_true of white acceleration q = 0.05), the truth
/// at the end against the σ step's 0.12 rad, and the section in `summary.md`
/// only where a filter adapts.
#[test]
fn the_adapted_noise_table_reads_the_runs_it_summarises() {
    use estlab_tables::collect::Collector;
    use estlab_tables::summary;
    let exp = experiment("sigma-step", |s| s.replace("runs: 100", "runs: 24"));
    let outs = runs(&exp);
    let mut c = Collector::new(&exp);
    for o in &outs {
        c.add(&exp, o);
    }
    let t = summary::tables(&exp, &c);
    let names: Vec<String> = exp.noise_entries().into_iter().map(|e| e.0).collect();
    assert_eq!(
        names,
        ["q_theta_theta", "q_theta_omega", "q_omega_omega", "r_theta"]
    );
    // Two adaptive filters × four entries, nothing for the EKF and the UKF.
    assert_eq!(t.adapted.len(), 8);
    let from = (exp.steps * 2 / 3) as usize;
    let dt = exp.dt;
    for a in &t.adapted {
        let e = label_index(&exp, &a.estimator);
        let col = names.iter().position(|n| *n == a.entry).unwrap();
        // Independently: each completed run's mean of its rows ≥ ⌊2·steps/3⌋.
        let per_run: Vec<f64> = outs
            .iter()
            .map(|o| &o.traces[e])
            .filter(|tr| tr.outcome == estlab_sim::Outcome::Completed)
            .map(|tr| {
                let v: Vec<f64> = tr.noise[col][from..].iter().map(|x| x.unwrap()).collect();
                v.iter().sum::<f64>() / v.len() as f64
            })
            .collect();
        let mean = per_run.iter().sum::<f64>() / per_run.len() as f64;
        assert_eq!(a.adapted.n, per_run.len(), "{a:?}");
        assert!(
            (a.adapted.mean - mean).abs() <= 1e-12 * mean.abs(),
            "{a:?} vs {mean}"
        );
        let (told, truth) = match a.entry.as_str() {
            "r_theta" => (0.06f64.powi(2), Some(0.12f64.powi(2))),
            // Q_true = q·[[dt³/3, dt²/2], [dt²/2, dt]], q = 0.05.
            "q_theta_theta" => (0.05 * dt.powi(3) / 3.0, None),
            "q_theta_omega" => (0.05 * dt.powi(2) / 2.0, None),
            "q_omega_omega" => (0.05 * dt, None),
            other => panic!("unexpected entry {other}"),
        };
        assert!((a.told - told).abs() <= 1e-15, "{a:?}: told {told}");
        match (a.truth, truth) {
            (Some(x), Some(y)) => assert!((x - y).abs() <= 1e-15, "{a:?}"),
            (None, None) => {}
            other => panic!("{a:?}: truth {other:?}"),
        }
    }
    let md = summary::summary_markdown(&exp, &c, &t, "estlab experiment sigma-step", &[]);
    assert!(md.contains("### Adapted noise"));
    assert!(
        md.contains("| sigma-step | `ekf-sage-husa` | `r_theta` | 0.0036 |"),
        "{md}"
    );
    // The kick has no adaptive filter: no such section.
    let kick = experiment("kick", |s| s.replace("runs: 100", "runs: 2"));
    let mut c = Collector::new(&kick);
    for r in 0..kick.runs {
        c.add(&kick, &simulate_run(&kick, r));
    }
    let t = summary::tables(&kick, &c);
    assert!(t.adapted.is_empty());
    assert!(!summary::summary_markdown(&kick, &c, &t, "", &[]).contains("Adapted noise"));
}
