//! `timing: true`: each estimator's wall time per observation cycle goes to
//! timing.md, which summary.md links to; without it there is neither.

mod common;
use common::manifest_dir;
use estlab_sim::{Registry, config, simulate_run};
use estlab_tables::collect::Collector;
use estlab_tables::summary;

fn kick(timing: bool) -> (config::Experiment, Collector) {
    let path = manifest_dir().join("../../experiments/kick.yaml");
    let text = std::fs::read_to_string(path)
        .unwrap()
        .replace("runs: 100", &format!("runs: 3\ntiming: {timing}"));
    let exp =
        config::parse("kick", &text, &Registry::builtin()).unwrap_or_else(|p| panic!("{p:?}"));
    let mut c = Collector::new(&exp);
    for run in 0..exp.runs {
        c.add(&exp, &simulate_run(&exp, run));
    }
    (exp, c)
}

#[test]
fn timing_md_holds_each_estimators_time_per_cycle_and_summary_md_links_it() {
    let (exp, c) = kick(true);
    // The kick reads the angle at 10 Hz for 10 s: 100 updates a run.
    let cycles = 3 * 100;
    let md = summary::timing_markdown(&exp, &c, Some(2)).expect("timing: true");
    for es in &exp.estimators {
        let (wall, runs) = c.wall(
            0,
            exp.estimators
                .iter()
                .position(|e| e.label == es.label)
                .unwrap(),
        );
        assert_eq!((runs, wall.cycles), (3, cycles), "{}", es.label);
        assert!(
            wall.seconds > 0.0 && wall.seconds.is_finite(),
            "{}",
            es.label
        );
        let line = md
            .lines()
            .find(|l| l.starts_with(&format!("| `{}` |", es.label)))
            .unwrap_or_else(|| panic!("{md}"));
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        assert_eq!(cells[2..4], ["3", &cycles.to_string()], "{line}");
        let per: f64 = cells[4].parse().unwrap_or_else(|_| panic!("{line}"));
        let expected = 1e6 * wall.seconds / cycles as f64;
        assert!(
            (per - expected).abs() <= 0.01 * expected,
            "{line}: {expected}"
        );
    }
    let t = summary::tables(&exp, &c);
    assert!(summary::summary_markdown(&exp, &c, &t, "x", &[]).contains("[timing.md](timing.md)"));
    let aggregated = summary::timing_markdown(&exp, &c, None).unwrap();
    assert!(aggregated.contains("Not measured here"), "{aggregated}");
}

#[test]
fn without_timing_nothing_is_measured_or_written() {
    let (exp, c) = kick(false);
    assert!(summary::timing_markdown(&exp, &c, Some(2)).is_none());
    assert_eq!(c.wall(0, 0).0.seconds, 0.0);
    let t = summary::tables(&exp, &c);
    assert!(!summary::summary_markdown(&exp, &c, &t, "x", &[]).contains("timing.md"));
}
