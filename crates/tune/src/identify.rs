//! Named parameters fitted by a log-likelihood, with 95 % profile-likelihood
//! intervals, the correlation matrix at the optimum and identifiability
//! warnings: what `estlab identify` runs (docs/identification.md).
//!
//! The objective is any log-likelihood `ℓ(θ)` of the parameters' natural
//! values (`None` where it cannot be computed: a filter failed). A positive
//! parameter is searched on a log scale, `y = ln θ`, within a factor of 1000
//! of its start; any other on a linear scale, within `±max(10·|start|, 1)` of
//! it. Nelder–Mead (argmin) maximises `ℓ` from the start and is restarted
//! from its best point until a restart gains less than `1e-6`; a search that
//! runs out of iterations is reported as not converged with its last point,
//! never as a result.
//!
//! Each parameter's 95 % interval is the profile-likelihood set
//! `2·(ℓ̂ − ℓ_p(θ_i)) ≤ χ²₁(0.95)`, where `ℓ_p` maximises over the other
//! parameters (Nelder–Mead again, warm-started); its ends are Brent roots
//! between the optimum and the search bound. The information matrix is the
//! negated central-difference Hessian of `ℓ` in `y`, and the correlation
//! matrix is that of its inverse.

use crate::{CHI2_1_95, TuneError, crossing_to};
use argmin::core::{CostFunction, Error, Executor, State, TerminationReason, TerminationStatus};
use argmin::solver::neldermead::NelderMead;
use nalgebra::{DMatrix, SymmetricEigen};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Above this condition number of the information matrix the parameters are
/// flagged as not separately identifiable.
pub const MAX_CONDITION: f64 = 1e8;

/// One parameter to fit.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamSpec {
    /// Its name (the YAML key).
    pub name: String,
    /// Where the search starts: the plant's value.
    pub start: f64,
    /// Searched as `ln θ` (a positive parameter).
    pub log_scale: bool,
}

impl ParamSpec {
    /// The search coordinate of a value.
    fn to_y(&self, v: f64) -> f64 {
        if self.log_scale { v.ln() } else { v }
    }

    /// The value of a search coordinate.
    fn to_value(&self, y: f64) -> f64 {
        if self.log_scale { y.exp() } else { y }
    }

    /// The search range in `y`.
    pub fn bounds(&self) -> (f64, f64) {
        let y0 = self.to_y(self.start);
        let half = if self.log_scale {
            crate::LN_BOUND
        } else {
            (10.0 * self.start.abs()).max(1.0)
        };
        (y0 - half, y0 + half)
    }

    /// The search range in the parameter's own units.
    pub fn value_bounds(&self) -> (f64, f64) {
        let (a, b) = self.bounds();
        (self.to_value(a), self.to_value(b))
    }

    /// The initial simplex step in `y`.
    fn step(&self) -> f64 {
        if self.log_scale {
            0.1
        } else {
            0.1 * self.start.abs().max(0.1)
        }
    }
}

/// One fitted parameter: a row of `identification.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct FittedParam {
    /// Its name.
    pub name: String,
    /// Its start.
    pub start: f64,
    /// The maximum-likelihood value.
    pub value: f64,
    /// The 95 % interval's lower end; `None` where it reaches the search bound.
    pub lo: Option<f64>,
    /// Its upper end; `None` where it reaches the search bound.
    pub hi: Option<f64>,
    /// The profile stays within the threshold over the whole search range.
    pub flat: bool,
}

impl FittedParam {
    /// Bounded on both sides by the data.
    pub fn identifiable(&self) -> bool {
        self.lo.is_some() && self.hi.is_some()
    }
}

/// The result of a fit.
#[derive(Debug, Clone, PartialEq)]
pub struct Fitted {
    /// The parameters, in the order asked for.
    pub params: Vec<FittedParam>,
    /// `ℓ` at the start.
    pub start_log_likelihood: f64,
    /// `ℓ̂`, at the optimum.
    pub log_likelihood: f64,
    /// The correlation matrix at the optimum (NaN where the information is
    /// not positive definite).
    pub correlation: Vec<Vec<f64>>,
    /// The information matrix's condition number (in the search coordinates;
    /// infinite where it is not positive definite).
    pub condition: f64,
    /// Each parameter's profile, `(value, 2·(ℓ̂ − ℓ_p))`, for the plot.
    pub profiles: Vec<Vec<(f64, f64)>>,
    /// What the data do not pin down, each naming the parameters involved.
    pub warnings: Vec<String>,
    /// How many times `ℓ` was evaluated.
    pub evaluations: usize,
}

/// How finely to look.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitOptions {
    /// Points of each profile drawn for the plot (0: none).
    pub plot_points: usize,
    /// Nelder–Mead iterations per parameter and search.
    pub iterations_per_param: u64,
    /// Profile-likelihood intervals (true), or the Wald intervals of the
    /// information matrix at the optimum, `ŷ ± z₀.₉₇₅·se` on the fitted scale
    /// (false: no profile is searched, a fit of many parameters is the
    /// optimum's cost alone).
    pub profiles: bool,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            plot_points: 11,
            iterations_per_param: 400,
            profiles: true,
        }
    }
}

/// Why there is no fit.
#[derive(Debug, thiserror::Error)]
pub enum FitError {
    /// `ℓ` cannot be computed at the start.
    #[error(
        "the log-likelihood cannot be computed at the start ({0}): start from values at which the filter runs"
    )]
    StartFails(String),
    /// The optimiser ran out of iterations: its last point is no result.
    #[error(
        "the optimiser did not converge in {iterations} iterations; its last point was {last} (log-likelihood {log_likelihood:.6}): not a result"
    )]
    NotConverged {
        /// Iterations spent.
        iterations: u64,
        /// The last point, `name = value, …`.
        last: String,
        /// `ℓ` there.
        log_likelihood: f64,
    },
    /// argmin failed.
    #[error("{0}")]
    Optimiser(#[from] TuneError),
}

/// `−ℓ` of the free coordinates, with the fixed ones filled in, as an argmin
/// problem; outside the bounds or where `ℓ` fails it is `1e300`.
struct Negated<'a, F> {
    ll: &'a F,
    specs: &'a [ParamSpec],
    fixed: Option<(usize, f64)>,
    evaluations: &'a AtomicUsize,
}

impl<F> Clone for Negated<'_, F> {
    fn clone(&self) -> Self {
        Self { ..*self }
    }
}

impl<F: Fn(&[f64]) -> Option<f64>> Negated<'_, F> {
    /// The full coordinate vector from the free ones.
    fn full(&self, free: &[f64]) -> Vec<f64> {
        match self.fixed {
            None => free.to_vec(),
            Some((i, v)) => {
                let mut y = free.to_vec();
                y.insert(i, v);
                y
            }
        }
    }

    fn value(&self, y: &[f64]) -> f64 {
        if y.iter().zip(self.specs).any(|(v, s)| {
            let (a, b) = s.bounds();
            !(a..=b).contains(v)
        }) {
            return 1e300;
        }
        let theta: Vec<f64> = y
            .iter()
            .zip(self.specs)
            .map(|(v, s)| s.to_value(*v))
            .collect();
        self.evaluations.fetch_add(1, Ordering::Relaxed);
        match (self.ll)(&theta) {
            Some(l) if l.is_finite() => -l,
            _ => 1e300,
        }
    }
}

impl<F: Fn(&[f64]) -> Option<f64>> CostFunction for Negated<'_, F> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, x: &Vec<f64>) -> Result<f64, Error> {
        Ok(self.value(&self.full(x)))
    }
}

/// Maximises over the free coordinates from `from`: `(best point, −ℓ there,
/// converged)`, restarting until a restart gains less than `1e-6`.
fn maximise<F: Fn(&[f64]) -> Option<f64>>(
    problem: &Negated<'_, F>,
    from: Vec<f64>,
    steps: &[f64],
    max_iters: u64,
    precise: bool,
) -> Result<(Vec<f64>, f64, bool, u64), TuneError> {
    // The optimum itself to 1e-10 in ℓ, up to six restarts; a profile's
    // inner maximum (warm-started next to it) to 1e-8, up to two: an error of
    // 1e-5 in ℓ_p moves an interval's end by far less than its accuracy.
    let (tol, restarts, enough) = if precise {
        (1e-10, 6, 1e-6)
    } else {
        (1e-8, 2, 1e-5)
    };
    if from.len() == 1 {
        // One coordinate: Brent's method (Nelder–Mead's two-point simplex can
        // stall short of the optimum) on a bracket around the start, moved
        // and widened while the minimum sits at one of its edges, so that it
        // stays in the start's valley (far away the filter may fail, and a
        // plateau of failures misleads a search over the whole range).
        let k = match problem.fixed {
            Some((0, _)) => 1,
            _ => 0,
        };
        let (a, b) = problem.specs[k].bounds();
        let f = |v: f64| problem.cost(&vec![v]).unwrap_or(1e300);
        let (mut lo, mut hi) = ((from[0] - 0.5).max(a), (from[0] + 0.5).min(b));
        let mut x = from[0];
        for _ in 0..12 {
            x = crate::minimise(f, lo, hi)?;
            let w = hi - lo;
            if x - lo < 1e-3 * w && lo > a {
                (lo, hi) = ((lo - w).max(a), lo + 0.1 * w);
            } else if hi - x < 1e-3 * w && hi < b {
                (lo, hi) = (hi - 0.1 * w, (hi + w).min(b));
            } else {
                break;
            }
        }
        let c = f(x);
        let c0 = f(from[0]);
        return Ok(if c0 < c {
            (from, c0, true, 0)
        } else {
            (vec![x], c, true, 0)
        });
    }
    let mut best = from;
    let mut cost = problem.cost(&best).unwrap_or(1e300);
    let mut spent = 0;
    for restart in 0..restarts {
        if best.is_empty() {
            return Ok((best, cost, true, spent));
        }
        let scale = if restart == 0 { 1.0 } else { 0.5 };
        let mut simplex = vec![best.clone()];
        for (i, s) in steps.iter().enumerate() {
            let mut p = best.clone();
            p[i] += scale * s;
            simplex.push(p);
        }
        let nm = NelderMead::new(simplex)
            .with_sd_tolerance(tol)
            .map_err(|e| TuneError::Optimiser(e.to_string()))?;
        let res = Executor::new(problem.clone(), nm)
            .configure(|s| s.max_iters(max_iters))
            .run()
            .map_err(|e| TuneError::Optimiser(e.to_string()))?;
        let state = res.state();
        spent += state.get_iter();
        let maxed = matches!(
            state.get_termination_status(),
            TerminationStatus::Terminated(TerminationReason::MaxItersReached)
        );
        let (p, c) = (
            state
                .get_best_param()
                .cloned()
                .ok_or_else(|| TuneError::Optimiser("Nelder–Mead returned no point".into()))?,
            state.get_best_cost(),
        );
        let gain = cost - c;
        if c < cost {
            best = p;
            cost = c;
        }
        if !maxed && gain < enough {
            return Ok((best, cost, true, spent));
        }
    }
    Ok((best, cost, false, spent))
}

/// The negated Hessian of `ℓ` in `y` at `y` by central differences (step
/// `h` per coordinate) over the coordinates `free`, in their order; `None`
/// where a point fails.
fn information<F: Fn(&[f64]) -> Option<f64>>(
    problem: &Negated<'_, F>,
    y: &[f64],
    h: &[f64],
    free: &[usize],
) -> Option<DMatrix<f64>> {
    let p = free.len();
    let f = |d: &[(usize, f64)]| -> Option<f64> {
        let mut z = y.to_vec();
        for &(i, s) in d {
            z[i] += s * h[i];
        }
        let v = problem.value(&z);
        (v < 1e299).then_some(v)
    };
    let f0 = f(&[])?;
    let mut m = DMatrix::zeros(p, p);
    for (a, &i) in free.iter().enumerate() {
        // −ℓ's second derivative is the information.
        m[(a, a)] = (f(&[(i, 1.0)])? - 2.0 * f0 + f(&[(i, -1.0)])?) / (h[i] * h[i]);
        for (b, &j) in free.iter().enumerate().take(a) {
            let v = (f(&[(i, 1.0), (j, 1.0)])?
                - f(&[(i, 1.0), (j, -1.0)])?
                - f(&[(i, -1.0), (j, 1.0)])?
                + f(&[(i, -1.0), (j, -1.0)])?)
                / (4.0 * h[i] * h[j]);
            m[(a, b)] = v;
            m[(b, a)] = v;
        }
    }
    Some(m)
}

/// Where `g` (positive at `x0`) first crosses 0 between `x0` and `bound`,
/// walking out in doubling steps from `first` (so that each inner search
/// starts next to the last) and bracketing the crossing for Brent; `None`
/// where it stays positive up to the bound or jumps across 0 (a filter
/// failure or a cliff, as [`crate::crossing`] judges).
fn walk_out(
    g: &impl Fn(f64) -> f64,
    x0: f64,
    bound: f64,
    first: f64,
) -> Result<Option<f64>, TuneError> {
    let dir = (bound - x0).signum();
    let (mut prev, mut d) = (x0, first.abs());
    loop {
        let cur = if (x0 + dir * d - bound) * dir >= 0.0 {
            bound
        } else {
            x0 + dir * d
        };
        if g(cur) < 0.0 {
            // To 1e-4 of the first step (the standard error where there is
            // one): below what the interval is reported to, and below the
            // noise of the warm-started inner searches.
            return crossing_to(g, prev, cur, 1e-4 * first.abs());
        }
        if cur == bound {
            return Ok(None);
        }
        prev = cur;
        d *= 2.0;
    }
}

/// Fits `specs` by maximising `ll`.
///
/// A profile that finds a higher likelihood than the optimum shows the search
/// stopped at a lesser maximum: the fit starts again from that point (at most
/// three times; after that it is reported as not converged).
pub fn fit<F>(ll: F, specs: &[ParamSpec], opts: &FitOptions) -> Result<Fitted, FitError>
where
    F: Fn(&[f64]) -> Option<f64>,
{
    let evaluations = AtomicUsize::new(0);
    let start: Vec<f64> = specs.iter().map(|s| s.start).collect();
    let start_ll = match ll(&start) {
        Some(v) if v.is_finite() => v,
        Some(v) => return Err(FitError::StartFails(format!("it is {v}"))),
        None => return Err(FitError::StartFails("the filter fails there".into())),
    };
    let mut from: Vec<f64> = specs.iter().map(|s| s.to_y(s.start)).collect();
    for attempt in 0..4 {
        match fit_from(&ll, specs, opts, from, start_ll, &evaluations)? {
            Ok(f) => return Ok(f),
            Err((better, l)) => {
                if attempt == 3 {
                    return Err(FitError::NotConverged {
                        iterations: 0,
                        last: better
                            .iter()
                            .zip(specs)
                            .map(|(v, s)| format!("{} = {:.6e}", s.name, s.to_value(*v)))
                            .collect::<Vec<_>>()
                            .join(", "),
                        log_likelihood: l,
                    });
                }
                from = better;
            }
        }
    }
    unreachable!("the loop returns")
}

/// One fit from `y0`: the result, or a better point a profile found.
#[allow(clippy::type_complexity)]
fn fit_from<F>(
    ll: &F,
    specs: &[ParamSpec],
    opts: &FitOptions,
    y0: Vec<f64>,
    start_ll: f64,
    evaluations: &AtomicUsize,
) -> Result<Result<Fitted, (Vec<f64>, f64)>, FitError>
where
    F: Fn(&[f64]) -> Option<f64>,
{
    let p = specs.len();
    let full = Negated {
        ll,
        specs,
        fixed: None,
        evaluations,
    };
    let steps: Vec<f64> = specs.iter().map(ParamSpec::step).collect();
    let max_iters = opts.iterations_per_param * p.max(1) as u64;
    let (y, cost, converged, iters) = maximise(&full, y0, &steps, max_iters, true)?;
    let describe = |y: &[f64]| {
        y.iter()
            .zip(specs)
            .map(|(v, s)| format!("{} = {:.6e}", s.name, s.to_value(*v)))
            .collect::<Vec<_>>()
            .join(", ")
    };
    if !converged {
        return Err(FitError::NotConverged {
            iterations: iters,
            last: describe(&y),
            log_likelihood: -cost,
        });
    }
    let best = -cost;
    // The information and the correlation at the optimum.
    let h: Vec<f64> = specs
        .iter()
        .map(|s| {
            if s.log_scale {
                1e-2
            } else {
                1e-2 * s.step() * 10.0
            }
        })
        .collect();
    // A parameter the optimum leaves at a search bound (within a difference
    // step of it: the data push it there) has no two-sided derivative: the
    // information, the correlation and the standard errors are the other
    // parameters', with it held at the bound.
    let free: Vec<usize> = (0..p)
        .filter(|&i| {
            let (a, b) = specs[i].bounds();
            y[i] - h[i] >= a && y[i] + h[i] <= b
        })
        .collect();
    let mut warnings = Vec::new();
    for i in (0..p).filter(|i| !free.contains(i)) {
        let (a, b) = specs[i].value_bounds();
        let (lo, _) = specs[i].bounds();
        warnings.push(format!(
            "`{}` sits at its search bound {} ({:.4e}): the data push it there; the information, correlation and standard errors are the others', with it held there",
            specs[i].name,
            if (y[i] - lo).abs() <= h[i] { "below" } else { "above" },
            if (y[i] - lo).abs() <= h[i] { a } else { b }
        ));
    }
    let info = information(&full, &y, &h, &free);
    let q = free.len();
    let (correlation, condition, se) = match info.as_ref().filter(|_| q > 0).and_then(|m| {
        let eig = SymmetricEigen::new(m.clone());
        let (lo, hi) = eig
            .eigenvalues
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        (lo > 0.0).then(|| (m.clone(), eig, hi / lo))
    }) {
        Some((m, eig, cond)) => {
            let cov = m
                .try_inverse()
                .unwrap_or_else(|| DMatrix::from_element(q, q, f64::NAN));
            // Back to all p parameters: NaN for those at a bound.
            let at = |i: usize| free.iter().position(|&f| f == i);
            let corr = (0..p)
                .map(|i| {
                    (0..p)
                        .map(|j| match (at(i), at(j)) {
                            (Some(a), Some(b)) => cov[(a, b)] / (cov[(a, a)] * cov[(b, b)]).sqrt(),
                            _ => f64::NAN,
                        })
                        .collect()
                })
                .collect();
            if cond > MAX_CONDITION {
                let (k, _) = eig.eigenvalues.iter().enumerate().fold(
                    (0, f64::INFINITY),
                    |(bk, bv), (k, &v)| {
                        if v < bv { (k, v) } else { (bk, bv) }
                    },
                );
                let v = eig.eigenvectors.column(k);
                let involved: Vec<String> = (0..q)
                    .filter(|&a| v[a].abs() > 0.2)
                    .map(|a| format!("`{}`", specs[free[a]].name))
                    .collect();
                warnings.push(format!(
                    "the information matrix's condition number is {cond:.2e}, above {MAX_CONDITION:.0e}: {} cannot be told apart by these data (their poorly determined combination is {})",
                    involved.join(", "),
                    (0..q)
                        .filter(|&a| v[a].abs() > 0.2)
                        .map(|a| format!(
                            "{:+.2}·{}{}",
                            v[a],
                            if specs[free[a]].log_scale { "ln " } else { "" },
                            specs[free[a]].name
                        ))
                        .collect::<Vec<_>>()
                        .join(" ")
                ));
            }
            let se: Vec<f64> = (0..p)
                .map(|i| at(i).map_or(f64::NAN, |a| cov[(a, a)].sqrt()))
                .collect();
            (corr, cond, se)
        }
        None => {
            if q > 0 {
                warnings.push(format!(
                    "the information matrix at the optimum is not positive definite: the likelihood is flat or ridged in some direction of {} (no correlation matrix)",
                    free.iter()
                        .map(|&i| format!("`{}`", specs[i].name))
                        .collect::<Vec<_>>()
                        .join(", ")
                ));
            }
            (vec![vec![f64::NAN; p]; p], f64::INFINITY, vec![f64::NAN; p])
        }
    };

    // Each parameter's profile likelihood and its interval, and any point
    // better than the optimum a profile comes across.
    let better = std::cell::RefCell::new(None::<(Vec<f64>, f64)>);
    let mut params = Vec::new();
    let mut profiles = Vec::new();
    for (i, spec) in specs.iter().enumerate() {
        if !opts.profiles {
            // Wald: ŷ ± z·se on the fitted scale, cut at the search bounds.
            let (a, b) = spec.bounds();
            let z = CHI2_1_95.sqrt();
            let end = |sign: f64, bound: f64| {
                let e = y[i] + sign * z * se[i];
                (e.is_finite() && (e - bound) * sign < 0.0).then(|| spec.to_value(e))
            };
            let (lo, hi) = (end(-1.0, a), end(1.0, b));
            if se[i].is_finite() && (lo.is_none() || hi.is_none()) {
                warnings.push(format!(
                    "`{}`: its 95 % Wald interval reaches the search bound {}",
                    spec.name,
                    if lo.is_none() { "below" } else { "above" }
                ));
            }
            params.push(FittedParam {
                name: spec.name.clone(),
                start: spec.start,
                value: spec.to_value(y[i]),
                lo,
                hi,
                // A parameter at a bound is bounded on its other side by
                // nothing the information can say: open, not flat.
                flat: !se[i].is_finite() && free.contains(&i),
            });
            profiles.push(Vec::new());
            continue;
        }
        // The other coordinates at the optimum: where each walk starts.
        let at_optimum = || {
            let mut o = y.clone();
            o.remove(i);
            o
        };
        let others_from = std::cell::RefCell::new(at_optimum());
        let other_steps: Vec<f64> = steps
            .iter()
            .enumerate()
            .filter(|(j, _)| *j != i)
            .map(|(_, s)| *s)
            .collect();
        let profiled = |v: f64| -> f64 {
            let problem = Negated {
                ll,
                specs,
                fixed: Some((i, v)),
                evaluations,
            };
            let from = others_from.borrow().clone();
            match maximise(&problem, from, &other_steps, max_iters, false) {
                Ok((o, c, _, _)) if c < 1e299 => {
                    if -c > best + 1e-6
                        && better
                            .borrow()
                            .as_ref()
                            .is_none_or(|b: &(Vec<f64>, f64)| -c > b.1)
                    {
                        let mut full = o.clone();
                        full.insert(i, v);
                        *better.borrow_mut() = Some((full, -c));
                    }
                    *others_from.borrow_mut() = o;
                    -c
                }
                _ => f64::NEG_INFINITY,
            }
        };
        // Each point once: the inner search is warm-started, so a second
        // look at a point could land elsewhere; the root finder must see one
        // function.
        // At the optimum the profile is ℓ̂ itself.
        let seen = std::cell::RefCell::new(vec![(y[i], CHI2_1_95 / 2.0)]);
        let g = |v: f64| {
            if let Some(&(_, r)) = seen.borrow().iter().find(|(x, _)| *x == v) {
                return r;
            }
            let r = profiled(v) - (best - CHI2_1_95 / 2.0);
            seen.borrow_mut().push((v, r));
            r
        };
        let (a, b) = spec.bounds();
        let first = if se[i].is_finite() && se[i] > 0.0 {
            se[i]
        } else {
            spec.step()
        };
        let lo = walk_out(&g, y[i], a, first)?;
        *others_from.borrow_mut() = at_optimum();
        let hi = walk_out(&g, y[i], b, first)?;
        // The plotted range: twice the interval's width beyond each end.
        let width = |end: Option<f64>, bound: f64| end.map_or(bound, |e| e + 2.0 * (e - y[i]));
        let (pa, pb) = (width(lo, a).max(a), width(hi, b).min(b));
        let mut profile = Vec::new();
        let mut flat = lo.is_none() && hi.is_none();
        if opts.plot_points >= 2 || flat {
            let n = opts.plot_points.max(11);
            // From the optimum outwards on each side, warm-starting each
            // point; `2·(ℓ̂ − ℓ_p) = χ² − 2·g`, and points seen before
            // (the optimum itself) come from `g`'s memory.
            let mut pts: Vec<(f64, f64)> = Vec::new();
            for (from, to) in [(y[i], pa), (y[i], pb)] {
                *others_from.borrow_mut() = at_optimum();
                for k in 0..=n / 2 {
                    let v = from + (to - from) * k as f64 / (n / 2) as f64;
                    pts.push((spec.to_value(v), CHI2_1_95 - 2.0 * g(v)));
                }
            }
            // Every point the interval's search evaluated too, so that the
            // drawn curve crosses the threshold where the interval ends (a
            // straight line between the coarse plot points need not).
            for &(v, r) in seen.borrow().iter() {
                if (pa..=pb).contains(&v) && r.is_finite() {
                    pts.push((spec.to_value(v), CHI2_1_95 - 2.0 * r));
                }
            }
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            pts.dedup_by(|a, b| a.0 == b.0);
            if flat {
                flat = pts.iter().all(|p| p.1 < CHI2_1_95);
            }
            if opts.plot_points >= 2 {
                profile = pts;
            }
        }
        let (va, vb) = spec.value_bounds();
        if flat {
            warnings.push(format!(
                "`{}`: its profile likelihood is flat over the whole search range [{va:.4e}, {vb:.4e}]: these data do not determine it",
                spec.name
            ));
        } else if lo.is_none() || hi.is_none() {
            warnings.push(format!(
                "`{}`: its 95 % interval reaches the search bound {}: the data bound it on one side only",
                spec.name,
                if lo.is_none() {
                    format!("below ({va:.4e})")
                } else {
                    format!("above ({vb:.4e})")
                }
            ));
        }
        params.push(FittedParam {
            name: spec.name.clone(),
            start: spec.start,
            value: spec.to_value(y[i]),
            lo: lo.map(|v| spec.to_value(v)),
            hi: hi.map(|v| spec.to_value(v)),
            flat,
        });
        profiles.push(profile);
    }
    if let Some(b) = better.into_inner() {
        return Ok(Err(b));
    }
    Ok(Ok(Fitted {
        params,
        start_log_likelihood: start_ll,
        log_likelihood: best,
        correlation,
        condition,
        profiles,
        warnings,
        evaluations: evaluations.load(Ordering::Relaxed),
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Gaussian data with known σ: ℓ(μ) = −Σ(x−μ)²/(2σ²); the profile
    /// interval is exactly x̄ ± √χ²₁(0.95)·σ/√n.
    #[test]
    fn a_gaussian_mean_has_the_closed_form_interval() {
        let xs = [1.3, 0.7, 2.1, 1.6, 0.9, 1.2, 1.8, 1.1];
        let sigma = 0.5;
        let ll = |t: &[f64]| {
            Some(-xs.iter().map(|x| (x - t[0]).powi(2)).sum::<f64>() / (2.0 * sigma * sigma))
        };
        let specs = [ParamSpec {
            name: "mu".into(),
            start: 1.0,
            log_scale: false,
        }];
        let f = fit(ll, &specs, &FitOptions::default()).unwrap();
        let n = xs.len() as f64;
        let mean = xs.iter().sum::<f64>() / n;
        let half = CHI2_1_95.sqrt() * sigma / n.sqrt();
        let p = &f.params[0];
        assert!((p.value - mean).abs() < 1e-4, "{} vs {mean}", p.value);
        // The ends are found to 1e-4 standard errors.
        let tol = 1e-4 * sigma / n.sqrt();
        assert!((p.lo.unwrap() - (mean - half)).abs() < tol);
        assert!((p.hi.unwrap() - (mean + half)).abs() < tol);
        assert!(f.warnings.is_empty(), "{:?}", f.warnings);
    }

    /// A likelihood that keeps falling as `a` shrinks puts it at its lower
    /// search bound: that is said, and `b`'s interval, standard error and
    /// correlation are still found (profile and Wald alike), not lost to a
    /// derivative across the bound.
    #[test]
    fn a_parameter_pushed_to_its_bound_leaves_the_others_intervals() {
        let ll = |t: &[f64]| Some(-t[0] * 100.0 - (t[1] - 0.3).powi(2) / (2.0 * 0.02 * 0.02));
        let specs = [
            ParamSpec {
                name: "a".into(),
                start: 0.05,
                log_scale: true,
            },
            ParamSpec {
                name: "b".into(),
                start: 0.25,
                log_scale: false,
            },
        ];
        let z = CHI2_1_95.sqrt();
        for profiles in [true, false] {
            let f = fit(
                ll,
                &specs,
                &FitOptions {
                    profiles,
                    ..FitOptions::default()
                },
            )
            .unwrap();
            let (a, b) = (&f.params[0], &f.params[1]);
            assert!((a.value / 5e-5 - 1.0).abs() < 0.05, "{}", a.value);
            assert!(
                f.warnings
                    .iter()
                    .any(|w| w.contains("`a` sits at its search bound below")),
                "{:?}",
                f.warnings
            );
            assert!(!a.identifiable());
            assert!((b.value - 0.3).abs() < 1e-4);
            assert!(
                (b.lo.unwrap() - (0.3 - z * 0.02)).abs() < 1e-4,
                "{profiles}: {:?}",
                b.lo
            );
            assert!(
                (b.hi.unwrap() - (0.3 + z * 0.02)).abs() < 1e-4,
                "{profiles}: {:?}",
                b.hi
            );
            assert!((f.correlation[1][1] - 1.0).abs() < 1e-12);
            assert!(f.correlation[0][1].is_nan());
        }
    }

    /// A bivariate Gaussian likelihood in (ln a, b) with correlation ρ: the
    /// profile interval of each is its marginal ±1.96σ, the correlation is ρ.
    #[test]
    fn a_correlated_pair_has_its_marginal_intervals_and_correlation() {
        let (ma, mb, sa, sb, rho) = (2.0f64.ln(), 0.3, 0.05, 0.02, 0.6);
        let ll = |t: &[f64]| {
            let (u, v) = ((t[0].ln() - ma) / sa, (t[1] - mb) / sb);
            Some(-(u * u - 2.0 * rho * u * v + v * v) / (2.0 * (1.0 - rho * rho)))
        };
        let specs = [
            ParamSpec {
                name: "a".into(),
                start: 1.5,
                log_scale: true,
            },
            ParamSpec {
                name: "b".into(),
                start: 0.25,
                log_scale: false,
            },
        ];
        let f = fit(ll, &specs, &FitOptions::default()).unwrap();
        let z = CHI2_1_95.sqrt();
        let (a, b) = (&f.params[0], &f.params[1]);
        assert!((a.value.ln() - ma).abs() < 1e-4);
        assert!((a.lo.unwrap().ln() - (ma - z * sa)).abs() < 1e-4);
        assert!((a.hi.unwrap().ln() - (ma + z * sa)).abs() < 1e-4);
        assert!((b.lo.unwrap() - (mb - z * sb)).abs() < 1e-5);
        assert!((b.hi.unwrap() - (mb + z * sb)).abs() < 1e-5);
        // On a Gaussian likelihood the Wald interval is the profile one.
        let w = fit(
            ll,
            &specs,
            &FitOptions {
                profiles: false,
                ..FitOptions::default()
            },
        )
        .unwrap();
        for (p, q) in w.params.iter().zip(&f.params) {
            assert!((p.value - q.value).abs() < 1e-6, "{}", p.name);
            assert!(
                (p.lo.unwrap() - q.lo.unwrap()).abs() < 1e-4,
                "{} lo",
                p.name
            );
            assert!(
                (p.hi.unwrap() - q.hi.unwrap()).abs() < 1e-4,
                "{} hi",
                p.name
            );
            assert!(p.identifiable());
        }
        assert!(
            w.evaluations < f.evaluations / 2,
            "{} vs {}",
            w.evaluations,
            f.evaluations
        );
        assert!(
            (f.correlation[0][1] - rho).abs() < 1e-3,
            "{:?}",
            f.correlation
        );
        assert!(f.warnings.is_empty(), "{:?}", f.warnings);
        assert!(f.condition.is_finite() && f.condition < MAX_CONDITION);
    }

    /// A likelihood that depends on a·b only: the pair is flagged, by name.
    #[test]
    fn a_product_only_is_flagged_as_not_identifiable() {
        let ll = |t: &[f64]| Some(-((t[0] * t[1]).ln() - 0.5).powi(2) / (2.0 * 0.01));
        let specs = [
            ParamSpec {
                name: "gain".into(),
                start: 1.0,
                log_scale: true,
            },
            ParamSpec {
                name: "inertia".into(),
                start: 1.0,
                log_scale: true,
            },
        ];
        let f = fit(ll, &specs, &FitOptions::default()).unwrap();
        let all = f.warnings.join("\n");
        assert!(all.contains("`gain`") && all.contains("`inertia`"), "{all}");
        assert!(f.params.iter().all(|p| !p.identifiable()), "{:?}", f.params);
    }

    /// A parameter the likelihood ignores has a flat profile.
    #[test]
    fn an_ignored_parameter_is_flat() {
        let ll = |t: &[f64]| Some(-(t[0] - 3.0).powi(2) / 0.02);
        let specs = [
            ParamSpec {
                name: "used".into(),
                start: 2.0,
                log_scale: false,
            },
            ParamSpec {
                name: "ignored".into(),
                start: 1.0,
                log_scale: true,
            },
        ];
        let f = fit(ll, &specs, &FitOptions::default()).unwrap();
        assert!(f.params[1].flat);
        assert!(f.params[0].identifiable());
        assert!(
            f.warnings
                .iter()
                .any(|w| w.contains("`ignored`") && w.contains("flat"))
        );
    }

    /// An optimiser out of iterations says so, with its last point.
    #[test]
    fn running_out_of_iterations_is_no_result() {
        let ll = |t: &[f64]| Some(-((t[0] - 5.0).powi(2) + 100.0 * (t[1] - t[0] * t[0]).powi(2)));
        let specs = [
            ParamSpec {
                name: "x".into(),
                start: 0.0,
                log_scale: false,
            },
            ParamSpec {
                name: "y".into(),
                start: 0.0,
                log_scale: false,
            },
        ];
        let opts = FitOptions {
            plot_points: 0,
            iterations_per_param: 3,
            profiles: true,
        };
        match fit(ll, &specs, &opts) {
            Err(FitError::NotConverged { last, .. }) => assert!(last.contains("x = ")),
            other => panic!("{other:?}"),
        }
    }

    /// A start where the likelihood fails is refused.
    #[test]
    fn a_failing_start_is_refused() {
        let specs = [ParamSpec {
            name: "x".into(),
            start: 1.0,
            log_scale: true,
        }];
        assert!(matches!(
            fit(|_: &[f64]| None, &specs, &FitOptions::default()),
            Err(FitError::StartFails(_))
        ));
    }
}
