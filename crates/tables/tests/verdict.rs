//! The verdict answers first, one line per question, then the details; and its
//! logic on a configuration whose answers are known: at q_scale = 4 (kick.yaml)
//! the three filters are conservative, naive differencing is overconfident and
//! costs more velocity error, ekf-fd is identical to ekf-analytic up to
//! round-off; at q_scale = 1 they are in their band on average.

mod common;
use common::manifest_dir;
use estlab_sim::{Registry, config, simulate_run};
use estlab_tables::collect::Collector;
use estlab_tables::summary;

fn verdict_of(yaml_edit: impl Fn(String) -> String) -> String {
    let path = manifest_dir().join("../../experiments/kick.yaml");
    let text = yaml_edit(std::fs::read_to_string(path).unwrap());
    let exp =
        config::parse("kick", &text, &Registry::builtin()).unwrap_or_else(|p| panic!("{p:?}"));
    let mut c = Collector::new(&exp);
    for run in 0..exp.runs {
        c.add(&exp, &simulate_run(&exp, run));
    }
    let t = summary::tables(&exp, &c);
    summary::verdict(&exp, &c, &t)
}

#[test]
fn one_line_per_question_then_the_details() {
    let v = verdict_of(|s| s.replace("runs: 100", "runs: 40"));
    let lines: Vec<&str> = v.lines().filter(|l| !l.trim().is_empty()).collect();
    assert!(lines[0].starts_with("**kick**"), "{v}");
    let heads = [
        "- **Velocity (ω):** `ekf-analytic`",
        "- **Angle (θ):** `ekf-analytic`",
        "- **Consistent:** none; overconfident: `naive-diff`; conservative: `ekf-analytic`, `ekf-fd`, `ukf`.",
        "- **What naive differencing costs:** ",
        "- **Against the Cramér–Rao bound:** ",
        "- **Diverged:** no run.",
    ];
    for (line, head) in lines[1..7].iter().zip(heads) {
        assert!(line.starts_with(head), "expected `{head}…`, got `{line}`");
    }
    assert!(
        lines[1].contains("`ekf-fd` identical up to round-off"),
        "{}",
        lines[1]
    );
    assert!(
        lines[7].starts_with("Details: Lowest velocity error"),
        "{}",
        lines[7]
    );
    // The bound's line is about ω before the kick, which the bound knows nothing of.
    assert!(
        lines[5].contains("on ω before the disturbance (t < 6 s)"),
        "{}",
        lines[5]
    );
    // The cost of differencing is a ratio above 1.
    let ratio: f64 = lines[4]
        .split("costs:** ")
        .nth(1)
        .and_then(|s| s.split('×').next())
        .and_then(|s| s.parse().ok())
        .unwrap();
    assert!(ratio > 1.5, "{}", lines[4]);
}

#[test]
fn with_the_true_q_the_filters_leave_the_conservative_group() {
    // At q_scale = 1 the quiet-window ANEES is inside its band on average
    // (2.09 in [1.63, 2.41]) but on only 86 % of the steps: not "consistent"
    // (≥ 90 %), and not conservative any more.
    let v = verdict_of(|s| s.replace("runs: 100", "runs: 100\nfilter: { q_scale: 1 }"));
    let line = v
        .lines()
        .find(|l| l.starts_with("- **Consistent:**"))
        .unwrap();
    assert_eq!(
        line,
        "- **Consistent:** none; in the band on average only: `ekf-analytic`, `ekf-fd`, `ukf`; overconfident: `naive-diff`."
    );
}

// The verdict's rules on small synthetic tables: an experiment parsed from a
// few lines, no run simulated, and summary rows written by hand, so that each
// test sets exactly the numbers a rule reads.

use estlab_metrics::run::Windows;
use estlab_metrics::stats::MeanCi;
use estlab_sim::Experiment;
use estlab_tables::summary::{CONSISTENT_SHARE, SummaryRow, Tables, metric_defs};

fn synthetic(yaml: &str) -> Experiment {
    config::parse("synthetic", yaml, &Registry::builtin()).unwrap_or_else(|p| panic!("{p:?}"))
}

/// A summary row of `label` in `exp`'s first scenario: `completed` of `runs`
/// runs completed, every RMSE `rmse` (the others NaN), the ANEES band `band`,
/// and the per-window (`[all, pre, post, rest]`) share of steps in band and
/// time-averaged ANEES.
fn row(
    exp: &Experiment,
    label: &str,
    (runs, completed): (usize, usize),
    rmse: f64,
    band: (f64, f64),
    in_band: [f64; 4],
    anees: [f64; 4],
) -> SummaryRow {
    let names: Vec<String> = metric_defs(exp).into_iter().map(|d| d.name).collect();
    let metrics = names
        .iter()
        .map(|n| MeanCi {
            n: completed,
            mean: if n.starts_with("rmse_") && completed > 0 {
                rmse
            } else {
                f64::NAN
            },
            half_width: f64::NAN,
        })
        .collect();
    SummaryRow {
        scenario: exp.scenarios[0].name.clone(),
        estimator: label.into(),
        runs,
        completed,
        diverged: runs - completed,
        names: std::sync::Arc::new(names),
        metrics,
        anees: anees[0],
        anees_band: band,
        anees_in_band: in_band,
        anees_windows: anees,
        anis: f64::NAN,
        anis_band: (f64::NAN, f64::NAN),
        anis_in_band: [f64::NAN; 4],
    }
}

/// The verdict of `rows` (no per-run rows: the paired differences are empty).
fn verdict_of_rows(exp: &Experiment, rows: Vec<SummaryRow>) -> String {
    let t = Tables {
        summary: rows,
        paired: Vec::new(),
        baseline: exp.baseline,
        adapted: Vec::new(),
    };
    summary::verdict(exp, &Collector::new(exp), &t)
}

fn line<'a>(v: &'a str, head: &str) -> &'a str {
    v.lines()
        .find(|l| l.starts_with(head))
        .unwrap_or_else(|| panic!("no line `{head}…` in:\n{v}"))
}

const KICKED: &str = "description: synthetic\nruns: 20\nestimators: [ekf-analytic, ukf, ckf, iekf, naive-diff]\nscenarios:\n  - name: kick\n    events:\n      - kick: { t: 6.0, delta_omega: 2.2 }\n";

const BAND: (f64, f64) = (1.63, 2.41);

/// Outside the disturbance the pre and rest windows count by their lengths
/// (here 300 and 150 steps): neither the whole run, nor the first second after
/// the kick, nor an unweighted mean of the two windows decides.
#[test]
fn the_quiet_window_weights_pre_and_rest_by_their_lengths() {
    let exp = synthetic(KICKED);
    let w = Windows::new(
        exp.steps as usize,
        exp.dt,
        exp.scenarios[0].disturbance_step().map(|d| d as usize),
    );
    let (pre, rest) = (w.pre.unwrap().len(), w.rest.unwrap().len());
    assert_eq!((pre, rest, exp.steps), (300, 150, 500));
    let n = (20, 20);
    let v = verdict_of_rows(
        &exp,
        vec![
            // (0.96·300 + 0.80·150)/450 = 0.907: consistent; the unweighted
            // mean (0.88), the whole run (0) and the post window (0) are not.
            row(
                &exp,
                "ekf-analytic",
                n,
                0.1,
                BAND,
                [0.0, 0.96, 0.0, 0.80],
                [2.0; 4],
            ),
            // (0.84·300 + 1.0·150)/450 = 0.893: not consistent, though the
            // unweighted mean (0.92) and the whole run (1.0) are; its quiet
            // ANEES (1.0·300 + 1.3·150)/450 = 1.1 is below the band.
            row(
                &exp,
                "ukf",
                n,
                0.1,
                BAND,
                [1.0, 0.84, 1.0, 1.0],
                [2.0, 1.0, 2.0, 1.3],
            ),
            // Quiet ANEES (1.2·300 + 2.2·150)/450 = 1.533: conservative, where
            // the unweighted mean (1.7) and the whole run (2.0) are in band.
            row(
                &exp,
                "ckf",
                n,
                0.1,
                BAND,
                [0.95, 0.5, 0.0, 0.5],
                [2.0, 1.2, 50.0, 2.2],
            ),
            // A window without a value leaves the other alone: 0.95.
            row(
                &exp,
                "iekf",
                n,
                0.1,
                BAND,
                [0.0, f64::NAN, 0.0, 0.95],
                [2.0, f64::NAN, 9.0, 2.0],
            ),
            // (5·300 + 6·150)/450 = 5.333: above the band.
            row(
                &exp,
                "naive-diff",
                n,
                0.3,
                BAND,
                [0.1; 4],
                [1.8, 5.0, 2.0, 6.0],
            ),
        ],
    );
    assert_eq!(
        line(&v, "- **Consistent:**"),
        "- **Consistent:** `ekf-analytic`, `iekf`; overconfident: `naive-diff`; conservative: `ukf`, `ckf`."
    );
    // The details give the weighted numbers (num() and pct() formats), and the
    // one band every estimator shares.
    for part in [
        "Consistency (ANEES in its 95 % band [1.630, 2.410] on ≥ 90 % of steps outside the first second after the disturbance): ",
        "consistent: `ekf-analytic` (ANEES 2.000, 91 % of steps in band), `iekf` (ANEES 2.000, 95 % of steps in band)",
        "conservative (ANEES below the band): `ukf` (ANEES 1.100, 89 % of steps in band), `ckf` (ANEES 1.533, 50 % of steps in band)",
        "overconfident or biased (above it): `naive-diff` (ANEES 5.333, 10 % of steps in band)",
    ] {
        assert!(v.contains(part), "expected `{part}` in:\n{v}");
    }
}

/// When the estimators completed different numbers of runs, each is judged
/// against the band of its own count and the details say so per estimator;
/// one that completed none is not judged, and the divergences are counted.
#[test]
fn different_run_counts_give_each_estimator_its_own_band() {
    let exp = synthetic(KICKED);
    let v = verdict_of_rows(
        &exp,
        vec![
            row(
                &exp,
                "ekf-analytic",
                (20, 20),
                0.1,
                (1.63, 2.41),
                [0.95; 4],
                [2.0; 4],
            ),
            // ANEES 1.62 is below the 20-run band but inside this 12-run one.
            row(
                &exp,
                "ukf",
                (20, 12),
                0.2,
                (1.55, 2.52),
                [0.5; 4],
                [1.62; 4],
            ),
            row(
                &exp,
                "ckf",
                (20, 0),
                f64::NAN,
                BAND,
                [f64::NAN; 4],
                [f64::NAN; 4],
            ),
            row(
                &exp,
                "iekf",
                (20, 19),
                0.1,
                (1.62, 2.43),
                [0.95; 4],
                [2.0; 4],
            ),
            row(&exp, "naive-diff", (20, 20), 0.3, BAND, [0.1; 4], [6.0; 4]),
        ],
    );
    assert_eq!(
        line(&v, "- **Consistent:**"),
        "- **Consistent:** `ekf-analytic`, `iekf`; in the band on average only: `ukf`; overconfident: `naive-diff`."
    );
    for part in [
        // No shared band in the heading.
        "Consistency (ANEES in its 95 % band on ≥ 90 % of steps outside",
        "`ekf-analytic` (ANEES 2.000, 95 % of steps in band, band [1.630, 2.410] for its 20 completed runs)",
        "`ukf` (ANEES 1.620, 50 % of steps in band, band [1.550, 2.520] for its 12 completed runs)",
        "`iekf` (ANEES 2.000, 95 % of steps in band, band [1.620, 2.430] for its 19 completed runs)",
        "no completed run to judge: `ckf`",
        "(`ckf` completed no run)",
    ] {
        assert!(v.contains(part), "expected `{part}` in:\n{v}");
    }
    assert_eq!(
        line(&v, "- **Diverged:**"),
        "- **Diverged:** `ukf` 8 of 20, `ckf` 20 of 20, `iekf` 1 of 20 (their metrics are left out of the means)."
    );
}

/// The rule is `share ≥ 0.9` on the value itself: exactly 90 % is consistent,
/// a hair below is not, though both print as "90 %". Without a disturbance
/// the whole run is the quiet window.
#[test]
fn ninety_percent_of_steps_in_band_is_the_boundary() {
    assert_eq!(CONSISTENT_SHARE, 0.9);
    let exp = synthetic(
        "description: synthetic\nruns: 20\nestimators: [ekf-analytic, ukf, ckf]\nscenarios:\n  - name: quiet\n",
    );
    let below = 0.9 - 1e-12;
    let n = (20, 20);
    let v = verdict_of_rows(
        &exp,
        vec![
            row(
                &exp,
                "ekf-analytic",
                n,
                0.1,
                BAND,
                [0.9, 0.0, 0.0, 0.0],
                [2.0; 4],
            ),
            row(&exp, "ukf", n, 0.1, BAND, [below, 1.0, 1.0, 1.0], [2.0; 4]),
            row(&exp, "ckf", n, 0.1, BAND, [1.0, 0.0, 0.0, 0.0], [2.0; 4]),
        ],
    );
    assert_eq!(
        line(&v, "- **Consistent:**"),
        "- **Consistent:** `ekf-analytic`, `ckf`; in the band on average only: `ukf`."
    );
    assert!(
        v.contains("on ≥ 90 % of steps over the run): consistent: `ekf-analytic` (ANEES 2.000, 90 % of steps in band)"),
        "{v}"
    );
    assert!(
        v.contains("`ukf` (ANEES 2.000, 90 % of steps in band)"),
        "{v}"
    );
    // No naive-diff and no reference named: no cost line.
    assert!(!v.contains("costs:**"), "{v}");
}

/// The cost line names the reference the experiment chose (`reference:`), not
/// naive-diff, and compares it with the best of the others, never itself.
#[test]
fn a_reference_that_is_not_naive_diff_is_named_and_left_out_of_the_best() {
    let exp = synthetic(
        "description: synthetic\nruns: 20\nestimators: [ekf-analytic, ukf, naive-diff]\nreference: ukf\nscenarios:\n  - name: quiet\n",
    );
    assert_eq!(exp.reference, Some(1));
    let n = (20, 20);
    let rows = |ukf: f64| {
        vec![
            row(&exp, "ekf-analytic", n, 0.10, BAND, [0.95; 4], [2.0; 4]),
            row(&exp, "ukf", n, ukf, BAND, [0.95; 4], [2.0; 4]),
            row(&exp, "naive-diff", n, 0.40, BAND, [0.1; 4], [6.0; 4]),
        ]
    };
    let v = verdict_of_rows(&exp, rows(0.25));
    assert_eq!(
        line(&v, "- **What "),
        "- **What `ukf` costs:** 2.500× the velocity error of `ekf-analytic` (0.250 vs 0.100 rad/s)."
    );
    assert!(!v.contains("naive differencing"), "{v}");
    // The reference is never its own comparison, even when it is the best.
    let v = verdict_of_rows(&exp, rows(0.05));
    assert_eq!(
        line(&v, "- **What "),
        "- **What `ukf` costs:** 0.500× the velocity error of `ekf-analytic` (0.0500 vs 0.100 rad/s)."
    );
    // The default reference is the first naive-diff, whatever its label.
    let exp = synthetic(
        "description: synthetic\nruns: 20\nestimators: [ekf-analytic, { name: naive-diff, label: diff }]\nscenarios:\n  - name: quiet\n",
    );
    let v = verdict_of_rows(
        &exp,
        vec![
            row(&exp, "ekf-analytic", n, 0.10, BAND, [0.95; 4], [2.0; 4]),
            row(&exp, "diff", n, 0.30, BAND, [0.1; 4], [6.0; 4]),
        ],
    );
    assert_eq!(
        line(&v, "- **What "),
        "- **What naive differencing costs:** 3.000× the velocity error of `ekf-analytic` (0.300 vs 0.100 rad/s)."
    );
}

/// With an `imm` beside its EKF on the kick, the verdict names what switching
/// gains (RMSE ω and ANEES in the first second after the kick) and costs (RMSE
/// ω before it, and its modes' filters), as paired ratios recomputed here from
/// the runs' own metrics; a scenario without a disturbance, or an IMM that is
/// itself the baseline, gets no such line.
#[test]
fn the_imm_line_names_its_gain_and_cost() {
    let yaml = "description: imm\nruns: 12\nestimators: [ekf-analytic, imm]\nbaseline: ekf-analytic\nscenarios:\n  - name: kick\n    events:\n      - kick: { t: 6.0, delta_omega: 2.2 }\n  - name: nominal\n";
    let exp = synthetic(yaml);
    let mut c = Collector::new(&exp);
    for run in 0..exp.runs {
        c.add(&exp, &simulate_run(&exp, run));
    }
    let t = summary::tables(&exp, &c);
    let v = summary::verdict(&exp, &c, &t);
    let l = line(
        &v,
        "- **What `imm` gains and costs** (against `ekf-analytic`, paired over the 12 runs both completed)",
    );
    assert_eq!(
        v.matches("gains and costs").count(),
        1,
        "one line, in the kick only:\n{v}"
    );
    // The paired ratio of means, from the runs of scenario 0.
    let names: Vec<String> = metric_defs(&exp).into_iter().map(|d| d.name).collect();
    let ratio = |metric: &str| {
        let i = names.iter().position(|n| n == metric).unwrap();
        let of = |e: usize| -> Vec<f64> {
            let mut rows: Vec<_> = c
                .rows
                .iter()
                .filter(|r| r.scenario == 0 && r.estimator == e)
                .collect();
            rows.sort_by_key(|r| r.run);
            rows.iter().map(|r| r.metrics.values[i]).collect()
        };
        let (imm, ekf) = (of(1), of(0));
        assert_eq!(imm.len(), 12);
        let diff: f64 = imm.iter().zip(&ekf).map(|(a, b)| a - b).sum::<f64>() / 12.0;
        let base: f64 = ekf.iter().sum::<f64>() / 12.0;
        1.0 + diff / base
    };
    let (post, pre) = (ratio("rmse_omega_post"), ratio("rmse_omega_pre"));
    assert!(post < 0.95 && pre > 0.99, "post {post}, pre {pre}");
    let after = format!("in the first second after the disturbance, RMSE ω {post:.3}× [");
    let before = format!("before it, RMSE ω {pre:.3}× [");
    assert!(l.contains(&after), "expected `{after}` in `{l}`");
    assert!(l.contains(&before), "expected `{before}` in `{l}`");
    // Each interval holds its ratio.
    for (head, r) in [(&after, post), (&before, pre)] {
        let rest = &l[l.find(head.as_str()).unwrap() + head.len()..];
        let (lo, hi) = rest.split_once(']').unwrap().0.split_once(", ").unwrap();
        let (lo, hi): (f64, f64) = (lo.parse().unwrap(), hi.parse().unwrap());
        assert!(lo < r && r < hi, "[{lo}, {hi}] does not hold {r} in `{l}`");
    }
    let rows: Vec<_> = t.summary.iter().filter(|r| r.scenario == "kick").collect();
    let (a, b) = (rows[1].anees_windows[2], rows[0].anees_windows[2]);
    assert!(a < b, "{a} {b}");
    // "; ANEES there <a> against <b> (each over its completed runs; band [".
    let head = "; ANEES there ";
    let rest = &l[l.find(head).unwrap_or_else(|| panic!("no ANEES in `{l}`")) + head.len()..];
    let (got_a, rest) = rest.split_once(" against ").unwrap();
    let (got_b, rest) = rest.split_once(' ').unwrap();
    assert!(
        rest.starts_with("(each over its completed runs; band ["),
        "{l}"
    );
    let close = |got: &str, want: f64| (got.parse::<f64>().unwrap() / want - 1.0).abs() < 1e-3;
    assert!(
        close(got_a, a) && close(got_b, b),
        "ANEES {got_a}, {got_b} vs {a}, {b}: {l}"
    );
    assert!(!l.contains("loses"), "no run lost, so none to compare: {l}");
    assert!(l.ends_with("; each step runs its 2 modes' filters."), "{l}");

    // The IMM as the baseline: nothing to compare it with.
    let exp = synthetic(
        &yaml
            .replace("baseline: ekf-analytic", "baseline: imm")
            .replace("runs: 12", "runs: 3"),
    );
    let mut c = Collector::new(&exp);
    for run in 0..exp.runs {
        c.add(&exp, &simulate_run(&exp, run));
    }
    let t = summary::tables(&exp, &c);
    let v = summary::verdict(&exp, &c, &t);
    assert!(!v.contains("gains and costs"), "{v}");
}

/// `published:` prints each named estimator beside its published value: the
/// ratio, whether its mean (here without a CI) is within 1.1× of it, and how
/// many runs were above twice it (none, and no median: no per-run rows here;
/// tests/lorenz.rs checks both on the shipped experiments' runs).
#[test]
fn the_published_values_are_set_beside_estlabs() {
    let exp = synthetic(
        "description: d\nruns: 10\nestimators: [ekf-analytic, ukf, ckf]\npublished:\n  source: Somebody (2012), Table 1\n  metric: rmse_state_a\n  values: { ekf-analytic: 0.5, ukf: 0.5 }\nscenarios:\n  - name: a\n",
    );
    let t = Tables {
        summary: vec![
            row(
                &exp,
                "ekf-analytic",
                (10, 10),
                0.54,
                (0.5, 2.0),
                [1.0; 4],
                [1.0; 4],
            ),
            row(&exp, "ukf", (10, 10), 0.6, (0.5, 2.0), [1.0; 4], [1.0; 4]),
            row(&exp, "ckf", (10, 10), 0.1, (0.5, 2.0), [1.0; 4], [1.0; 4]),
        ],
        paired: Vec::new(),
        baseline: 0,
        adapted: Vec::new(),
    };
    let s = summary::published_section(&exp, &Collector::new(&exp), &t);
    assert!(s.contains("Source: Somebody (2012), Table 1."), "{s}");
    assert!(
        s.contains(
            "| `ekf-analytic` | 0.500 | 0.540 (of 10 runs) | 1.080 | yes, on its mean (no CI) | — | — | 0 |"
        ),
        "{s}"
    );
    assert!(
        s.contains(
            "| `ukf` | 0.500 | 0.600 (of 10 runs) | 1.200 | no: up to 20 % above | — | — | 0 |"
        ),
        "{s}"
    );
    assert!(
        !s.contains("`ckf`"),
        "an estimator with no published value: {s}"
    );
    // Without `published:` there is no section.
    let plain = synthetic(
        "description: d\nruns: 10\nestimators: [ekf-analytic]\nscenarios:\n  - name: a\n",
    );
    assert_eq!(
        summary::published_section(&plain, &Collector::new(&plain), &t),
        ""
    );
}

/// An estimator whose NEES is undefined in every run (a singular covariance)
/// is said to be so, not put in a consistency group by a NaN comparison.
#[test]
fn an_undefined_nees_is_named_not_judged() {
    let exp = synthetic(
        "description: d\nruns: 10\nestimators: [ekf-analytic, enkf]\nscenarios:\n  - name: a\n",
    );
    let nan = [f64::NAN; 4];
    let v = verdict_of_rows(
        &exp,
        vec![
            row(
                &exp,
                "ekf-analytic",
                (10, 10),
                0.2,
                (0.8, 1.2),
                [0.95; 4],
                [1.0; 4],
            ),
            row(&exp, "enkf", (10, 10), 0.2, (0.8, 1.2), nan, nan),
        ],
    );
    let consistent = line(&v, "- **Consistent:**");
    assert_eq!(
        consistent,
        "- **Consistent:** `ekf-analytic`; NEES undefined (a singular covariance): `enkf`."
    );
}

/// `experiments/actuator.yaml` (30 runs): the actuator's cost is each
/// estimator's RMSE ω against its own with the ideal actuator on the same
/// runs. Naive differencing never uses the input, so the lag costs it the same
/// whether the filters know it or not; a known lag costs the model-based
/// filters nothing (within 1 %), an unknown 20 % gain loss more than 10 %; and
/// the table's ratio is the per-run ratio's mean, recomputed here.
#[test]
fn the_actuators_cost_is_the_paired_ratio_to_the_ideal_actuator() {
    let path = manifest_dir().join("../../experiments/actuator.yaml");
    let text = std::fs::read_to_string(path)
        .unwrap()
        .replace("runs: 100", "runs: 30");
    let exp =
        config::parse("actuator", &text, &Registry::builtin()).unwrap_or_else(|p| panic!("{p:?}"));
    let mut c = Collector::new(&exp);
    for run in 0..exp.runs {
        c.add(&exp, &simulate_run(&exp, run));
    }
    let t = summary::tables(&exp, &c);
    let v = summary::verdict(&exp, &c, &t);
    let table: Vec<&str> = v
        .lines()
        .skip_while(|l| !l.starts_with("**The actuator's cost**"))
        .filter(|l| l.starts_with("| "))
        .collect();
    assert_eq!(
        table[0], "| scenario | actuator | `ekf-analytic` | `ekf-fd` | `ukf` | `naive-diff` |",
        "{v}"
    );
    let ratio = |scenario: &str, col: usize| -> f64 {
        let row = table
            .iter()
            .find(|l| l.starts_with(&format!("| {scenario} |")))
            .unwrap_or_else(|| panic!("no row {scenario}: {v}"));
        let cell = row.split('|').nth(col + 3).unwrap().trim();
        cell.split('×').next().unwrap().parse().unwrap()
    };
    assert_eq!(ratio("lag-ignored", 3), ratio("lag-modelled", 3));
    for col in 0..3 {
        assert!((ratio("lag-modelled", col) - 1.0).abs() < 0.01, "{v}");
        assert!(ratio("gain", col) > 1.1, "{v}");
        assert!(
            ratio("lag-ignored", col) > ratio("lag-modelled", col),
            "{v}"
        );
    }
    // The EKF's gain ratio, by hand from the per-run metrics.
    let col = summary::metric_defs(&exp)
        .iter()
        .position(|d| d.name == "rmse_omega")
        .unwrap();
    let at = |s: usize, run: u64| {
        c.rows
            .iter()
            .find(|r| r.scenario == s && r.estimator == 0 && r.run == run)
            .unwrap()
            .metrics
            .values[col]
    };
    let gain = exp.scenarios.iter().position(|s| s.name == "gain").unwrap();
    let by_hand = (0..exp.runs).map(|r| at(gain, r) / at(0, r)).sum::<f64>() / exp.runs as f64;
    assert!(
        (ratio("gain", 0) - by_hand).abs() < 1e-3,
        "{} vs {by_hand}",
        ratio("gain", 0)
    );
    assert!(v.contains("- **Survive:** "), "{v}");
}
