//! How the cost of one EKF and one UKF step (predict + update, every angle
//! measured) grows with the number of states n, on a chain of n/2 coupled
//! pendulums, with two backends: nalgebra fixed-size matrices (n known at compile
//! time, no allocation) and faer dynamic matrices (n at run time). The fitted
//! exponents are computed by `benches/report.py`.

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use estlab_estimators::{Ekf, Estimator, JacobianSource, Ukf, UkfParams};
use estlab_model::{ChainDynamics, PendulumChain, PendulumParams};
use faer::linalg::solvers::Solve;
use faer::{Mat, Side};
use nalgebra::{SMatrix, SVector};
use std::hint::black_box;

const DT: f64 = 0.02;
const K: f64 = 2.0;
const Q: f64 = 1e-4;
const R: f64 = 0.0036;

fn dynamics() -> ChainDynamics {
    ChainDynamics {
        params: PendulumParams::default(),
        coupling: K,
        dt: DT,
    }
}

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

type ChainEkf<const N: usize, const M: usize> = Ekf<PendulumChain<N, M>, N, M>;
type ChainUkf<const N: usize, const M: usize> = Ukf<PendulumChain<N, M>, N, M>;

/// The nalgebra EKF and UKF on the chain of N/2 pendulums, from the same prior
/// and noise as the faer filters.
fn nalgebra_filters<const N: usize, const M: usize>() -> (ChainEkf<N, M>, ChainUkf<N, M>) {
    let chain = PendulumChain::<N, M>::new(PendulumParams::default(), K, DT).expect("N = 2M");
    let x0 = SVector::<f64, N>::from_column_slice(&initial_state(N));
    let p0 = SMatrix::<f64, N, N>::identity() * 0.01;
    let q = SMatrix::<f64, N, N>::identity() * Q;
    let r = SMatrix::<f64, M, M>::identity() * R;
    let ekf = Ekf::new("ekf", chain, JacobianSource::Analytic, q, r, x0, p0).expect("valid prior");
    let ukf = Ukf::new(
        chain,
        UkfParams {
            alpha: 1.0,
            beta: 2.0,
            kappa: Some(0.0),
        },
        q,
        r,
        x0,
        p0,
    )
    .expect("valid prior");
    (ekf, ukf)
}

fn bench_nalgebra<const N: usize, const M: usize>(
    c: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
) {
    let (mut ekf, mut ukf) = nalgebra_filters::<N, M>();
    let zs: Vec<SVector<f64, M>> = measurements(M, 64)
        .iter()
        .map(|z| SVector::<f64, M>::from_column_slice(z))
        .collect();
    let mut k = 0;
    c.bench_with_input(BenchmarkId::new("ekf-nalgebra", N), &N, |b, _| {
        b.iter(|| {
            k = (k + 1) % zs.len();
            ekf.predict(&nalgebra::Vector1::new(black_box(0.1))).ok();
            ekf.update(black_box(&zs[k])).ok();
        })
    });
    let mut k = 0;
    c.bench_with_input(BenchmarkId::new("ukf-nalgebra", N), &N, |b, _| {
        b.iter(|| {
            k = (k + 1) % zs.len();
            ukf.predict(&nalgebra::Vector1::new(black_box(0.1))).ok();
            ukf.update(black_box(&zs[k])).ok();
        })
    });
}

/// A dynamic-size EKF on faer: the same equations as `estlab_estimators::Ekf`
/// (Joseph form, symmetrised), with `n` chosen at run time.
struct FaerEkf {
    f: ChainDynamics,
    x: Vec<f64>,
    p: Mat<f64>,
    q: Mat<f64>,
    r: Mat<f64>,
}

impl FaerEkf {
    fn new(n: usize) -> Self {
        let m = n / 2;
        Self {
            f: dynamics(),
            x: initial_state(n),
            p: Mat::<f64>::identity(n, n) * faer::Scale(0.01),
            q: Mat::<f64>::identity(n, n) * faer::Scale(Q),
            r: Mat::<f64>::identity(m, m) * faer::Scale(R),
        }
    }

    fn predict(&mut self, u: f64) {
        let n = self.x.len();
        let mut jac = Mat::<f64>::zeros(n, n);
        self.f.jacobian(&self.x, |i, j, v| jac[(i, j)] = v);
        let mut next = vec![0.0; n];
        self.f.transition(&self.x, u, &mut next);
        self.x = next;
        let p = &jac * &self.p * jac.transpose() + &self.q;
        self.p = symmetrise(&p);
    }

    fn update(&mut self, z: &[f64]) -> Option<()> {
        let (n, m) = (self.x.len(), z.len());
        // H selects the angles: H·P and H·P·Hᵀ are row/column selections.
        let hp = Mat::<f64>::from_fn(m, n, |i, j| self.p[(2 * i, j)]);
        let s = Mat::<f64>::from_fn(m, m, |i, j| hp[(i, 2 * j)]) + &self.r;
        let llt = s.llt(Side::Lower).ok()?;
        let gain = llt.solve(&hp).transpose().to_owned(); // K = P Hᵀ S⁻¹ = (S⁻¹ H P)ᵀ
        let nu = Mat::<f64>::from_fn(m, 1, |i, _| z[i] - self.x[2 * i]);
        let dx = &gain * &nu;
        for i in 0..n {
            self.x[i] += dx[(i, 0)];
        }
        let mut i_kh = Mat::<f64>::identity(n, n);
        for i in 0..n {
            for j in 0..m {
                i_kh[(i, 2 * j)] -= gain[(i, j)];
            }
        }
        let p = &i_kh * &self.p * i_kh.transpose() + &gain * &self.r * gain.transpose();
        self.p = symmetrise(&p);
        Some(())
    }
}

fn symmetrise(p: &Mat<f64>) -> Mat<f64> {
    let n = p.nrows();
    Mat::<f64>::from_fn(n, n, |i, j| 0.5 * (p[(i, j)] + p[(j, i)]))
}

/// A dynamic-size UKF on faer (Merwe points, α = 1, β = 2, κ = 0), the same
/// equations as `estlab_estimators::Ukf`.
struct FaerUkf {
    e: FaerEkf,
}

impl FaerUkf {
    fn sigma(&self) -> Option<(Mat<f64>, f64, f64, f64)> {
        let n = self.e.x.len() as f64;
        let (alpha, beta, kappa) = (1.0, 2.0, 0.0);
        let lambda = alpha * alpha * (n + kappa) - n;
        let scaled = &self.e.p * faer::Scale(n + lambda);
        let l = scaled.llt(Side::Lower).ok()?.L().to_owned();
        let w0m = lambda / (n + lambda);
        Some((
            l,
            w0m,
            w0m + 1.0 - alpha * alpha + beta,
            1.0 / (2.0 * (n + lambda)),
        ))
    }

    fn predict(&mut self, u: f64) -> Option<()> {
        let n = self.e.x.len();
        let (l, w0m, w0c, wi) = self.sigma()?;
        let mut ys = Mat::<f64>::zeros(n, 2 * n + 1);
        let mut pt = self.e.x.clone();
        let mut out = vec![0.0; n];
        for s in 0..=2 * n {
            for i in 0..n {
                pt[i] = self.e.x[i]
                    + match s {
                        0 => 0.0,
                        s if s <= n => l[(i, s - 1)],
                        s => -l[(i, s - n - 1)],
                    };
            }
            self.e.f.transition(&pt, u, &mut out);
            for i in 0..n {
                ys[(i, s)] = out[i];
            }
        }
        let mean: Vec<f64> = (0..n)
            .map(|i| w0m * ys[(i, 0)] + wi * (1..=2 * n).map(|s| ys[(i, s)]).sum::<f64>())
            .collect();
        let d = Mat::<f64>::from_fn(n, 2 * n + 1, |i, s| ys[(i, s)] - mean[i]);
        let w = Mat::<f64>::from_fn(2 * n + 1, 2 * n + 1, |a, b| {
            if a == b {
                if a == 0 { w0c } else { wi }
            } else {
                0.0
            }
        });
        let p = &d * &w * d.transpose() + &self.e.q;
        self.e.x = mean;
        self.e.p = symmetrise(&p);
        Some(())
    }

    fn update(&mut self, z: &[f64]) -> Option<()> {
        let (n, m) = (self.e.x.len(), z.len());
        let (l, _w0m, w0c, wi) = self.sigma()?;
        // h(χ) = angles: the points' offsets in the angle rows.
        let dx = Mat::<f64>::from_fn(n, 2 * n + 1, |i, s| match s {
            0 => 0.0,
            s if s <= n => l[(i, s - 1)],
            s => -l[(i, s - n - 1)],
        });
        // Σ Wm = 1 and χ_0 − x = 0, so ẑ_j = x_{2j} + Wi·Σ_s dx_{2j,s}.
        let zhat: Vec<f64> = (0..m)
            .map(|j| self.e.x[2 * j] + wi * (1..=2 * n).map(|s| dx[(2 * j, s)]).sum::<f64>())
            .collect();
        let dz = Mat::<f64>::from_fn(m, 2 * n + 1, |j, s| {
            self.e.x[2 * j] + dx[(2 * j, s)] - zhat[j]
        });
        let w = Mat::<f64>::from_fn(2 * n + 1, 2 * n + 1, |a, b| {
            if a == b {
                if a == 0 { w0c } else { wi }
            } else {
                0.0
            }
        });
        let s = &dz * &w * dz.transpose() + &self.e.r;
        let pxz = &dx * &w * dz.transpose();
        let llt = s.llt(Side::Lower).ok()?;
        let gain = llt.solve(pxz.transpose()).transpose().to_owned();
        let nu = Mat::<f64>::from_fn(m, 1, |j, _| z[j] - zhat[j]);
        let delta = &gain * &nu;
        for i in 0..n {
            self.e.x[i] += delta[(i, 0)];
        }
        let p = &self.e.p - &gain * &s * gain.transpose();
        self.e.p = symmetrise(&p);
        Some(())
    }
}

fn bench_faer(c: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>, n: usize) {
    let zs = measurements(n / 2, 64);
    let mut ekf = FaerEkf::new(n);
    let mut k = 0;
    c.bench_with_input(BenchmarkId::new("ekf-faer", n), &n, |b, _| {
        b.iter(|| {
            k = (k + 1) % zs.len();
            ekf.predict(black_box(0.1));
            ekf.update(black_box(&zs[k]));
        })
    });
    let mut ukf = FaerUkf { e: FaerEkf::new(n) };
    let mut k = 0;
    c.bench_with_input(BenchmarkId::new("ukf-faer", n), &n, |b, _| {
        b.iter(|| {
            k = (k + 1) % zs.len();
            ukf.predict(black_box(0.1));
            ukf.update(black_box(&zs[k]));
        })
    });
}

/// The faer filters must compute what the nalgebra ones compute.
fn check_backends() {
    const N: usize = 8;
    const M: usize = 4;
    let (mut ekf, mut ukf) = nalgebra_filters::<N, M>();
    let (mut fe, mut fu) = (FaerEkf::new(N), FaerUkf { e: FaerEkf::new(N) });
    for z in measurements(M, 20) {
        ekf.predict(&nalgebra::Vector1::new(0.1)).ok();
        ekf.update(&SVector::<f64, M>::from_column_slice(&z)).ok();
        ukf.predict(&nalgebra::Vector1::new(0.1)).ok();
        ukf.update(&SVector::<f64, M>::from_column_slice(&z)).ok();
        fe.predict(0.1);
        fe.update(&z);
        fu.predict(0.1);
        fu.update(&z);
    }
    for (name, est, f) in [
        ("ekf", ekf.covariance(), &fe),
        ("ukf", ukf.covariance(), &fu.e),
    ] {
        for i in 0..N {
            for j in 0..N {
                let d = (est[(i, j)] - f.p[(i, j)]).abs();
                assert!(
                    d < 1e-10,
                    "{name}: faer and nalgebra covariances differ at ({i}, {j}) by {d:e}"
                );
            }
        }
    }
}

fn scaling(c: &mut Criterion) {
    faer::set_global_parallelism(faer::Par::Seq);
    check_backends();
    let mut g = c.benchmark_group("scaling");
    g.sample_size(30);
    bench_nalgebra::<2, 1>(&mut g);
    bench_nalgebra::<4, 2>(&mut g);
    bench_nalgebra::<8, 4>(&mut g);
    bench_nalgebra::<16, 8>(&mut g);
    bench_nalgebra::<32, 16>(&mut g);
    bench_nalgebra::<64, 32>(&mut g);
    for n in [2, 4, 8, 16, 32, 64] {
        bench_faer(&mut g, n);
    }
    g.finish();
}

criterion_group!(benches, scaling);
criterion_main!(benches);
