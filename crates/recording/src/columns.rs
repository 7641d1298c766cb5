//! Component columns built from flat buffers, for the per-step entities
//! with the most instances (the plant's strips, the ellipses' transforms).
//!
//! The archetypes' builders take one value per instance (a `Vec` per line
//! strip, a struct per matrix) and serialize them one by one; for a run's
//! 2,500 strips and 2,000 transforms that was a third of what building a
//! recording cost. These build the same Arrow arrays, of the datatypes the
//! components themselves declare (`Loggable::arrow_datatype`), from one
//! buffer of floats; the read-back test checks the values they hold.

use crate::rerun;
use arrow::array::{ArrayRef, FixedSizeListArray, Float32Array, Float64Array, ListArray};
use arrow::buffer::OffsetBuffer;
use arrow::datatypes::DataType;
use re_sdk::external::re_log_types::external::arrow;
use re_sdk_types::components::{LineStrip2D, Position2D, Scalar, TransformMat3x3, Translation3D};
use rerun::{ComponentDescriptor, Loggable, SerializedComponentBatch, SerializedComponentColumn};
use std::sync::Arc;

/// `values` as the fixed-size lists of floats that `datatype` declares.
fn fixed(datatype: DataType, values: Vec<f32>) -> Result<FixedSizeListArray, String> {
    let DataType::FixedSizeList(field, n) = datatype else {
        return Err(format!("{datatype} is not a fixed-size list"));
    };
    FixedSizeListArray::try_new(field, n, Arc::new(Float32Array::from(values)), None)
        .map_err(|e| e.to_string())
}

/// One instance per row of a fixed-size float component.
fn unit_rows<C: Loggable>(
    descriptor: ComponentDescriptor,
    values: Vec<f32>,
) -> Result<SerializedComponentColumn, String> {
    let array: ArrayRef = Arc::new(fixed(C::arrow_datatype(), values)?);
    SerializedComponentBatch::new(array, descriptor)
        .column_of_unit_batches()
        .map_err(|e| e.to_string())
}

/// `Scalars`: `width` values per row, `rows` rows.
pub(crate) fn scalars(
    values: Vec<f64>,
    width: usize,
    rows: usize,
) -> Result<SerializedComponentColumn, String> {
    if Scalar::arrow_datatype() != DataType::Float64 {
        return Err(format!("Scalar is {}", Scalar::arrow_datatype()));
    }
    let array: ArrayRef = Arc::new(Float64Array::from(values));
    SerializedComponentBatch::new(array, rerun::Scalars::descriptor_scalars())
        .partitioned(std::iter::repeat_n(width, rows))
        .map_err(|e| e.to_string())
}

/// `Points2D`'s positions: `xy` as x, y pairs, `row_lens[r]` points in row `r`.
pub(crate) fn positions(
    xy: Vec<f32>,
    row_lens: &[usize],
) -> Result<SerializedComponentColumn, String> {
    let array: ArrayRef = Arc::new(fixed(Position2D::arrow_datatype(), xy)?);
    SerializedComponentBatch::new(array, rerun::Points2D::descriptor_positions())
        .partitioned(row_lens.iter().copied())
        .map_err(|e| e.to_string())
}

/// `Transform3D`'s translation, one `[x, y, z]` per row.
pub(crate) fn translations(xyz: Vec<f32>) -> Result<SerializedComponentColumn, String> {
    unit_rows::<Translation3D>(rerun::Transform3D::descriptor_translation(), xyz)
}

/// `Transform3D`'s 3×3 matrix, nine floats (column-major) per row.
pub(crate) fn matrices(m: Vec<f32>) -> Result<SerializedComponentColumn, String> {
    unit_rows::<TransformMat3x3>(rerun::Transform3D::descriptor_mat3x3(), m)
}

/// Line strips: `points` as x, y pairs, `strip_lens[s]` points in strip
/// `s`, `row_lens[r]` strips in row `r`.
pub(crate) fn strips(
    points: Vec<f32>,
    strip_lens: &[usize],
    row_lens: &[usize],
) -> Result<SerializedComponentColumn, String> {
    let DataType::List(field) = LineStrip2D::arrow_datatype() else {
        return Err("LineStrip2D is not a list".into());
    };
    let points = fixed(field.data_type().clone(), points)?;
    let list = ListArray::try_new(
        field,
        OffsetBuffer::from_lengths(strip_lens.iter().copied()),
        Arc::new(points),
        None,
    )
    .map_err(|e| e.to_string())?;
    SerializedComponentBatch::new(Arc::new(list), rerun::LineStrips2D::descriptor_strips())
        .partitioned(row_lens.iter().copied())
        .map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The same arrays as the archetypes' own builders make.
    #[test]
    fn columns_equal_the_archetypes_serialization() {
        let strip_a = vec![[0.0f32, 0.0], [0.5, -1.0]];
        let strip_b = vec![[1.0f32, 2.0], [3.0, 4.0], [5.0, 6.0]];
        let sdk = rerun::LineStrips2D::new([strip_a.clone(), strip_b.clone(), Vec::new()])
            .columns([2, 1])
            .unwrap()
            .next()
            .unwrap();
        let flat: Vec<f32> = strip_a.iter().chain(&strip_b).flatten().copied().collect();
        let ours = strips(flat, &[2, 3, 0], &[2, 1]).unwrap();
        assert_eq!(ours.descriptor, sdk.descriptor);
        assert_eq!(&ours.list_array, &sdk.list_array);

        let t = [[1.0f32, 2.0, 0.0], [3.0, -4.0, 0.0]];
        let m = [
            [1.0f32, 2.0, 0.0, 3.0, 4.0, 0.0, 0.0, 0.0, 1.0],
            [5.0, 6.0, 0.0, 7.0, 8.0, 0.0, 0.0, 0.0, 1.0],
        ];
        let sdk: Vec<SerializedComponentColumn> = rerun::Transform3D::update_fields()
            .with_many_translation(t)
            .with_many_mat3x3(m.map(re_sdk_types::datatypes::Mat3x3))
            .columns_of_unit_batches()
            .unwrap()
            .collect();
        let ours = [
            translations(t.iter().flatten().copied().collect()).unwrap(),
            matrices(m.iter().flatten().copied().collect()).unwrap(),
        ];
        assert_eq!(sdk.len(), 2);
        for o in &ours {
            let s = sdk.iter().find(|s| s.descriptor == o.descriptor).unwrap();
            assert_eq!(&o.list_array, &s.list_array);
        }
        let v = vec![1.0, f64::NAN, -2.5, 3.0, 4.0, 5.0];
        let sdk = rerun::Scalars::new(v.clone())
            .columns([3, 3])
            .unwrap()
            .next()
            .unwrap();
        let ours = scalars(v, 3, 2).unwrap();
        assert_eq!(ours.descriptor, sdk.descriptor);
        // Arrow's equality treats NaN as a value (bitwise), as the file does.
        assert_eq!(&ours.list_array, &sdk.list_array);
        let pts = [[0.5f32, 1.0], [2.0, -3.0], [4.0, 5.0]];
        let sdk = rerun::Points2D::new(pts)
            .columns([1, 2])
            .unwrap()
            .find(|c| c.descriptor == rerun::Points2D::descriptor_positions())
            .unwrap();
        let ours = positions(pts.iter().flatten().copied().collect(), &[1, 2]).unwrap();
        assert_eq!(&ours.list_array, &sdk.list_array);
    }
}
