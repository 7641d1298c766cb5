//! `summary.md` and the tables printed on the terminal.

use super::verdict::verdict;
use super::{SummaryRow, Tables, metric_defs};
use crate::collect::Collector;
use estlab_metrics::stats::{MeanCi, median_ci};
use estlab_sim::Experiment;
use std::fmt::Write as _;

/// A signed number for prose.
pub(crate) struct Num(pub(crate) f64);

impl std::fmt::Display for Num {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let s = num(self.0);
        if f.sign_plus() && self.0 >= 0.0 {
            write!(f, "+{s}")
        } else {
            f.write_str(&s)
        }
    }
}

/// A number for a table: 3–4 significant digits, `—` when undefined.
pub fn num(v: f64) -> String {
    if !v.is_finite() {
        return "—".into();
    }
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if a >= 100.0 {
        format!("{v:.1}")
    } else if a >= 10.0 {
        format!("{v:.2}")
    } else if a >= 0.1 {
        format!("{v:.3}")
    } else if a >= 0.001 {
        format!("{v:.4}")
    } else {
        format!("{v:.2e}")
    }
}

pub(crate) fn pct(v: f64) -> String {
    if v.is_finite() {
        format!("{:.0} %", 100.0 * v)
    } else {
        "—".into()
    }
}

fn ci(m: &MeanCi) -> String {
    if m.half_width.is_finite() {
        format!("{} ± {}", num(m.mean), num(m.half_width))
    } else {
        num(m.mean)
    }
}

/// A published value is *reproduced* when estlab's mean with its 95 % CI is
/// at most this many times the published one (within 10 %, or better).
pub const REPRODUCED_WITHIN: f64 = 1.1;

/// `## Against the published values`: for each estimator the experiment's
/// `published:` names, in each scenario, estlab's mean ± 95 % CI of the metric
/// over its completed runs beside the published value, their ratio, whether
/// it is reproduced ([`REPRODUCED_WITHIN`]), the median with its
/// distribution-free 95 % interval and the same test on its upper end, and
/// the runs more than twice the published value (a filter that lost the
/// trajectory). Empty without one.
pub fn published_section(exp: &Experiment, c: &Collector, t: &Tables) -> String {
    let Some(pb) = &exp.published else {
        return String::new();
    };
    let mut out = String::new();
    let _ = writeln!(
        out,
        "## Against the published values\n\n`{}` per run, mean ± 95 % CI over the completed runs, beside the published value. Source: {}.\n\nThe median, with its distribution-free 95 % interval (order statistics), is the typical run's value: a filter that loses the trajectory in a few runs moves the mean a long way and the median by a rank or two. It is shown beside the mean, which is what \"reproduced\" judges.\n",
        pb.metric, pb.source
    );
    let column = metric_defs(exp).iter().position(|d| d.name == pb.metric);
    for (si, sc) in exp.scenarios.iter().enumerate() {
        if exp.scenarios.len() > 1 {
            let _ = writeln!(out, "**{}**\n", sc.name);
        }
        out.push_str("| estimator | published | estlab | estlab ÷ published | reproduced (≤ 1.1× with CI) | median [95 % CI] | median ≤ 1.1× with CI | runs above 2× published |\n|---|---:|---:|---:|---|---:|---|---:|\n");
        for &(e, value) in &pb.values {
            let label = &exp.estimators[e].label;
            let Some(row) = t
                .summary
                .iter()
                .find(|r| r.scenario == sc.name && &r.estimator == label)
            else {
                continue;
            };
            let m = row.ci(&pb.metric);
            let per_run: Vec<f64> = c
                .rows
                .iter()
                .filter(|r| r.scenario == si && r.estimator == e)
                .filter(|r| r.outcome == estlab_sim::Outcome::Completed)
                .filter_map(|r| column.map(|i| r.metrics.values[i]))
                .collect();
            let far = per_run.iter().filter(|v| **v > 2.0 * value).count();
            let upper = m.mean
                + if m.half_width.is_finite() {
                    m.half_width
                } else {
                    0.0
                };
            let verdict = if !m.mean.is_finite() {
                "no completed run".to_string()
            } else if !m.half_width.is_finite() && upper <= REPRODUCED_WITHIN * value {
                "yes, on its mean (no CI)".to_string()
            } else if upper <= REPRODUCED_WITHIN * value {
                "yes".to_string()
            } else {
                format!("no: up to {:.0} % above", 100.0 * (upper / value - 1.0))
            };
            let med = median_ci(&per_run);
            let (median, typical) = if med.n == 0 {
                ("—".to_string(), "—".to_string())
            } else if !med.hi.is_finite() {
                (
                    format!("{} (too few runs for an interval)", num(med.median)),
                    "—".to_string(),
                )
            } else {
                let word = if med.hi <= REPRODUCED_WITHIN * value {
                    "yes".to_string()
                } else {
                    format!("no: up to {:.0} % above", 100.0 * (med.hi / value - 1.0))
                };
                (
                    format!("{} [{}, {}]", num(med.median), num(med.lo), num(med.hi)),
                    word,
                )
            };
            let _ = writeln!(
                out,
                "| `{label}` | {} | {} (of {} runs) | {} | {verdict} | {median} | {typical} | {far} |",
                num(value),
                ci(&m),
                row.completed,
                num(m.mean / value),
            );
        }
        out.push('\n');
    }
    out
}

/// The error and consistency tables in Markdown (also printed to the terminal).
pub fn markdown_tables(exp: &Experiment, t: &Tables) -> String {
    let mut out = String::new();
    for sc in &exp.scenarios {
        let rows: Vec<&SummaryRow> = t.summary.iter().filter(|r| r.scenario == sc.name).collect();
        let has_dist = sc.disturbance_step().is_some();
        let _ = writeln!(
            out,
            "### {} — error and control (mean ± 95 % CI over completed runs)\n",
            sc.name
        );
        let layout = exp.layout();
        let fs = &layout.states[layout.focus];
        let shown: Vec<_> = layout
            .shown_states()
            .into_iter()
            .map(|k| &layout.states[k])
            .collect();
        out.push_str("| estimator | runs | diverged |");
        for st in &shown {
            if st.unit.is_empty() {
                let _ = write!(out, " RMSE {} |", st.symbol);
            } else {
                let _ = write!(out, " RMSE {} ({}) |", st.symbol, st.unit);
            }
        }
        if has_dist {
            let _ = write!(
                out,
                " RMSE {0} 1 s after ({1}) | peak {0} err ({1}) | recovery (s) |",
                fs.symbol, fs.unit
            );
        }
        for st in &shown {
            let _ = write!(out, " 2σ cov. {} |", st.symbol);
        }
        // An autonomous plant (no input) has no input columns.
        let input = layout.inputs.first();
        if let Some(input) = input {
            let _ = write!(out, " RMS u ({}) | saturated |", input.unit);
        }
        out.push_str("\n|---|---:|---:|");
        for _ in &shown {
            out.push_str("---:|");
        }
        if has_dist {
            out.push_str("---:|---:|---:|");
        }
        for _ in &shown {
            out.push_str("---:|");
        }
        out.push_str(if input.is_some() {
            "---:|---:|\n"
        } else {
            "\n"
        });
        for r in &rows {
            let _ = write!(out, "| `{}` | {} | {} |", r.estimator, r.runs, r.diverged);
            for st in &shown {
                let _ = write!(out, " {} |", ci(&r.ci(&format!("rmse_{}", st.name))));
            }
            if has_dist {
                let _ = write!(
                    out,
                    " {} | {} | {} |",
                    ci(&r.ci(&format!("rmse_{}_post", fs.name))),
                    ci(&r.ci(&format!("peak_{}_error", fs.name))),
                    ci(&r.ci("recovery_time"))
                );
            }
            for st in &shown {
                let _ = write!(out, " {} |", pct(r.mean(&format!("coverage_{}", st.name))));
            }
            match input {
                Some(input) => {
                    let _ = writeln!(
                        out,
                        " {} | {} |",
                        num(r.mean(&format!("rms_{}", input.name))),
                        pct(r.mean("saturated_share"))
                    );
                }
                None => out.push('\n'),
            }
        }
        if shown.len() < layout.n() {
            let names: Vec<&str> = shown.iter().map(|s| s.symbol).collect();
            let input = input.map_or(String::new(), |i| format!(", and the input `{}`", i.name));
            let _ = writeln!(
                out,
                "\nShown: {} of the {} states{input}; `summary.csv` has every state and input.",
                names.join(", "),
                layout.n(),
            );
        }
        // The runs the consistency is over: every estimator's completed runs
        // (the NEES of a run that diverged is not averaged in).
        let n = rows.first().map_or(0, |r| r.completed);
        let over = if rows.iter().all(|r| r.completed == n) {
            format!("{n} completed runs")
        } else {
            format!(
                "each estimator's completed runs, up to {}",
                rows.iter().map(|r| r.completed).max().unwrap_or(0)
            )
        };
        let _ = writeln!(
            out,
            "\n### {} — consistency (Monte-Carlo over {over})\n",
            sc.name
        );
        if has_dist {
            out.push_str("| estimator | ANEES: whole run | before | first 1 s after | rest | 95 % band | in band: before | first 1 s after | rest | ANIS | 95 % band | in band |\n|---|---:|---:|---:|---:|---|---:|---:|---:|---:|---|---:|\n");
        } else {
            out.push_str("| estimator | ANEES | 95 % band | in band | ANIS | 95 % band | in band |\n|---|---:|---|---:|---:|---|---:|\n");
        }
        for r in &rows {
            let band = |b: (f64, f64)| format!("[{}, {}]", num(b.0), num(b.1));
            if has_dist {
                let _ = writeln!(
                    out,
                    "| `{}` | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                    r.estimator,
                    num(r.anees),
                    num(r.anees_windows[1]),
                    num(r.anees_windows[2]),
                    num(r.anees_windows[3]),
                    band(r.anees_band),
                    pct(r.anees_in_band[1]),
                    pct(r.anees_in_band[2]),
                    pct(r.anees_in_band[3]),
                    num(r.anis),
                    band(r.anis_band),
                    pct(r.anis_in_band[0])
                );
            } else {
                let _ = writeln!(
                    out,
                    "| `{}` | {} | {} | {} | {} | {} | {} |",
                    r.estimator,
                    num(r.anees),
                    band(r.anees_band),
                    pct(r.anees_in_band[0]),
                    num(r.anis),
                    band(r.anis_band),
                    pct(r.anis_in_band[0])
                );
            }
        }
        out.push('\n');
    }
    out
}

/// `### Against the Cramér–Rao bound`: per scenario, each causal estimator's
/// bound (the RMS of the posterior Cramér–Rao bound along its runs' truth,
/// mean over its completed runs) and its RMSE ÷ bound ([`super::bound_ratio`])
/// for the shown states, and for the focus state before the disturbance
/// where there is one. Smoothers are left out: they use later readings,
/// which the filtering bound does not. Empty for a replay (no truth).
pub fn bound_markdown(exp: &Experiment, c: &Collector, t: &Tables) -> String {
    let mut out = String::new();
    if exp.is_replay() {
        return out;
    }
    let layout = exp.layout();
    let fs = &layout.states[layout.focus];
    let shown: Vec<_> = layout
        .shown_states()
        .into_iter()
        .map(|k| &layout.states[k])
        .collect();
    let smoothers: Vec<String> = exp
        .estimators
        .iter()
        .filter(|e| e.smooths)
        .map(|e| format!("`{}`", e.label))
        .collect();
    let _ = writeln!(
        out,
        "### Against the Cramér–Rao bound\n\nThe posterior Cramér–Rao bound along each run's own truth, on the filters' model with the truth's noise (docs/consistency.md): the mean squared error no estimator can beat there, to the extent that the filters' model is the truth's and is close to linear over the errors. “Bound” is its RMS over the window, mean over the estimator's completed runs; “÷ bound” the RMSE over the bound pooled over those runs (the root of the mean squared error over the bound's mean) ± its jackknife 95 % CI over runs. An estimator at the bound has 1.{}\n",
        if smoothers.is_empty() {
            String::new()
        } else {
            format!(
                " Left out: {}, which smooth with later readings, where the filtering bound does not hold.",
                smoothers.join(", ")
            )
        }
    );
    let unit = |u: &str| {
        if u.is_empty() {
            String::new()
        } else {
            format!(" ({u})")
        }
    };
    for (s, sc) in exp.scenarios.iter().enumerate() {
        if exp.scenarios.len() > 1 {
            let _ = writeln!(out, "**{}**\n", sc.name);
        }
        let pre = sc.disturbance_step().is_some();
        out.push_str("| estimator |");
        for st in &shown {
            let _ = write!(
                out,
                " bound {0}{1} | RMSE {0} ÷ bound |",
                st.symbol,
                unit(st.unit)
            );
        }
        if pre {
            let _ = write!(
                out,
                " bound {0} before{1} | RMSE {0} before ÷ bound |",
                fs.symbol,
                unit(fs.unit)
            );
        }
        out.push_str("\n|---|");
        for _ in 0..shown.len() + usize::from(pre) {
            out.push_str("---:|---:|");
        }
        out.push('\n');
        for (e, es) in exp.estimators.iter().enumerate() {
            if es.smooths {
                continue;
            }
            let Some(row) = t
                .summary
                .iter()
                .find(|r| r.scenario == sc.name && r.estimator == es.label)
            else {
                continue;
            };
            let _ = write!(out, "| `{}` |", es.label);
            let mut cells = |name: &str, suffix: &str| {
                let _ = write!(
                    out,
                    " {} | {} |",
                    num(row.mean(&format!("pcrb_{name}{suffix}"))),
                    ci(&super::bound_ratio(exp, c, s, e, name, suffix))
                );
            };
            for st in &shown {
                cells(st.name, "");
            }
            if pre {
                cells(fs.name, "_pre");
            }
            out.push('\n');
        }
        out.push('\n');
    }
    out
}

/// `timing.md` (`timing: true`): each estimator's wall time per observation
/// cycle (its updates and predicts over the completed runs, divided by their
/// updates), measured on this machine with `threads` workers; `None` without
/// `timing`. Not bit-identical from run to run, which is why it is a file of
/// its own.
pub fn timing_markdown(exp: &Experiment, c: &Collector, threads: Option<usize>) -> Option<String> {
    if !exp.timing {
        return None;
    }
    let mut out = String::new();
    let Some(threads) = threads else {
        let _ = writeln!(
            out,
            "# {} — wall time per observation cycle\n\nNot measured here: these tables were aggregated from shards' runs.parquet files, which hold no timing. Run `estlab experiment {0}` on one machine to measure it.",
            exp.name
        );
        return Some(out);
    };
    let _ = writeln!(
        out,
        "# {} — wall time per observation cycle\n\nThe time each estimator spent in its updates and predicts, summed over its completed runs and divided by their observation cycles (updates), on this machine with {threads} worker thread(s) sharing its cores. A measurement, not a result: it changes from run to run, so it is here and not in summary.md. The benchmark `just bench-lorenz` times the same cycles on their own, beside DAPPER (reports/bench/README.md).\n",
        exp.name
    );
    for (s, sc) in exp.scenarios.iter().enumerate() {
        if exp.scenarios.len() > 1 {
            let _ = writeln!(out, "**{}**\n", sc.name);
        }
        out.push_str("| estimator | completed runs | cycles | wall time per cycle (µs) |\n|---|---:|---:|---:|\n");
        for (e, es) in exp.estimators.iter().enumerate() {
            let (wall, runs) = c.wall(s, e);
            let per = if wall.cycles > 0 {
                num(1e6 * wall.seconds / wall.cycles as f64)
            } else {
                "—".into()
            };
            let _ = writeln!(out, "| `{}` | {runs} | {} | {per} |", es.label, wall.cycles);
        }
        out.push('\n');
    }
    Some(out)
}

fn paired_markdown(exp: &Experiment, t: &Tables) -> String {
    let defs = metric_defs(exp);
    let mut out = String::new();
    let Some(first) = t.paired.first() else {
        return out;
    };
    let _ = writeln!(
        out,
        "Per-seed differences `estimator − {}` (all estimators share their random numbers), mean with 95 % CI; “yes” where the interval excludes 0.\n",
        first.baseline
    );
    out.push_str("| scenario | estimator | metric | baseline mean | Δ mean [95 % CI] | relative | beyond noise |\n|---|---|---|---:|---|---:|---|\n");
    for p in &t.paired {
        let Some(m) = defs.iter().find(|d| d.name == p.metric) else {
            continue;
        };
        let unit = if m.unit.is_empty() {
            String::new()
        } else {
            format!(" ({})", m.unit)
        };
        let _ = writeln!(
            out,
            "| {} | `{}` | {}{} | {} | {} [{}, {}] | {} | {} |",
            p.scenario,
            p.estimator,
            m.label,
            unit,
            num(p.baseline_mean),
            num(p.diff.mean),
            num(p.diff.lo()),
            num(p.diff.hi()),
            if p.relative().is_finite() {
                format!("{:+.1} %", 100.0 * p.relative())
            } else {
                "—".into()
            },
            if p.significant() { "yes" } else { "no" }
        );
    }
    out
}

/// The adaptive filters' noise estimates (`rows`: [`Tables::adapted`], or a
/// replay's) against what they were told and, for `R`, the truth at the end of
/// the run; nothing without an adaptive filter.
pub fn adapted_markdown(exp: &Experiment, rows: &[super::AdaptedRow]) -> String {
    let mut out = String::new();
    if rows.is_empty() {
        return out;
    }
    let _ = writeln!(
        out,
        "\n### Adapted noise\n\nWhat the adaptive filters made of Q and R: each completed run's time average over its last third (t ≥ {} s), mean with 95 % CI over the runs; “told” is what the filter started from (q_scale·Q_true, r_scale·R), “true at the end” the variance of the sensor's noise at the last step (outliers aside{}). `runs.parquet` has every step's value.\n",
        num((exp.steps * 2 / 3) as f64 * exp.dt),
        if exp.is_replay() {
            "; unknown for a replayed log, whose readings carry the rig's own noise"
        } else {
            ""
        }
    );
    out.push_str("| scenario | estimator | entry | told | adapted [95 % CI] | true at the end | adapted ÷ true |\n|---|---|---|---:|---|---:|---:|\n");
    for a in rows {
        let (truth, ratio) = a.truth.map_or(("—".to_string(), "—".to_string()), |v| {
            (num(v), format!("{:.2}", a.adapted.mean / v))
        });
        let _ = writeln!(
            out,
            "| {} | `{}` | `{}` | {} | {} [{}, {}] | {} | {} |",
            a.scenario,
            a.estimator,
            a.entry,
            num(a.told),
            num(a.adapted.mean),
            num(a.adapted.lo()),
            num(a.adapted.hi()),
            truth,
            ratio
        );
    }
    out
}

/// The whole `summary.md`.
pub fn summary_markdown(
    exp: &Experiment,
    c: &Collector,
    t: &Tables,
    command: &str,
    plots: &[String],
) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "# {} — summary\n\n{}\n", exp.name, exp.description);
    let _ = writeln!(
        out,
        "{} runs × {} scenario(s) × {} estimators, {} s at {} Hz (sensor every {} steps), seed {}.\n",
        exp.runs,
        exp.scenarios.len(),
        exp.estimators.len(),
        num(exp.steps as f64 * exp.dt),
        num(1.0 / exp.dt),
        exp.scenarios
            .first()
            .and_then(|s| s.sensors.first())
            .map_or(0, |s| s.every),
        exp.seed
    );
    out.push_str("## Verdict\n\n");
    out.push_str(&verdict(exp, c, t));
    out.push_str(&published_section(exp, c, t));
    if exp.timing {
        out.push_str("Each estimator's wall time per observation cycle on the machine that ran this: [timing.md](timing.md) (a measurement, kept out of this file, which is bit-identical from run to run).\n\n");
    }
    let _ = writeln!(out, "Plant: {}.\n", exp.plant.describe());
    let units: Vec<&str> = {
        let l = exp.layout();
        let mut u: Vec<&str> = l
            .states
            .iter()
            .map(|s| s.unit)
            .chain(["s"])
            .chain(l.inputs.iter().map(|i| i.unit))
            .collect();
        u.dedup();
        u.retain(|u| !u.is_empty());
        u
    };
    let _ = write!(out, "## Tables\n\nUnits: {}.", units.join(", "));
    out.push_str(" Coverage: share of steps with the error inside the filter's own ±2σ (≈ 95 % for an honest filter). Windows: before the disturbance, its first second, the rest.\n\n");
    out.push_str(&markdown_tables(exp, t));
    out.push_str(&bound_markdown(exp, c, t));
    out.push_str("### Paired comparisons\n\n");
    out.push_str(&paired_markdown(exp, t));
    out.push_str(&adapted_markdown(exp, &t.adapted));
    if !plots.is_empty() {
        out.push_str("\n## Plots\n\n");
        for p in plots {
            let _ = writeln!(out, "![{p}]({p})\n");
        }
    }
    let _ = writeln!(
        out,
        "## Reproduce\n\n```sh\n{command}\n```\n\nPer-step data: `data/{0}/runs.parquet`; per-run metrics: `data/{0}/metrics.parquet`; ANEES/ANIS per step: `data/{0}/consistency.parquet`; all columns of this table: `reports/{0}/summary.csv`, `reports/{0}/paired.csv`.",
        exp.name
    );
    out
}
