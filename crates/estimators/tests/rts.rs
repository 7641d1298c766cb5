//! The RTS smoother against an independent one: FilterPy 1.4.5's
//! `KalmanFilter.batch_filter` + `rts_smoother` on a fixed linear sequence
//! (`data/fixtures/rts.csv`, made by `python3 tools/fixtures/rts.py`). The
//! filtered and smoothed means and covariances must agree to 1e-9 (relative
//! to max(1, |value|)); the unscented RTS must equal the EKF's on the same
//! linear model (the unscented transform is exact there) to 1e-12.

mod common;
use common::assert_close;
use common::manifest_dir;
use estlab_estimators::{
    Ekf, Estimator, ForwardStep, JacobianSource, Rts, Ukf, UkfParams, rts_smooth,
};
use estlab_model::LinearModel;
use nalgebra::{Matrix1, Matrix2, RowVector2, Vector1, Vector2};

struct Row {
    z: f64,
    filtered: [f64; 5],
    smoothed: [f64; 5],
}

fn fixture() -> Vec<Row> {
    let path = manifest_dir().join("../../data/fixtures/rts.csv");
    let text = std::fs::read_to_string(&path).unwrap();
    text.lines()
        .filter(|l| !l.starts_with('#'))
        .skip(1)
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            Row {
                z: v[1],
                filtered: v[2..7].try_into().unwrap(),
                smoothed: v[7..12].try_into().unwrap(),
            }
        })
        .collect()
}

fn model() -> LinearModel<2, 1> {
    LinearModel {
        a: Matrix2::new(1.0, 0.02, 0.1962, 0.998),
        b: Vector2::zeros(),
        c: RowVector2::new(1.0, 0.0),
        dt: 0.02,
    }
}

fn noise() -> (Matrix2<f64>, Matrix1<f64>, Vector2<f64>, Matrix2<f64>) {
    (
        Matrix2::new(2.6667e-6, 2e-4, 2e-4, 0.02),
        Matrix1::new(0.0036),
        Vector2::new(0.1, 0.0),
        Matrix2::new(0.01, 0.0, 0.0, 0.25),
    )
}

fn numbers(x: &Vector2<f64>, p: &Matrix2<f64>) -> [f64; 5] {
    [x[0], x[1], p[(0, 0)], p[(0, 1)], p[(1, 1)]]
}

/// FilterPy's order: predict, then update, per reading.
fn run(mut f: Box<dyn Estimator<2, 1>>, rows: &[Row]) -> (Vec<[f64; 5]>, Vec<[f64; 5]>) {
    let mut filtered = Vec::new();
    for r in rows {
        f.predict(&Vector1::new(0.0)).unwrap();
        f.update(&Vector1::new(r.z)).unwrap();
        filtered.push(numbers(&f.state(), &f.covariance()));
    }
    let smoothed = f.smoothed().expect("a smoother").unwrap();
    // Entry 0 is the smoothed prior (FilterPy has none).
    let smoothed = smoothed[1..].iter().map(|(x, p)| numbers(x, p)).collect();
    (filtered, smoothed)
}

#[test]
fn rts_ekf_equals_filterpys_rts_smoother() {
    let rows = fixture();
    assert_eq!(rows.len(), 60);
    let (q, r, x0, p0) = noise();
    let ekf = Ekf::new(
        "ekf-analytic",
        model(),
        JacobianSource::Analytic,
        q,
        r,
        x0,
        p0,
    )
    .unwrap();
    let (filtered, smoothed) = run(Box::new(Rts::new("rts-ekf", ekf)), &rows);
    for (k, row) in rows.iter().enumerate() {
        assert_close(
            &filtered[k],
            &row.filtered,
            1e-9,
            &format!("filtered step {k}"),
        );
        assert_close(
            &smoothed[k],
            &row.smoothed,
            1e-9,
            &format!("smoothed step {k}"),
        );
    }
    // The smoother changed something: the first step's smoothed ω differs.
    assert!((rows[0].smoothed[1] - rows[0].filtered[1]).abs() > 0.1);
}

#[test]
fn unscented_rts_equals_the_ekfs_on_a_linear_model() {
    let rows = fixture();
    let (q, r, x0, p0) = noise();
    let ekf = Ekf::new(
        "ekf-analytic",
        model(),
        JacobianSource::Analytic,
        q,
        r,
        x0,
        p0,
    )
    .unwrap();
    let ukf = Ukf::new(model(), UkfParams::default(), q, r, x0, p0).unwrap();
    let (_, a) = run(Box::new(Rts::new("rts-ekf", ekf)), &rows);
    let (_, b) = run(Box::new(Rts::new("rts-ukf", ukf)), &rows);
    for k in 0..rows.len() {
        assert_close(&b[k], &a[k], 1e-12, &format!("step {k}"));
    }
}

#[test]
fn smoothing_never_increases_the_covariance_and_ends_at_the_filter() {
    let rows = fixture();
    let (filtered, smoothed) = {
        let (q, r, x0, p0) = noise();
        let ekf = Ekf::new(
            "ekf-analytic",
            model(),
            JacobianSource::Analytic,
            q,
            r,
            x0,
            p0,
        )
        .unwrap();
        run(Box::new(Rts::new("rts-ekf", ekf)), &rows)
    };
    assert_eq!(smoothed.last(), filtered.last());
    for k in 0..rows.len() {
        let f = Matrix2::new(
            filtered[k][2],
            filtered[k][3],
            filtered[k][3],
            filtered[k][4],
        );
        let s = Matrix2::new(
            smoothed[k][2],
            smoothed[k][3],
            smoothed[k][3],
            smoothed[k][4],
        );
        let d = f - s;
        // P_filtered − P_smoothed ⪰ 0 (2×2: trace and determinant ≥ 0).
        assert!(
            d.trace() >= -1e-15 && d.determinant() >= -1e-18,
            "step {k}: {d}"
        );
    }
    // A step whose prediction is not positive definite is an error, not a panic.
    let bad = ForwardStep {
        x: Vector2::zeros(),
        p: Matrix2::identity(),
        x_next: Vector2::zeros(),
        p_next: Matrix2::zeros(),
        cross: Matrix2::identity(),
    };
    assert!(rts_smooth(&[bad], (Vector2::zeros(), Matrix2::identity())).is_err());
}
