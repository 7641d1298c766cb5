//! Problems in an input file, collected with their line and column.
//!
//! [`Validator`] gathers every problem of one file (a config section, a plant's
//! parameters) instead of stopping at the first; [`locate`] finds a field path's
//! line and column in the YAML text. Used by `config` and by each plant, so
//! neither depends on the other for it.

mod locate;

pub use locate::locate;
use serde::de::DeserializeOwned;

/// One problem in an experiment file.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    /// 1-based line, where known.
    pub line: Option<usize>,
    /// 1-based column, where known.
    pub column: Option<usize>,
    /// Field path, e.g. `rates.sensor_hz` or `scenarios[0].events[1]`.
    pub path: String,
    /// What was found and what is allowed.
    pub message: String,
}

/// Collects the problems of one file.
pub(crate) struct Validator<'a> {
    text: &'a str,
    pub(crate) problems: Vec<Problem>,
    /// While set, problems are dropped: the rest of an experiment whose model
    /// file failed would be checked against a stand-in plant.
    pub(crate) muted: bool,
}

impl<'a> Validator<'a> {
    pub(crate) fn new(text: &'a str) -> Self {
        Self {
            text,
            problems: Vec::new(),
            muted: false,
        }
    }

    /// The text the problems' lines refer to.
    pub(crate) fn text(&self) -> &'a str {
        self.text
    }

    pub(crate) fn problem(&mut self, path: &str, message: impl Into<String>) {
        if self.muted {
            return;
        }
        let (line, column) =
            locate(self.text, path).map_or((None, None), |(l, c)| (Some(l), Some(c)));
        self.problems.push(Problem {
            line,
            column,
            path: path.to_string(),
            message: message.into(),
        });
    }

    /// A positive finite number, or a problem.
    pub(crate) fn positive(&mut self, path: &str, v: f64, unit: &str) -> bool {
        if v.is_finite() && v > 0.0 {
            true
        } else {
            self.problem(
                path,
                format!("{v}{unit} is not allowed: a positive finite number is required"),
            );
            false
        }
    }

    pub(crate) fn non_negative(&mut self, path: &str, v: f64, unit: &str) -> bool {
        if v.is_finite() && v >= 0.0 {
            true
        } else {
            self.problem(
                path,
                format!("{v}{unit} is not allowed: a finite number ≥ 0 is required"),
            );
            false
        }
    }

    pub(crate) fn finite(&mut self, path: &str, v: f64) -> bool {
        if v.is_finite() {
            true
        } else {
            self.problem(
                path,
                format!("{v} is not allowed: a finite number is required"),
            );
            false
        }
    }

    /// A section read with the plant's own schema: its default when absent.
    pub(crate) fn section<T: DeserializeOwned + Default>(
        &mut self,
        path: &str,
        value: Option<&serde_yaml::Value>,
    ) -> T {
        let Some(value) = value else {
            return T::default();
        };
        match serde_yaml::from_value::<T>(value.clone()) {
            Ok(t) => t,
            Err(e) => {
                let msg = e.to_string().replace("expected one of", "allowed:");
                // Point at the offending field where the message names it.
                let field = msg
                    .strip_prefix("unknown field `")
                    .and_then(|r| r.split('`').next())
                    .map(|f| format!("{path}.{f}"));
                match field {
                    Some(f) => {
                        let at = if locate(self.text, &f).is_some() {
                            f
                        } else {
                            path.to_string()
                        };
                        self.problem(&at, msg);
                    }
                    None => self.problem(path, msg),
                }
                T::default()
            }
        }
    }
}
