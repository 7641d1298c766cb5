//! The tables as polars frames, and writing them as Parquet and CSV.

use super::{PairedRow, SummaryRow, Tables, metric_defs};
use crate::collect::Collector;
use crate::{Context, TableError, finite};
use estlab_sim::{Experiment, Outcome};
use polars_core::prelude::*;
use polars_io::prelude::*;
use std::fs::File;
use std::path::Path;

/// `metrics.parquet`: one row per (scenario, estimator, run).
pub fn metrics_frame(exp: &Experiment, c: &Collector) -> Result<DataFrame, TableError> {
    let n = c.rows.len();
    let mut cols = vec![
        Column::new("experiment".into(), vec![exp.name.as_str(); n]),
        Column::new(
            "scenario".into(),
            c.rows
                .iter()
                .map(|r| exp.scenarios[r.scenario].name.as_str())
                .collect::<Vec<_>>(),
        ),
        Column::new(
            "estimator".into(),
            c.rows
                .iter()
                .map(|r| exp.estimators[r.estimator].label.as_str())
                .collect::<Vec<_>>(),
        ),
        Column::new(
            "seed".into(),
            c.rows.iter().map(|r| r.seed).collect::<Vec<_>>(),
        ),
        Column::new(
            "run".into(),
            c.rows.iter().map(|r| r.run).collect::<Vec<_>>(),
        ),
        Column::new(
            "status".into(),
            c.rows
                .iter()
                .map(|r| r.outcome.status())
                .collect::<Vec<_>>(),
        ),
        Column::new(
            "diverged_t".into(),
            c.rows
                .iter()
                .map(|r| match r.outcome {
                    Outcome::Diverged { t, .. } => Some(t),
                    _ => None,
                })
                .collect::<Vec<_>>(),
        ),
        Column::new(
            "reason".into(),
            c.rows
                .iter()
                .map(|r| match &r.outcome {
                    Outcome::Diverged { reason, .. } => Some(reason.as_str()),
                    _ => None,
                })
                .collect::<Vec<_>>(),
        ),
    ];
    for (i, m) in metric_defs(exp).iter().enumerate() {
        if m.name == "stayed_up" {
            cols.push(Column::new(
                m.name.as_str().into(),
                c.rows
                    .iter()
                    .map(|r| r.metrics.stayed_up)
                    .collect::<Vec<_>>(),
            ));
        } else {
            cols.push(Column::new(
                m.name.as_str().into(),
                c.rows
                    .iter()
                    .map(|r| finite(r.metrics.values[i]))
                    .collect::<Vec<_>>(),
            ));
        }
    }
    DataFrame::new(n, cols).ctx(|| "building the metrics frame".into())
}

/// `consistency.parquet`: per (scenario, estimator, step) ANEES, ANIS, bands, and
/// the RMS errors across runs.
pub fn consistency_frame(exp: &Experiment, c: &Collector) -> Result<DataFrame, TableError> {
    let steps = exp.steps as usize;
    let (mut sc, mut es, mut step, mut t) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut anees, mut anis, mut runs) = (Vec::new(), Vec::new(), Vec::new());
    let (mut nlo, mut nhi, mut ilo, mut ihi) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let layout = exp.layout();
    let mut rmse: Vec<Vec<Option<f64>>> = vec![Vec::new(); layout.n()];
    for (s, scn) in exp.scenarios.iter().enumerate() {
        for (e, est) in exp.estimators.iter().enumerate() {
            let cons = c.consistency(s, e);
            let per_state = c.rmse_per_step(s, e);
            for k in 0..steps {
                sc.push(scn.name.as_str());
                es.push(est.label.as_str());
                step.push(k as u64);
                t.push(exp.time(k as u64));
                anees.push(finite(cons.anees[k]));
                anis.push(cons.anis[k]);
                runs.push(cons.runs as u64);
                nlo.push(cons.nees_band.map(|b| b.lo));
                nhi.push(cons.nees_band.map(|b| b.hi));
                ilo.push(cons.nis_bands[k].map(|b| b.lo));
                ihi.push(cons.nis_bands[k].map(|b| b.hi));
                for (dst, src) in rmse.iter_mut().zip(&per_state) {
                    dst.push(finite(src[k]));
                }
            }
        }
    }
    let n = sc.len();
    let mut cols = vec![
        Column::new("scenario".into(), sc),
        Column::new("estimator".into(), es),
        Column::new("step".into(), step),
        Column::new("t".into(), t),
        Column::new("runs".into(), runs),
        Column::new("anees".into(), anees),
        Column::new("anees_band_lo".into(), nlo),
        Column::new("anees_band_hi".into(), nhi),
        Column::new("anis".into(), anis),
        Column::new("anis_band_lo".into(), ilo),
        Column::new("anis_band_hi".into(), ihi),
    ];
    for (st, col) in layout.states.iter().zip(rmse) {
        cols.push(Column::new(format!("rmse_{}", st.name).into(), col));
    }
    DataFrame::new(n, cols).ctx(|| "building the consistency frame".into())
}

/// `summary.csv`: the required columns first, then every metric's mean and CI.
pub fn summary_frame(exp: &Experiment, t: &Tables) -> Result<DataFrame, TableError> {
    let layout = exp.layout();
    let defs = metric_defs(exp);
    let whole: Vec<String> = layout
        .states
        .iter()
        .map(|s| format!("rmse_{}", s.name))
        .collect();
    let r = &t.summary;
    let n = r.len();
    let f = |g: &dyn Fn(&SummaryRow) -> f64| r.iter().map(|x| finite(g(x))).collect::<Vec<_>>();
    let mut cols = vec![
        Column::new(
            "scenario".into(),
            r.iter().map(|x| x.scenario.as_str()).collect::<Vec<_>>(),
        ),
        Column::new(
            "estimator".into(),
            r.iter().map(|x| x.estimator.as_str()).collect::<Vec<_>>(),
        ),
        Column::new(
            "runs".into(),
            r.iter().map(|x| x.runs as u64).collect::<Vec<_>>(),
        ),
    ];
    for name in &whole {
        cols.push(Column::new(name.as_str().into(), f(&|x| x.mean(name))));
    }
    cols.extend([
        Column::new("anees".into(), f(&|x| x.anees)),
        Column::new("anees_band_lo".into(), f(&|x| x.anees_band.0)),
        Column::new("anees_band_hi".into(), f(&|x| x.anees_band.1)),
        Column::new("anees_in_band_share".into(), f(&|x| x.anees_in_band[0])),
        Column::new("anis".into(), f(&|x| x.anis)),
        Column::new("anis_band_lo".into(), f(&|x| x.anis_band.0)),
        Column::new("anis_band_hi".into(), f(&|x| x.anis_band.1)),
        Column::new("anis_in_band_share".into(), f(&|x| x.anis_in_band[0])),
        Column::new(
            "diverged".into(),
            r.iter().map(|x| x.diverged as u64).collect::<Vec<_>>(),
        ),
        Column::new(
            "completed".into(),
            r.iter().map(|x| x.completed as u64).collect::<Vec<_>>(),
        ),
    ]);
    for (i, w) in ["pre", "post", "rest"].iter().enumerate() {
        cols.push(Column::new(
            format!("anees_in_band_{w}").into(),
            f(&|x| x.anees_in_band[i + 1]),
        ));
        cols.push(Column::new(
            format!("anis_in_band_{w}").into(),
            f(&|x| x.anis_in_band[i + 1]),
        ));
    }
    for (i, m) in defs.iter().enumerate() {
        if !whole.contains(&m.name) {
            cols.push(Column::new(
                m.name.as_str().into(),
                f(&|x| x.metrics[i].mean),
            ));
        }
        cols.push(Column::new(
            format!("{}_ci95", m.name).into(),
            f(&|x| x.metrics[i].half_width),
        ));
    }
    DataFrame::new(n, cols).ctx(|| "building the summary frame".into())
}

/// `paired.csv`.
pub fn paired_frame(t: &Tables) -> Result<DataFrame, TableError> {
    let p = &t.paired;
    let f = |g: &dyn Fn(&PairedRow) -> f64| p.iter().map(|x| finite(g(x))).collect::<Vec<_>>();
    DataFrame::new(
        p.len(),
        vec![
            Column::new(
                "scenario".into(),
                p.iter().map(|x| x.scenario.as_str()).collect::<Vec<_>>(),
            ),
            Column::new(
                "estimator".into(),
                p.iter().map(|x| x.estimator.as_str()).collect::<Vec<_>>(),
            ),
            Column::new(
                "baseline".into(),
                p.iter().map(|x| x.baseline.as_str()).collect::<Vec<_>>(),
            ),
            Column::new(
                "metric".into(),
                p.iter().map(|x| x.metric.as_str()).collect::<Vec<_>>(),
            ),
            Column::new(
                "pairs".into(),
                p.iter().map(|x| x.diff.n as u64).collect::<Vec<_>>(),
            ),
            Column::new("baseline_mean".into(), f(&|x| x.baseline_mean)),
            Column::new("diff_mean".into(), f(&|x| x.diff.mean)),
            Column::new("diff_ci_lo".into(), f(&|x| x.diff.lo())),
            Column::new("diff_ci_hi".into(), f(&|x| x.diff.hi())),
            Column::new("relative".into(), f(&|x| x.relative())),
            Column::new(
                "significant".into(),
                p.iter().map(|x| x.significant()).collect::<Vec<_>>(),
            ),
        ],
    )
    .ctx(|| "building the paired frame".into())
}

/// Writes a frame as Parquet.
pub fn write_parquet(df: &mut DataFrame, path: &Path) -> Result<(), TableError> {
    let file = File::create(path).ctx(|| format!("creating {}", path.display()))?;
    ParquetWriter::new(file)
        .with_compression(ParquetCompression::Zstd(None))
        .finish(df)
        .ctx(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// Writes a frame as CSV with a header.
pub fn write_csv(df: &mut DataFrame, path: &Path) -> Result<(), TableError> {
    let mut file = File::create(path).ctx(|| format!("creating {}", path.display()))?;
    CsvWriter::new(&mut file)
        .include_header(true)
        .finish(df)
        .ctx(|| format!("writing {}", path.display()))?;
    Ok(())
}
