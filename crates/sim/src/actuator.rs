//! Actuator models: what stands between the controller's command and the
//! input the plant feels (docs/actuator.md).
//!
//! Each control step `k` the command `c_k` (every input alike) goes through
//!
//! 1. the dead zone: `0` where `|c_k| < dead_zone`, else `c_k`;
//! 2. the gain and offset: `gain·v + offset`;
//! 3. the plant's input limits (the clip every plant has);
//! 4. the rate limit: at most `rate_limit·dt` from the last step's value
//!    (which starts at 0, a motor at rest);
//! 5. the first-order lag with time constant `lag` (0: none): the applied
//!    input is `τ(t)` with `τ̇ = (a_k − τ)/lag` over the step, `a_k` the held
//!    output of 1–4, so that `τ(t_k + s) = a_k + (τ_k − a_k)·e^{−s/lag}`
//!    exactly, and `τ` starts at 0.
//!
//! The truth applies `τ(t)` inside its integrator (at each Runge–Kutta stage's
//! time). The filters predict with one input per step: the step's mean
//! applied input when they know the actuator (`filters_know_actuator`, the
//! default), else the commanded input clipped to the limits — what they saw
//! before actuators existed.

use nalgebra::SVector;
use serde::Deserialize;

/// `actuator:` as written (in the plant section or in a scenario).
#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ActuatorCfg {
    /// The torque (input) per unit command (default 1).
    pub gain: Option<f64>,
    /// Added after the gain (default 0).
    pub offset: Option<f64>,
    /// Commands with `|c| <` this give 0 (default 0).
    pub dead_zone: Option<f64>,
    /// The applied input's largest change per second (default `.inf`).
    pub rate_limit: Option<f64>,
    /// First-order lag time constant in seconds (default 0: none).
    pub lag: Option<f64>,
    /// Whether the filters predict with the applied input (default true) or
    /// with the commanded input, clipped.
    pub filters_know_actuator: Option<bool>,
}

/// A checked actuator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Actuator {
    /// Input per unit command.
    pub gain: f64,
    /// Added after the gain.
    pub offset: f64,
    /// Commands below it in magnitude give 0.
    pub dead_zone: f64,
    /// Largest change of the applied input per second (`inf`: none).
    pub rate_limit: f64,
    /// Lag time constant (s; 0: none).
    pub lag: f64,
    /// Whether the filters predict with the applied input.
    pub filters_know: bool,
}

/// The fields identify may fit, with their units and whether they are
/// positive (fitted on a log scale).
pub const FIELDS: [(&str, &str, bool); 5] = [
    ("gain", "", true),
    ("offset", "input", false),
    ("dead_zone", "input", true),
    ("rate_limit", "input/s", true),
    ("lag", "s", true),
];

impl Actuator {
    /// The ideal actuator (applied = commanded, clipped).
    pub const IDEAL: Actuator = Actuator {
        gain: 1.0,
        offset: 0.0,
        dead_zone: 0.0,
        rate_limit: f64::INFINITY,
        lag: 0.0,
        filters_know: true,
    };

    /// Checks `cfg`; an error names the field (`at` is its section's path)
    /// and what it must be.
    pub fn check(cfg: &ActuatorCfg, at: &str) -> Result<Actuator, Vec<(String, String)>> {
        let mut errors = Vec::new();
        let mut field =
            |name: &str, v: Option<f64>, default: f64, ok: fn(f64) -> bool, must: &str| {
                let v = v.unwrap_or(default);
                if !ok(v) {
                    errors.push((format!("{at}.{name}"), format!("{v} is not {must}")));
                }
                v
            };
        let a = Actuator {
            gain: field(
                "gain",
                cfg.gain,
                1.0,
                |v| v.is_finite() && v > 0.0,
                "a positive finite number (a reversed actuator is a sign in the controller)",
            ),
            offset: field("offset", cfg.offset, 0.0, f64::is_finite, "a finite number"),
            dead_zone: field(
                "dead_zone",
                cfg.dead_zone,
                0.0,
                |v| v.is_finite() && v >= 0.0,
                "a finite number ≥ 0",
            ),
            rate_limit: field(
                "rate_limit",
                cfg.rate_limit,
                f64::INFINITY,
                |v| v > 0.0,
                "positive (.inf: no limit)",
            ),
            lag: field(
                "lag",
                cfg.lag,
                0.0,
                |v| v.is_finite() && v >= 0.0,
                "a finite number of seconds ≥ 0 (0: no lag)",
            ),
            filters_know: cfg.filters_know_actuator.unwrap_or(true),
        };
        if errors.is_empty() {
            Ok(a)
        } else {
            Err(errors)
        }
    }

    /// The value of field `name` ([`FIELDS`]).
    pub fn field(&self, name: &str) -> Option<f64> {
        Some(match name {
            "gain" => self.gain,
            "offset" => self.offset,
            "dead_zone" => self.dead_zone,
            "rate_limit" => self.rate_limit,
            "lag" => self.lag,
            _ => return None,
        })
    }

    /// Steps 1–3 of the module's pipeline for one input.
    #[inline]
    fn shaped(&self, c: f64, limit: f64) -> f64 {
        let v = if c.abs() < self.dead_zone { 0.0 } else { c };
        (self.gain * v + self.offset).clamp(-limit, limit)
    }

    /// In words, for reports.
    pub fn describe(&self) -> String {
        let mut parts = Vec::new();
        if self.gain != 1.0 {
            parts.push(format!("gain {}", self.gain));
        }
        if self.offset != 0.0 {
            parts.push(format!("offset {}", self.offset));
        }
        if self.dead_zone > 0.0 {
            parts.push(format!("dead zone {}", self.dead_zone));
        }
        if self.rate_limit.is_finite() {
            parts.push(format!("rate limit {}/s", self.rate_limit));
        }
        if self.lag > 0.0 {
            parts.push(format!("lag {} s", self.lag));
        }
        if parts.is_empty() {
            parts.push("ideal".into());
        }
        format!(
            "{}; the filters {}",
            parts.join(", "),
            if self.filters_know {
                "know it"
            } else {
                "see the command, clipped"
            }
        )
    }
}

/// One step of an actuator: the held output `a` of steps 1–4 and the lag's
/// value `tau0` at the step's start.
#[derive(Debug, Clone, Copy)]
pub struct Applied<const U: usize> {
    /// The held target of the lag (the applied input without a lag).
    pub held: SVector<f64, U>,
    /// The lag's output at the step's start.
    pub start: SVector<f64, U>,
    /// The lag time constant (0: none).
    pub lag: f64,
}

impl<const U: usize> Applied<U> {
    /// The applied input `s` seconds into the step.
    #[inline]
    pub fn at(&self, s: f64) -> SVector<f64, U> {
        if self.lag > 0.0 {
            let e = (-s / self.lag).exp();
            self.held + (self.start - self.held) * e
        } else {
            self.held
        }
    }

    /// The mean applied input over a step of `dt`:
    /// `a + (τ₀ − a)·(lag/dt)·(1 − e^{−dt/lag})`.
    #[inline]
    pub fn mean(&self, dt: f64) -> SVector<f64, U> {
        if self.lag > 0.0 {
            let f = self.lag / dt * -(-dt / self.lag).exp_m1();
            self.held + (self.start - self.held) * f
        } else {
            self.held
        }
    }
}

/// An actuator's memory: the last rate-limited output and the lag's state,
/// both 0 at the start (a motor at rest).
#[derive(Debug, Clone, Copy)]
pub struct ActuatorState<const U: usize> {
    held: SVector<f64, U>,
    tau: SVector<f64, U>,
}

impl<const U: usize> Default for ActuatorState<U> {
    fn default() -> Self {
        Self {
            held: SVector::zeros(),
            tau: SVector::zeros(),
        }
    }
}

impl<const U: usize> ActuatorState<U> {
    /// The step with command `c` (limits `limits`, step `dt`), advancing the
    /// state to the step's end.
    pub fn step(
        &mut self,
        a: &Actuator,
        c: &SVector<f64, U>,
        limits: &SVector<f64, U>,
        dt: f64,
    ) -> Applied<U> {
        let max_change = a.rate_limit * dt;
        let held = SVector::<f64, U>::from_fn(|r, _| {
            let target = a.shaped(c[r], limits[r]);
            if max_change.is_finite() {
                target.clamp(self.held[r] - max_change, self.held[r] + max_change)
            } else {
                target
            }
        });
        self.held = held;
        let out = Applied {
            held,
            start: self.tau,
            lag: a.lag,
        };
        self.tau = if a.lag > 0.0 { out.at(dt) } else { held };
        out
    }
}

/// The inputs the filters predict with over the first `steps` of a run's
/// commands `commands[r][k]`: each step's mean applied input when they know
/// `a`, else the command clipped.
pub fn filter_inputs<const U: usize>(
    a: &Actuator,
    commands: &[Vec<f64>],
    steps: usize,
    limits: &SVector<f64, U>,
    dt: f64,
) -> Vec<SVector<f64, U>> {
    let n = steps;
    let mut state = ActuatorState::<U>::default();
    (0..n)
        .map(|k| {
            let c = SVector::<f64, U>::from_fn(|r, _| commands[r][k]);
            if a.filters_know {
                state.step(a, &c, limits, dt).mean(dt)
            } else {
                SVector::<f64, U>::from_fn(|r, _| c[r].clamp(-limits[r], limits[r]))
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn act(f: impl FnOnce(&mut Actuator)) -> Actuator {
        let mut a = Actuator::IDEAL;
        f(&mut a);
        a
    }

    fn one(a: &Actuator, cs: &[f64], dt: f64) -> Vec<(f64, f64)> {
        let mut s = ActuatorState::<1>::default();
        let lim = SVector::<f64, 1>::new(15.0);
        cs.iter()
            .map(|&c| {
                let o = s.step(a, &SVector::<f64, 1>::new(c), &lim, dt);
                (o.held[0], o.mean(dt)[0])
            })
            .collect()
    }

    #[test]
    fn the_ideal_actuator_is_the_clip() {
        let out = one(
            &Actuator::IDEAL,
            &[-20.0, -3.5, 0.0, 1e-9, 14.0, 99.0],
            0.02,
        );
        let want = [-15.0, -3.5, 0.0, 1e-9, 14.0, 15.0];
        for ((h, m), w) in out.iter().zip(want) {
            assert_eq!(*h, w);
            assert_eq!(*m, w);
        }
    }

    #[test]
    fn dead_zone_gain_offset_and_limits_in_that_order() {
        let a = act(|a| {
            a.dead_zone = 1.0;
            a.gain = 0.8;
            a.offset = 0.5;
        });
        let out = one(&a, &[0.99, -0.5, 1.0, -2.0, 30.0], 0.02);
        // |c| < 1 → 0 → 0.5; 1.0 passes → 1.3; −2 → −1.1; 30 → 24.5 → 15.
        let want = [0.5, 0.5, 1.3, -1.1, 15.0];
        for ((h, _), w) in out.iter().zip(want) {
            assert!((h - w).abs() < 1e-15, "{h} vs {w}");
        }
    }

    #[test]
    fn the_rate_limit_ramps_from_rest() {
        // 50 N·m/s at dt = 0.02: at most 1 per step.
        let a = act(|a| a.rate_limit = 50.0);
        let out = one(&a, &[10.0, 10.0, 10.0, -0.5, -0.5, 2.0], 0.02);
        let want = [1.0, 2.0, 3.0, 2.0, 1.0, 2.0];
        for ((h, _), w) in out.iter().zip(want) {
            assert!((h - w).abs() < 1e-12, "{h} vs {w}");
        }
    }

    /// The lag's step mean and end value against the closed forms of
    /// `τ̇ = (a − τ)/T` from rest under a constant command: `τ(t) = a(1 −
    /// e^{−t/T})`, whose mean over `[t_k, t_k + dt]` is `a − a·T/dt·(e^{−t_k/T}
    /// − e^{−t_{k+1}/T})`.
    #[test]
    fn the_lag_is_the_first_order_response() {
        let (t, dt, c) = (0.04, 0.02, 3.0);
        let a = act(|a| a.lag = t);
        let mut s = ActuatorState::<1>::default();
        let lim = SVector::<f64, 1>::new(15.0);
        for k in 0..20 {
            let o = s.step(&a, &SVector::<f64, 1>::new(c), &lim, dt);
            let (t0, t1) = (k as f64 * dt, (k + 1) as f64 * dt);
            let start = c * (1.0 - (-t0 / t).exp());
            assert!((o.start[0] - start).abs() < 1e-14, "step {k}");
            assert!((o.at(dt)[0] - c * (1.0 - (-t1 / t).exp())).abs() < 1e-14);
            let mean = c - c * t / dt * ((-t0 / t).exp() - (-t1 / t).exp());
            assert!((o.mean(dt)[0] - mean).abs() < 1e-14, "step {k}");
            // The mean lies between the step's end values.
            assert!(o.mean(dt)[0] > o.start[0] && o.mean(dt)[0] < o.at(dt)[0]);
        }
    }

    #[test]
    fn filters_that_do_not_know_see_the_clipped_command() {
        let a = act(|a| {
            a.gain = 0.5;
            a.filters_know = false;
        });
        let u = filter_inputs::<1>(
            &a,
            &[vec![2.0, 40.0]],
            2,
            &SVector::<f64, 1>::new(15.0),
            0.02,
        );
        assert_eq!((u[0][0], u[1][0]), (2.0, 15.0));
        let known = act(|a| a.gain = 0.5);
        let u = filter_inputs::<1>(
            &known,
            &[vec![2.0, 40.0]],
            2,
            &SVector::<f64, 1>::new(15.0),
            0.02,
        );
        assert_eq!((u[0][0], u[1][0]), (1.0, 15.0));
    }

    #[test]
    fn bad_fields_are_named() {
        let cfg = ActuatorCfg {
            gain: Some(0.0),
            dead_zone: Some(-1.0),
            lag: Some(f64::NAN),
            ..Default::default()
        };
        let e = Actuator::check(&cfg, "plant.actuator").unwrap_err();
        let paths: Vec<&str> = e.iter().map(|(p, _)| p.as_str()).collect();
        assert_eq!(
            paths,
            [
                "plant.actuator.gain",
                "plant.actuator.dead_zone",
                "plant.actuator.lag"
            ]
        );
    }
}
