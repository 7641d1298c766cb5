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

/// `estlab validate`.
pub fn validate(name: &str) -> Result<(), Failure> {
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
