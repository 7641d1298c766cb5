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
        "- **Diverged:** no run.",
    ];
    for (line, head) in lines[1..6].iter().zip(heads) {
        assert!(line.starts_with(head), "expected `{head}…`, got `{line}`");
    }
    assert!(
        lines[1].contains("`ekf-fd` identical up to round-off"),
        "{}",
        lines[1]
    );
    assert!(
        lines[6].starts_with("Details: Lowest velocity error"),
        "{}",
        lines[6]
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
