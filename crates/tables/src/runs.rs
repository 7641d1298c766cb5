//! `runs.parquet`: one row per (run, scenario, estimator, step), in that order,
//! in row groups of [`ROW_GROUP_ROWS`] rows.
//!
//! Columns ([`columns`]): `experiment, scenario, estimator, seed, step, t`, then
//! the plant's truth, readings, inputs, estimate and covariance named from its
//! layout (`data/README.md`), then `nees, nis`, a replay's references, any
//! adapted noise (`q_*`, `r_*`) and mode probabilities (`mode_p_<i>`), then
//! `status, run, reason`. Readings and `nis` are null off measurement/update
//! steps; the estimate, covariance, inputs and NEES are null on a `diverged`
//! row; `reason` is null except on that row; the noise and mode columns are
//! null for the estimators that do not report them.

use crate::{Context, TableError, finite};
use estlab_sim::{Cause, Experiment, Outcome, RunOutput, RunTrace};
use polars_core::prelude::*;
use polars_io::prelude::*;
use std::fs::File;
use std::path::{Path, PathBuf};

/// The column names for an experiment's plant, in order: `experiment, scenario,
/// estimator, seed, step, t`, the truth, the readings, the commanded and applied
/// inputs, the estimate, the covariance entries, `nees, nis, status, run, reason`.
/// For the pendulum: `…, theta_true, omega_true, z, u_cmd, u, theta_hat,
/// omega_hat, p_tt, p_to, p_oo, nees, nis, status, run, reason`.
pub fn columns(exp: &Experiment) -> Vec<String> {
    let mut c: Vec<String> = ["experiment", "scenario", "estimator", "seed", "step", "t"]
        .map(String::from)
        .to_vec();
    c.extend(float_columns(exp));
    c.extend(["status", "run", "reason"].map(String::from));
    c
}

/// The float columns, in file order.
fn float_columns(exp: &Experiment) -> Vec<String> {
    let l = exp.layout();
    let (u_cmd, u) = l.input_columns();
    let mut c = l.truth_columns();
    c.extend(l.z_columns());
    c.extend(u_cmd);
    c.extend(u);
    c.extend(l.estimate_columns());
    c.extend(l.cov_columns());
    c.extend(["nees", "nis"].map(String::from));
    // A replay's held-out references and normalised innovations.
    if exp.is_replay() {
        for s in exp.reference_states() {
            c.push(format!("{}_ref", l.states[s].name));
        }
        c.push("innovation_norm".into());
    }
    // An adaptive filter's Q and R (null for the others).
    c.extend(exp.noise_entries().into_iter().map(|e| e.0));
    // A multiple-model filter's mode probabilities (null for the others).
    c.extend(exp.mode_columns());
    c
}

fn opt(v: &[f64]) -> Vec<Option<f64>> {
    v.iter().map(|x| finite(*x)).collect()
}

/// The rows of one run's traces as a frame.
pub fn frame(exp: &Experiment, out: &RunOutput) -> Result<DataFrame, TableError> {
    let rows: usize = out.traces.iter().map(RunTrace::len).sum();
    let mut experiment = Vec::with_capacity(rows);
    let (mut scenario, mut estimator, mut status, mut reason) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut seed, mut run, mut step, mut t) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let names = float_columns(exp);
    let n_modes = exp.mode_count();
    // Float columns in file order; the truth is never null, the readings and
    // NIS are null where absent, everything else where undefined.
    let mut floats: Vec<Vec<Option<f64>>> = vec![Vec::with_capacity(rows); names.len()];
    let mut truth_cols: Vec<Vec<f64>> = vec![Vec::with_capacity(rows); exp.layout().n()];
    for tr in &out.traces {
        let n = tr.len();
        let sc = exp.scenarios[tr.scenario].name.as_str();
        let es = exp.estimators[tr.estimator].label.as_str();
        for i in 0..n {
            experiment.push(exp.name.as_str());
            scenario.push(sc);
            estimator.push(es);
            seed.push(tr.seed);
            run.push(tr.run);
            step.push(i as u64);
            t.push(exp.time(i as u64));
            status.push(tr.row_status(i));
            reason.push(match &tr.outcome {
                Outcome::Diverged { reason, .. } if i + 1 == n => Some(reason.as_str()),
                _ => None,
            });
        }
        for (dst, src) in truth_cols.iter_mut().zip(&tr.truth) {
            dst.extend_from_slice(src);
        }
        let mut k = tr.truth.len();
        for src in &tr.z {
            floats[k].extend_from_slice(src);
            k += 1;
        }
        for src in tr
            .u_cmd
            .iter()
            .chain(&tr.u)
            .chain(&tr.estimate)
            .chain(&tr.cov)
        {
            floats[k].extend(opt(src));
            k += 1;
        }
        floats[k].extend(opt(&tr.nees));
        floats[k + 1].extend_from_slice(&tr.nis);
        if exp.is_replay() {
            let mut k = k + 2;
            for src in &tr.reference {
                floats[k].extend(opt(src));
                k += 1;
            }
            floats[k].extend_from_slice(&tr.innovation);
        }
        let first_mode = names.len() - n_modes;
        let first_noise = first_mode - tr.noise.len();
        for (i, src) in tr.noise.iter().enumerate() {
            floats[first_noise + i].extend(src.iter().map(|v| v.and_then(finite)));
        }
        for (i, dst) in floats[first_mode..].iter_mut().enumerate() {
            match tr.modes.get(i) {
                Some(src) => dst.extend(src.iter().map(|v| v.and_then(finite))),
                None => dst.extend(std::iter::repeat_n(None, n)),
            }
        }
    }
    let mut columns = vec![
        Column::new("experiment".into(), experiment),
        Column::new("scenario".into(), scenario),
        Column::new("estimator".into(), estimator),
        Column::new("seed".into(), seed),
        Column::new("step".into(), step),
        Column::new("t".into(), t),
    ];
    let ns = truth_cols.len();
    for (name, col) in names.iter().zip(truth_cols) {
        columns.push(Column::new(name.as_str().into(), col));
    }
    for (name, col) in names.iter().zip(floats).skip(ns) {
        columns.push(Column::new(name.as_str().into(), col));
    }
    columns.push(Column::new("status".into(), status));
    columns.push(Column::new("run".into(), run));
    columns.push(Column::new("reason".into(), reason));
    DataFrame::new(rows, columns).ctx(|| "building the runs frame".into())
}

/// Rows per Parquet row group. Memory is a trade-off between the rows buffered
/// for one group (while it is rechunked and encoded) and the metadata polars
/// keeps for every group written until the footer: smaller groups keep more
/// metadata, larger ones buffer more rows. 2¹⁶ rows (33 kick runs) gave the
/// lowest peak of the sizes tried for long experiments (the measurements are
/// in the commit log: `git log -S ROW_GROUP_ROWS`).
pub const ROW_GROUP_ROWS: usize = 1 << 16;

/// Streams runs into a Parquet file. Frames are buffered and written in row
/// groups of exactly [`ROW_GROUP_ROWS`] rows (the last one shorter), so at most
/// about two row groups of rows are held at once however many runs there are.
/// Boundaries depend only on the sequence of runs, so the same runs in the same
/// order give the same file.
pub struct RunsWriter {
    writer: Option<polars_io::parquet::write::BatchedWriter<File>>,
    path: PathBuf,
    buffer: Option<DataFrame>,
    group_rows: usize,
    rows: u64,
}

impl RunsWriter {
    /// Writes to `path` (a staged temporary path) in row groups of
    /// [`ROW_GROUP_ROWS`] rows.
    pub fn create(path: &Path) -> Result<Self, TableError> {
        Self::with_group_rows(path, ROW_GROUP_ROWS)
    }

    /// Writes to `path` in row groups of `group_rows` rows (at least 1).
    pub fn with_group_rows(path: &Path, group_rows: usize) -> Result<Self, TableError> {
        Ok(Self {
            writer: None,
            path: path.to_path_buf(),
            buffer: None,
            group_rows: group_rows.max(1),
            rows: 0,
        })
    }

    /// Appends the rows of one run.
    pub fn write(&mut self, exp: &Experiment, out: &RunOutput) -> Result<(), TableError> {
        self.write_frame(frame(exp, out)?)
    }

    /// Appends a frame built by [`frame`] (e.g. on a worker thread).
    pub fn write_frame(&mut self, df: DataFrame) -> Result<(), TableError> {
        self.rows += df.height() as u64;
        match self.buffer.as_mut() {
            None => self.buffer = Some(df),
            Some(b) => {
                b.vstack_mut_owned(df)
                    .ctx(|| format!("buffering rows for {}", self.path.display()))?;
            }
        }
        let g = self.group_rows;
        while self.buffer.as_ref().is_some_and(|b| b.height() >= g) {
            let Some(b) = self.buffer.take() else { break };
            let rest = b.height() - g;
            if rest > 0 {
                // Copy the remainder out so the full group's memory is freed
                // once it is written (a slice would keep it alive).
                let mut tail = b.slice(g as i64, rest);
                tail.rechunk_mut();
                self.buffer = Some(tail);
            }
            let head = b.slice(0, g);
            drop(b);
            self.write_group(head)?;
        }
        Ok(())
    }

    /// Writes `df` as one row group.
    fn write_group(&mut self, mut df: DataFrame) -> Result<(), TableError> {
        // One chunk per column: the batched writer makes one row group of each
        // chunk, so a frame stacked from runs must be rechunked first.
        df.rechunk_mut();
        if self.writer.is_none() {
            let file =
                File::create(&self.path).ctx(|| format!("creating {}", self.path.display()))?;
            let w = ParquetWriter::new(file)
                .with_compression(ParquetCompression::Lz4Raw)
                .with_row_group_size(Some(self.group_rows))
                .batched(df.schema())
                .ctx(|| format!("starting {}", self.path.display()))?;
            self.writer = Some(w);
        }
        if let Some(w) = self.writer.as_mut() {
            w.write_batch(&df)
                .ctx(|| format!("writing {}", self.path.display()))?;
        }
        Ok(())
    }

    fn flush(&mut self) -> Result<(), TableError> {
        match self.buffer.take() {
            Some(df) if df.height() > 0 => self.write_group(df),
            _ => Ok(()),
        }
    }

    /// Finishes the file; returns the rows written.
    pub fn finish(mut self, exp: &Experiment) -> Result<u64, TableError> {
        self.flush()?;
        match self.writer {
            Some(w) => {
                w.finish()
                    .ctx(|| format!("finishing {}", self.path.display()))?;
            }
            None => {
                // No run at all: still write a valid, empty file with the schema.
                let empty = RunOutput {
                    run: 0,
                    seed: 0,
                    traces: Vec::new(),
                };
                let mut df = frame(exp, &empty)?;
                let file =
                    File::create(&self.path).ctx(|| format!("creating {}", self.path.display()))?;
                ParquetWriter::new(file)
                    .finish(&mut df)
                    .ctx(|| format!("writing {}", self.path.display()))?;
            }
        }
        Ok(self.rows)
    }
}

fn open(path: &Path) -> Result<File, TableError> {
    File::open(path).ctx(|| format!("opening {}", path.display()))
}

/// The footer of a Parquet file.
fn footer(path: &Path) -> Result<polars_io::parquet::metadata::FileMetadataRef, TableError> {
    Ok(ParquetReader::new(open(path)?)
        .get_metadata()
        .ctx(|| format!("reading the footer of {}", path.display()))?
        .clone())
}

/// The number of rows in each row group of a Parquet file, in file order.
pub fn row_group_heights(path: &Path) -> Result<Vec<usize>, TableError> {
    Ok(footer(path)?
        .row_groups
        .iter()
        .map(|g| g.num_rows())
        .collect())
}

/// Reads a `runs.parquet` back into runs, in file order (all of them in memory;
/// [`for_each_run`] streams instead).
pub fn read(exp: &Experiment, path: &Path) -> Result<Vec<RunOutput>, TableError> {
    let mut outs = Vec::new();
    for_each_run(exp, path, |out| {
        outs.push(out);
        Ok(())
    })?;
    Ok(outs)
}

/// Replays a `runs.parquet` run by run, in file order, reading one row group at
/// a time, so memory stays that of a row group and a run however large the file.
/// A run (or one of its traces) may straddle row groups; it is handed to `visit`
/// whole, once its last row has been read. Stops at the first error of `visit`.
pub fn for_each_run(
    exp: &Experiment,
    path: &Path,
    mut visit: impl FnMut(RunOutput) -> Result<(), TableError>,
) -> Result<(), TableError> {
    let meta = footer(path)?;
    let mut pending: Option<RunOutput> = None;
    let mut offset = 0usize;
    for height in meta.row_groups.iter().map(|g| g.num_rows()) {
        let mut reader = ParquetReader::new(open(path)?);
        reader.set_metadata(meta.clone());
        let df = reader
            .with_slice(Some((offset, height)))
            .finish()
            .ctx(|| format!("reading {}", path.display()))?;
        decode(exp, path, &df, offset, &mut pending, &mut visit)?;
        offset += height;
    }
    match pending {
        Some(out) => visit(out),
        None => Ok(()),
    }
}

/// Decodes the rows of one row group (starting at file row `first_row`) into
/// traces, extending the pending run; hands on every run that is complete.
fn decode(
    exp: &Experiment,
    path: &Path,
    df: &DataFrame,
    first_row: usize,
    pending: &mut Option<RunOutput>,
    visit: &mut impl FnMut(RunOutput) -> Result<(), TableError>,
) -> Result<(), TableError> {
    let bad = |what: String| TableError::Mismatch(format!("{}: {what}", path.display()));
    let s = |name: &str| -> Result<Vec<Option<String>>, TableError> {
        let c = df
            .column(name)
            .ctx(|| format!("{}: column {name}", path.display()))?;
        let ca = c
            .str()
            .ctx(|| format!("{}: column {name}", path.display()))?;
        Ok(ca.iter().map(|v| v.map(str::to_string)).collect())
    };
    let u = |name: &str| -> Result<Vec<u64>, TableError> {
        let c = df
            .column(name)
            .ctx(|| format!("{}: column {name}", path.display()))?;
        // The keys of a row are never null in a file estlab wrote: a null is a
        // damaged or foreign file, refused rather than read as run 0 / step 0.
        c.u64()
            .ctx(|| format!("{}: column {name}", path.display()))?
            .iter()
            .enumerate()
            .map(|(i, v)| {
                v.ok_or_else(|| {
                    TableError::Mismatch(format!(
                        "{}: row {}: column {name} is null (expected an unsigned integer)",
                        path.display(),
                        first_row + i
                    ))
                })
            })
            .collect()
    };
    let f = |name: &str| -> Result<Vec<Option<f64>>, TableError> {
        let c = df
            .column(name)
            .ctx(|| format!("{}: column {name}", path.display()))?;
        Ok(c.f64()
            .ctx(|| format!("{}: column {name}", path.display()))?
            .iter()
            .collect())
    };
    let (experiment, scenario, estimator, status, reason) = (
        s("experiment")?,
        s("scenario")?,
        s("estimator")?,
        s("status")?,
        s("reason")?,
    );
    let (seed, run, step) = (u("seed")?, u("run")?, u("step")?);
    // The float columns, in file order.
    let mut v: Vec<Vec<Option<f64>>> = Vec::new();
    for n in float_columns(exp) {
        v.push(f(&n)?);
    }
    let l = exp.layout();
    let (n_states, n_z, n_u) = (l.n(), l.m(), l.inputs.len());
    let n_noise = exp.noise_entries().len();
    let n_modes = exp.mode_count();
    let first_mode = v.len() - n_modes;
    let first_noise = first_mode - n_noise;
    let nan = |x: Option<f64>| x.unwrap_or(f64::NAN);
    let mut i = 0;
    let height = df.height();
    while i < height {
        let row = first_row + i;
        if experiment[i].as_deref() != Some(exp.name.as_str()) {
            return Err(bad(format!(
                "row {row} belongs to experiment {:?}, not {}",
                experiment[i], exp.name
            )));
        }
        let sc = exp
            .scenarios
            .iter()
            .position(|x| Some(x.name.as_str()) == scenario[i].as_deref());
        let es = exp
            .estimators
            .iter()
            .position(|x| Some(x.label.as_str()) == estimator[i].as_deref());
        let (Some(sc), Some(es)) = (sc, es) else {
            return Err(bad(format!(
                "row {row}: scenario {:?} / estimator {:?} is not in the experiment file",
                scenario[i], estimator[i]
            )));
        };
        // The trace this segment continues: the pending run's last one, if the
        // previous row group ended inside it.
        let continues = pending
            .as_ref()
            .and_then(|o| o.traces.last())
            .is_some_and(|t| {
                t.run == run[i]
                    && t.scenario == sc
                    && t.estimator == es
                    && t.outcome == Outcome::Completed
                    && step[i] == t.len() as u64
            });
        let mut tr = RunTrace {
            scenario: sc,
            estimator: es,
            run: run[i],
            seed: seed[i],
            ..RunTrace::with_capacity(0, n_states, n_z, n_u, l.cov_entries().len())
                .with_noise(n_noise, 0)
                .with_modes(n_modes, 0)
        };
        let start = i;
        while i < height
            && run[i] == tr.run
            && scenario[i] == scenario[start]
            && estimator[i] == estimator[start]
            && (i == start || step[i] == step[i - 1] + 1)
        {
            let mut c = 0;
            for col in &mut tr.truth {
                col.push(nan(v[c][i]));
                c += 1;
            }
            for col in &mut tr.z {
                col.push(v[c][i]);
                c += 1;
            }
            for col in tr.u_cmd.iter_mut().chain(&mut tr.u).chain(&mut tr.estimate) {
                col.push(nan(v[c][i]));
                c += 1;
            }
            for col in &mut tr.cov {
                col.push(nan(v[c][i]));
                c += 1;
            }
            tr.nees.push(nan(v[c][i]));
            tr.nis.push(v[c + 1][i]);
            for (k, col) in tr.noise.iter_mut().enumerate() {
                col.push(v[first_noise + k][i]);
            }
            for (k, col) in tr.modes.iter_mut().enumerate() {
                col.push(v[first_mode + k][i]);
            }
            if status[i].as_deref() == Some("diverged") {
                let reason = reason[i].clone().ok_or_else(|| {
                    bad(format!(
                        "row {}: a diverged row with a null reason",
                        first_row + i
                    ))
                })?;
                tr.outcome = Outcome::Diverged {
                    step: step[i],
                    t: exp.time(step[i]),
                    cause: Cause::from_logged(&reason),
                    reason,
                };
            }
            i += 1;
        }
        match pending.as_mut() {
            Some(o) if o.run == tr.run => {
                if continues && let Some(last) = o.traces.last_mut() {
                    last.extend(tr);
                } else {
                    o.traces.push(tr);
                }
            }
            _ => {
                let next = RunOutput {
                    run: tr.run,
                    seed: tr.seed,
                    traces: vec![tr],
                };
                if let Some(done) = pending.replace(next) {
                    visit(done)?;
                }
            }
        }
    }
    Ok(())
}

/// `runs.parquet` as a sink: each run's frame built on the workers ([`frame`]),
/// appended in run order.
pub struct RunsSink<'a> {
    frames: FramesOf<'a>,
    writer: TimedWriter,
}

struct FramesOf<'a>(&'a Experiment);

struct TimedWriter {
    writer: RunsWriter,
    elapsed: std::time::Duration,
}

impl estlab_sim::sink::Prepare for FramesOf<'_> {
    fn prepare(
        &self,
        out: &RunOutput,
    ) -> Result<estlab_sim::sink::Prepared, estlab_sim::sink::SinkError> {
        Ok(Box::new(frame(self.0, out)?))
    }
}

impl estlab_sim::sink::Accept for TimedWriter {
    fn accept(
        &mut self,
        _out: &RunOutput,
        prepared: estlab_sim::sink::Prepared,
    ) -> Result<(), estlab_sim::sink::SinkError> {
        let df = estlab_sim::sink::prepared::<DataFrame>(prepared, "runs.parquet")?;
        let t = std::time::Instant::now();
        self.writer.write_frame(df)?;
        self.elapsed += t.elapsed();
        Ok(())
    }
}

impl<'a> RunsSink<'a> {
    /// Streams the runs of `exp` into `writer`.
    pub fn new(exp: &'a Experiment, writer: RunsWriter) -> Self {
        Self {
            frames: FramesOf(exp),
            writer: TimedWriter {
                writer,
                elapsed: std::time::Duration::ZERO,
            },
        }
    }

    /// The writer, to finish the file, and the time spent appending.
    pub fn into_writer(self) -> (RunsWriter, std::time::Duration) {
        (self.writer.writer, self.writer.elapsed)
    }
}

impl estlab_sim::sink::Sink for RunsSink<'_> {
    fn parts(
        &mut self,
    ) -> (
        &dyn estlab_sim::sink::Prepare,
        &mut dyn estlab_sim::sink::Accept,
    ) {
        (&self.frames, &mut self.writer)
    }
}
