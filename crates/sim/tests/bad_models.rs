//! The corpus of bad model files in `tests/bad-models/`: each file says in
//! `# expect:` lines what its error must contain (`\n` for a line break, as
//! in the caret under the bad token), and none may load — alone
//! (`estlab validate plants/x.yaml`) or named by an experiment.

mod common;
use common::manifest_dir;
use estlab_sim::{ConfigError, Registry, config};

fn corpus() -> Vec<std::path::PathBuf> {
    let dir = manifest_dir().join("../../tests/bad-models");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "yaml"))
        .collect();
    files.sort();
    files
}

fn expected(text: &str) -> Vec<String> {
    text.lines()
        .filter_map(|l| l.strip_prefix("# expect: "))
        .map(|e| e.replace("\\n", "\n"))
        .collect()
}

#[test]
fn every_bad_model_is_rejected_with_its_expected_message() {
    let files = corpus();
    // Exactly the corpus: a file deleted by mistake fails here.
    assert_eq!(files.len(), 29, "the corpus has {} files", files.len());
    let mut failures = Vec::new();
    for f in files {
        let text = std::fs::read_to_string(&f).unwrap();
        let want = expected(&text);
        assert!(!want.is_empty(), "{} has no `# expect:` line", f.display());
        let (spec, problems) = config::check_model_text(&text, &f.display().to_string(), 0.02);
        assert!(spec.is_none(), "{} must not load", f.display());
        let message = ConfigError {
            file: f.clone(),
            problems,
        }
        .to_string();
        for e in want {
            if !message.contains(&e) {
                failures.push(format!(
                    "{}:\n  expected: {e}\n  got:      {message}",
                    f.display()
                ));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n\n"));
}

#[test]
fn an_experiment_naming_a_bad_model_reports_the_models_lines() {
    let dir = manifest_dir().join("../../tests/bad-models");
    let text = "description: d\nplant: { file: unknown-name.yaml }\nscenarios:\n  - name: a\n";
    let err = config::parse_in("e", text, &Registry::builtin(), &dir).unwrap_err();
    let msg = ConfigError {
        file: "e.yaml".into(),
        problems: err,
    }
    .to_string();
    assert!(msg.contains("e.yaml:2:10: plant.file: "), "{msg}");
    assert!(
        msg.contains("unknown-name.yaml:15:25: dynamics.omega: unknown name `thta`"),
        "{msg}"
    );
}

#[test]
fn a_model_file_with_noise_or_controller_sections_is_refused() {
    let text = format!(
        "description: d\nplant: {{ file: {}/../../plants/pendulum.yaml }}\nnoise: {{ q: 1 }}\nscenarios:\n  - name: a\n",
        manifest_dir().display()
    );
    let err = config::parse("e", &text, &Registry::builtin()).unwrap_err();
    assert!(
        err.iter()
            .any(|p| p.path == "noise" && p.message.contains("a model file sets its own noise")),
        "{err:?}"
    );
}

/// A model file of a shape this build has no estimators for (1 state, 1
/// reading, no input) is refused, naming the shapes there are and the exact
/// row that would add it.
#[test]
fn a_model_of_an_uncompiled_shape_names_the_row_to_add() {
    let text = "description: d
plant:
  kind: model
  name: decay
  description: One state decaying.
  states: [x]
  dynamics: { x: -x }
  sensors: { s: { measure: x, sigma: 0.1, rate_hz: 10 } }
  process_noise: { diagonal: { x: 1.0e-3 } }
  prior: { mean: [1.0], std: [0.1] }
scenarios:
  - name: a
";
    let err = config::parse("e", text, &Registry::builtin()).unwrap_err();
    let shape = err
        .iter()
        .find(|p| p.path == "plant")
        .unwrap_or_else(|| panic!("no problem at `plant`: {err:?}"));
    for want in [
        "the model decay has 1 states, 1 readings and 0 inputs",
        "the shapes (2, 1, 1), (3, 1, 1), (3, 2, 2), (4, 2, 1), (3, 3, 0), (40, 40, 0) only",
        "add the row `Model1x1x0(ModelPlant<1, 1, 0>; 1, 1, 0; model_1x1x0; \"\"; \"…\")` to the `plant_table_rows!` block of crates/sim/src/plants/model_file.rs",
    ] {
        assert!(
            shape.message.contains(want),
            "`{want}` not in: {}",
            shape.message
        );
    }
    // The shape mutes what would follow from it: one problem, not a cascade.
    assert_eq!(err.len(), 1, "{err:?}");
}
