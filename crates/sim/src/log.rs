//! A recorded run of real hardware as the source of a scenario
//! (`docs/replay.md`): its file, the columns that are the readings, the input and
//! the held-out references, and how the sensor is emulated from it.
//!
//! A log is read and checked when the experiment is loaded, so a bad log is a
//! bad input (exit 2, nothing written) with its file, row and column: a missing
//! or misnamed column, a value that is not a finite number, a row with the
//! wrong number of fields (a truncated file), time that does not increase, a
//! gap longer than `max_gap_s`, an empty file, a log shorter than one sensor
//! period.

use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// `scenarios[i].log` as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LogCfg {
    /// The CSV (or `.parquet`) file, relative to the experiment file's folder
    /// (or absolute).
    pub file: String,
    /// The time column (s); need not be uniform.
    #[serde(default = "defaults::time")]
    pub time: String,
    /// One column per sensor, in the plant's sensor order.
    #[serde(default = "defaults::measure")]
    pub measure: Vec<String>,
    /// One column per input, in the plant's input order.
    #[serde(default = "defaults::input")]
    pub input: Vec<String>,
    /// Held-out references no estimator sees: state name → column. Default
    /// `{ omega: velocity }` when the log has a `velocity` column.
    #[serde(default)]
    pub reference: Option<BTreeMap<String, String>>,
    /// `emulated` (default): the reading is the logged channel plus seeded
    /// N(0, σ²) noise (σ of the scenario's sensor); `as-logged`: the logged
    /// channel itself.
    #[serde(default = "defaults::noise")]
    pub noise: String,
    /// Quantise the readings to multiples of this (0: do not).
    #[serde(default)]
    pub quantum: f64,
    /// The longest allowed step between two rows (s).
    #[serde(default = "defaults::max_gap")]
    pub max_gap_s: f64,
    /// `first-reading` (default): the prior's mean of each measured state is the
    /// first reading; `prior`: the experiment's prior as written.
    #[serde(default = "defaults::start")]
    pub start: String,
}

mod defaults {
    pub fn time() -> String {
        "time".into()
    }
    pub fn measure() -> Vec<String> {
        vec!["position".into()]
    }
    pub fn input() -> Vec<String> {
        vec!["torque".into()]
    }
    pub fn noise() -> String {
        "emulated".into()
    }
    pub fn max_gap() -> f64 {
        0.1
    }
    pub fn start() -> String {
        "first-reading".into()
    }
}

/// A checked log.
#[derive(Debug, Clone, PartialEq)]
pub struct Log {
    /// The file as resolved.
    pub file: PathBuf,
    /// Time of each row (s), strictly increasing.
    pub t: Vec<f64>,
    /// Per sensor, the logged channel.
    pub measured: Vec<Vec<f64>>,
    /// Per input, the logged channel.
    pub input: Vec<Vec<f64>>,
    /// `(state, column name, values)` of each reference.
    pub reference: Vec<(usize, String, Vec<f64>)>,
    /// Add seeded noise to the readings (else: as logged).
    pub emulate_noise: bool,
    /// Quantum of the readings (0: none).
    pub quantum: f64,
    /// Start the prior at the first reading.
    pub start_at_first_reading: bool,
    /// The logged inputs outside the plant's limits, one entry per such input.
    pub beyond_limits: Vec<BeyondLimits>,
}

impl Log {
    /// Filter steps of `dt` from the first row that lie within the log.
    pub fn steps(&self, dt: f64) -> u64 {
        let span = self.t[self.t.len() - 1] - self.t[0];
        ((span / dt) * (1.0 + 1e-12)).floor() as u64 + 1
    }

    /// Time of filter step `k`.
    pub fn time(&self, k: u64, dt: f64) -> f64 {
        self.t[0] + k as f64 * dt
    }

    /// The index of the last row with time ≤ `t` (the first row if none).
    pub fn row_at(&self, t: f64) -> usize {
        self.t.partition_point(|&x| x <= t).saturating_sub(1)
    }

    /// `values` linearly interpolated at `t` (held at the ends); exact at a
    /// row's own time.
    pub fn interpolate(&self, values: &[f64], t: f64) -> f64 {
        let i = self.row_at(t);
        if i + 1 >= self.t.len() || self.t[i] == t {
            return values[i];
        }
        let (t0, t1) = (self.t[i], self.t[i + 1]);
        values[i] + (values[i + 1] - values[i]) * ((t - t0) / (t1 - t0))
    }
}

/// Reads a Parquet file into its column names and its columns as f64 (null:
/// NaN), or a message; registered by a program that links a Parquet reader
/// (the estlab binary: polars), since this crate does not.
pub type ColumnReader = fn(&Path) -> Result<(Vec<String>, Vec<Vec<f64>>), String>;

static PARQUET_READER: std::sync::OnceLock<ColumnReader> = std::sync::OnceLock::new();

/// Registers the Parquet reader (the first registration wins).
pub fn set_parquet_reader(read: ColumnReader) {
    let _ = PARQUET_READER.set(read);
}

/// The fields of a CSV line: comma-separated, trimmed. The logs estlab reads
/// are numeric, so quoting is not supported (a quoted field is not a number
/// and is reported as such). Hand-written rather than the `csv` crate, whose
/// `serde_core/default` feature would change serde's build for polars and
/// rerun and rebuild both (ARCHITECTURE.md).
fn split(line: &str) -> impl Iterator<Item = &str> {
    line.trim_end_matches('\r').split(',').map(str::trim)
}

/// What the log must provide, from the plant and the experiment.
pub struct Needs<'a> {
    /// Sensor names, for messages.
    pub sensors: usize,
    /// Inputs.
    pub inputs: usize,
    /// State names (for the reference keys).
    pub states: &'a [&'a str],
    /// The longest sensor period (s): a log must span at least one.
    pub sensor_period: f64,
    /// The plant's actuator limits `|u_i| ≤ limit_i`, one per input: logged
    /// inputs beyond them are counted ([`Log::beyond_limits`]).
    pub limits: &'a [f64],
}

/// A logged input outside the plant's actuator limits: the replay applies the
/// logged values as they are (they are what the rig applied), and the
/// experiment reports this on stderr and in `summary.md`.
#[derive(Debug, Clone, PartialEq)]
pub struct BeyondLimits {
    /// The input's column in the log.
    pub column: String,
    /// The limit `|u| ≤ limit` of the plant.
    pub limit: f64,
    /// Rows beyond it.
    pub rows: usize,
    /// The first such row's line in the file (the header being line 1; for a
    /// Parquet log, the row index + 2) and its value.
    pub first_line: usize,
    /// The first such value.
    pub first_value: f64,
}

impl std::fmt::Display for BeyondLimits {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "column `{}`: {} row(s) outside the plant's limit |u| ≤ {}, the first at line {} ({}); replayed as logged",
            self.column,
            self.rows,
            self.limit,
            self.first_line,
            // Six decimals, trailing zeros dropped: 1.507692, 20.
            format!("{:.6}", self.first_value)
                .trim_end_matches('0')
                .trim_end_matches('.')
        )
    }
}

/// Reads and checks a log; the problems found, each with the YAML field it
/// belongs to (relative to the `log` section) and the message.
pub fn load(cfg: &LogCfg, base: &Path, needs: &Needs<'_>) -> Result<Log, Vec<(String, String)>> {
    let mut problems = Vec::new();
    let mut bad = |field: &str, msg: String| problems.push((field.to_string(), msg));
    if cfg.measure.len() != needs.sensors {
        bad(
            "measure",
            format!(
                "lists {} column(s) but the plant has {} sensor(s): one column per sensor",
                cfg.measure.len(),
                needs.sensors
            ),
        );
    }
    if cfg.input.len() != needs.inputs {
        bad(
            "input",
            format!(
                "lists {} column(s) but the plant has {} input(s): one column per input",
                cfg.input.len(),
                needs.inputs
            ),
        );
    }
    let emulate_noise = match cfg.noise.as_str() {
        "emulated" => true,
        "as-logged" => false,
        other => {
            bad(
                "noise",
                format!("unknown `{other}` (allowed: emulated, as-logged)"),
            );
            true
        }
    };
    let start_at_first_reading = match cfg.start.as_str() {
        "first-reading" => true,
        "prior" => false,
        other => {
            bad(
                "start",
                format!("unknown `{other}` (allowed: first-reading, prior)"),
            );
            true
        }
    };
    if !(cfg.quantum.is_finite() && cfg.quantum >= 0.0) {
        bad(
            "quantum",
            format!(
                "{} is not allowed: 0 (none) or a positive step",
                cfg.quantum
            ),
        );
    }
    if !(cfg.max_gap_s.is_finite() && cfg.max_gap_s > 0.0) {
        bad(
            "max_gap_s",
            format!(
                "{} s is not allowed: a positive number of seconds",
                cfg.max_gap_s
            ),
        );
    }
    let file = {
        let p = PathBuf::from(&cfg.file);
        if p.is_absolute() { p } else { base.join(p) }
    };
    if !problems.is_empty() {
        return Err(problems);
    }
    let shown = file.display().to_string();
    let fail = |msg: String| vec![("file".to_string(), format!("{shown}: {msg}"))];
    let is_parquet = file.extension().is_some_and(|e| e == "parquet");
    let text = if is_parquet {
        String::new()
    } else {
        std::fs::read_to_string(&file).map_err(|e| fail(format!("cannot read the log: {e}")))?
    };
    // A UTF-8 byte-order mark, as spreadsheet exports write it, is not part of
    // the first column's name.
    let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let (header, parquet): (Vec<String>, Option<Vec<Vec<f64>>>) = if is_parquet {
        let read = PARQUET_READER.get().ok_or_else(|| {
            fail("Parquet logs are read by the estlab binary (this program registered no Parquet reader); convert it to CSV".into())
        })?;
        let (h, c) = read(&file).map_err(&fail)?;
        (h, Some(c))
    } else {
        let h = lines
            .next()
            .map(|(_, l)| split(l).map(str::to_string).collect())
            .unwrap_or_default();
        (h, None)
    };
    if header.is_empty() || header.iter().all(|h| h.is_empty()) {
        return Err(fail("is empty: a header row (e.g. `time,position,velocity,torque`) and data rows are required".into()));
    }
    let col = |field: &str, name: &str| -> Result<usize, (String, String)> {
        header.iter().position(|h| h == name).ok_or_else(|| {
            (
                field.to_string(),
                format!(
                    "{shown}: no column `{name}` (the header has: {}); name one of them",
                    header.join(", ")
                ),
            )
        })
    };
    let mut missing = Vec::new();
    let time_col = col("time", &cfg.time).map_err(|e| missing.push(e)).ok();
    let measure_cols: Vec<Option<usize>> = cfg
        .measure
        .iter()
        .enumerate()
        .map(|(j, m)| {
            col(&format!("measure[{j}]"), m)
                .map_err(|e| missing.push(e))
                .ok()
        })
        .collect();
    let input_cols: Vec<Option<usize>> = cfg
        .input
        .iter()
        .enumerate()
        .map(|(j, m)| {
            col(&format!("input[{j}]"), m)
                .map_err(|e| missing.push(e))
                .ok()
        })
        .collect();
    let refs: Vec<(usize, String, String)> = match &cfg.reference {
        Some(map) => map
            .iter()
            .filter_map(
                |(state, column)| match needs.states.iter().position(|s| s == state) {
                    Some(i) => Some((i, state.clone(), column.clone())),
                    None => {
                        missing.push((
                            format!("reference.{state}"),
                            format!(
                                "`{state}` is not a state of the plant (states: {})",
                                needs.states.join(", ")
                            ),
                        ));
                        None
                    }
                },
            )
            .collect(),
        None => match (
            needs.states.iter().position(|s| *s == "omega"),
            header.iter().any(|h| h == "velocity"),
        ) {
            (Some(i), true) => vec![(i, "omega".into(), "velocity".into())],
            _ => Vec::new(),
        },
    };
    let ref_cols: Vec<Option<usize>> = refs
        .iter()
        .map(|(_, state, c)| {
            col(&format!("reference.{state}"), c)
                .map_err(|e| missing.push(e))
                .ok()
        })
        .collect();
    if !missing.is_empty() {
        return Err(missing);
    }
    let (Some(time_col), Some(measure_cols), Some(input_cols), Some(ref_cols)) = (
        time_col,
        measure_cols.into_iter().collect::<Option<Vec<_>>>(),
        input_cols.into_iter().collect::<Option<Vec<_>>>(),
        ref_cols.into_iter().collect::<Option<Vec<_>>>(),
    ) else {
        return Err(fail("columns missing".into()));
    };
    let wanted: Vec<(usize, &str)> = std::iter::once((time_col, cfg.time.as_str()))
        .chain(
            measure_cols
                .iter()
                .zip(&cfg.measure)
                .map(|(c, n)| (*c, n.as_str())),
        )
        .chain(
            input_cols
                .iter()
                .zip(&cfg.input)
                .map(|(c, n)| (*c, n.as_str())),
        )
        .chain(ref_cols.iter().zip(&refs).map(|(c, r)| (*c, r.2.as_str())))
        .collect();
    let mut columns: Vec<Vec<f64>> = vec![Vec::new(); wanted.len()];
    let mut lines_of_rows = Vec::new();
    if let Some(raw) = &parquet {
        // Rows are counted from 1, the first data row (a Parquet file has no
        // header line).
        let rows = raw.first().map_or(0, Vec::len);
        for (slot, &(c, name)) in wanted.iter().enumerate() {
            for (i, &v) in raw[c].iter().enumerate() {
                if !v.is_finite() {
                    return Err(fail(format!(
                        "row {}, column `{name}`: {v} is not finite (null or NaN): remove or fill the row",
                        i + 1
                    )));
                }
            }
            columns[slot] = raw[c].clone();
        }
        lines_of_rows = (1..=rows).collect();
    }
    for (r, line_text) in lines {
        let line = r + 1;
        let record: Vec<&str> = split(line_text).collect();
        if record.len() != header.len() {
            return Err(fail(format!(
                "row {line} has {} field(s), the header {}: a truncated or malformed row",
                record.len(),
                header.len()
            )));
        }
        for (slot, &(c, name)) in wanted.iter().enumerate() {
            let text = record[c];
            let v: f64 = text.parse().map_err(|_| {
                fail(format!(
                    "row {line}, column `{name}`: `{text}` is not a number"
                ))
            })?;
            if !v.is_finite() {
                return Err(fail(format!(
                    "row {line}, column `{name}`: {text} is not finite: remove or fill the row"
                )));
            }
            columns[slot].push(v);
        }
        lines_of_rows.push(line);
    }
    let t = columns[0].clone();
    let line_of = |i: usize| lines_of_rows.get(i).copied().unwrap_or(i + 2);
    if t.is_empty() {
        return Err(fail("has a header but no data rows".into()));
    }
    for i in 1..t.len() {
        let line = line_of(i);
        if t[i] <= t[i - 1] {
            let what = if t[i] == t[i - 1] {
                "duplicates"
            } else {
                "is before"
            };
            return Err(fail(format!(
                "row {line}, column `{}`: {} {what} the previous row's {}: time must increase",
                cfg.time,
                t[i],
                t[i - 1]
            )));
        }
        if t[i] - t[i - 1] > cfg.max_gap_s {
            return Err(fail(format!(
                "row {line}, column `{}`: a gap of {:.4} s after t = {} s exceeds max_gap_s = {} s (raise it or split the log)",
                cfg.time,
                t[i] - t[i - 1],
                t[i - 1],
                cfg.max_gap_s
            )));
        }
    }
    let span = t[t.len() - 1] - t[0];
    if span < needs.sensor_period {
        return Err(fail(format!(
            "spans {span} s, less than one sensor period ({} s): nothing to estimate from",
            needs.sensor_period
        )));
    }
    let k = cfg.measure.len();
    let l = cfg.input.len();
    let mut it = columns.into_iter().skip(1);
    let measured: Vec<Vec<f64>> = it.by_ref().take(k).collect();
    let input: Vec<Vec<f64>> = it.by_ref().take(l).collect();
    let reference = refs
        .into_iter()
        .zip(it)
        .map(|((state, _, column), v)| (state, column, v))
        .collect();
    let beyond_limits = input
        .iter()
        .zip(&cfg.input)
        .zip(needs.limits)
        .filter_map(|((values, column), &limit)| {
            let mut beyond = values.iter().enumerate().filter(|(_, u)| u.abs() > limit);
            let (first, &first_value) = beyond.next()?;
            Some(BeyondLimits {
                column: column.clone(),
                limit,
                rows: 1 + beyond.count(),
                first_line: line_of(first),
                first_value,
            })
        })
        .collect();
    Ok(Log {
        file,
        t,
        measured,
        input,
        reference,
        emulate_noise,
        quantum: cfg.quantum,
        start_at_first_reading,
        beyond_limits,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn log(t: Vec<f64>) -> Log {
        Log {
            file: "x".into(),
            measured: vec![t.iter().map(|v| 2.0 * v).collect()],
            input: vec![vec![0.0; t.len()]],
            t,
            reference: vec![],
            emulate_noise: false,
            quantum: 0.0,
            start_at_first_reading: false,
            beyond_limits: Vec::new(),
        }
    }

    #[test]
    fn interpolation_is_exact_at_rows_and_linear_between() {
        let l = log(vec![0.0, 0.1, 0.3]);
        let m = &l.measured[0];
        assert_eq!(l.interpolate(m, 0.1), 0.2);
        assert!((l.interpolate(m, 0.2) - 0.4).abs() < 1e-15);
        assert_eq!(l.interpolate(m, 0.5), 0.6);
        assert_eq!(l.row_at(0.25), 1);
        assert_eq!(l.steps(0.02), 16);
    }
}
