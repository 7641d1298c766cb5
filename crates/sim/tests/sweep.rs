//! Scenario sweeps: one scenario per combination, each equal to the scenario
//! written out by hand; a path that names nothing, or values that are not a
//! list, are errors at the `sweep:` line naming the path (a path's dots are
//! not the file's nesting, so the locator stops at `sweep`).

use estlab_sim::{Registry, config};

const SWEPT: &str = "description: a sweep
scenarios:
  - name: kick
    description: The kick.
    events:
      - kick: { t: 6.0, delta_omega: 2.2 }
      - sensor: { rate_hz: 10 }
    sweep:
      events[0].kick.delta_omega: [0.5, 4]
      events[1].sensor.rate_hz: [10, 2]
";

#[test]
fn a_sweep_is_its_scenarios_written_out() {
    let swept = config::parse("s", SWEPT, &Registry::builtin()).unwrap_or_else(|p| panic!("{p:?}"));
    let names: Vec<&str> = swept.scenarios.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "kick-delta_omega0p5-rate_hz10",
            "kick-delta_omega0p5-rate_hz2",
            "kick-delta_omega4-rate_hz10",
            "kick-delta_omega4-rate_hz2"
        ]
    );
    assert_eq!(
        swept.scenarios[1].description,
        "The kick; delta_omega = 0.5, rate_hz = 2."
    );
    let mut written = String::from("description: written out\nscenarios:\n");
    for (i, (dw, hz)) in [("0.5", 10), ("0.5", 2), ("4", 10), ("4", 2)]
        .iter()
        .enumerate()
    {
        written.push_str(&format!(
            "  - name: c{i}\n    events:\n      - kick: {{ t: 6.0, delta_omega: {dw} }}\n      - sensor: {{ rate_hz: {hz} }}\n"
        ));
    }
    let by_hand = config::parse("w", &written, &Registry::builtin()).unwrap();
    for (a, b) in swept.scenarios.iter().zip(&by_hand.scenarios) {
        assert_eq!(
            (&a.kicks, &a.sensors, a.steps),
            (&b.kicks, &b.sensors, b.steps)
        );
    }
    assert_eq!(swept.scenarios[2].kicks[0].delta, 4.0);
    assert_eq!(swept.scenarios[1].sensors[0].every, 25);
}

fn problems(text: &str) -> Vec<String> {
    config::parse("bad", text, &Registry::builtin())
        .expect_err("must be rejected")
        .iter()
        .map(|p| {
            format!(
                "{}:{}: {}: {}",
                p.line.unwrap_or(0),
                p.column.unwrap_or(0),
                p.path,
                p.message
            )
        })
        .collect()
}

#[test]
fn a_sweep_that_names_nothing_or_lists_nothing_is_an_error_at_its_line() {
    let missing = SWEPT.replace("events[1].sensor.rate_hz", "events[1].sensor.sigma");
    let p = problems(&missing);
    assert!(
        p.iter().any(|m| m.starts_with("8:5:") && m.contains("scenarios[0].sweep.events[1].sensor.sigma: the scenario has no `events[1].sensor.sigma`")),
        "{p:?}"
    );
    let not_a_list = SWEPT.replace("[0.5, 4]", "0.5");
    let p = problems(&not_a_list);
    assert!(
        p.iter()
            .any(|m| m.contains("sweep.events[0].kick.delta_omega: is not a list")),
        "{p:?}"
    );
    // Too many combinations: an error, not an allocation.
    let values: Vec<String> = (0..40)
        .map(|k| format!("{}", 0.1 * k as f64 + 0.1))
        .collect();
    let huge = SWEPT
        .replace("[0.5, 4]", &format!("[{}]", values.join(", ")))
        .replace(
            "[10, 2]",
            "[10, 5, 2, 1, 10, 5, 2, 1, 10, 5, 2, 1, 10, 5, 2, 1, 10, 5, 2, 1, 10, 5, 2, 1, 10, 5]",
        );
    let p = problems(&huge);
    assert!(
        p.iter()
            .any(|m| m.contains("sweep: makes 1040 scenarios: at most 1000")),
        "{p:?}"
    );
    // A swept value is checked like a written one: a kick after the run.
    let late = SWEPT.replace(
        "events[0].kick.delta_omega: [0.5, 4]",
        "events[0].kick.t: [3, 30]",
    );
    let p = problems(&late);
    assert!(
        p.iter()
            .any(|m| m.contains("kick.t: 30 s is outside the run")),
        "{p:?}"
    );
}
