//! How the cost of one EKF and one UKF step (predict + update, every angle
//! measured) grows with the number of states n, on a chain of n/2 coupled
//! pendulums, with two backends: nalgebra fixed-size matrices (`ekf-analytic`,
//! `ukf`) and faer's dense kernels on buffers allocated once (`ekf-faer`,
//! `ukf-faer`, the filters the pipeline runs). That both compute the same is
//! tested in `crates/estimators/tests/faer_backend.rs`. The fitted exponents are
//! computed by `benches/report.py`.

#[macro_use]
mod common;

use criterion::{BenchmarkId, Criterion, criterion_group};
use estlab_estimators::{Ekf, Estimator, FaerEkf, FaerUkf, JacobianSource, Ukf, UkfParams};
use estlab_model::{PendulumChain, PendulumParams};
use nalgebra::{SMatrix, SVector};
use std::hint::black_box;

const DT: f64 = 0.02;
const K: f64 = 2.0;
const Q: f64 = 1e-4;
const R: f64 = 0.0036;

fn initial_state(n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| {
            if i % 2 == 0 {
                0.05 * ((i / 2) as f64 + 1.0).sin()
            } else {
                0.0
            }
        })
        .collect()
}

fn measurements(m: usize, steps: usize) -> Vec<Vec<f64>> {
    (0..steps)
        .map(|k| {
            (0..m)
                .map(|i| 0.05 * ((k * 7 + i * 3) as f64 * 0.01).sin())
                .collect()
        })
        .collect()
}

fn bench_backends<const N: usize, const M: usize>(
    c: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
) {
    let chain = PendulumChain::<N, M>::new(PendulumParams::default(), K, DT).expect("N = 2M");
    let x0 = SVector::<f64, N>::from_column_slice(&initial_state(N));
    let p0 = SMatrix::<f64, N, N>::identity() * 0.01;
    let q = SMatrix::<f64, N, N>::identity() * Q;
    let r = SMatrix::<f64, M, M>::identity() * R;
    let ukf = UkfParams {
        alpha: 1.0,
        beta: 2.0,
        kappa: Some(0.0),
    };
    let filters: Vec<(&str, Box<dyn Estimator<N, M>>)> = vec![
        (
            "ekf-nalgebra",
            Box::new(
                Ekf::new("ekf", chain, JacobianSource::Analytic, q, r, x0, p0).expect("prior"),
            ),
        ),
        (
            "ukf-nalgebra",
            Box::new(Ukf::new(chain, ukf, q, r, x0, p0).expect("prior")),
        ),
        (
            "ekf-faer",
            Box::new(FaerEkf::new(chain, q, r, x0, p0).expect("prior")),
        ),
        (
            "ukf-faer",
            Box::new(FaerUkf::new(chain, ukf, q, r, x0, p0).expect("prior")),
        ),
    ];
    let zs: Vec<SVector<f64, M>> = measurements(M, 64)
        .iter()
        .map(|z| SVector::<f64, M>::from_column_slice(z))
        .collect();
    for (name, mut est) in filters {
        let mut k = 0;
        c.bench_with_input(BenchmarkId::new(name, N), &N, |b, _| {
            b.iter(|| {
                k = (k + 1) % zs.len();
                est.predict(&nalgebra::Vector1::new(black_box(0.1))).ok();
                est.update(black_box(&zs[k])).ok();
            })
        });
    }
}

fn scaling(c: &mut Criterion) {
    let mut g = c.benchmark_group("scaling");
    g.sample_size(30);
    bench_backends::<2, 1>(&mut g);
    bench_backends::<4, 2>(&mut g);
    bench_backends::<8, 4>(&mut g);
    bench_backends::<16, 8>(&mut g);
    bench_backends::<20, 10>(&mut g);
    bench_backends::<32, 16>(&mut g);
    bench_backends::<64, 32>(&mut g);
    g.finish();
}

criterion_group!(benches, scaling);
criterion_main_with_font!(benches);
