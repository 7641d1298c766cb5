//! The metrics of one run: one row of `metrics.parquet`.
//!
//! Windows: a scenario with a disturbance at step `d` (its first kick or dropout)
//! has three — `pre` = `[0, d)`, `post` = the first second `[d, d + 1 s)`, `rest` =
//! the remainder — and one without has only the whole run; per-window values are
//! NaN (null in the tables) where a window does not exist or is empty.

use crate::chi2;
use crate::stats::{mean, rmse};

/// How long an error must stay inside its 2σ band to count as recovered (s).
pub const RECOVERY_HOLD_S: f64 = 0.5;
/// Length of the `post` window after a disturbance (s).
pub const POST_WINDOW_S: f64 = 1.0;
/// |θ| band for the settling time after a disturbance (rad).
pub const SETTLE_BAND_RAD: f64 = 0.1;

/// The slices of one run that metrics need. All have the same length (the
/// recorded steps); undefined values are NaN (`nis`: `None` off update steps).
#[derive(Debug, Clone, Copy)]
pub struct TraceRef<'a> {
    /// Filter step (s).
    pub dt: f64,
    /// Torque limit (N·m).
    pub torque_limit: f64,
    /// Step of the first disturbance, if the scenario has one.
    pub disturbance: Option<usize>,
    /// Steps the run was meant to have (a diverged run has fewer rows).
    pub planned_steps: usize,
    /// True θ.
    pub theta_true: &'a [f64],
    /// True ω.
    pub omega_true: &'a [f64],
    /// θ̂.
    pub theta_hat: &'a [f64],
    /// ω̂.
    pub omega_hat: &'a [f64],
    /// P_θθ.
    pub p_tt: &'a [f64],
    /// P_ωω.
    pub p_oo: &'a [f64],
    /// NEES per step.
    pub nees: &'a [f64],
    /// NIS on update steps.
    pub nis: &'a [Option<f64>],
    /// Applied torque.
    pub u: &'a [f64],
    /// Commanded torque.
    pub u_cmd: &'a [f64],
    /// Whether the pendulum fell (|θ| > π/2) in this run.
    pub fell: bool,
}

/// Index ranges of the metric windows.
#[derive(Debug, Clone, PartialEq)]
pub struct Windows {
    /// `[0, d)`, or `None` without a disturbance.
    pub pre: Option<std::ops::Range<usize>>,
    /// `[d, d + 1 s)`.
    pub post: Option<std::ops::Range<usize>>,
    /// `[d + 1 s, end)`.
    pub rest: Option<std::ops::Range<usize>>,
}

impl Windows {
    /// Windows for a run of `steps` steps with a disturbance at `d`.
    pub fn new(steps: usize, dt: f64, d: Option<usize>) -> Self {
        match d {
            None => Self {
                pre: None,
                post: None,
                rest: None,
            },
            Some(d) => {
                let d = d.min(steps);
                let post_end = (d + (POST_WINDOW_S / dt).round() as usize).min(steps);
                Self {
                    pre: Some(0..d),
                    post: Some(d..post_end),
                    rest: Some(post_end..steps),
                }
            }
        }
    }
}

/// One run's metrics. NaN where undefined.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunMetrics {
    /// RMSE of θ over the run (rad).
    pub rmse_theta: f64,
    /// RMSE of ω over the run (rad/s).
    pub rmse_omega: f64,
    /// RMSE of θ before the disturbance.
    pub rmse_theta_pre: f64,
    /// RMSE of ω before the disturbance.
    pub rmse_omega_pre: f64,
    /// RMSE of θ in the first second after it.
    pub rmse_theta_post: f64,
    /// RMSE of ω in the first second after it.
    pub rmse_omega_post: f64,
    /// RMSE of θ in the rest.
    pub rmse_theta_rest: f64,
    /// RMSE of ω in the rest.
    pub rmse_omega_rest: f64,
    /// max |ω − ω̂| from the disturbance on (rad/s).
    pub peak_omega_error: f64,
    /// Time from the disturbance until |ω − ω̂| ≤ 2σ_ω holds for 0.5 s (s).
    pub recovery_time: f64,
    /// The same rule from t = 0 (s).
    pub convergence_time: f64,
    /// Time-averaged NEES.
    pub mean_nees: f64,
    /// Average NIS over update steps.
    pub mean_nis: f64,
    /// Share of steps with NEES above the single-run 95 % χ²(2) bound.
    pub nees_above_share: f64,
    /// Share of steps with |θ − θ̂| ≤ 2σ_θ.
    pub coverage_theta: f64,
    /// Share of steps with |ω − ω̂| ≤ 2σ_ω.
    pub coverage_omega: f64,
    /// RMS applied torque (N·m).
    pub rms_torque: f64,
    /// Share of steps where the commanded torque exceeded the limit.
    pub saturated_share: f64,
    /// max |θ| of the truth (rad).
    pub max_abs_theta: f64,
    /// Whether the pendulum stayed within |θ| ≤ π/2.
    pub stayed_up: bool,
    /// Time from the disturbance after which |θ| stays within 0.1 rad (s).
    pub settling_time: f64,
}

/// First step `k ≥ from` from which `inside[j]` holds for every `j` in
/// `[k, k + hold)`; `None` if no such step (the hold must fit in the run).
pub fn first_sustained(inside: &[bool], from: usize, hold: usize) -> Option<usize> {
    let mut run = 0usize;
    for (j, &ok) in inside.iter().enumerate().skip(from) {
        if ok {
            run += 1;
            if run >= hold.max(1) {
                return Some(j + 1 - hold.max(1));
            }
        } else {
            run = 0;
        }
    }
    None
}

impl RunMetrics {
    /// Computes every metric of one run.
    pub fn compute(t: &TraceRef<'_>) -> Self {
        let n = t.theta_true.len();
        let e_theta: Vec<f64> = (0..n).map(|i| t.theta_true[i] - t.theta_hat[i]).collect();
        let e_omega: Vec<f64> = (0..n).map(|i| t.omega_true[i] - t.omega_hat[i]).collect();
        let w = Windows::new(n, t.dt, t.disturbance);
        let win_rmse = |e: &[f64], r: &Option<std::ops::Range<usize>>| match r {
            Some(r) if !r.is_empty() => rmse(e[r.clone()].iter().copied()),
            _ => f64::NAN,
        };
        let inside_omega: Vec<bool> = (0..n)
            .map(|i| e_omega[i].abs() <= 2.0 * t.p_oo[i].sqrt())
            .collect();
        let inside_theta: Vec<bool> = (0..n)
            .map(|i| e_theta[i].abs() <= 2.0 * t.p_tt[i].sqrt())
            .collect();
        let hold = (RECOVERY_HOLD_S / t.dt).round() as usize;
        let to_time =
            |k: Option<usize>, from: usize| k.map_or(f64::NAN, |k| (k - from) as f64 * t.dt);
        let (peak, recovery, settling) = match t.disturbance {
            Some(d) if d < n => {
                let peak = e_omega[d..]
                    .iter()
                    .filter(|v| v.is_finite())
                    .fold(0.0f64, |m, v| m.max(v.abs()));
                let recovery = to_time(first_sustained(&inside_omega, d, hold), d);
                // Settled: |θ| ≤ band from some step to the end of a completed run.
                let settled_from = if n == t.planned_steps {
                    let last_out = (d..n)
                        .rev()
                        .find(|&i| t.theta_true[i].abs() > SETTLE_BAND_RAD);
                    match last_out {
                        None => Some(d),
                        Some(i) if i + 1 < n => Some(i + 1),
                        Some(_) => None,
                    }
                } else {
                    None
                };
                (peak, recovery, to_time(settled_from, d))
            }
            _ => (f64::NAN, f64::NAN, f64::NAN),
        };
        let upper = chi2::single_run_upper(2).unwrap_or(f64::NAN);
        let finite_nees: Vec<f64> = t.nees.iter().copied().filter(|v| v.is_finite()).collect();
        let share = |v: &[bool]| {
            if n == 0 {
                f64::NAN
            } else {
                v.iter().filter(|b| **b).count() as f64 / n as f64
            }
        };
        let saturated: Vec<bool> = t.u_cmd.iter().map(|u| u.abs() > t.torque_limit).collect();
        Self {
            rmse_theta: rmse(e_theta.iter().copied()),
            rmse_omega: rmse(e_omega.iter().copied()),
            rmse_theta_pre: win_rmse(&e_theta, &w.pre),
            rmse_omega_pre: win_rmse(&e_omega, &w.pre),
            rmse_theta_post: win_rmse(&e_theta, &w.post),
            rmse_omega_post: win_rmse(&e_omega, &w.post),
            rmse_theta_rest: win_rmse(&e_theta, &w.rest),
            rmse_omega_rest: win_rmse(&e_omega, &w.rest),
            peak_omega_error: peak,
            recovery_time: recovery,
            convergence_time: to_time(first_sustained(&inside_omega, 0, hold), 0),
            mean_nees: mean(finite_nees.iter().copied()),
            mean_nis: mean(t.nis.iter().flatten().copied()),
            nees_above_share: if finite_nees.is_empty() {
                f64::NAN
            } else {
                finite_nees.iter().filter(|v| **v > upper).count() as f64 / finite_nees.len() as f64
            },
            coverage_theta: share(&inside_theta),
            coverage_omega: share(&inside_omega),
            rms_torque: rmse(t.u.iter().copied()),
            saturated_share: share(&saturated),
            max_abs_theta: t.theta_true.iter().fold(0.0f64, |m, v| m.max(v.abs())),
            stayed_up: !t.fell,
            settling_time: settling,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A hand-built 10-step trace at dt = 0.1 with a disturbance at step 4.
    struct Fixture {
        theta_true: Vec<f64>,
        omega_true: Vec<f64>,
        theta_hat: Vec<f64>,
        omega_hat: Vec<f64>,
        p_tt: Vec<f64>,
        p_oo: Vec<f64>,
        nees: Vec<f64>,
        nis: Vec<Option<f64>>,
        u: Vec<f64>,
        u_cmd: Vec<f64>,
    }

    fn fixture() -> Fixture {
        let n = 10;
        Fixture {
            theta_true: vec![0.0, 0.0, 0.0, 0.0, 0.3, 0.2, 0.05, 0.0, 0.0, 0.0],
            // ω error (ω̂ = 0): 0.1 everywhere except the disturbance steps 4, 5 (3.0, 1.0).
            omega_true: vec![0.1, 0.1, 0.1, 0.1, 3.0, 1.0, 0.1, 0.1, 0.1, 0.1],
            theta_hat: vec![0.0, 0.0, 0.0, 0.0, 0.3, 0.2, 0.05, 0.0, 0.0, 0.0],
            omega_hat: vec![0.0; n],
            p_tt: vec![1.0; n],
            p_oo: vec![0.01; n], // 2σ = 0.2: inside except steps 4, 5
            nees: vec![1.0, 1.0, 1.0, 1.0, 900.0, 100.0, 1.0, 1.0, 1.0, 1.0],
            nis: vec![
                Some(0.5),
                None,
                Some(1.5),
                None,
                None,
                None,
                None,
                None,
                None,
                None,
            ],
            u: vec![3.0, -4.0, 0.0, 0.0, 15.0, 15.0, 0.0, 0.0, 0.0, 0.0],
            u_cmd: vec![3.0, -4.0, 0.0, 0.0, 20.0, 16.0, 0.0, 0.0, 0.0, 0.0],
        }
    }

    fn trace(f: &Fixture) -> TraceRef<'_> {
        TraceRef {
            dt: 0.1,
            torque_limit: 15.0,
            disturbance: Some(4),
            planned_steps: 10,
            theta_true: &f.theta_true,
            omega_true: &f.omega_true,
            theta_hat: &f.theta_hat,
            omega_hat: &f.omega_hat,
            p_tt: &f.p_tt,
            p_oo: &f.p_oo,
            nees: &f.nees,
            nis: &f.nis,
            u: &f.u,
            u_cmd: &f.u_cmd,
            fell: false,
        }
    }

    #[test]
    fn metrics_of_a_hand_built_trace() {
        let f = fixture();
        let m = RunMetrics::compute(&trace(&f));
        // θ error is zero everywhere.
        assert_eq!(m.rmse_theta, 0.0);
        // ω errors: eight of 0.1, then 3.0 and 1.0 → √((8·0.01 + 9 + 1)/10).
        let expected = ((8.0 * 0.01 + 9.0 + 1.0) / 10.0f64).sqrt();
        assert!((m.rmse_omega - expected).abs() < 1e-12);
        assert!((m.rmse_omega_pre - 0.1).abs() < 1e-12);
        // post window = 1 s = 10 steps, clipped to the run: steps 4..10.
        let post = ((9.0 + 1.0 + 4.0 * 0.01) / 6.0f64).sqrt();
        assert!((m.rmse_omega_post - post).abs() < 1e-12);
        assert!(m.rmse_omega_rest.is_nan(), "the rest window is empty");
        assert_eq!(m.peak_omega_error, 3.0);
        // Back inside 2σ from step 6 and the 0.5 s hold (5 steps: 6..=10) does not fit
        // in 10 steps; with steps 6..=9 only four are left → not recovered.
        assert!(m.recovery_time.is_nan());
        // From the start the error is inside for steps 0..=3 (four < five): the
        // first sustained stretch is 6..=10, which does not fit either.
        assert!(m.convergence_time.is_nan());
        assert!((m.mean_nees - 100.8).abs() < 1e-12); // (8 + 900 + 100)/10
        assert_eq!(m.mean_nis, 1.0);
        assert_eq!(m.nees_above_share, 0.2);
        assert_eq!(m.coverage_theta, 1.0);
        assert_eq!(m.coverage_omega, 0.8);
        let rms = ((9.0 + 16.0 + 225.0 + 225.0) / 10.0f64).sqrt();
        assert!((m.rms_torque - rms).abs() < 1e-12);
        assert_eq!(m.saturated_share, 0.2);
        assert_eq!(m.max_abs_theta, 0.3);
        assert!(m.stayed_up);
        // |θ| > 0.1 last at step 5 → settled from step 6, 0.2 s after the disturbance.
        assert!((m.settling_time - 0.2).abs() < 1e-12);
    }

    #[test]
    fn recovery_time_when_the_hold_fits() {
        let mut f = fixture();
        f.omega_true.extend([0.1; 5]);
        for v in [&mut f.theta_true, &mut f.theta_hat] {
            v.extend([0.0; 5]);
        }
        f.omega_hat.extend([0.0; 5]);
        f.p_tt.extend([1.0; 5]);
        f.p_oo.extend([0.01; 5]);
        f.nees.extend([1.0; 5]);
        f.nis.extend([None; 5]);
        f.u.extend([0.0; 5]);
        f.u_cmd.extend([0.0; 5]);
        let mut t = trace(&f);
        t.planned_steps = 15;
        let m = RunMetrics::compute(&t);
        // Inside again from step 6, 0.2 s after the disturbance at step 4.
        assert!((m.recovery_time - 0.2).abs() < 1e-12, "{}", m.recovery_time);
        assert!((m.convergence_time - 0.6).abs() < 1e-12);
    }

    #[test]
    fn sustained_rule() {
        let v = [true, false, true, true, true, false];
        assert_eq!(first_sustained(&v, 0, 3), Some(2));
        assert_eq!(first_sustained(&v, 0, 4), None);
        assert_eq!(first_sustained(&v, 3, 2), Some(3));
    }
}
