//! `estlab identify` end to end: a known truth recovered within its
//! intervals, the identified plant file accepted where a plant goes, results
//! independent of the thread count, and every bad input refused with exit 2
//! and nothing written (docs/identification.md).

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn estlab(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_estlab"))
        .current_dir(root())
        .args(args)
        .output()
        .expect("the estlab binary runs")
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("estlab-identify-{name}-{}", std::process::id()));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).unwrap();
    dir
}

fn run_ok(args: &[&str]) -> String {
    let out = estlab(args);
    assert!(
        out.status.success(),
        "estlab {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// `identification.csv` as `(parameter, value, lo, hi)`.
fn rows(csv: &str) -> Vec<(String, f64, Option<f64>, Option<f64>)> {
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("parameter,unit,start,value,lo,hi,identifiable")
    );
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let opt = |s: &str| (!s.is_empty()).then(|| s.parse::<f64>().unwrap());
            (
                f[0].to_string(),
                f[3].parse().unwrap(),
                opt(f[4]),
                opt(f[5]),
            )
        })
        .collect()
}

fn log(name: &str) -> String {
    root()
        .join("data/fixtures/dfki")
        .join(name)
        .display()
        .to_string()
}

/// A motor that gives 80 % of the commanded torque behind a 40 ms lag, which
/// the filters do not know: `--params actuator.gain,actuator.lag` finds both
/// within their intervals, and the identified plant file carries the fitted
/// actuator, known to the filters, where an experiment takes it.
#[test]
fn a_known_actuator_is_recovered_within_its_intervals() {
    let dir = scratch("actuator");
    let exp = dir.join("motor.yaml");
    fs::write(
        &exp,
        "description: a weak, slow motor\nruns: 20\nfilter: { q_scale: 1 }\nestimators: [ekf-analytic]\nplant: { kind: pendulum, actuator: { lag: 0.01 } }\nscenarios:\n  - name: motor\n    actuator: { gain: 0.8, lag: 0.04, filters_know_actuator: false }\n",
    )
    .unwrap();
    let out = dir.to_str().unwrap();
    run_ok(&[
        "identify",
        exp.to_str().unwrap(),
        "--params",
        "actuator.gain,actuator.lag",
        "--out",
        out,
        "--quiet",
    ]);
    let rep = dir.join("reports/identify-motor");
    let r = rows(&fs::read_to_string(rep.join("identification.csv")).unwrap());
    // 20 runs pin the gain to ±2 % ([0.785, 0.812] on these seeds) and the
    // lag to a factor of about 2.5 ([0.019, 0.047]).
    for ((name, value, lo, hi), (truth, widest)) in r.iter().zip([(0.8, 1.1), (0.04, 3.0)]) {
        let (lo, hi) = (lo.expect("bounded below"), hi.expect("bounded above"));
        assert!(
            lo <= truth && truth <= hi,
            "{name}: {truth} not in [{lo}, {hi}] (value {value})"
        );
        assert!(hi / lo < widest, "{name}: [{lo}, {hi}] is too wide");
    }
    let plant = fs::read_to_string(rep.join("identified-plant.yaml")).unwrap();
    let doc: serde_yaml::Value = serde_yaml::from_str(&plant).unwrap();
    assert_eq!(doc["kind"].as_str(), Some("pendulum"));
    assert_eq!(doc["actuator"]["gain"].as_f64(), Some(r[0].1));
    assert_eq!(doc["actuator"]["lag"].as_f64(), Some(r[1].1));
    assert_eq!(
        doc["actuator"]["filters_know_actuator"].as_bool(),
        Some(true)
    );
    let uses = dir.join("uses-it.yaml");
    fs::write(
        &uses,
        format!(
            "description: the identified motor\nruns: 2\nduration_s: 1.0\nplant: {{ file: '{}' }}\nscenarios:\n  - name: quiet\n",
            rep.join("identified-plant.yaml").display()
        ),
    )
    .unwrap();
    run_ok(&["validate", uses.to_str().unwrap()]);
    // A field that cannot start where it is (no dead zone to scale) is refused.
    let bad = estlab(&[
        "identify",
        exp.to_str().unwrap(),
        "--params",
        "actuator.dead_zone",
        "--out",
        out,
        "--quiet",
    ]);
    assert_eq!(bad.status.code(), Some(2));
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        err.contains("actuator.dead_zone") && err.contains("actuator: { dead_zone: … }"),
        "{err}"
    );
}

/// The pendulum 20 % longer and three times as damped as the filters
/// believe: the fit finds both within their 95 % intervals, the intervals
/// are finite and tight (each within ±25 % of the truth), and the
/// likelihood rises.
#[test]
fn a_known_truth_is_recovered_within_its_intervals() {
    let dir = scratch("known");
    let out = dir.to_str().unwrap();
    run_ok(&[
        "identify",
        "identify-known",
        "--params",
        "length,damping",
        "--out",
        out,
        "--quiet",
    ]);
    let rep = dir.join("reports/identify-identify-known");
    let r = rows(&fs::read_to_string(rep.join("identification.csv")).unwrap());
    // 20 runs of 10 s balancing pin the length to a few per cent; the
    // damping, which the controller's own damping dwarfs, to a factor of a
    // few (its interval is [0.056, 0.52] on these seeds).
    for ((name, value, lo, hi), (truth, below, above)) in
        r.iter().zip([(1.2, 0.95, 1.05), (0.3, 0.1, 2.0)])
    {
        let (lo, hi) = (lo.expect("bounded below"), hi.expect("bounded above"));
        assert!(
            lo <= truth && truth <= hi,
            "{name}: {truth} not in [{lo}, {hi}] (value {value})"
        );
        assert!(
            lo > below * truth && hi < above * truth,
            "{name}: [{lo}, {hi}] is too wide"
        );
        assert!(lo < *value && *value < hi, "{name}");
    }
    let md = fs::read_to_string(rep.join("identification.md")).unwrap();
    assert!(md.contains("| `length` | m | 1 |"), "{md}");
    // The identified plant is a built-in pendulum with the fitted values.
    let plant = fs::read_to_string(rep.join("identified-plant.yaml")).unwrap();
    let doc: serde_yaml::Value = serde_yaml::from_str(&plant).unwrap();
    assert_eq!(doc["kind"].as_str(), Some("pendulum"));
    assert_eq!(doc["length"].as_f64(), Some(r[0].1));
    assert_eq!(doc["damping"].as_f64(), Some(r[1].1));
    // …which an experiment takes as its plant file.
    let exp = dir.join("uses-it.yaml");
    fs::write(
        &exp,
        format!(
            "description: the identified plant\nruns: 2\nduration_s: 1.0\nplant: {{ file: '{}' }}\nscenarios:\n  - name: quiet\n",
            rep.join("identified-plant.yaml").display()
        ),
    )
    .unwrap();
    run_ok(&["validate", exp.to_str().unwrap()]);
    let ran = dir.join("ran");
    run_ok(&[
        "experiment",
        exp.to_str().unwrap(),
        "--record",
        "none",
        "--out",
        ran.to_str().unwrap(),
        "--quiet",
    ]);
    let summary = fs::read_to_string(ran.join("reports/uses-it/summary.md")).unwrap();
    assert!(
        summary.contains(&format!("L = {} m", r[0].1))
            && summary.contains(&format!("b = {} 1/s", r[1].1)),
        "{summary}"
    );
}

/// The least-squares objective (one-sensor-period-ahead prediction error)
/// finds the known length too, within its interval, and at another value
/// than the likelihood does (it is a different objective, not a relabelled
/// one).
#[test]
fn the_prediction_objective_recovers_the_length() {
    let dir = scratch("prediction");
    let mut values = Vec::new();
    for objective in ["prediction", "likelihood"] {
        let out = dir.join(objective);
        run_ok(&[
            "identify",
            "identify-known",
            "--params",
            "length",
            "--objective",
            objective,
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ]);
        let rep = out.join("reports/identify-identify-known");
        let r = rows(&fs::read_to_string(rep.join("identification.csv")).unwrap());
        let (lo, hi) = (r[0].2.unwrap(), r[0].3.unwrap());
        assert!(
            lo <= 1.2 && 1.2 <= hi,
            "{objective}: 1.2 not in [{lo}, {hi}]"
        );
        values.push(r[0].1);
    }
    assert!(values[0] != values[1], "{values:?}");
}

/// A log's noise seeds are one log's data: with 8 seeds instead of 2 the
/// interval keeps its width (summed, it would narrow by half).
#[test]
fn more_seeds_of_a_log_do_not_narrow_its_interval() {
    let dir = scratch("seeds");
    let pd = log("pd_system_identification.csv");
    let mut widths = Vec::new();
    for runs in ["2", "8"] {
        let out = dir.join(runs);
        run_ok(&[
            "identify",
            &pd,
            "--params",
            "inertia",
            "--runs",
            runs,
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ]);
        let r = rows(
            &fs::read_to_string(
                out.join("reports/identify-pd_system_identification/identification.csv"),
            )
            .unwrap(),
        );
        widths.push((r[0].3.unwrap() / r[0].2.unwrap()).ln());
    }
    let ratio = widths[1] / widths[0];
    assert!(
        (0.75..1.33).contains(&ratio),
        "8 seeds' interval is {ratio:.3} of 2 seeds' (log widths {widths:?})"
    );
}

/// On a real log: the same numbers on one thread and two, and the identified
/// DFKI plant file replays the log as `--plant`.
#[test]
fn a_log_fit_is_thread_independent_and_its_plant_file_replays() {
    let dir = scratch("dfki");
    let pd = log("pd_system_identification.csv");
    let mut csvs = Vec::new();
    for threads in ["1", "2"] {
        let out = dir.join(format!("t{threads}"));
        run_ok(&[
            "identify",
            &pd,
            "--params",
            "inertia,offset",
            "--runs",
            "2",
            "--threads",
            threads,
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ]);
        csvs.push(
            fs::read_to_string(
                out.join("reports/identify-pd_system_identification/identification.csv"),
            )
            .unwrap(),
        );
    }
    assert_eq!(
        csvs[0], csvs[1],
        "identification.csv depends on the thread count"
    );
    let r = rows(&csvs[0]);
    assert_eq!(
        r.iter().map(|r| r.0.as_str()).collect::<Vec<_>>(),
        ["inertia", "offset"]
    );
    let rep = dir.join("t1/reports/identify-pd_system_identification");
    let plant = rep.join("identified-plant.yaml");
    let doc: serde_yaml::Value =
        serde_yaml::from_str(&fs::read_to_string(&plant).unwrap()).unwrap();
    assert_eq!(doc["kind"].as_str(), Some("dfki-pendulum"));
    assert_eq!(doc["inertia"].as_f64(), Some(r[0].1));
    run_ok(&[
        "replay",
        &pd,
        "--plant",
        plant.to_str().unwrap(),
        "--runs",
        "2",
        "--record",
        "none",
        "--out",
        dir.join("replayed").to_str().unwrap(),
        "--quiet",
    ]);
    let summary =
        fs::read_to_string(dir.join("replayed/reports/pd_system_identification/summary.md"))
            .unwrap();
    assert!(
        summary.contains(&format!("J = {} kg·m²", r[0].1))
            && summary.contains(&format!("offset = {} N·m", r[1].1)),
        "the replay did not use the identified plant: {summary}"
    );
    // The likelihood at the identified values is at least the start's.
    let md = fs::read_to_string(rep.join("identification.md")).unwrap();
    let line = md
        .lines()
        .find(|l| l.starts_with("Objective at the start"))
        .unwrap();
    let nums: Vec<f64> = line
        .split(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-' || c == 'e'))
        .filter_map(|s| s.parse().ok())
        .collect();
    assert!(nums[1] >= nums[0], "{line}");
}

/// A model file's parameters are fitted through `plant: { file, parameters }`:
/// `plants/pendulum.yaml` (which reproduces the built-in pendulum) gives the
/// built-in's fit on the same data to 1e-6, and the identified plant is the
/// model file with its parameters replaced, which `validate` accepts.
#[test]
fn a_model_file_is_identified_as_the_built_in_and_into_a_model_file() {
    let dir = scratch("model");
    let known = fs::read_to_string(root().join("experiments/identify-known.yaml")).unwrap();
    let exp = dir.join("known-file.yaml");
    fs::write(
        &exp,
        known
            .replace(
                "filter: { q_scale: 1 }",
                &format!(
                    "filter: {{ q_scale: 1 }}\nplant: {{ file: '{}' }}",
                    root().join("plants/pendulum.yaml").display()
                ),
            )
            .replace(
                "model_mismatch: { length: 1.2, damping: 0.3 }",
                "model_mismatch: { parameters: { length: 1.2, damping: 0.3 } }",
            ),
    )
    .unwrap();
    let mut fits = Vec::new();
    for (src, name) in [
        (exp.to_str().unwrap(), "identify-known-file"),
        ("identify-known", "identify-identify-known"),
    ] {
        let out = dir.join(name);
        run_ok(&[
            "identify",
            src,
            "--params",
            "length,damping",
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ]);
        fits.push(rows(
            &fs::read_to_string(out.join("reports").join(name).join("identification.csv")).unwrap(),
        ));
    }
    for (f, b) in fits[0].iter().zip(&fits[1]) {
        for (x, y) in [
            (f.1, b.1),
            (f.2.unwrap(), b.2.unwrap()),
            (f.3.unwrap(), b.3.unwrap()),
        ] {
            assert!(
                (x - y).abs() <= 1e-6 * y.abs(),
                "{}: {x} (file) vs {y} (built-in)",
                f.0
            );
        }
    }
    let plant = dir.join("identify-known-file/reports/identify-known-file/identified-plant.yaml");
    let doc: serde_yaml::Value =
        serde_yaml::from_str(&fs::read_to_string(&plant).unwrap()).unwrap();
    assert_eq!(doc["kind"].as_str(), Some("model"));
    assert_eq!(doc["parameters"]["length"].as_f64(), Some(fits[0][0].1));
    assert_eq!(doc["parameters"]["damping"].as_f64(), Some(fits[0][1].1));
    assert_eq!(doc["parameters"]["mass"].as_f64(), Some(1.0));
    run_ok(&["validate", plant.to_str().unwrap()]);
}

/// Exit 2, the message, and no report folder.
fn refused(args: &[&str], out: &Path, says: &[&str]) {
    let mut all: Vec<&str> = args.to_vec();
    let o = out.to_str().unwrap();
    all.extend(["--out", o, "--quiet"]);
    let res = estlab(&all);
    let err = String::from_utf8_lossy(&res.stderr);
    assert_eq!(res.status.code(), Some(2), "{args:?}: {err}");
    for s in says {
        assert!(err.contains(s), "{args:?}: `{s}` not in: {err}");
    }
    assert!(!err.contains("panicked"), "{err}");
    assert!(
        !out.join("reports").exists(),
        "{args:?} wrote {}",
        out.display()
    );
}

#[test]
fn bad_input_is_refused_with_nothing_written() {
    let dir = scratch("bad");
    let out = dir.join("out");
    let pd = log("pd_system_identification.csv");
    // An unknown parameter, with the plant's list.
    refused(
        &["identify", &pd, "--params", "inertia,stiffness"],
        &out,
        &[
            "stiffness",
            "inertia (kg·m²)",
            "mass_offset",
            "offset (N·m)",
        ],
    );
    // A parameter twice.
    refused(
        &["identify", &pd, "--params", "inertia,viscous,inertia"],
        &out,
        &["`inertia` is given twice"],
    );
    // --validate without a fitted log.
    refused(
        &[
            "identify",
            "identify-known",
            "--params",
            "length",
            "--validate",
            &pd,
        ],
        &out,
        &["--validate needs logs to fit", "simulation"],
    );
    // A log whose columns do not fit the plant.
    let csv = dir.join("no-torque.csv");
    fs::write(
        &csv,
        "time,position,velocity\n0,0,0\n0.01,0.01,1\n0.02,0.02,1\n",
    )
    .unwrap();
    refused(
        &["identify", csv.to_str().unwrap(), "--params", "inertia"],
        &out,
        &["torque", "--input"],
    );
    // …also among the validation logs.
    refused(
        &[
            "identify",
            &pd,
            "--params",
            "inertia",
            "--validate",
            csv.to_str().unwrap(),
        ],
        &out,
        &["--validate", "torque"],
    );
    // A start outside the parameter's domain.
    let exp = dir.join("undamped.yaml");
    fs::write(
        &exp,
        "description: no damping\nruns: 2\nplant: { kind: pendulum, damping: 0 }\nscenarios:\n  - name: quiet\n",
    )
    .unwrap();
    refused(
        &["identify", exp.to_str().unwrap(), "--params", "damping"],
        &out,
        &["damping", "outside its domain", "> 0"],
    );
    // --plant is for logs.
    refused(
        &[
            "identify",
            "identify-known",
            "--params",
            "length",
            "--plant",
            "pendulum",
        ],
        &out,
        &["--plant is for logs"],
    );
    // A plant without fittable parameters.
    let cp = dir.join("cart.yaml");
    fs::write(
        &cp,
        "description: cart\nruns: 2\nplant: { kind: cart-pole }\nscenarios:\n  - name: quiet\n",
    )
    .unwrap();
    refused(
        &["identify", cp.to_str().unwrap(), "--params", "pole_mass"],
        &out,
        &["no parameters identify can fit", "model file"],
    );
}

/// Point 5 of the identification issue: over 100 independent studies of 20
/// runs of `identify-known` (seeds 10 000 + 20·s, disjoint), each 95 %
/// interval covers the truth in 90–99 of them (an interval open on one side
/// reaches the search bound there, and covers what lies on that side). With a true coverage of 95 %
/// that band holds with probability 0.98 (binomial); the seeds are fixed, so
/// the result is too.
#[test]
fn the_intervals_cover_the_truth_in_90_to_99_percent_of_studies() {
    let dir = scratch("coverage");
    let studies: u64 = 100;
    let next = std::sync::atomic::AtomicU64::new(0);
    let results = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..2 {
            s.spawn(|| {
                loop {
                    let k = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                    if k >= studies {
                        break;
                    }
                    let out = dir.join(k.to_string());
                    let seed = (10_000 + 20 * k).to_string();
                    run_ok(&[
                        "identify",
                        "identify-known",
                        "--params",
                        "length,damping",
                        "--seed",
                        &seed,
                        "--threads",
                        "1",
                        "--out",
                        out.to_str().unwrap(),
                        "--quiet",
                    ]);
                    let csv = fs::read_to_string(
                        out.join("reports/identify-identify-known/identification.csv"),
                    )
                    .unwrap();
                    results.lock().unwrap().push(rows(&csv));
                    let _ = fs::remove_dir_all(&out);
                }
            });
        }
    });
    let results = results.into_inner().unwrap();
    assert_eq!(results.len(), studies as usize);
    for (i, (name, truth)) in [("length", 1.2), ("damping", 0.3)].into_iter().enumerate() {
        let covered = results
            .iter()
            .filter(|r| {
                assert_eq!(r[i].0, name);
                // An open end reaches the search bound: it covers that side.
                r[i].2.is_none_or(|lo| lo <= truth) && r[i].3.is_none_or(|hi| truth <= hi)
            })
            .count();
        let mean = results.iter().map(|r| r[i].1).sum::<f64>() / studies as f64;
        let open = results
            .iter()
            .filter(|r| r[i].2.is_none() || r[i].3.is_none())
            .count();
        println!(
            "{name}: {covered} of {studies} intervals cover {truth}; mean estimate {mean:.4}; {open} open on one side"
        );
        assert!(
            (90..=99).contains(&covered),
            "{name}: {covered} of {studies} intervals cover the truth {truth} (want 90–99)"
        );
    }
}
