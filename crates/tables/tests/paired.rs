//! `paired.csv` against a second computation: the per-run metrics of
//! `metrics.parquet`, read back with polars, joined on (scenario, run) between
//! each estimator and the baseline, and reduced to a mean difference with a
//! Student-t 95 % interval whose quantile is computed here from the t
//! distribution's closed form (not by `statrs`, which the tables use). Two
//! estimators diverge in chosen runs, one of them the baseline, so the pairs
//! must leave out every run where either side diverged.

use estlab_estimators::registry::Boxed;
use estlab_estimators::{
    BuildContext, Ekf, Estimator, EstimatorDef, EstimatorError, Innovation, JacobianSource,
    ParamError, ParamReader, Stage,
};
use estlab_model::Model;
use estlab_sim::registry::Registry;
use estlab_sim::{config, simulate_run};
use estlab_tables::collect::Collector;
use estlab_tables::summary;
use nalgebra::{SMatrix, SVector};
use polars_core::prelude::*;
use polars_io::prelude::*;
use std::collections::BTreeMap;

/// An analytic EKF that fails its predict at step 150 (t = 3 s) in the runs
/// whose seed is `DIVISOR·k + REMAINDER`, and is the EKF otherwise.
struct Flaky<const N: usize, const M: usize, const U: usize> {
    inner: Boxed<N, M, U>,
    name: &'static str,
    fails: bool,
    steps: u32,
}

impl<const N: usize, const M: usize, const U: usize> Estimator<N, M, U> for Flaky<N, M, U> {
    fn name(&self) -> &str {
        self.name
    }
    fn predict(&mut self, u: &SVector<f64, U>) -> Result<(), EstimatorError> {
        self.steps += 1;
        if self.fails && self.steps == 150 {
            return Err(EstimatorError::NotPositiveDefinite {
                stage: Stage::Predict,
                what: "covariance",
            });
        }
        self.inner.predict(u)
    }
    fn update_masked(
        &mut self,
        z: &SVector<f64, M>,
        present: &[bool; M],
    ) -> Result<Innovation<M>, EstimatorError> {
        self.inner.update_masked(z, present)
    }
    fn state(&self) -> SVector<f64, N> {
        self.inner.state()
    }
    fn covariance(&self) -> SMatrix<f64, N, N> {
        self.inner.covariance()
    }
    fn last_innovation(&self) -> Option<Innovation<M>> {
        self.inner.last_innovation()
    }
}

struct FlakyDef<const DIVISOR: u64, const REMAINDER: u64>;

macro_rules! flaky {
    ($name:literal, $d:literal, $r:literal) => {
        impl EstimatorDef for FlakyDef<$d, $r> {
            const NAME: &'static str = $name;
            const SUMMARY: &'static str = "test: an EKF that diverges in chosen runs";
            const PARAMS: &'static [&'static str] = &[];
            const MODEL_BASED: bool = true;
            type Params = ();
            fn parse(_: &mut ParamReader<'_>, _: usize) -> Result<(), ParamError> {
                Ok(())
            }
            fn build<Mdl, const N: usize, const M: usize, const U: usize>(
                _: &(),
                ctx: &BuildContext<'_, Mdl, N, M, U>,
            ) -> Result<Boxed<N, M, U>, EstimatorError>
            where
                Mdl: Model<N, M, U> + Clone + 'static,
            {
                Ok(Box::new(Flaky {
                    inner: Box::new(Ekf::new(
                        $name,
                        ctx.model.clone(),
                        JacobianSource::Analytic,
                        ctx.q,
                        ctx.r,
                        ctx.prior_mean,
                        ctx.prior_cov,
                    )?),
                    name: $name,
                    fails: ctx.seed % $d == $r,
                    steps: 0,
                }))
            }
        }
    };
}
flaky!("flaky-thirds", 3, 0);
flaky!("flaky-quarters", 4, 1);

/// Seeds 100..=111. The baseline diverges in 102, 105, 108 and 111, the other
/// flaky EKF in 101, 105 and 109.
const FILE: &str = r#"
description: paired differences with divergences
runs: 12
seed: 100
duration_s: 8.0
estimators: [ekf-analytic, flaky-thirds, ukf, naive-diff, flaky-quarters]
baseline: flaky-thirds
scenarios:
  - name: kick
    events:
      - kick: { t: 4.0, delta_omega: 2.2 }
  - name: quiet
"#;

/// `P(|T| ≤ t)` for Student's t with `nu` degrees of freedom, in closed form
/// (Abramowitz & Stegun 26.7.3 and 26.7.4, θ = atan(t/√ν)).
fn t_two_sided(t: f64, nu: u32) -> f64 {
    let theta = (t / f64::from(nu).sqrt()).atan();
    let (s, c) = theta.sin_cos();
    if nu % 2 == 1 {
        // (2/π)(θ + sin θ (cos θ + (2/3)cos³θ + … + (2·4…(ν−3))/(3·5…(ν−2)) cos^(ν−2)θ))
        let mut sum = 0.0;
        if nu >= 3 {
            let mut term = c;
            sum = term;
            let mut k = 3;
            while k < nu {
                term *= f64::from(k - 1) / f64::from(k) * c * c;
                sum += term;
                k += 2;
            }
        }
        2.0 / std::f64::consts::PI * (theta + s * sum)
    } else {
        // sin θ (1 + (1/2)cos²θ + … + (1·3…(ν−3))/(2·4…(ν−2)) cos^(ν−2)θ)
        let (mut term, mut sum) = (1.0, 1.0);
        let mut k = 2;
        while k < nu {
            term *= f64::from(k - 1) / f64::from(k) * c * c;
            sum += term;
            k += 2;
        }
        s * sum
    }
}

/// The two-sided 95 % quantile `t_ν(0.975)`, by bisection.
fn t975(nu: u32) -> f64 {
    let (mut lo, mut hi) = (0.0, 1e3);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if t_two_sided(mid, nu) < 0.95 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[test]
fn the_t_quantile_matches_the_printed_tables() {
    // Student's t table, 97.5 % column.
    for (nu, t) in [
        (1, 12.7062),
        (2, 4.3027),
        (3, 3.1824),
        (5, 2.5706),
        (6, 2.4469),
        (7, 2.3646),
        (10, 2.2281),
        (11, 2.2010),
        (30, 2.0423),
    ] {
        assert!((t975(nu) - t).abs() < 1e-4, "t_{nu}(0.975) = {}", t975(nu));
    }
}

fn column(df: &DataFrame, name: &str) -> Vec<Option<f64>> {
    df.column(name)
        .unwrap_or_else(|e| panic!("{name}: {e}"))
        .cast(&DataType::Float64)
        .unwrap()
        .f64()
        .unwrap()
        .iter()
        .map(|v| v.filter(|v| v.is_finite()))
        .collect()
}

fn strings(df: &DataFrame, name: &str) -> Vec<String> {
    df.column(name)
        .unwrap()
        .str()
        .unwrap()
        .iter()
        .map(|v| v.unwrap_or("").to_string())
        .collect()
}

/// Equal as numbers to `tol` relative to `scale`, or both missing.
fn same(what: &str, a: Option<f64>, b: Option<f64>, scale: f64) {
    match (a, b) {
        (None, None) => {}
        (Some(x), Some(y)) => assert!(
            (x - y).abs() <= 1e-9 * scale.abs().max(1e-12),
            "{what}: paired.csv {x} vs independent {y}"
        ),
        _ => panic!("{what}: paired.csv {a:?} vs independent {b:?}"),
    }
}

#[test]
fn paired_csv_equals_an_independent_join_on_run_with_t_intervals() {
    let registry = Registry::builtin()
        .with::<FlakyDef<3, 0>>()
        .with::<FlakyDef<4, 1>>();
    let exp = config::parse("paired", FILE, &registry).unwrap_or_else(|p| panic!("{p:?}"));
    let mut c = Collector::new(&exp);
    for run in 0..exp.runs {
        c.add(&exp, &simulate_run(&exp, run));
    }
    let t = summary::tables(&exp, &c);
    let dir = std::env::temp_dir().join(format!("estlab-paired-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (mp, pp) = (dir.join("metrics.parquet"), dir.join("paired.csv"));
    summary::write_parquet(&mut summary::metrics_frame(&exp, &c).unwrap(), &mp).unwrap();
    summary::write_csv(&mut summary::paired_frame(&t).unwrap(), &pp).unwrap();
    let metrics = ParquetReader::new(std::fs::File::open(&mp).unwrap())
        .finish()
        .unwrap();
    let paired = CsvReadOptions::default()
        .with_has_header(true)
        .try_into_reader_with_file_path(Some(pp.clone()))
        .unwrap()
        .finish()
        .unwrap();
    let _ = std::fs::remove_dir_all(&dir);

    // The divergences are where they were put, in both scenarios.
    let (est, status, seed) = (
        strings(&metrics, "estimator"),
        strings(&metrics, "status"),
        column(&metrics, "seed"),
    );
    let diverged = |label: &str| -> Vec<u64> {
        let mut v: Vec<u64> = (0..metrics.height())
            .filter(|&i| est[i] == label && status[i] != "completed")
            .map(|i| seed[i].unwrap() as u64)
            .collect();
        v.sort_unstable();
        v
    };
    assert_eq!(
        diverged("flaky-thirds"),
        [102, 102, 105, 105, 108, 108, 111, 111]
    );
    assert_eq!(diverged("flaky-quarters"), [101, 101, 105, 105, 109, 109]);

    // One row per (scenario, estimator other than the baseline, metric).
    let metric_names = [
        "rmse_theta",
        "rmse_omega",
        "rmse_omega_post",
        "peak_omega_error",
        "recovery_time",
        "mean_nees",
    ];
    assert_eq!(paired.height(), 2 * 4 * metric_names.len(), "{paired}");
    assert!(
        strings(&paired, "baseline")
            .iter()
            .all(|b| b == "flaky-thirds")
    );

    // The join: the estimator's completed rows and the baseline's, stacked with
    // the value in `x` or `y` and a 1 in `nx` or `ny`, summed per (scenario,
    // run). A group with nx = ny = 1 is a pair; x − y its difference. (An inner
    // join as a group-by: estlab builds polars-core's eager group-by, not
    // polars-ops' joins.)
    let completed = metrics
        .filter(
            &metrics
                .column("status")
                .unwrap()
                .str()
                .unwrap()
                .equal("completed"),
        )
        .unwrap();
    let (c_est, c_sc, c_run) = (
        strings(&completed, "estimator"),
        strings(&completed, "scenario"),
        column(&completed, "run"),
    );
    let (sc_col, est_col, metric_col) = (
        strings(&paired, "scenario"),
        strings(&paired, "estimator"),
        strings(&paired, "metric"),
    );
    let csv: BTreeMap<&str, Vec<Option<f64>>> = [
        "pairs",
        "baseline_mean",
        "diff_mean",
        "diff_ci_lo",
        "diff_ci_hi",
        "relative",
    ]
    .into_iter()
    .map(|n| (n, column(&paired, n)))
    .collect();
    let significant: Vec<Option<bool>> = paired
        .column("significant")
        .unwrap()
        .bool()
        .unwrap()
        .iter()
        .collect();
    let mut checked = BTreeMap::new();
    for i in 0..paired.height() {
        let (sc, e, m) = (&sc_col[i], &est_col[i], metric_col[i].as_str());
        assert!(metric_names.contains(&m), "{m}");
        let values = column(&completed, m);
        let keep: Vec<usize> = (0..completed.height())
            .filter(|&j| {
                &c_sc[j] == sc
                    && (c_est[j] == *e || c_est[j] == "flaky-thirds")
                    && values[j].is_some()
            })
            .collect();
        let mine = |j: usize| c_est[j] == *e;
        let col = |name: &str, pick: &dyn Fn(usize) -> f64| {
            Column::new(
                name.into(),
                keep.iter().map(|&j| pick(j)).collect::<Vec<_>>(),
            )
        };
        let stacked = DataFrame::new_infer_height(vec![
            Column::new(
                "scenario".into(),
                keep.iter().map(|&j| c_sc[j].as_str()).collect::<Vec<_>>(),
            ),
            Column::new(
                "run".into(),
                keep.iter().map(|&j| c_run[j]).collect::<Vec<_>>(),
            ),
            col("x", &|j| if mine(j) { values[j].unwrap() } else { 0.0 }),
            col("y", &|j| if mine(j) { 0.0 } else { values[j].unwrap() }),
            col("nx", &|j| if mine(j) { 1.0 } else { 0.0 }),
            col("ny", &|j| if mine(j) { 0.0 } else { 1.0 }),
        ])
        .unwrap();
        #[allow(deprecated)]
        let joined = stacked
            .group_by_stable(["scenario", "run"])
            .unwrap()
            .select(["x", "y", "nx", "ny"])
            .sum()
            .unwrap();
        let (x, y, nx, ny) = (
            column(&joined, "x_sum"),
            column(&joined, "y_sum"),
            column(&joined, "nx_sum"),
            column(&joined, "ny_sum"),
        );
        let pairs: Vec<(f64, f64)> = (0..joined.height())
            .filter(|&k| nx[k] == Some(1.0) && ny[k] == Some(1.0))
            .map(|k| (x[k].unwrap() - y[k].unwrap(), y[k].unwrap()))
            .collect();
        let n = pairs.len();
        let mean = |v: &mut dyn Iterator<Item = f64>| v.sum::<f64>() / n as f64;
        let d = (n > 0).then(|| mean(&mut pairs.iter().map(|p| p.0)));
        let base = (n > 0).then(|| mean(&mut pairs.iter().map(|p| p.1)));
        let half = (n > 1).then(|| {
            let d = d.unwrap();
            let var = pairs.iter().map(|p| (p.0 - d).powi(2)).sum::<f64>() / (n - 1) as f64;
            t975(n as u32 - 1) * (var / n as f64).sqrt()
        });
        let scale = d.unwrap_or(0.0).abs() + half.unwrap_or(0.0) + base.unwrap_or(0.0).abs();
        let what = |col: &str| format!("{sc}/{e}/{m} {col}");
        same(&what("pairs"), csv["pairs"][i], Some(n as f64), 1.0);
        same(&what("baseline_mean"), csv["baseline_mean"][i], base, scale);
        same(&what("diff_mean"), csv["diff_mean"][i], d, scale);
        let (lo, hi) = (
            d.zip(half).map(|(d, h)| d - h),
            d.zip(half).map(|(d, h)| d + h),
        );
        same(&what("diff_ci_lo"), csv["diff_ci_lo"][i], lo, scale);
        same(&what("diff_ci_hi"), csv["diff_ci_hi"][i], hi, scale);
        let rel = d.zip(base).map(|(d, b)| d / b).filter(|r| r.is_finite());
        same(
            &what("relative"),
            csv["relative"][i],
            rel,
            rel.map_or(1.0, f64::abs),
        );
        let sig = lo.zip(hi).is_some_and(|(lo, hi)| lo > 0.0 || hi < 0.0);
        assert_eq!(significant[i], Some(sig), "{}", what("significant"));
        checked.insert((sc.clone(), e.clone(), m.to_string()), n);
    }
    // Every run where either side diverged is left out of the pairs: 8 runs
    // against the baseline alone, 6 with the other flaky EKF (105 is in both).
    for sc in ["kick", "quiet"] {
        for (e, n) in [
            ("ekf-analytic", 8),
            ("ukf", 8),
            ("naive-diff", 8),
            ("flaky-quarters", 6),
        ] {
            let key = (sc.to_string(), e.to_string(), "rmse_omega".to_string());
            assert_eq!(checked.get(&key), Some(&n), "{key:?}");
        }
    }
}
