//! `estlab tune`: each model-based estimator's noise scales chosen from the
//! data (docs/tuning.md), written to `reports/<exp>/tuning.{md,csv}` with a
//! profile plot per estimator and parameter.

use super::{Layout, install_interrupt, load};
use crate::Failure;
use anyhow::anyhow;
use clap::ValueEnum;
use estlab_sim::output::Staging;
use estlab_sim::{Experiment, RunOutput, simulate_run};
use estlab_tables::collect::Collector;
use estlab_tables::{TableError, plots, summary};
use estlab_tune::{Fit, Objective, Problem, Tuned, by_consistency, by_likelihood};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::Instant;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ObjectiveArg {
    /// Maximise the innovations' log-likelihood (no truth needed: logs too).
    Likelihood,
    /// Bring the time-averaged NIS to its expectation (no truth needed).
    Nis,
    /// Bring the time-averaged NEES to its expectation (simulation only).
    Nees,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ParamsArg {
    /// `q_scale` alone.
    Q,
    /// `q_scale` and `r_scale` (likelihood only).
    #[value(name = "q,r")]
    QR,
}

#[derive(Debug, clap::Args)]
pub struct TuneArgs {
    /// Experiment name (experiments/<name>.yaml), a path, or a log-replay experiment.
    pub experiment: String,
    /// What the scales are chosen by.
    #[arg(long, value_enum, default_value_t = ObjectiveArg::Likelihood)]
    pub objective: ObjectiveArg,
    /// Which scales are tuned.
    #[arg(long, value_enum, default_value_t = ParamsArg::Q)]
    pub params: ParamsArg,
    /// Runs of the data (default: the experiment's).
    #[arg(long)]
    pub runs: Option<u64>,
    /// Base seed of the data (default: the experiment's). The before/after
    /// check runs on the next `runs` seeds.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Worker threads (0: all cores). Results do not depend on it.
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Root folder for reports/.
    #[arg(long, default_value = ".")]
    pub out: PathBuf,
    /// No progress bar, no table on the terminal.
    #[arg(long)]
    pub quiet: bool,
}

/// Runs `runs` seeds of `exp` in parallel, in run order.
fn simulate_all(exp: &Experiment) -> Vec<RunOutput> {
    (0..exp.runs)
        .into_par_iter()
        .map(|r| simulate_run(exp, r))
        .collect()
}

/// Per estimator and scenario of a closed-loop check: RMSE of the focus state,
/// the quiet window's mean ANEES and ANIS with their per-step bands.
struct Check {
    rmse: f64,
    anees: f64,
    anees_band: Option<(f64, f64)>,
    anis: f64,
    anis_band: Option<(f64, f64)>,
}

fn check(exp: &Experiment, outs: &[RunOutput], e: usize) -> Check {
    let mut c = Collector::new(exp);
    for o in outs {
        c.add(exp, o);
    }
    let t = summary::tables(exp, &c);
    let l = exp.layout();
    let metric = format!("rmse_{}", l.states[l.focus].name);
    let label = &exp.estimators[e].label;
    let rmse = t
        .summary
        .iter()
        .find(|r| r.scenario == exp.scenarios[0].name && r.estimator == *label)
        .and_then(|r| {
            r.names
                .iter()
                .position(|n| *n == metric)
                .map(|i| r.metrics[i].mean)
        })
        .unwrap_or(f64::NAN);
    let cons = c.consistency(0, e);
    let quiet = exp.scenarios[0]
        .disturbance_step()
        .map_or(exp.steps as usize, |d| d as usize);
    let n = cons.anees.len().min(quiet);
    let anees = cons.anees[..n].iter().sum::<f64>() / n.max(1) as f64;
    let nis: Vec<f64> = cons.anis[..n].iter().flatten().copied().collect();
    Check {
        rmse,
        anees,
        anees_band: cons.nees_band.map(|b| (b.lo, b.hi)),
        anis: nis.iter().sum::<f64>() / nis.len().max(1) as f64,
        anis_band: cons.nis_band.map(|b| (b.lo, b.hi)),
    }
}

fn num(v: f64) -> String {
    summary::num(v)
}

fn opt(v: Option<f64>) -> String {
    v.map_or_else(|| "—".into(), num)
}

fn band(v: f64, b: Option<(f64, f64)>) -> String {
    match b {
        Some((lo, hi)) => format!(
            "{} {} [{}, {}]",
            num(v),
            if (lo..=hi).contains(&v) {
                "in"
            } else {
                "outside"
            },
            num(lo),
            num(hi)
        ),
        None => num(v),
    }
}

pub fn tune(args: &TuneArgs) -> Result<(), Failure> {
    let started = Instant::now();
    let mut exp = load(&args.experiment)?;
    if let Some(r) = args.runs {
        exp = exp
            .with_runs(r)
            .map_err(|e| Failure::BadInput(anyhow!("--runs {r}: tune needs {e}")))?;
    }
    if let Some(s) = args.seed {
        exp = exp.with_seed(s);
    }
    let objective = match args.objective {
        ObjectiveArg::Likelihood => Objective::Likelihood,
        ObjectiveArg::Nis => Objective::Nis,
        ObjectiveArg::Nees => Objective::Nees,
    };
    let both = args.params == ParamsArg::QR;
    if both && objective != Objective::Likelihood {
        return Err(Failure::BadInput(anyhow!(
            "--params q,r needs --objective likelihood: one consistency condition cannot choose two scales"
        )));
    }
    if objective == Objective::Nees && exp.is_replay() {
        return Err(Failure::BadInput(anyhow!(
            "--objective nees needs the truth, and `{}` replays logs: use --objective likelihood or nis",
            exp.name
        )));
    }
    let tuned_ix: Vec<usize> = (0..exp.estimators.len())
        .filter(|&e| exp.estimators[e].model_based && !exp.estimators[e].adapts_noise)
        .collect();
    if tuned_ix.is_empty() {
        return Err(Failure::BadInput(anyhow!(
            "`{}` has no model-based estimator with fixed Q and R to tune",
            exp.name
        )));
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads)
        .build()
        .map_err(|e| Failure::Run(anyhow!("threads: {e}")))?;
    let cancel = install_interrupt()?;
    let layout = Layout::new(&args.out, &exp);
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        let b = ProgressBar::new(tuned_ix.len() as u64 + 1);
        b.set_style(
            ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} {msg}")
                .map_err(|e| Failure::Run(anyhow!("{e}")))?
                .progress_chars("=> "),
        );
        b
    };
    bar.set_message(format!("simulating {} runs", exp.runs));
    let data = pool.install(|| simulate_all(&exp));
    bar.inc(1);
    let mut results: Vec<(usize, Result<Tuned, String>)> = Vec::new();
    for &e in &tuned_ix {
        if cancel.load(Ordering::SeqCst) {
            return Err(Failure::Interrupted("nothing was written".into()));
        }
        bar.set_message(format!("tuning {}", exp.estimators[e].label));
        let traces: Vec<_> = data
            .iter()
            .flat_map(|o| o.traces.iter().filter(|t| t.estimator == e))
            .collect();
        // The quiet window: before each scenario's first disturbance (an
        // unannounced kick is no process noise of the model).
        let until = traces
            .iter()
            .map(|t| {
                exp.scenarios[t.scenario]
                    .disturbance_step()
                    .map_or(usize::MAX, |d| d as usize)
            })
            .collect();
        let p = Problem {
            exp: &exp,
            traces,
            until,
            r_scale: exp.estimators[e].r_scale,
            plot_points: 41,
        };
        let r = pool.install(|| match objective {
            Objective::Likelihood => by_likelihood(&p, both),
            _ => by_consistency(&p, objective, exp.layout().n()),
        });
        results.push((e, r.map_err(|err| err.to_string())));
        bar.inc(1);
    }
    bar.finish_and_clear();

    // Outputs, staged and committed together.
    let staging = Staging::new();
    let stage = |name: &str| -> Result<PathBuf, TableError> {
        let p = layout.reports.join(name);
        staging.stage(&p).map_err(|source| TableError::Io {
            context: format!("staging {}", p.display()),
            source,
        })
    };
    let mut csv = String::from("estimator,parameter,objective,value,lo,hi,identifiable\n");
    let mut md = String::new();
    let command = format!(
        "estlab tune {} --objective {} --params {} --runs {} --seed {}",
        args.experiment,
        objective.name(),
        if both { "q,r" } else { "q" },
        exp.runs,
        exp.seed
    );
    let _ = writeln!(
        md,
        "# {}: noise scales tuned by {}\n\n{} runs (seeds {}–{}), each estimator's own closed loop as data, scored open loop {} ([docs/tuning.md](../../docs/tuning.md)). Scales are relative to the truth's Q and the plant's R; the search range is [0.001, 1000].\n\nPlant: {}.\n",
        exp.name,
        objective.name(),
        exp.runs,
        exp.seed,
        exp.seed + exp.runs - 1,
        if exp.scenarios.iter().any(|s| s.disturbance_step().is_some()) {
            "on the quiet window before each scenario's first disturbance"
        } else {
            "over every step"
        },
        exp.plant.describe()
    );
    let _ = writeln!(
        md,
        "| estimator | parameter | value | 95 % interval | identifiable |\n|---|---|---|---|---|"
    );
    let mut warnings = Vec::new();
    let mut yaml = String::from("estimators:\n");
    let mut plots_md = Vec::new();
    let mut tuned_exp = exp.clone();
    for (e, r) in &results {
        let label = &exp.estimators[*e].label;
        match r {
            Ok(t) => {
                let mut line = format!(
                    "  - {{ name: {}, label: {label}-tuned",
                    exp.estimators[*e].name
                );
                for (f, profile) in t.fits.iter().zip(&t.profiles) {
                    let _ = writeln!(
                        csv,
                        "{label},{},{},{},{},{},{}",
                        f.parameter,
                        objective.name(),
                        f.value,
                        f.lo.map_or(String::new(), |v| v.to_string()),
                        f.hi.map_or(String::new(), |v| v.to_string()),
                        f.identifiable()
                    );
                    let shown = if f.identifiable() {
                        num(f.value)
                    } else {
                        format!("({})", num(f.value))
                    };
                    let _ = writeln!(
                        md,
                        "| `{label}` | `{}` | {shown} | [{}, {}] | {} |",
                        f.parameter,
                        opt(f.lo),
                        opt(f.hi),
                        if f.identifiable() { "yes" } else { "**no**" }
                    );
                    if !f.identifiable() {
                        warnings.push(not_identified(label, f));
                    }
                    let _ = write!(line, ", {}: {}", f.parameter, num(f.value));
                    let s = &tuned_exp.estimators[*e];
                    let (q, r) = match f.parameter {
                        "r_scale" => (s.q_scale, f.value),
                        _ => (f.value, s.r_scale),
                    };
                    tuned_exp = tuned_exp.with_scales(*e, q, r).map_err(|m| {
                        Failure::Run(anyhow!("{label}: the tuned {}: {m}", f.parameter))
                    })?;
                    let stem = format!("tuning_{label}_{}", f.parameter);
                    let plot = plots::ProfilePlot {
                        title: format!(
                            "{label}: {} against {}",
                            objective_axis(objective),
                            f.parameter
                        ),
                        x_label: f.parameter.to_string(),
                        y_label: objective_axis(objective).to_string(),
                        points: profile.clone(),
                        thresholds: t.thresholds.clone(),
                        value: f.value,
                        interval: (f.lo, f.hi),
                        log_x: true,
                    };
                    let svg = plots::draw_profile(&plot, &stem, &stage)
                        .map_err(|e| Failure::Run(anyhow!("{e}")))?;
                    plots_md.push(format!("![{label}: {}]({svg})", f.parameter));
                }
                let _ = writeln!(yaml, "{line} }}");
            }
            Err(err) => {
                let _ = writeln!(csv, "{label},q_scale,{},,,,false", objective.name());
                let _ = writeln!(md, "| `{label}` | `q_scale` | — | — | **no** |");
                warnings.push(format!("`{label}`: {err}"));
            }
        }
    }
    if !warnings.is_empty() {
        let _ = writeln!(md, "\n**Warnings**\n");
        for w in &warnings {
            let _ = writeln!(md, "- {w}");
        }
    }
    let _ = writeln!(
        md,
        "\n## Using the tuned values\n\nAdd these entries to the experiment's `estimators:` (or set `q_scale`/`r_scale` on the existing ones):\n\n```yaml\n{yaml}```\n"
    );

    // Before and after, in closed loop on fresh seeds (a simulation), or open
    // loop on the same data (a log: it is what it is).
    let _ = writeln!(md, "## Before and after\n");
    let focus = {
        let l = exp.layout();
        format!(
            "RMSE {} ({})",
            l.states[l.focus].symbol, l.states[l.focus].unit
        )
    };
    if exp.is_replay() {
        let _ = writeln!(
            md,
            "A log is replayed open loop: both rows score the same data, pooled over every scenario's runs; the RMSE is against the log's held-out reference; whiteness: runs whose innovations fail Ljung–Box (10 lags) at 5 %.\n\n| estimator | scales | {focus} | time-averaged NIS | whiteness rejected |\n|---|---|---|---|---|"
        );
        for (e, r) in &results {
            let Ok(t) = r else { continue };
            let label = &exp.estimators[*e].label;
            let before = before_scores(&exp, &data, *e);
            let spec = &exp.estimators[*e];
            let after = &tuned_exp.estimators[*e];
            for (what, s, q, r) in [
                ("configured", before, spec.q_scale, spec.r_scale),
                (
                    "tuned",
                    Some(t.at_best.clone()),
                    after.q_scale,
                    after.r_scale,
                ),
            ] {
                let Some(s) = s else { continue };
                let _ = writeln!(
                    md,
                    "| `{label}` | {what} (q {}, r {}) | {} | {} | {} |",
                    num(q),
                    num(r),
                    num(s.focus_rmse()),
                    num(s.nis_sum / s.nis_dof.max(1) as f64),
                    whiteness(&exp, &data, *e, q, r)
                );
            }
        }
    } else {
        let fresh = exp.clone().with_seed(exp.seed.wrapping_add(exp.runs));
        let fresh_tuned = tuned_exp.clone().with_seed(fresh.seed);
        let (before, after) = pool.install(|| (simulate_all(&fresh), simulate_all(&fresh_tuned)));
        let _ = writeln!(
            md,
            "Closed loop on {} fresh seeds ({}–{}), scenario `{}`; the quiet window's mean ANEES and ANIS against their per-step 95 % bands; whiteness: runs whose quiet-window innovations fail Ljung–Box (10 lags) at 5 %.\n\n| estimator | scales | {focus} | ANEES (quiet) | ANIS (quiet) | whiteness rejected |\n|---|---|---|---|---|---|",
            fresh.runs,
            fresh.seed,
            fresh.seed + fresh.runs - 1,
            exp.scenarios[0].name
        );
        for (e, r) in &results {
            if r.is_err() {
                continue;
            }
            let label = &exp.estimators[*e].label;
            for (what, x, outs) in [
                (
                    format!(
                        "q {}, r {}",
                        num(exp.estimators[*e].q_scale),
                        num(exp.estimators[*e].r_scale)
                    ),
                    &fresh,
                    &before,
                ),
                (
                    format!(
                        "q {}, r {}",
                        num(tuned_exp.estimators[*e].q_scale),
                        num(tuned_exp.estimators[*e].r_scale)
                    ),
                    &fresh_tuned,
                    &after,
                ),
            ] {
                let c = check(x, outs, *e);
                let spec = &x.estimators[*e];
                let _ = writeln!(
                    md,
                    "| `{label}` | {what} | {} | {} | {} | {} |",
                    num(c.rmse),
                    band(c.anees, c.anees_band),
                    band(c.anis, c.anis_band),
                    whiteness(x, outs, *e, spec.q_scale, spec.r_scale)
                );
            }
        }
    }
    if !plots_md.is_empty() {
        let _ = writeln!(md, "\n## Profiles\n\n{}\n", plots_md.join("\n\n"));
    }
    let _ = writeln!(
        md,
        "## Reproduce\n\n```\n{command}\n```\n\nWall time: {:.1} s on {} threads.",
        started.elapsed().as_secs_f64(),
        pool.current_num_threads()
    );
    let write = |name: &str, text: &str| -> Result<(), Failure> {
        let p = stage(name).map_err(|e| Failure::Run(anyhow!("{e}")))?;
        std::fs::write(&p, text).map_err(|e| Failure::Run(anyhow!("{}: {e}", p.display())))
    };
    write("tuning.csv", &csv)?;
    write("tuning.md", &md)?;
    if cancel.load(Ordering::SeqCst) {
        return Err(Failure::Interrupted("nothing was written".into()));
    }
    staging
        .commit(&layout.data, &[])
        .map_err(|e| Failure::Run(anyhow!("committing outputs: {e}")))?;
    if !args.quiet {
        println!("{md}");
        println!(
            "→ {}/tuning.md, {}/tuning.csv",
            layout.reports.display(),
            layout.reports.display()
        );
    }
    Ok(())
}

/// The share of runs whose innovations (first sensor, normalised) fail the
/// Ljung–Box test over 10 lags at 5 %, among the runs long enough to test.
fn whiteness(exp: &Experiment, data: &[RunOutput], e: usize, q_scale: f64, r_scale: f64) -> String {
    use estlab_metrics::whiteness::{LAGS, ljung_box, whiteness_rejected};
    let (mut tested, mut rejected) = (0usize, 0usize);
    for t in data
        .iter()
        .flat_map(|o| o.traces.iter().filter(|t| t.estimator == e))
    {
        let until = exp.scenarios[t.scenario]
            .disturbance_step()
            .map_or(usize::MAX, |d| d as usize);
        let Ok((_, nu)) =
            estlab_sim::refilter::refilter_innovations(exp, t, q_scale, r_scale, until)
        else {
            continue;
        };
        if let Some(lb) = ljung_box(&nu, LAGS) {
            tested += 1;
            rejected += usize::from(whiteness_rejected(&lb));
        }
    }
    if tested == 0 {
        "—".into()
    } else {
        format!("{rejected} of {tested}")
    }
}

/// The configured scales' scores on the same data (a log's "before").
fn before_scores(
    exp: &Experiment,
    data: &[RunOutput],
    e: usize,
) -> Option<estlab_sim::refilter::Scores> {
    let spec = &exp.estimators[e];
    let mut total = estlab_sim::refilter::Scores::default();
    for t in data
        .iter()
        .flat_map(|o| o.traces.iter().filter(|t| t.estimator == e))
    {
        total.add(
            &estlab_sim::refilter::refilter(exp, t, spec.q_scale, spec.r_scale, usize::MAX).ok()?,
        );
    }
    Some(total)
}

fn objective_axis(o: Objective) -> &'static str {
    match o {
        Objective::Likelihood => "2·(ℓmax − ℓ), profile",
        Objective::Nis => "Σ NIS / Σ m",
        Objective::Nees => "Σ NEES / (n · steps)",
    }
}

fn not_identified(label: &str, f: &Fit) -> String {
    let side = match (f.lo, f.hi) {
        (None, None) => "on either side",
        (None, Some(_)) => "below",
        (Some(_), None) => "above",
        _ => "",
    };
    format!(
        "`{label}` `{}`: the data do not bound it {side} within [0.001, 1000] (the profile stays within the threshold there, or it jumps: the filter fails on a run, or falls off a cliff, beyond the chosen value): not bounded by these runs, so no interval is given and its value is shown in parentheses",
        f.parameter
    )
}
