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
/// Columns are in the plant's layout order.
#[derive(Debug, Clone)]
pub struct TraceRef<'a> {
    /// Filter step (s).
    pub dt: f64,
    /// Actuator limits, one per input.
    pub limits: &'a [f64],
    /// Step of the first disturbance, if the scenario has one.
    pub disturbance: Option<usize>,
    /// Steps the run was meant to have (a diverged run has fewer rows).
    pub planned_steps: usize,
    /// True state, per state.
    pub truth: Vec<&'a [f64]>,
    /// Estimate, per state.
    pub estimate: Vec<&'a [f64]>,
    /// Variance of each state's estimate.
    pub variance: Vec<&'a [f64]>,
    /// NEES per step.
    pub nees: &'a [f64],
    /// NIS on update steps.
    pub nis: &'a [Option<f64>],
    /// Applied input, per input.
    pub u: Vec<&'a [f64]>,
    /// Commanded input, per input.
    pub u_cmd: Vec<&'a [f64]>,
    /// Whether the plant fell in this run.
    pub fell: bool,
    /// The state the peak error and recovery time are about.
    pub focus: usize,
    /// The state whose magnitude the settling time watches.
    pub upright: usize,
    /// The analysis steps the DAPPER averages `rmse_state_a` and `spread_a`
    /// take: those with a reading after the burn-in, in order (any at or past
    /// the trace's end are ignored).
    pub analysis: Vec<usize>,
    /// The posterior Cramér–Rao bound's diagonal along the truth, per state
    /// (`J_k⁻¹`, `estlab_sim::pcrb`); empty where there is none (a replay).
    pub bound: Vec<&'a [f64]>,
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

/// One run's metrics, NaN where undefined, in the order of [`metric_defs`].
#[derive(Debug, Clone, PartialEq)]
pub struct RunMetrics {
    /// The values, in [`metric_defs`] order (`stayed_up` as 1 or 0).
    pub values: Vec<f64>,
    /// Whether the plant stayed up.
    pub stayed_up: bool,
}

/// A per-run metric: its column name, unit and human label.
#[derive(Debug, Clone, PartialEq)]
pub struct MetricDef {
    /// Column name (`rmse_theta`).
    pub name: String,
    /// Unit ("" for a share or a pure number).
    pub unit: String,
    /// Human label (`RMSE θ`).
    pub label: String,
}

/// `χ²` with a subscript, e.g. `χ²₂`.
fn chi2_sub(n: usize) -> String {
    let digits = ['₀', '₁', '₂', '₃', '₄', '₅', '₆', '₇', '₈', '₉'];
    let sub: String = n
        .to_string()
        .chars()
        .map(|c| digits[c.to_digit(10).unwrap_or(0) as usize])
        .collect();
    format!("χ²{sub}")
}

/// The metrics of a plant, in table order: RMSE of every state over the run and
/// per window, the focus state's peak error, recovery and convergence times,
/// NEES/NIS, 2σ coverage per state, RMS input, saturation, the upright state's
/// maximum, whether the plant stayed up, and the settling time. For the pendulum
/// these are `rmse_theta, rmse_omega, rmse_theta_pre, …, settling_time`.
pub fn metric_defs(layout: &estlab_model::Layout) -> Vec<MetricDef> {
    let d = |name: String, unit: &str, label: String| MetricDef {
        name,
        unit: unit.to_string(),
        label,
    };
    // `<prefix>_<state>` per state over the run, then per window.
    let per_window = |v: &mut Vec<MetricDef>, prefix: &str, label: &str| {
        for (suffix, words) in [
            ("", ""),
            ("_pre", " before"),
            ("_post", " first 1 s after"),
            ("_rest", " rest"),
        ] {
            for s in &layout.states {
                v.push(d(
                    format!("{prefix}_{}{suffix}", s.name),
                    s.unit,
                    format!("{label} {}{words}", s.symbol),
                ));
            }
        }
    };
    let mut v = Vec::new();
    per_window(&mut v, "rmse", "RMSE");
    let f = &layout.states[layout.focus];
    v.push(d(
        format!("peak_{}_error", f.name),
        f.unit,
        format!("peak |{} error| after", f.symbol),
    ));
    v.push(d("recovery_time".into(), "s", "recovery time".into()));
    v.push(d("convergence_time".into(), "s", "convergence time".into()));
    v.push(d("mean_nees".into(), "", "mean NEES".into()));
    v.push(d("mean_nis".into(), "", "mean NIS".into()));
    v.push(d(
        "nees_above_share".into(),
        "",
        format!("share NEES > {}(0.95)", chi2_sub(layout.n())),
    ));
    for s in &layout.states {
        v.push(d(
            format!("coverage_{}", s.name),
            "",
            format!("2σ coverage {}", s.symbol),
        ));
    }
    for i in &layout.inputs {
        v.push(d(
            format!("rms_{}", i.name),
            i.unit,
            format!("RMS {}", i.name),
        ));
    }
    v.push(d("saturated_share".into(), "", "share saturated".into()));
    let up = &layout.states[layout.upright];
    v.push(d(
        format!("max_abs_{}", up.name),
        up.unit,
        format!("max |{}|", up.symbol),
    ));
    v.push(d("stayed_up".into(), "", "stayed up".into()));
    v.push(d("settling_time".into(), "s", "settling time".into()));
    v.push(d(
        "rmse_state_a".into(),
        "",
        "analysis RMSE over the states".into(),
    ));
    v.push(d("spread_a".into(), "", "analysis spread".into()));
    per_window(&mut v, "pcrb", "bound");
    v
}

/// The bound's RMS over `range`: `√(mean_k B_k,ii)`, the error an estimator
/// at the bound at every step would have as its RMSE there; NaN for an empty
/// window or without a bound.
pub fn bound_rms(bound: &[f64], range: &std::ops::Range<usize>) -> f64 {
    let r = range.start.min(bound.len())..range.end.min(bound.len());
    if r.is_empty() {
        f64::NAN
    } else {
        (bound[r.clone()].iter().sum::<f64>() / r.len() as f64).sqrt()
    }
}

/// DAPPER's `rmse.a` and `spread.a` of one run: at each analysis step `k`,
/// `√(mean_i (x̂_i − x_i)²)` and `√(mean_i P_ii)`, averaged over the steps
/// (NaN without one). Steps past the trace's end are ignored.
pub fn analysis_rmse_spread(t: &TraceRef<'_>) -> (f64, f64) {
    let n = t.nees.len();
    let ns = t.truth.len() as f64;
    let (mut e_sum, mut s_sum, mut count) = (0.0, 0.0, 0usize);
    for &k in t.analysis.iter().take_while(|&&k| k < n) {
        let (mut e2, mut var) = (0.0, 0.0);
        for i in 0..t.truth.len() {
            let e = t.estimate[i][k] - t.truth[i][k];
            e2 += e * e;
            var += t.variance[i][k];
        }
        e_sum += (e2 / ns).sqrt();
        s_sum += (var / ns).sqrt();
        count += 1;
    }
    if count == 0 {
        (f64::NAN, f64::NAN)
    } else {
        (e_sum / count as f64, s_sum / count as f64)
    }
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
    /// Computes every metric of one run, in [`metric_defs`] order.
    pub fn compute(t: &TraceRef<'_>) -> Self {
        let n = t.nees.len();
        let ns = t.truth.len();
        let err: Vec<Vec<f64>> = (0..ns)
            .map(|s| (0..n).map(|i| t.truth[s][i] - t.estimate[s][i]).collect())
            .collect();
        let w = Windows::new(n, t.dt, t.disturbance);
        let win_rmse = |e: &[f64], r: &Option<std::ops::Range<usize>>| match r {
            Some(r) if !r.is_empty() => rmse(e[r.clone()].iter().copied()),
            _ => f64::NAN,
        };
        let inside: Vec<Vec<bool>> = (0..ns)
            .map(|s| {
                (0..n)
                    .map(|i| err[s][i].abs() <= 2.0 * t.variance[s][i].sqrt())
                    .collect()
            })
            .collect();
        let (e_focus, inside_focus) = (&err[t.focus], &inside[t.focus]);
        let upright = t.truth[t.upright];
        let hold = (RECOVERY_HOLD_S / t.dt).round() as usize;
        let to_time =
            |k: Option<usize>, from: usize| k.map_or(f64::NAN, |k| (k - from) as f64 * t.dt);
        let (peak, recovery, settling) = match t.disturbance {
            Some(d) if d < n => {
                let peak = e_focus[d..]
                    .iter()
                    .filter(|v| v.is_finite())
                    .fold(0.0f64, |m, v| m.max(v.abs()));
                let recovery = to_time(first_sustained(inside_focus, d, hold), d);
                // Settled: |x_upright| ≤ band from some step to the end of a completed run.
                let settled_from = if n == t.planned_steps {
                    let last_out = (d..n).rev().find(|&i| upright[i].abs() > SETTLE_BAND_RAD);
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
        let upper = chi2::single_run_upper(ns).unwrap_or(f64::NAN);
        let finite_nees: Vec<f64> = t.nees.iter().copied().filter(|v| v.is_finite()).collect();
        let share = |v: &[bool]| {
            if n == 0 {
                f64::NAN
            } else {
                v.iter().filter(|b| **b).count() as f64 / n as f64
            }
        };
        let saturated: Vec<bool> = (0..n)
            .map(|i| {
                t.u_cmd
                    .iter()
                    .zip(t.limits)
                    .any(|(u, lim)| u[i].abs() > *lim)
            })
            .collect();
        let mut v = Vec::new();
        for e in &err {
            v.push(rmse(e.iter().copied()));
        }
        for win in [&w.pre, &w.post, &w.rest] {
            for e in &err {
                v.push(win_rmse(e, win));
            }
        }
        v.push(peak);
        v.push(recovery);
        v.push(to_time(first_sustained(inside_focus, 0, hold), 0));
        v.push(mean(finite_nees.iter().copied()));
        v.push(mean(t.nis.iter().flatten().copied()));
        v.push(if finite_nees.is_empty() {
            f64::NAN
        } else {
            finite_nees.iter().filter(|v| **v > upper).count() as f64 / finite_nees.len() as f64
        });
        for ins in &inside {
            v.push(share(ins));
        }
        for u in &t.u {
            v.push(rmse(u.iter().copied()));
        }
        v.push(share(&saturated));
        v.push(upright.iter().fold(0.0f64, |m, x| m.max(x.abs())));
        v.push(if t.fell { 0.0 } else { 1.0 });
        v.push(settling);
        let (rmse_a, spread_a) = analysis_rmse_spread(t);
        v.push(rmse_a);
        v.push(spread_a);
        let whole = Some(0..n);
        for win in [&whole, &w.pre, &w.post, &w.rest] {
            for s in 0..ns {
                v.push(match (win, t.bound.get(s)) {
                    (Some(r), Some(b)) => bound_rms(b, r),
                    _ => f64::NAN,
                });
            }
        }
        Self {
            values: v,
            stayed_up: !t.fell,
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
        b_tt: Vec<f64>,
        b_oo: Vec<f64>,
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
            b_tt: vec![0.5; n],
            b_oo: (0..n).map(|k| 0.01 * (k + 1) as f64).collect(),
        }
    }

    fn trace(f: &Fixture) -> TraceRef<'_> {
        TraceRef {
            dt: 0.1,
            limits: &[15.0],
            disturbance: Some(4),
            planned_steps: 10,
            truth: vec![&f.theta_true, &f.omega_true],
            estimate: vec![&f.theta_hat, &f.omega_hat],
            variance: vec![&f.p_tt, &f.p_oo],
            nees: &f.nees,
            nis: &f.nis,
            u: vec![&f.u],
            u_cmd: vec![&f.u_cmd],
            fell: false,
            focus: 1,
            upright: 0,
            analysis: vec![2, 5, 9, 12],
            bound: vec![&f.b_tt, &f.b_oo],
        }
    }

    /// The pendulum's metric names, for looking values up by name.
    fn get(m: &RunMetrics, name: &str) -> f64 {
        let layout = estlab_model::Layout {
            plant: "test",
            states: vec![
                estlab_model::layout::StateDef {
                    name: "theta",
                    symbol: "θ",
                    unit: "rad",
                    quantity: "angle",
                    rate: Some(1),
                },
                estlab_model::layout::StateDef {
                    name: "omega",
                    symbol: "ω",
                    unit: "rad/s",
                    quantity: "velocity",
                    rate: None,
                },
            ],
            sensors: vec![],
            inputs: vec![estlab_model::layout::InputDef {
                name: "torque",
                unit: "N·m",
            }],
            focus: 1,
            upright: 0,
            cov_names: None,
            z_names: None,
            cov_block: None,
            shown: None,
            phase: None,
            inputs_by_name: false,
        };
        let defs = metric_defs(&layout);
        assert_eq!(defs.len(), m.values.len());
        let i = defs.iter().position(|d| d.name == name).expect(name);
        m.values[i]
    }

    #[test]
    fn metrics_of_a_hand_built_trace() {
        let f = fixture();
        let m = RunMetrics::compute(&trace(&f));
        // θ error is zero everywhere.
        assert_eq!(get(&m, "rmse_theta"), 0.0);
        // ω errors: eight of 0.1, then 3.0 and 1.0 → √((8·0.01 + 9 + 1)/10).
        let expected = ((8.0 * 0.01 + 9.0 + 1.0) / 10.0f64).sqrt();
        assert!((get(&m, "rmse_omega") - expected).abs() < 1e-12);
        assert!((get(&m, "rmse_omega_pre") - 0.1).abs() < 1e-12);
        // post window = 1 s = 10 steps, clipped to the run: steps 4..10.
        let post = ((9.0 + 1.0 + 4.0 * 0.01) / 6.0f64).sqrt();
        assert!((get(&m, "rmse_omega_post") - post).abs() < 1e-12);
        assert!(
            get(&m, "rmse_omega_rest").is_nan(),
            "the rest window is empty"
        );
        assert_eq!(get(&m, "peak_omega_error"), 3.0);
        // Back inside 2σ from step 6 and the 0.5 s hold (5 steps: 6..=10) does not fit
        // in 10 steps; with steps 6..=9 only four are left → not recovered.
        assert!(get(&m, "recovery_time").is_nan());
        // From the start the error is inside for steps 0..=3 (four < five): the
        // first sustained stretch is 6..=10, which does not fit either.
        assert!(get(&m, "convergence_time").is_nan());
        assert!((get(&m, "mean_nees") - 100.8).abs() < 1e-12); // (8 + 900 + 100)/10
        assert_eq!(get(&m, "mean_nis"), 1.0);
        assert_eq!(get(&m, "nees_above_share"), 0.2);
        assert_eq!(get(&m, "coverage_theta"), 1.0);
        assert_eq!(get(&m, "coverage_omega"), 0.8);
        let rms = ((9.0 + 16.0 + 225.0 + 225.0) / 10.0f64).sqrt();
        assert!((get(&m, "rms_torque") - rms).abs() < 1e-12);
        assert_eq!(get(&m, "saturated_share"), 0.2);
        assert_eq!(get(&m, "max_abs_theta"), 0.3);
        assert!(m.stayed_up);
        // |θ| > 0.1 last at step 5 → settled from step 6, 0.2 s after the disturbance.
        assert!((get(&m, "settling_time") - 0.2).abs() < 1e-12);
        // Analysis steps 2, 5, 9 (12 is past the end): errors (0, 0.1), (0, 1.0),
        // (0, 0.1); variances (1, 0.01) at each.
        let rms = |e: f64| (e * e / 2.0f64).sqrt();
        let expected = (rms(0.1) + rms(1.0) + rms(0.1)) / 3.0;
        assert!((get(&m, "rmse_state_a") - expected).abs() < 1e-15);
        assert!((get(&m, "spread_a") - (1.01f64 / 2.0).sqrt()).abs() < 1e-15);
        // The bound: √(mean B_ii) per window; B_ωω = 0.01·(k + 1).
        assert!((get(&m, "pcrb_theta") - 0.5f64.sqrt()).abs() < 1e-15);
        let b = |r: std::ops::Range<usize>| {
            (r.clone().map(|k| 0.01 * (k + 1) as f64).sum::<f64>() / r.len() as f64).sqrt()
        };
        assert!((get(&m, "pcrb_omega") - b(0..10)).abs() < 1e-15);
        assert!((get(&m, "pcrb_omega_pre") - b(0..4)).abs() < 1e-15);
        assert!((get(&m, "pcrb_omega_post") - b(4..10)).abs() < 1e-15);
        assert!(
            get(&m, "pcrb_omega_rest").is_nan(),
            "the rest window is empty"
        );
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
        assert!(
            (get(&m, "recovery_time") - 0.2).abs() < 1e-12,
            "{}",
            get(&m, "recovery_time")
        );
        assert!((get(&m, "convergence_time") - 0.6).abs() < 1e-12);
    }

    #[test]
    fn sustained_rule() {
        let v = [true, false, true, true, true, false];
        assert_eq!(first_sustained(&v, 0, 3), Some(2));
        assert_eq!(first_sustained(&v, 0, 4), None);
        assert_eq!(first_sustained(&v, 3, 2), Some(3));
    }
}
