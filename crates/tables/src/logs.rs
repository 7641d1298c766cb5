//! Reading a log stored as Parquet, for `estlab_sim::log` (which has no Parquet
//! reader of its own): every column as f64, nulls as NaN (reported by the log's
//! checks with their row).

use polars_core::prelude::*;
use polars_io::prelude::*;
use std::path::Path;

/// The column names and columns of a Parquet log.
pub fn read_parquet_columns(path: &Path) -> Result<(Vec<String>, Vec<Vec<f64>>), String> {
    let file = std::fs::File::open(path).map_err(|e| format!("cannot read the log: {e}"))?;
    let df = ParquetReader::new(file)
        .finish()
        .map_err(|e| format!("cannot read the Parquet log: {e}"))?;
    let mut names = Vec::new();
    let mut cols = Vec::new();
    for c in df.columns() {
        names.push(c.name().to_string());
        let v: Vec<f64> = match c.cast(&DataType::Float64) {
            Ok(f) => f
                .f64()
                .map_err(|e| format!("column `{}`: {e}", c.name()))?
                .iter()
                .map(|x| x.unwrap_or(f64::NAN))
                .collect(),
            // A text column: fine unless it is one the experiment names, whose
            // values then read as not finite.
            Err(_) => vec![f64::NAN; c.len()],
        };
        cols.push(v);
    }
    Ok((names, cols))
}
