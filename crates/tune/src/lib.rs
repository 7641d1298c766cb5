//! # estlab-tune — noise scales chosen from the data, with their uncertainty
//!
//! Each model-based estimator's `q_scale` (and with `--params q,r` its
//! `r_scale`) is chosen on a log scale from runs whose inputs and readings
//! stay fixed ([`estlab_sim::refilter`]), by one of three objectives
//! (docs/tuning.md):
//!
//! - **likelihood**: maximise the innovations' log-likelihood (no truth
//!   needed); its 95 % interval is the profile-likelihood set
//!   `2·(ℓ̂ − ℓ_p) ≤ χ²₁(0.95)`, and a side where the profile stays inside
//!   that threshold up to the search bound is *not identifiable*;
//! - **nis**: bring the time-averaged NIS to its expectation (`Σ NIS = Σ m`);
//!   the interval is the set of scales whose `Σ NIS` lies in its χ² band;
//! - **nees**: the same with the NEES (simulation only).
//!
//! The optimiser and root finder are argmin's Brent (one parameter) and
//! Nelder–Mead (two). Scores are summed in run order, so results do not
//! depend on the thread count.

use argmin::core::{CostFunction, Error, Executor, State};
use argmin::solver::brent::{BrentOpt, BrentRoot};
use argmin::solver::neldermead::NelderMead;
use estlab_metrics::chi2::chi2_quantile;
use estlab_sim::refilter::{Scores, refilter};
use estlab_sim::{Experiment, RunTrace};
use rayon::prelude::*;

pub mod identify;

/// The search range of every scale: `[10⁻³, 10³]` times the truth's.
pub const LN_BOUND: f64 = 6.907_755_278_982_137;
/// `χ²₁(0.95)`: the profile-likelihood threshold of a 95 % interval.
pub const CHI2_1_95: f64 = 3.841_458_820_694_124;

/// What the scales are chosen by.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Objective {
    /// The innovations' log-likelihood.
    Likelihood,
    /// Time-averaged NIS at its expectation.
    Nis,
    /// Time-averaged NEES at its expectation (needs the truth).
    Nees,
}

impl Objective {
    /// Its name in the outputs.
    pub fn name(self) -> &'static str {
        match self {
            Objective::Likelihood => "likelihood",
            Objective::Nis => "nis",
            Objective::Nees => "nees",
        }
    }
}

/// One tuned parameter: a row of `tuning.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct Fit {
    /// `q_scale` or `r_scale`.
    pub parameter: &'static str,
    /// The chosen scale.
    pub value: f64,
    /// The 95 % interval's lower end; `None` where the data do not bound it.
    pub lo: Option<f64>,
    /// Its upper end; `None` where the data do not bound it.
    pub hi: Option<f64>,
}

impl Fit {
    /// Bounded on both sides by the data.
    pub fn identifiable(&self) -> bool {
        self.lo.is_some() && self.hi.is_some()
    }
}

/// The objective against one scale, for the plot: `(scale, value)` with
/// `value` = `2·(ℓ̂ − ℓ_p)` (likelihood) or `Σ NIS / Σ m`, `Σ NEES / (n·steps)`.
pub type Profile = Vec<(f64, f64)>;

/// The result for one estimator.
#[derive(Debug, Clone, PartialEq)]
pub struct Tuned {
    /// The tuned parameters, `q_scale` first.
    pub fits: Vec<Fit>,
    /// One profile per fit, in the same order.
    pub profiles: Vec<Profile>,
    /// The objective's threshold lines for the plot (`χ²₁(0.95)`, or the
    /// band's ends as ratios).
    pub thresholds: Vec<f64>,
    /// The scores at the chosen scales.
    pub at_best: Scores,
}

/// Why tuning could not be done.
#[derive(Debug, thiserror::Error)]
pub enum TuneError {
    /// The data cannot be tuned on (said why, for the user).
    #[error("{0}")]
    Refused(String),
    /// argmin reported an error.
    #[error("the optimiser failed: {0}")]
    Optimiser(String),
    /// The filter fails on some run at the parameters the optimiser found, so
    /// there are no scores to report there (never reported as zeros).
    #[error(
        "the filter fails at the optimum q_scale = {q_scale:.6e}, r_scale = {r_scale:.6e} on run {run}: {reason}"
    )]
    FailsAtOptimum {
        /// The `q_scale` found.
        q_scale: f64,
        /// The `r_scale` found (or the configured one).
        r_scale: f64,
        /// The first run whose filter fails there.
        run: u64,
        /// How it fails.
        reason: String,
    },
}

/// The data and what is tuned: the traces of one estimator (its own loop's
/// inputs and readings) and the steps scored (the quiet window before the
/// first disturbance, or all).
pub struct Problem<'a> {
    /// The experiment the traces are of.
    pub exp: &'a Experiment,
    /// The estimator's traces, one per run.
    pub traces: Vec<&'a RunTrace>,
    /// Steps scored per trace: `[0, until)`.
    pub until: Vec<usize>,
    /// The estimator's configured `r_scale` (kept when only `q` is tuned).
    pub r_scale: f64,
    /// Points of each profile drawn for the plot (0: none, for studies that
    /// only need the intervals).
    pub plot_points: usize,
}

impl Problem<'_> {
    /// The pooled scores at `(ln q_scale, ln r_scale)`; `None` if any run's
    /// filter fails there.
    pub fn scores(&self, lq: f64, lr: f64) -> Option<Scores> {
        self.scores_at_best(lq, lr).ok()
    }

    /// [`Problem::scores`], with a failing run as an error naming the run and
    /// why (at the optimum, never reported as a row of zeros). The runs are
    /// scored in parallel and summed in run order.
    fn scores_at_best(&self, lq: f64, lr: f64) -> Result<Scores, TuneError> {
        let (q, r) = (lq.exp(), lr.exp());
        let each: Vec<Result<Scores, String>> = self
            .traces
            .par_iter()
            .zip(self.until.par_iter())
            .map(|(t, &until)| refilter(self.exp, t, q, r, until))
            .collect();
        let mut total = Scores::default();
        for (s, t) in each.into_iter().zip(&self.traces) {
            let s = s.map_err(|reason| TuneError::FailsAtOptimum {
                q_scale: q,
                r_scale: r,
                run: t.run,
                reason,
            })?;
            total.add(&s);
        }
        Ok(total)
    }

    fn log_likelihood(&self, lq: f64, lr: f64) -> f64 {
        self.scores(lq, lr)
            .map_or(f64::NEG_INFINITY, |s| s.log_likelihood)
    }
}

/// A scalar function as an argmin problem.
struct Scalar<F: Fn(f64) -> f64>(F);

impl<F: Fn(f64) -> f64> CostFunction for Scalar<F> {
    type Param = f64;
    type Output = f64;
    fn cost(&self, x: &f64) -> Result<f64, Error> {
        let v = (self.0)(*x);
        // Brent needs finite values: a failed filter is a very bad fit (the
        // sign kept, for the root finder).
        Ok(if v.is_nan() {
            1e300
        } else {
            v.clamp(-1e300, 1e300)
        })
    }
}

/// A function of the two log-scales as an argmin problem.
struct Pair<F: Fn(f64, f64) -> f64>(F);

impl<F: Fn(f64, f64) -> f64> CostFunction for Pair<F> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, x: &Vec<f64>) -> Result<f64, Error> {
        let v = (self.0)(x[0], x[1]);
        Ok(if v.is_finite() { v } else { 1e300 })
    }
}

/// The minimiser of `f` on `[a, b]` (argmin's Brent).
fn minimise(f: impl Fn(f64) -> f64, a: f64, b: f64) -> Result<f64, TuneError> {
    let res = Executor::new(Scalar(f), BrentOpt::new(a, b).set_tolerance(1.5e-8, 1e-6))
        .configure(|s| s.max_iters(200))
        .run()
        .map_err(|e| TuneError::Optimiser(e.to_string()))?;
    res.state()
        .get_best_param()
        .copied()
        .ok_or_else(|| TuneError::Optimiser("Brent returned no point".into()))
}

/// The root of `f` in `[a, b]`, where `f(a)` and `f(b)` differ in sign
/// (argmin's Brent root finder).
fn root(f: impl Fn(f64) -> f64, a: f64, b: f64) -> Result<f64, TuneError> {
    root_to(f, a, b, 1e-6)
}

/// [`root`] to the tolerance `tol` in `x`.
fn root_to(f: impl Fn(f64) -> f64, a: f64, b: f64, tol: f64) -> Result<f64, TuneError> {
    let res = Executor::new(Scalar(f), BrentRoot::new(a, b, tol))
        .configure(|s| s.max_iters(200))
        .run()
        .map_err(|e| TuneError::Optimiser(e.to_string()))?;
    res.state()
        .get_best_param()
        .copied()
        .ok_or_else(|| TuneError::Optimiser("Brent returned no root".into()))
}

/// Where `g` (decreasing away from `x0` on that side) crosses 0 between `x0`
/// and `bound`; `None` if it stays above up to the bound (not bounded there).
fn crossing(g: &impl Fn(f64) -> f64, x0: f64, bound: f64) -> Result<Option<f64>, TuneError> {
    crossing_to(g, x0, bound, 1e-6)
}

/// [`crossing`] with the root found to `tol` in `x`.
fn crossing_to(
    g: &impl Fn(f64) -> f64,
    x0: f64,
    bound: f64,
    tol: f64,
) -> Result<Option<f64>, TuneError> {
    if g(x0) <= 0.0 {
        return Err(TuneError::Optimiser(
            "the objective at the chosen value is not above the interval's threshold: the optimiser did not converge there (a multimodal or failing objective)".into(),
        ));
    }
    if g(bound) >= 0.0 {
        return Ok(None);
    }
    let (a, b) = if bound < x0 { (bound, x0) } else { (x0, bound) };
    let r = root_to(g, a, b, tol)?;
    // A "crossing" where the objective jumps (the filter fails on a run, or
    // falls off a cliff) is no bound the data give: 0.1 % further on, a
    // smooth objective has moved by far less than 1.
    let step = 1e-3 * (bound - x0).signum();
    let beyond = g(r + step);
    if !(beyond.is_finite() && beyond.abs() < 1.0) {
        return Ok(None);
    }
    Ok(Some(r))
}

/// `n` log-spaced points between `a` and `b` (log scales).
fn grid(a: f64, b: f64, n: usize) -> Vec<f64> {
    if n < 2 {
        return Vec::new();
    }
    (0..n)
        .map(|i| a + (b - a) * i as f64 / (n - 1) as f64)
        .collect()
}

/// The plotted range around an interval: twice its width (at least a factor
/// of 3) beyond each end, within the search bounds.
fn plot_range(x: f64, lo: Option<f64>, hi: Option<f64>) -> (f64, f64) {
    // Twice the interval's width beyond each end (×3 at least).
    let (wl, wh) = (
        lo.map_or(1.1, |l| 2.0 * (x - l)),
        hi.map_or(1.1, |h| 2.0 * (h - x)),
    );
    let a = lo.map_or(-LN_BOUND, |l| l - wl.max(1.1));
    let b = hi.map_or(LN_BOUND, |h| h + wh.max(1.1));
    (a.max(-LN_BOUND), b.min(LN_BOUND))
}

/// Tunes `q_scale` (and `r_scale` when `both`) of one estimator by the
/// likelihood.
pub fn by_likelihood(p: &Problem<'_>, both: bool) -> Result<Tuned, TuneError> {
    let lr0 = p.r_scale.ln();
    if !both {
        let x = minimise(|lq| -p.log_likelihood(lq, lr0), -LN_BOUND, LN_BOUND)?;
        let best = p.log_likelihood(x, lr0);
        let g = |lq: f64| p.log_likelihood(lq, lr0) - (best - CHI2_1_95 / 2.0);
        let lo = crossing(&g, x, -LN_BOUND)?;
        let hi = crossing(&g, x, LN_BOUND)?;
        let (a, b) = plot_range(x, lo, hi);
        let profile = grid(a, b, p.plot_points)
            .into_iter()
            .map(|lq| (lq.exp(), 2.0 * (best - p.log_likelihood(lq, lr0))))
            .collect();
        return Ok(Tuned {
            fits: vec![Fit {
                parameter: "q_scale",
                value: x.exp(),
                lo: lo.map(f64::exp),
                hi: hi.map(f64::exp),
            }],
            profiles: vec![profile],
            thresholds: vec![CHI2_1_95],
            at_best: p.scores_at_best(x, lr0)?,
        });
    }
    // Both: Nelder–Mead from the configured point, then each parameter's
    // profile likelihood (the other one maximised by Brent at each point).
    let start = vec![0.0f64, lr0];
    let simplex = vec![
        start.clone(),
        vec![start[0] + 0.7, start[1]],
        vec![start[0], start[1] + 0.7],
    ];
    let nm = NelderMead::new(simplex)
        .with_sd_tolerance(1e-10)
        .map_err(|e| TuneError::Optimiser(e.to_string()))?;
    let res = Executor::new(Pair(|lq, lr| -p.log_likelihood(lq, lr)), nm)
        .configure(|s| s.max_iters(400))
        .run()
        .map_err(|e| TuneError::Optimiser(e.to_string()))?;
    let xy = res
        .state()
        .get_best_param()
        .cloned()
        .ok_or_else(|| TuneError::Optimiser("Nelder–Mead returned no point".into()))?;
    let (lq, lr) = (
        xy[0].clamp(-LN_BOUND, LN_BOUND),
        xy[1].clamp(-LN_BOUND, LN_BOUND),
    );
    let best = p.log_likelihood(lq, lr);
    let mut fits = Vec::new();
    let mut profiles = Vec::new();
    for (k, name) in [(0usize, "q_scale"), (1, "r_scale")] {
        let x = if k == 0 { lq } else { lr };
        let profiled = |v: f64| -> f64 {
            let other = minimise(
                |w| {
                    -if k == 0 {
                        p.log_likelihood(v, w)
                    } else {
                        p.log_likelihood(w, v)
                    }
                },
                -LN_BOUND,
                LN_BOUND,
            );
            match other {
                Ok(w) if k == 0 => p.log_likelihood(v, w),
                Ok(w) => p.log_likelihood(w, v),
                Err(_) => f64::NEG_INFINITY,
            }
        };
        let g = |v: f64| profiled(v) - (best - CHI2_1_95 / 2.0);
        let lo = crossing(&g, x, -LN_BOUND)?;
        let hi = crossing(&g, x, LN_BOUND)?;
        let (a, b) = plot_range(x, lo, hi);
        profiles.push(
            grid(a, b, p.plot_points / 2)
                .into_iter()
                .map(|v| (v.exp(), 2.0 * (best - profiled(v))))
                .collect(),
        );
        fits.push(Fit {
            parameter: name,
            value: x.exp(),
            lo: lo.map(f64::exp),
            hi: hi.map(f64::exp),
        });
    }
    Ok(Tuned {
        fits,
        profiles,
        thresholds: vec![CHI2_1_95],
        at_best: p.scores_at_best(lq, lr)?,
    })
}

/// Tunes `q_scale` (R kept at the configured `r_scale`) so that the pooled
/// NIS (`Objective::Nees`: NEES) equals its expectation; the interval is where
/// it lies in its two-sided 95 % χ² band.
pub fn by_consistency(
    p: &Problem<'_>,
    objective: Objective,
    n_states: usize,
) -> Result<Tuned, TuneError> {
    let lr0 = p.r_scale.ln();
    let stat = |lq: f64| -> Option<(f64, f64)> {
        let s = p.scores(lq, lr0)?;
        Some(match objective {
            Objective::Nees => (s.nees_sum, (n_states * s.nees_steps) as f64),
            _ => (s.nis_sum, s.nis_dof as f64),
        })
    };
    let Some((_, dof)) = stat(0.0) else {
        return Err(TuneError::Refused(
            "the filter fails at the truth's scale on these runs".into(),
        ));
    };
    if dof == 0.0 {
        return Err(TuneError::Refused(match objective {
            Objective::Nees => "no step has a truth to compute the NEES against (a log): use --objective likelihood or nis".into(),
            _ => "no reading to compute the NIS of".into(),
        }));
    }
    let (band_lo, band_hi) = (
        chi2_quantile(dof, 0.025).unwrap_or(f64::NAN),
        chi2_quantile(dof, 0.975).unwrap_or(f64::NAN),
    );
    // ln(Σ / target): decreasing in the scale (more Q, larger S and P).
    let rel = |lq: f64, target: f64| stat(lq).map_or(f64::INFINITY, |(v, _)| (v / target).ln());
    let (at_lo, at_hi) = (rel(-LN_BOUND, dof), rel(LN_BOUND, dof));
    if !(at_lo > 0.0 && at_hi < 0.0) {
        return Err(TuneError::Refused(format!(
            "no scale in [1e-3, 1e3] brings the time-averaged {} to its expectation (it is {:.3} and {:.3} of it at the ends)",
            objective.name().to_uppercase(),
            at_lo.exp(),
            at_hi.exp()
        )));
    }
    let centre = root(|lq| rel(lq, dof), -LN_BOUND, LN_BOUND)?;
    // The band's ends: Σ at its upper quantile gives the interval's low end
    // (Σ falls as the scale grows), at its lower quantile the high end.
    let lo = crossing(&|lq| -rel(lq, band_hi), centre, -LN_BOUND)?;
    let hi = crossing(&|lq| rel(lq, band_lo), centre, LN_BOUND)?;
    let (a, b) = plot_range(centre, lo, hi);
    let profile = grid(a, b, p.plot_points)
        .into_iter()
        .map(|lq| (lq.exp(), rel(lq, dof).exp()))
        .collect();
    Ok(Tuned {
        fits: vec![Fit {
            parameter: "q_scale",
            value: centre.exp(),
            lo: lo.map(f64::exp),
            hi: hi.map(f64::exp),
        }],
        profiles: vec![profile],
        thresholds: vec![band_lo / dof, band_hi / dof],
        at_best: p.scores_at_best(centre, lr0)?,
    })
}
