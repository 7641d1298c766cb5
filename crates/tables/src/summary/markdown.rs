//! `summary.md` and the tables printed on the terminal.

use super::verdict::verdict;
use super::{SummaryRow, Tables, metric_defs};
use crate::collect::Collector;
use estlab_metrics::stats::MeanCi;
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
            let _ = write!(out, " RMSE {} ({}) |", st.symbol, st.unit);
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
        let input = &layout.inputs[0];
        let _ = write!(
            out,
            " RMS u ({}) | saturated |\n|---|---:|---:|",
            input.unit
        );
        for _ in &shown {
            out.push_str("---:|");
        }
        if has_dist {
            out.push_str("---:|---:|---:|");
        }
        for _ in &shown {
            out.push_str("---:|");
        }
        out.push_str("---:|---:|\n");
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
            let _ = writeln!(
                out,
                " {} | {} |",
                num(r.mean(&format!("rms_{}", input.name))),
                pct(r.mean("saturated_share"))
            );
        }
        if shown.len() < layout.n() {
            let names: Vec<&str> = shown.iter().map(|s| s.symbol).collect();
            let _ = writeln!(
                out,
                "\nShown: {} of the {} states, and the input `{}`; `summary.csv` has every state and input.",
                names.join(", "),
                layout.n(),
                input.name
            );
        }
        let n = rows.first().map_or(0, |r| r.completed);
        let _ = writeln!(
            out,
            "\n### {} — consistency (Monte-Carlo over {n} completed runs)\n",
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
        u
    };
    let _ = write!(out, "## Tables\n\nUnits: {}.", units.join(", "));
    out.push_str(" Coverage: share of steps with the error inside the filter's own ±2σ (≈ 95 % for an honest filter). Windows: before the disturbance, its first second, the rest.\n\n");
    out.push_str(&markdown_tables(exp, t));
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
