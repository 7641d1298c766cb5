//! `estlab list` and `estlab validate`.

use super::*;

/// `estlab list`.
pub fn list(dir: &Path) -> Result<(), Failure> {
    let files = experiment_files(dir);
    if files.is_empty() {
        return Err(Failure::BadInput(anyhow!(
            "{}: no experiment files (*.yaml) found",
            dir.display()
        )));
    }
    let registry = Registry::builtin();
    for f in files {
        let name = f
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        match config::load(&f, &registry) {
            Ok(e) => println!(
                "{name:<12} {} runs, {} scenario(s), {} estimators — {}",
                e.runs,
                e.scenarios.len(),
                e.estimators.len(),
                e.description
            ),
            Err(err) => {
                let first = err
                    .to_string()
                    .lines()
                    .next()
                    .unwrap_or_default()
                    .to_string();
                let more = err.problems.len().saturating_sub(1);
                let more = if more > 0 {
                    format!(" (+{more} more; run `estlab validate {}`)", f.display())
                } else {
                    String::new()
                };
                println!("{name:<12} INVALID: {first}{more}");
            }
        }
    }
    Ok(())
}

/// Whether `name` is a path to a model file (`kind: model`). A file that is
/// not valid YAML is one when a line of it reads `kind: model`, so that its
/// syntax error is reported as the model file's (with its line) rather than
/// as an experiment's unknown field `kind`.
fn is_model_file(name: &str) -> bool {
    std::fs::read_to_string(name).is_ok_and(|t| {
        match serde_yaml::from_str::<serde_yaml::Value>(&t) {
            Ok(v) => v.get("kind").and_then(|k| k.as_str()) == Some("model"),
            Err(_) => t.lines().any(|l| l.trim_end() == "kind: model"),
        }
    })
}

/// A model file checked alone, at the default filter rate of 50 Hz.
fn load_model(path: &str) -> Result<estlab_sim::plants::ModelSpec, Failure> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| Failure::BadInput(anyhow!("{path}: cannot read the model file: {e}")))?;
    match config::check_model_text(&text, path, 1.0 / 50.0) {
        (Some(spec), _) => Ok(spec),
        (None, problems) => Err(Failure::BadInput(anyhow!(
            "{}",
            config::ConfigError {
                file: path.into(),
                problems,
            }
        ))),
    }
}

fn shape_note(spec: &estlab_sim::plants::ModelSpec) -> String {
    let shape = spec.shape();
    if estlab_sim::plants::MODEL_SHAPES.contains(&shape) {
        String::new()
    } else {
        format!(
            " — but this build runs model files of the shapes {:?} only (n states, m readings, u inputs); see docs/plants/model-files.md",
            estlab_sim::plants::MODEL_SHAPES
        )
    }
}

/// `estlab plant FILE`: a model file's states, readings, inputs and its
/// symbolic Jacobians.
pub fn plant(path: &str) -> Result<(), Failure> {
    let spec = load_model(path)?;
    let l = spec.layout;
    let list = |v: Vec<String>| {
        if v.is_empty() {
            "none".to_string()
        } else {
            v.join(", ")
        }
    };
    println!("{} — {}", spec.name, spec.description);
    println!(
        "states ({}): {}",
        l.n(),
        list(
            l.states
                .iter()
                .map(|s| if s.unit.is_empty() {
                    s.name.to_string()
                } else {
                    format!("{} [{}]", s.name, s.unit)
                })
                .collect()
        )
    );
    println!(
        "readings ({}): {}",
        l.m(),
        list(
            l.sensors
                .iter()
                .zip(&spec.sigmas)
                .map(|(s, sigma)| format!("{} (σ = {sigma})", s.name))
                .collect()
        )
    );
    println!(
        "inputs ({}): {}",
        l.inputs.len(),
        list(
            l.inputs
                .iter()
                .zip(&spec.limits)
                .map(|(i, lim)| if lim.is_finite() {
                    format!("{} (|u| ≤ {lim})", i.name)
                } else {
                    i.name.to_string()
                })
                .collect()
        )
    );
    println!(
        "parameters: {}",
        list(
            spec.parameter_names
                .iter()
                .zip(&spec.parameters)
                .map(|(n, v)| format!("{n} = {v}"))
                .collect()
        )
    );
    println!(
        "filters' model: {}; truth: RK4, {} substeps",
        spec.scheme, spec.truth_substeps
    );
    println!("verdict focus: {}", l.states[l.focus].name);
    println!("\nsymbolic (A = ∂g/∂x and H = ∂h/∂x; entries not shown are 0):");
    for (what, e) in &spec.symbolic {
        println!("  {what} = {e}");
    }
    let note = shape_note(&spec);
    if !note.is_empty() {
        println!("\nnote{note}");
    }
    Ok(())
}

/// `estlab validate`: an experiment, or a model file alone.
pub fn validate(name: &str) -> Result<(), Failure> {
    if is_model_file(name) {
        let spec = load_model(name)?;
        let (n, m, u) = spec.shape();
        println!(
            "{name}: ok — model `{}`: {n} states, {m} readings, {u} inputs, {} parameters{}",
            spec.name,
            spec.parameters.len(),
            shape_note(&spec)
        );
        return Ok(());
    }
    let exp = load(name)?;
    println!(
        "{}: ok — {} runs × {} scenario(s) × {} estimators × {} steps = {} rows",
        exp.name,
        exp.runs,
        exp.scenarios.len(),
        exp.estimators.len(),
        exp.steps,
        exp.rows()
    );
    Ok(())
}
