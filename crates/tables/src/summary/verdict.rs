//! The generated verdict: plain statements of the numbers.

use super::markdown::{Num, num, pct};
use super::{SummaryRow, Tables, metric_defs, paired_diff, windows};
use crate::collect::Collector;
use estlab_sim::Experiment;
use std::fmt::Write as _;

/// A per-window value (`[all, pre, post, rest]`) outside the disturbance: the
/// pre and rest windows weighted by their lengths, or the whole run when the
/// scenario has no disturbance.
fn quiet(exp: &Experiment, s: usize, per_window: &[f64; 4]) -> f64 {
    let w = windows(exp, s);
    match (w.pre, w.rest) {
        (Some(pre), Some(rest)) => {
            let (a, b) = (pre.len() as f64, rest.len() as f64);
            let (x, y) = (per_window[1], per_window[3]);
            match (x.is_finite(), y.is_finite()) {
                (true, true) => (x * a + y * b) / (a + b),
                (true, false) => x,
                (false, true) => y,
                _ => f64::NAN,
            }
        }
        _ => per_window[0],
    }
}

/// Share of steps with ANEES in band outside the disturbance.
fn quiet_share(exp: &Experiment, s: usize, r: &SummaryRow) -> f64 {
    quiet(exp, s, &r.anees_in_band)
}

/// Time-averaged ANEES outside the disturbance.
fn quiet_anees(exp: &Experiment, s: usize, r: &SummaryRow) -> f64 {
    quiet(exp, s, &r.anees_windows)
}

/// `angle` → `Angle`.
fn capitalise(s: &str) -> String {
    let mut c = s.chars();
    c.next()
        .map_or_else(String::new, |f| f.to_uppercase().chain(c).collect())
}

/// The share of quiet steps in band above which a filter is called consistent.
pub const CONSISTENT_SHARE: f64 = 0.9;

/// The generated verdict, per scenario: one line per question — which estimator
/// for the unmeasured rate (the focus state), which for the measured angle (the
/// upright state), who is consistent, what naive differencing costs, what
/// diverged — then the details (paired differences with CIs, ANEES per
/// estimator). Plain statements of the numbers.
pub fn verdict(exp: &Experiment, c: &Collector, t: &Tables) -> String {
    let mut out = String::new();
    for (s, sc) in exp.scenarios.iter().enumerate() {
        let rows: Vec<&SummaryRow> = t.summary.iter().filter(|r| r.scenario == sc.name).collect();
        let _ = write!(out, "**{}**", sc.name);
        if !sc.description.is_empty() {
            let _ = write!(out, " ({})", sc.description.trim_end_matches('.'));
        }
        out.push_str(".\n\n");
        // One line per question first, the numbers behind them after.
        let mut answers: Vec<String> = Vec::new();
        let mut details = String::new();
        let layout = exp.layout();
        let defs = metric_defs(exp);
        let (fs, us) = (&layout.states[layout.focus], &layout.states[layout.upright]);
        let focus_metric = format!("rmse_{}", fs.name);
        for (metric, what) in [
            (focus_metric.clone(), format!("{} error", fs.quantity)),
            (
                format!("rmse_{}", us.name),
                format!("{} error", us.quantity),
            ),
        ] {
            let metric = metric.as_str();
            let mut ranked: Vec<&&SummaryRow> =
                rows.iter().filter(|r| r.mean(metric).is_finite()).collect();
            ranked.sort_by(|a, b| a.mean(metric).total_cmp(&b.mean(metric)));
            let Some(best) = ranked.first() else { continue };
            let unit = defs
                .iter()
                .find(|d| d.name == metric)
                .map_or("", |d| d.unit.as_str());
            let state = if metric == focus_metric { fs } else { us };
            let _ = write!(
                details,
                "Lowest {what}: `{}` (RMSE {} {unit})",
                best.estimator,
                num(best.mean(metric))
            );
            let mut as_good = Vec::new();
            let idx = |label: &str| {
                exp.estimators
                    .iter()
                    .position(|e| e.label == label)
                    .unwrap_or(0)
            };
            let mut others = Vec::new();
            for other in ranked.iter().skip(1) {
                let (d, base) = paired_diff(
                    exp,
                    c,
                    s,
                    idx(&other.estimator),
                    idx(&best.estimator),
                    metric,
                );
                if d.mean.abs() <= 1e-9 * base.abs() {
                    as_good.push(format!("`{}` identical up to round-off", other.estimator));
                } else if d.half_width.is_finite() && d.lo() <= 0.0 {
                    as_good.push(format!("`{}` within noise", other.estimator));
                }
                let verdict = if d.mean.abs() <= 1e-9 * base.abs() {
                    "identical up to round-off".to_string()
                } else if !d.half_width.is_finite() {
                    String::new()
                } else if d.lo() > 0.0 {
                    format!("[{}, {}], beyond noise", num(d.lo()), num(d.hi()))
                } else {
                    format!("[{}, {}], within noise", num(d.lo()), num(d.hi()))
                };
                if !d.mean.is_finite() {
                    // No run where both completed with a finite value: nothing to pair.
                    others.push(format!(
                        "`{}` none (no run where both completed with a finite value)",
                        other.estimator
                    ));
                    continue;
                }
                let rel = if base == 0.0 || d.mean.abs() <= 1e-9 * base.abs() {
                    String::new()
                } else {
                    let r = 100.0 * d.mean / base;
                    if r.abs() >= 1.0 {
                        format!(" ({r:+.1} %)")
                    } else {
                        format!(" ({r:+.3} %)")
                    }
                };
                others.push(format!(
                    "`{}` {:+}{rel} {verdict}",
                    other.estimator,
                    Num(d.mean)
                ));
            }
            if !others.is_empty() {
                let _ = write!(details, "; paired differences: {}", others.join("; "));
            }
            let tie = if as_good.is_empty() {
                String::new()
            } else {
                format!(" ({})", as_good.join("; "))
            };
            answers.push(format!(
                "- **{} ({}):** `{}`, RMSE {} {unit}{tie}.",
                capitalise(state.quantity),
                state.symbol,
                best.estimator,
                num(best.mean(metric))
            ));
            let missing: Vec<String> = rows
                .iter()
                .filter(|r| !r.mean(metric).is_finite())
                .map(|r| format!("`{}`", r.estimator))
                .collect();
            if !missing.is_empty() {
                let _ = write!(details, " ({} completed no run)", missing.join(", "));
            }
            details.push_str(". ");
        }
        // Consistency.
        // Consistency, judged outside the disturbance window, against each
        // estimator's own band (its number of completed runs sets the band).
        let same_n = rows.windows(2).all(|w| w[0].completed == w[1].completed);
        let (mut ok, mut low, mut high, mut mixed, mut none, mut undefined) = (
            Vec::new(),
            Vec::new(),
            Vec::new(),
            Vec::new(),
            Vec::new(),
            Vec::new(),
        );
        for r in &rows {
            if r.completed == 0 {
                none.push(format!("`{}`", r.estimator));
                continue;
            }
            let share = quiet_share(exp, s, r);
            let quiet = quiet_anees(exp, s, r);
            let band = if same_n {
                String::new()
            } else {
                format!(
                    ", band [{}, {}] for its {} completed runs",
                    num(r.anees_band.0),
                    num(r.anees_band.1),
                    r.completed
                )
            };
            let label = format!(
                "`{}` (ANEES {}, {} of steps in band{band})",
                r.estimator,
                num(quiet),
                pct(share)
            );
            if !quiet.is_finite() {
                // No completed run had a NEES at every step: a singular
                // covariance (an ensemble of at most n members, a
                // deterministic model's square-root filter) has none.
                undefined.push(format!("`{}`", r.estimator));
            } else if share >= CONSISTENT_SHARE {
                ok.push(label);
            } else if quiet < r.anees_band.0 {
                low.push(label);
            } else if quiet > r.anees_band.1 {
                high.push(label);
            } else {
                mixed.push(label);
            }
        }
        let window = if sc.disturbance_step().is_some() {
            "outside the first second after the disturbance"
        } else {
            "over the run"
        };
        let band = match rows.iter().find(|r| r.completed > 0) {
            Some(r) if same_n => format!(" [{}, {}]", num(r.anees_band.0), num(r.anees_band.1)),
            _ => String::new(),
        };
        let _ = write!(
            details,
            "Consistency (ANEES in its 95 % band{band} on ≥ {:.0} % of steps {window}): ",
            100.0 * CONSISTENT_SHARE
        );
        let names = |v: &[String]| -> String {
            v.iter()
                .map(|l| l.split(" (").next().unwrap_or(l).to_string())
                .collect::<Vec<_>>()
                .join(", ")
        };
        let group = |what: &str, v: &[String]| {
            if v.is_empty() {
                String::new()
            } else {
                format!("; {what}: {}", names(v))
            }
        };
        answers.push(format!(
            "- **Consistent:** {}{}{}{}{}.",
            if ok.is_empty() {
                "none".to_string()
            } else {
                names(&ok)
            },
            group("in the band on average only", &mixed),
            group("overconfident", &high),
            group("conservative", &low),
            group("NEES undefined (a singular covariance)", &undefined),
        ));
        let mut parts = Vec::new();
        for (name, v) in [
            ("consistent", &ok),
            ("conservative (ANEES below the band)", &low),
            ("overconfident or biased (above it)", &high),
            ("in the band on average but not step by step", &mixed),
            ("no completed run to judge", &none),
            (
                "NEES undefined in every completed run (its covariance became singular)",
                &undefined,
            ),
        ] {
            if !v.is_empty() || name == "consistent" {
                parts.push(format!(
                    "{name}: {}",
                    if v.is_empty() {
                        "none".to_string()
                    } else {
                        v.join(", ")
                    }
                ));
            }
        }
        let _ = write!(details, "{}. ", parts.join("; "));
        // Naive differencing.
        let fm = focus_metric.as_str();
        let reference = exp.reference.map(|i| exp.estimators[i].label.as_str());
        if let Some(naive) = reference.and_then(|l| rows.iter().find(|r| r.estimator == l)) {
            let best = rows
                .iter()
                .filter(|r| r.estimator != naive.estimator && r.mean(fm).is_finite())
                .min_by(|a, b| a.mean(fm).total_cmp(&b.mean(fm)));
            if let Some(best) = best.filter(|_| naive.mean(fm).is_finite()) {
                let ratio = naive.mean(fm) / best.mean(fm);
                let who = if exp
                    .estimators
                    .iter()
                    .any(|e| e.label == naive.estimator && e.name == "naive-diff")
                {
                    "Naive differencing".to_string()
                } else {
                    format!("`{}`", naive.estimator)
                };
                answers.push(format!(
                    "- **What {} costs:** {}× the {} error of `{}` ({} vs {} {}).",
                    if who == "Naive differencing" {
                        "naive differencing".to_string()
                    } else {
                        who.clone()
                    },
                    num(ratio),
                    fs.quantity,
                    best.estimator,
                    num(naive.mean(fm)),
                    num(best.mean(fm)),
                    fs.unit
                ));
            }
        }
        answers.extend(bound_line(exp, c, s));
        answers.extend(multiple_model_lines(exp, c, t, s, &rows));
        let diverged: Vec<String> = rows
            .iter()
            .filter(|r| r.diverged > 0)
            .map(|r| format!("`{}` {} of {}", r.estimator, r.diverged, r.runs))
            .collect();
        if diverged.is_empty() {
            answers.push("- **Diverged:** no run.".into());
        } else {
            answers.push(format!(
                "- **Diverged:** {} (their metrics are left out of the means).",
                diverged.join(", ")
            ));
        }
        let _ = write!(
            out,
            "{}\n\nDetails: {}\n\n",
            answers.join("\n"),
            details.trim_end()
        );
    }
    if exp.scenarios.len() > 1 {
        out.push_str(&across_scenarios(exp, t));
    }
    out.push_str(&actuator_costs(exp, c));
    out
}

/// For an experiment whose scenarios put actuators (docs/actuator.md) between
/// command and plant: each estimator's RMSE on the focus state in each such
/// scenario against its own in the first scenario without one, as the mean
/// of the per-run ratios over the runs completed in both (the scenarios
/// share their random numbers run by run), and which runs diverged.
fn actuator_costs(exp: &Experiment, c: &Collector) -> String {
    let Some(reference) = exp.scenarios.iter().position(|s| s.actuator.is_none()) else {
        return String::new();
    };
    let faulty: Vec<usize> = (0..exp.scenarios.len())
        .filter(|&s| exp.scenarios[s].actuator.is_some())
        .collect();
    if faulty.is_empty() {
        return String::new();
    }
    let layout = exp.layout();
    let fs = &layout.states[layout.focus];
    let defs = metric_defs(exp);
    let Some(col) = defs
        .iter()
        .position(|d| d.name == format!("rmse_{}", fs.name))
    else {
        return String::new();
    };
    let value = |s: usize, e: usize, run: u64| {
        c.rows
            .iter()
            .find(|r| r.scenario == s && r.estimator == e && r.run == run)
            .filter(|r| matches!(r.outcome, estlab_sim::Outcome::Completed))
            .map(|r| r.metrics.values[col])
    };
    let ref_name = &exp.scenarios[reference].name;
    let mut table = format!(
        "| scenario | actuator | {} |\n|---|---|{}\n",
        exp.estimators
            .iter()
            .map(|e| format!("`{}`", e.label))
            .collect::<Vec<_>>()
            .join(" | "),
        "---:|".repeat(exp.estimators.len())
    );
    let mut worst: Option<(f64, String)> = None;
    let mut lost: Vec<String> = Vec::new();
    for &s in &faulty {
        let sc = &exp.scenarios[s];
        let mut cells = Vec::new();
        for (e, es) in exp.estimators.iter().enumerate() {
            let ratios: Vec<f64> = (0..exp.runs)
                .filter_map(|run| Some(value(s, e, run)? / value(reference, e, run)?))
                .collect();
            let ended = |plant: bool| {
                c.rows
                    .iter()
                    .filter(|r| r.scenario == s && r.estimator == e)
                    .filter(|r| {
                        matches!(r.outcome, estlab_sim::Outcome::Diverged { cause, .. }
                            if (cause == estlab_sim::Cause::PlantFailure) == plant)
                    })
                    .count()
            };
            let (fell, failed) = (ended(true), ended(false));
            let diverged = fell + failed;
            let m = estlab_metrics::stats::mean_ci(&ratios);
            for (k, why) in [(fell, "the plant fell"), (failed, "the estimator failed")] {
                if k > 0 {
                    lost.push(format!(
                        "`{}` {k} of {} in {} ({why})",
                        es.label, exp.runs, sc.name
                    ));
                }
            }
            if es.model_based && m.mean.is_finite() && worst.as_ref().is_none_or(|w| m.mean > w.0) {
                worst = Some((m.mean, format!("`{}` in {}", es.label, sc.name)));
            }
            cells.push(if m.mean.is_finite() {
                format!(
                    "{}× [{}, {}]{}",
                    num(m.mean),
                    num(m.lo()),
                    num(m.hi()),
                    if diverged > 0 {
                        format!(" ({diverged} ended early)")
                    } else {
                        String::new()
                    }
                )
            } else {
                "—".into()
            });
        }
        let _ = writeln!(
            table,
            "| {} | {} | {} |",
            sc.name,
            sc.actuator.map_or_else(String::new, |a| a.describe()),
            cells.join(" | ")
        );
    }
    format!(
        "**The actuator's cost**: each estimator's RMSE {} against its own in `{ref_name}` (the ideal actuator) on the same runs, the mean of the per-run ratios with its 95 % CI.\n\n{table}\n- **Survive:** {}.\n- **Hardest hit:** {}.\n\n",
        fs.symbol,
        if lost.is_empty() {
            "every estimator completes every run through every actuator".to_string()
        } else {
            format!("all but these runs, which ended early: {}", lost.join(", "))
        },
        worst.map_or("—".into(), |(m, w)| format!(
            "{w}, {}× its RMSE {} with the ideal actuator",
            num(m),
            fs.symbol
        )),
    )
}

/// How close a causal estimator's RMSE comes to within this factor of
/// the Cramér–Rao bound for the verdict to say none can do much better.
pub const NEAR_BOUND: f64 = 1.1;

/// The estimator closest to the posterior Cramér–Rao bound on the focus
/// state, before the disturbance where there is one (the bound knows no
/// kick), else over the run: its RMSE ÷ bound with the CI, and what that
/// says. Smoothers are left out (the filtering bound does not hold for
/// them); nothing for a replay or without a finite ratio.
fn bound_line(exp: &Experiment, c: &Collector, s: usize) -> Option<String> {
    if exp.is_replay() {
        return None;
    }
    let layout = exp.layout();
    let fs = &layout.states[layout.focus];
    let sc = &exp.scenarios[s];
    let (suffix, window) = match sc.disturbance_step() {
        Some(d) => {
            let t = format!("{:.3}", exp.time(d));
            let t = t.trim_end_matches('0').trim_end_matches('.');
            ("_pre", format!(" before the disturbance (t < {t} s)"))
        }
        None => ("", String::new()),
    };
    let ratios: Vec<(usize, estlab_metrics::stats::MeanCi)> = exp
        .estimators
        .iter()
        .enumerate()
        .filter(|(_, es)| !es.smooths)
        .map(|(e, _)| (e, super::bound_ratio(exp, c, s, e, fs.name, suffix)))
        .filter(|(_, r)| r.mean.is_finite())
        .collect();
    let &(e, r) = ratios.iter().min_by(|a, b| a.1.mean.total_cmp(&b.1.mean))?;
    // The others whose ratio lies inside the lowest one's CI.
    let tied: Vec<String> = ratios
        .iter()
        .filter(|(o, q)| *o != e && r.half_width.is_finite() && q.mean <= r.hi())
        .map(|(o, _)| format!("`{}`", exp.estimators[*o].label))
        .collect();
    let tied = if tied.is_empty() {
        String::new()
    } else {
        format!(" ({} within its CI)", tied.join(", "))
    };
    let ci = if r.half_width.is_finite() {
        format!(" [{}, {}]", num(r.lo()), num(r.hi()))
    } else {
        String::new()
    };
    let excess = 100.0 * (r.mean - 1.0);
    let meaning = if r.half_width.is_finite() && r.hi() < 1.0 {
        // Taken along each run's truth on the filters' model, the bound is
        // not a strict limit where the truth is another model or the
        // dynamics are far from linear over the errors.
        "below the bound beyond noise: here it is not a strict limit (the truth is not the filters' model, or the dynamics are far from linear over the errors)".to_string()
    } else if r.mean <= 1.0 {
        if r.half_width.is_finite() {
            "at the bound within its CI: no estimator can do much better here".to_string()
        } else {
            "at the bound (one run, no CI): no estimator can do much better here".to_string()
        }
    } else if r.mean <= NEAR_BOUND {
        format!("{excess:.1} % above the bound: no estimator can do much better here")
    } else {
        format!(
            "{excess:.1} % above the bound: a better estimator may exist, if the bound can be reached here"
        )
    };
    Some(format!(
        "- **Against the Cramér–Rao bound:** `{}` has the lowest RMSE relative to it on {}{window}, {}×{ci} the bound{tied}; {meaning}.",
        exp.estimators[e].label,
        fs.symbol,
        num(r.mean),
    ))
}

/// For each `imm` of the experiment (not itself the baseline), in a scenario
/// with a disturbance: what switching gains and what it costs against the
/// baseline. The gain: its focus-state RMSE in the first second after the
/// disturbance, paired over the runs both completed, and its ANEES there
/// beside the baseline's (each over its own completed runs) and the band; the
/// cost: its RMSE before the disturbance, where a quiet filter does best, any
/// difference in runs lost, and its modes' filters, each run at every step.
fn multiple_model_lines(
    exp: &Experiment,
    c: &Collector,
    t: &Tables,
    s: usize,
    rows: &[&SummaryRow],
) -> Vec<String> {
    let sc = &exp.scenarios[s];
    if sc.disturbance_step().is_none() {
        return Vec::new();
    }
    let layout = exp.layout();
    let fs = &layout.states[layout.focus];
    let baseline = &exp.estimators[t.baseline];
    let row = |label: &str| rows.iter().find(|r| r.estimator == label);
    let mut lines = Vec::new();
    for (e, es) in exp.estimators.iter().enumerate() {
        if es.name != "imm" || e == t.baseline {
            continue;
        }
        // The paired ratio to the baseline, with its 95 % CI, over the runs
        // where both completed, and how many those are.
        let ratio = |metric: String| {
            let (d, base) = paired_diff(exp, c, s, e, t.baseline, &metric);
            if !(d.mean.is_finite() && base.is_finite() && base != 0.0) {
                return (
                    "none (no run where both completed with a finite value)".to_string(),
                    0,
                );
            }
            let r = |v: f64| format!("{:.3}", 1.0 + v / base);
            let text = if d.half_width.is_finite() {
                format!("{}× [{}, {}]", r(d.mean), r(d.lo()), r(d.hi()))
            } else {
                format!("{}×", r(d.mean))
            };
            (text, d.n)
        };
        let (after, paired) = ratio(format!("rmse_{}_post", fs.name));
        let (before, _) = ratio(format!("rmse_{}_pre", fs.name));
        let (mine, theirs) = (row(&es.label), row(&baseline.label));
        // ANEES is not paired: each filter's over its own completed runs,
        // beside its band (lower is not better below the band).
        let anees = match (mine, theirs) {
            (Some(a), Some(b)) if a.anees_windows[2].is_finite() && b.anees_windows[2] > 0.0 => {
                format!(
                    "; ANEES there {} against {} (each over its completed runs; band [{}, {}])",
                    num(a.anees_windows[2]),
                    num(b.anees_windows[2]),
                    num(a.anees_band.0),
                    num(a.anees_band.1)
                )
            }
            _ => String::new(),
        };
        let lost = match (mine, theirs) {
            (Some(a), Some(b)) if a.diverged != b.diverged => format!(
                "; it loses {} of {} runs, `{}` {}",
                a.diverged, a.runs, baseline.label, b.diverged
            ),
            _ => String::new(),
        };
        let modes = es
            .params
            .get::<estlab_estimators::ImmParams>()
            .map_or(0, |p| p.modes.len());
        let filters = match modes {
            0 => String::new(),
            1 => "; each step runs its one mode's filter".to_string(),
            k => format!("; each step runs its {k} modes' filters"),
        };
        lines.push(format!(
            "- **What `{}` gains and costs** (against `{}`, paired over the {paired} runs both \
             completed): in the first second after the disturbance, RMSE {sym} {after}{anees}; \
             before it, RMSE {sym} {before}{lost}{filters}.",
            es.label,
            baseline.label,
            sym = fs.symbol,
        ));
    }
    lines
}

/// How much lower than the baseline's an estimator's RMSE must be, the whole
/// 95 % CI of the paired difference included, to "pay off": a gain users
/// would notice, not only one the runs can resolve.
pub const PAYS_OFF: f64 = 0.01;

/// The sentence that answers "where does this estimator start to pay off
/// over the baseline?": the cells (in the experiment's scenario order, which
/// for a sweep is the order it expands in) where its paired RMSE is at least [`PAYS_OFF`] lower
/// with the whole CI, the first of them; or, when there is none, its largest
/// gain beyond noise.
fn pays_off(rows: &[&crate::summary::PairedRow], n: usize, baseline: &str, symbol: &str) -> String {
    let pct = |v: f64| format!("{:+.2} %", 100.0 * v);
    let ci = |p: &crate::summary::PairedRow| {
        format!(
            "{} [{}, {}]",
            pct(p.relative()),
            pct(p.diff.lo() / p.baseline_mean),
            pct(p.diff.hi() / p.baseline_mean)
        )
    };
    let threshold = format!("{:.0} %", 100.0 * PAYS_OFF);
    let paying: Vec<_> = rows
        .iter()
        .filter(|p| p.diff.hi() / p.baseline_mean <= -PAYS_OFF)
        .collect();
    if let Some(first) = paying.first() {
        let cells: Vec<&str> = paying.iter().map(|p| p.scenario.as_str()).collect();
        return format!(
            "It pays off (RMSE {symbol} at least {threshold} below `{baseline}`'s, the whole 95 % CI) in {} of {n}: {}; first in {}, {}.",
            paying.len(),
            cells.join(", "),
            first.scenario,
            ci(first)
        );
    }
    let best = rows
        .iter()
        .filter(|p| p.significant() && p.diff.mean < 0.0)
        .min_by(|a, b| a.relative().total_cmp(&b.relative()));
    match best {
        Some(p) => format!(
            "It pays off nowhere (never {threshold} below `{baseline}`'s RMSE {symbol} with the whole 95 % CI): its largest gain is {} in {}.",
            ci(p),
            p.scenario
        ),
        None => format!(
            "It pays off nowhere: its RMSE {symbol} is never below `{baseline}`'s beyond noise."
        ),
    }
}

/// For an experiment with several scenarios: where each model-based estimator
/// beats the baseline on the focus state's RMSE (paired, beyond noise), and
/// where it loses to it.
fn across_scenarios(exp: &Experiment, t: &Tables) -> String {
    let layout = exp.layout();
    let fs = &layout.states[layout.focus];
    let metric = format!("rmse_{}", fs.name);
    let baseline = &exp.estimators[t.baseline].label;
    let n = exp.scenarios.len();
    let mut lines = Vec::new();
    let mut any_pays = false;
    for (e, es) in exp.estimators.iter().enumerate() {
        if e == t.baseline || !es.model_based {
            continue;
        }
        let rows: Vec<_> = t
            .paired
            .iter()
            .filter(|p| p.estimator == es.label && p.metric == metric && p.diff.mean.is_finite())
            .collect();
        let better: Vec<_> = rows
            .iter()
            .filter(|p| p.significant() && p.diff.mean < 0.0)
            .collect();
        let worse: Vec<_> = rows
            .iter()
            .filter(|p| p.significant() && p.diff.mean > 0.0)
            .collect();
        any_pays |= rows
            .iter()
            .any(|p| p.diff.hi() / p.baseline_mean <= -PAYS_OFF);
        let extreme = |v: &[&&crate::summary::PairedRow], pick: fn(f64, f64) -> bool| {
            v.iter()
                .copied()
                .reduce(|a, b| {
                    if pick(b.relative(), a.relative()) {
                        b
                    } else {
                        a
                    }
                })
                .map(|p| format!(" (most: {:+.2} % in {})", 100.0 * p.relative(), p.scenario))
                .unwrap_or_default()
        };
        lines.push(format!(
            "- `{}`: lower beyond noise in {} of {n}{}, higher in {}{}, within noise in {}{}. {}",
            es.label,
            better.len(),
            extreme(&better, |a, b| a < b),
            worse.len(),
            extreme(&worse, |a, b| a > b),
            rows.len() - better.len() - worse.len(),
            if rows.len() < n {
                format!("; no paired runs in {}", n - rows.len())
            } else {
                String::new()
            },
            pays_off(&rows, n, baseline, fs.symbol)
        ));
    }
    if lines.is_empty() {
        return String::new();
    }
    // Where none does, say where the estimators do part ways.
    let elsewhere = if any_pays {
        ""
    } else {
        "\n\nNo filter pays off here. Where estimators do part ways: the field's published benchmarks, `lorenz63` and `lorenz96` (`just experiment lorenz63`, `just experiment lorenz96`)."
    };
    format!(
        "**Across the {n} scenarios**: RMSE {} against `{baseline}` on the same runs (`paired_rmse_{}.svg`).\n\n{}{elsewhere}\n\n",
        fs.symbol,
        fs.name,
        lines.join("\n")
    )
}

#[cfg(test)]
mod tests {
    //! The verdict's logic on synthetic tables: the quiet window's weighting,
    //! the 90 % boundary, rows with different run counts, and a reference
    //! that is not naive-diff.
    use super::*;
    use estlab_metrics::stats::MeanCi;
    use estlab_sim::{Registry, config};

    /// The kick (t = 6 s of 10 s at 50 Hz: pre 300 steps, post 50, rest 150)
    /// and a quiet scenario, with three estimators.
    fn experiment(reference: &str) -> Experiment {
        let yaml = format!(
            "description: d\nduration_s: 10.0\nestimators: [ekf-analytic, ukf, naive-diff]\nreference: {reference}\nscenarios:\n  - name: kick\n    events:\n      - kick: {{ t: 6.0, delta_omega: 2.2 }}\n  - name: quiet\n"
        );
        config::parse("v", &yaml, &Registry::builtin()).unwrap()
    }

    /// A row whose metrics are all `rmse_omega` = `omega`, else NaN.
    fn row(
        exp: &Experiment,
        scenario: &str,
        label: &str,
        share: [f64; 4],
        anees: [f64; 4],
        completed: usize,
    ) -> SummaryRow {
        let names: Vec<String> = metric_defs(exp).iter().map(|d| d.name.clone()).collect();
        let omega = match label {
            "ekf-analytic" => 0.2,
            "ukf" => 0.25,
            _ => 0.9,
        };
        let metrics = names
            .iter()
            .map(|n| MeanCi {
                n: completed,
                mean: if n == "rmse_omega" { omega } else { f64::NAN },
                half_width: f64::NAN,
            })
            .collect();
        SummaryRow {
            scenario: scenario.into(),
            estimator: label.into(),
            runs: 100,
            completed,
            diverged: 100 - completed,
            names: std::sync::Arc::new(names),
            metrics,
            anees: anees[0],
            anees_band: (1.6, 2.4),
            anees_in_band: share,
            anees_windows: anees,
            anis: f64::NAN,
            anis_band: (f64::NAN, f64::NAN),
            anis_in_band: [f64::NAN; 4],
        }
    }

    fn tables(rows: Vec<SummaryRow>) -> Tables {
        Tables {
            summary: rows,
            paired: Vec::new(),
            baseline: 0,
            adapted: Vec::new(),
        }
    }

    /// The verdict's lines for scenario `name` (its answers).
    fn answers(text: &str, name: &str) -> String {
        let start = text.find(&format!("**{name}**")).unwrap();
        let rest = &text[start..];
        rest[..rest.find("Details:").unwrap()].to_string()
    }

    #[test]
    fn the_quiet_window_weights_pre_and_rest_by_their_lengths() {
        let exp = experiment("naive-diff");
        // (0.5·300 + 0.8·150)/450, the post window (50 steps) left out.
        let v = quiet(&exp, 0, &[9.0, 0.5, 7.0, 0.8]);
        assert!(
            (v - (0.5 * 300.0 + 0.8 * 150.0) / 450.0).abs() < 1e-15,
            "{v}"
        );
        // One window without a value: the other alone.
        assert_eq!(quiet(&exp, 0, &[9.0, f64::NAN, 7.0, 0.8]), 0.8);
        assert_eq!(quiet(&exp, 0, &[9.0, 0.5, 7.0, f64::NAN]), 0.5);
        assert!(quiet(&exp, 0, &[9.0, f64::NAN, 7.0, f64::NAN]).is_nan());
        // No disturbance: the whole run.
        assert_eq!(quiet(&exp, 1, &[9.0, 0.5, 7.0, 0.8]), 9.0);
    }

    #[test]
    fn ninety_percent_of_quiet_steps_in_band_is_consistent_and_just_below_is_not() {
        let exp = experiment("naive-diff");
        let c = Collector::new(&exp);
        // Quiet share: (x·300 + y·150)/450 with x = y, so exactly x.
        let in_band = [2.0, 2.0, 9.0, 2.0];
        let rows = vec![
            row(
                &exp,
                "kick",
                "ekf-analytic",
                [0.0, 0.9, 0.0, 0.9],
                in_band,
                100,
            ),
            row(&exp, "kick", "ukf", [0.0, 0.899, 0.0, 0.899], in_band, 100),
            row(
                &exp,
                "kick",
                "naive-diff",
                [0.0, 0.1, 0.0, 0.1],
                [1.0, 1.0, 9.0, 1.0],
                100,
            ),
            row(
                &exp,
                "quiet",
                "ekf-analytic",
                [0.95, 0.0, 0.0, 0.0],
                [3.0; 4],
                100,
            ),
            row(&exp, "quiet", "ukf", [0.5, 0.0, 0.0, 0.0], [3.0; 4], 100),
            row(
                &exp,
                "quiet",
                "naive-diff",
                [0.5, 0.0, 0.0, 0.0],
                [1.0; 4],
                100,
            ),
        ];
        let text = verdict(&exp, &c, &tables(rows));
        let kick = answers(&text, "kick");
        assert!(
            kick.contains("- **Consistent:** `ekf-analytic`; in the band on average only: `ukf`; conservative: `naive-diff`."),
            "{kick}"
        );
        // The quiet scenario judges the whole run: 95 % in band is
        // consistent whatever the post window; ANEES 3 above the band is
        // overconfident, 1 below it conservative.
        let quiet = answers(&text, "quiet");
        assert!(
            quiet.contains("- **Consistent:** `ekf-analytic`; overconfident: `ukf`; conservative: `naive-diff`."),
            "{quiet}"
        );
    }

    #[test]
    fn rows_with_different_run_counts_get_their_own_bands_and_a_reference_is_named() {
        // The reference is ukf, not naive-diff: it is named, not "naive
        // differencing", and compared with the best of the others.
        let exp = experiment("ukf");
        let c = Collector::new(&exp);
        let rows = vec![
            row(
                &exp,
                "kick",
                "ekf-analytic",
                [0.0, 0.95, 0.0, 0.95],
                [2.0; 4],
                100,
            ),
            row(&exp, "kick", "ukf", [0.0, 0.95, 0.0, 0.95], [2.0; 4], 81),
            row(
                &exp,
                "kick",
                "naive-diff",
                [0.0, 0.95, 0.0, 0.95],
                [2.0; 4],
                100,
            ),
            row(&exp, "quiet", "ekf-analytic", [0.95; 4], [2.0; 4], 100),
            row(&exp, "quiet", "ukf", [0.95; 4], [2.0; 4], 100),
            row(&exp, "quiet", "naive-diff", [0.95; 4], [2.0; 4], 100),
        ];
        let text = verdict(&exp, &c, &tables(rows));
        let kick = &text[text.find("**kick**").unwrap()..text.find("**quiet**").unwrap()];
        assert!(
            kick.contains("- **What `ukf` costs:** 1.250× the velocity error of `ekf-analytic` (0.250 vs 0.200 rad/s)."),
            "{kick}"
        );
        assert!(kick.contains("- **Diverged:** `ukf` 19 of 100"), "{kick}");
        // Different completed counts: each row states its own band, the
        // heading none.
        assert!(kick.contains("for its 81 completed runs"), "{kick}");
        assert!(
            kick.contains("Consistency (ANEES in its 95 % band on ≥ 90 %"),
            "{kick}"
        );
        // No run paired (the collector is empty): said so, not "NaN %".
        assert!(
            kick.contains("`ukf` none (no run where both completed with a finite value)"),
            "{kick}"
        );
        assert!(!text.contains("NaN"), "{text}");
        // The same counts: the band once, in the heading.
        let quiet = &text[text.find("**quiet**").unwrap()..];
        assert!(
            quiet.contains("Consistency (ANEES in its 95 % band [1.600, 2.400] on ≥ 90 %"),
            "{quiet}"
        );
        assert!(!quiet.contains("completed runs)"), "{quiet}");
    }
}
