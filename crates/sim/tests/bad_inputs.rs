//! The corpus of bad experiment files in `tests/bad-inputs/`: each file says in
//! `# expect:` lines what its error must contain (and, with `# problems: N`,
//! how many problems it reports), and none may load.

mod common;
use common::manifest_dir;
use estlab_sim::{Registry, config};

#[test]
fn every_bad_file_is_rejected_with_its_expected_message() {
    let dir = manifest_dir().join("../../tests/bad-inputs");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    // Exactly the corpus: a file deleted by mistake fails here.
    assert_eq!(files.len(), 61, "the corpus has {} files", files.len());
    let mut failures = Vec::new();
    for f in files {
        let text = std::fs::read_to_string(&f).unwrap();
        let expected: Vec<&str> = text
            .lines()
            .filter_map(|l| l.strip_prefix("# expect: "))
            .collect();
        assert!(
            !expected.is_empty(),
            "{} has no `# expect:` line",
            f.display()
        );
        let err = config::load(&f, &Registry::builtin())
            .expect_err(&format!("{} must not load", f.display()));
        // `# problems: N`: exactly that many problems (one rule, reported once).
        let want_problems = text
            .lines()
            .find_map(|l| l.strip_prefix("# problems: "))
            .map(|n| n.trim().parse::<usize>().unwrap());
        if let Some(n) = want_problems.filter(|n| err.problems.len() != *n) {
            failures.push(format!(
                "{}: {} problems, expected {n}: {err}",
                f.display(),
                err.problems.len()
            ));
        }
        let message = err.to_string();
        eprintln!("{message}");
        for e in expected {
            if !message.contains(e) {
                failures.push(format!(
                    "{}:\n  expected: {e}\n  got:      {message}",
                    f.display()
                ));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn shipped_experiments_all_validate() {
    let dir = manifest_dir().join("../../experiments");
    let names: Vec<String> = [
        "kick",
        "nominal",
        "saturation",
        "dropout",
        "mismatch",
        "large-kick",
        "q-sweep",
    ]
    .map(String::from)
    .to_vec();
    for n in &names {
        let e = config::load(&dir.join(format!("{n}.yaml")), &Registry::builtin())
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(&e.name, n);
        assert_eq!(e.dt, 0.02);
        assert_eq!(e.scenarios[0].sensors[0].every, 5);
    }
    let sweep = config::load(&dir.join("q-sweep.yaml"), &Registry::builtin()).unwrap();
    // Three model-based estimators × 7 values, plus naive-diff once.
    assert_eq!(sweep.estimators.len(), 3 * 7 + 1);
    let kick = config::load(&dir.join("kick.yaml"), &Registry::builtin()).unwrap();
    assert_eq!(
        kick.scenarios[0].kicks,
        vec![estlab_sim::config::Kick {
            step: 300,
            state: 1,
            delta: 2.2
        }]
    );
    assert_eq!(kick.runs, 100);
    assert_eq!(kick.steps, 500);
}
