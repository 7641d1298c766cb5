//! Cost of one filter step for each estimator on the pendulum: predict alone,
//! update alone, and a full 50 Hz cycle (five predicts and one update), against
//! hand-unrolled scalar implementations of the same EKF and UKF steps (the floor).

mod common;

use criterion::{BatchSize, Criterion, Throughput, criterion_group, criterion_main};
use estlab_estimators::Estimator;
use estlab_model::white_accel_q;
use estlab_sim::registry::BuildContext;
use nalgebra::Vector1;
use std::hint::black_box;

const DT: f64 = 0.02;
const R: f64 = 0.0036;

fn build(name: &str) -> Box<dyn Estimator<2, 1>> {
    let exp = common::kick();
    let spec = exp
        .estimators
        .iter()
        .find(|e| e.label == name)
        .expect("estimator in kick.yaml");
    let ctx = BuildContext {
        model: estlab_model::Pendulum::new(exp.plant, exp.dt),
        q: white_accel_q(exp.q, exp.dt) * spec.q_scale,
        r: exp.sigma_z * exp.sigma_z,
        prior: &exp.scenarios[0].prior,
        params: &spec.kind.params,
    };
    spec.kind.build(&ctx).expect("estimator builds")
}

/// The EKF step written out in scalars: the floor `ekf-analytic` is measured against.
#[derive(Clone, Copy)]
struct ScalarEkf {
    x0: f64,
    x1: f64,
    p00: f64,
    p01: f64,
    p11: f64,
    q00: f64,
    q01: f64,
    q11: f64,
}

impl ScalarEkf {
    fn new() -> Self {
        let q = white_accel_q(0.05 * 4.0, DT);
        Self {
            x0: 0.1,
            x1: 0.0,
            p00: 0.01,
            p01: 0.0,
            p11: 0.25,
            q00: q[(0, 0)],
            q01: q[(0, 1)],
            q11: q[(1, 1)],
        }
    }
    #[inline]
    fn predict(&mut self, u: f64) {
        let (g_l, b) = (9.81, 0.1);
        let f10 = g_l * self.x0.cos() * DT;
        let f11 = 1.0 - b * DT;
        let x0 = self.x0 + self.x1 * DT;
        let x1 = self.x1 + (g_l * self.x0.sin() - b * self.x1 + u) * DT;
        // P' = F P Fᵀ + Q with F = [[1, dt], [f10, f11]]
        let a00 = self.p00 + DT * self.p01;
        let a01 = self.p01 + DT * self.p11;
        let a10 = f10 * self.p00 + f11 * self.p01;
        let a11 = f10 * self.p01 + f11 * self.p11;
        self.p00 = a00 + a01 * DT + self.q00;
        self.p01 = a00 * f10 + a01 * f11 + self.q01;
        self.p11 = a10 * f10 + a11 * f11 + self.q11;
        self.x0 = x0;
        self.x1 = x1;
    }
    #[inline]
    fn update(&mut self, z: f64) {
        let s = self.p00 + R;
        let (k0, k1) = (self.p00 / s, self.p01 / s);
        let nu = z - self.x0;
        self.x0 += k0 * nu;
        self.x1 += k1 * nu;
        // Joseph form with H = [1, 0]: (I − KH) = [[1 − k0, 0], [−k1, 1]].
        let (m00, m10) = (1.0 - k0, -k1);
        let p00 = m00 * m00 * self.p00 + k0 * k0 * R;
        let p01 = m00 * (m10 * self.p00 + self.p01) + k0 * k1 * R;
        let p11 = m10 * (m10 * self.p00 + self.p01) + (m10 * self.p01 + self.p11) + k1 * k1 * R;
        self.p00 = p00;
        self.p01 = p01;
        self.p11 = p11;
    }
}

/// The UKF step written out in scalars (n = 2, α = 1, β = 2, κ = 1: λ = 1).
#[derive(Clone, Copy)]
struct ScalarUkf {
    e: ScalarEkf,
}

impl ScalarUkf {
    #[inline]
    fn f(x0: f64, x1: f64, u: f64) -> (f64, f64) {
        (x0 + x1 * DT, x1 + (9.81 * x0.sin() - 0.1 * x1 + u) * DT)
    }
    /// Lower Cholesky factor of 3·P.
    #[inline]
    fn spread(&self) -> (f64, f64, f64) {
        let l00 = (3.0 * self.e.p00).sqrt();
        let l10 = 3.0 * self.e.p01 / l00;
        let l11 = (3.0 * self.e.p11 - l10 * l10).sqrt();
        (l00, l10, l11)
    }
    #[inline]
    fn predict(&mut self, u: f64) {
        let (w0m, w0c, wi) = (1.0 / 3.0, 7.0 / 3.0, 1.0 / 6.0);
        let (l00, l10, l11) = self.spread();
        let e = &self.e;
        let pts = [
            Self::f(e.x0, e.x1, u),
            Self::f(e.x0 + l00, e.x1 + l10, u),
            Self::f(e.x0, e.x1 + l11, u),
            Self::f(e.x0 - l00, e.x1 - l10, u),
            Self::f(e.x0, e.x1 - l11, u),
        ];
        let m0 = w0m * pts[0].0 + wi * (pts[1].0 + pts[2].0 + pts[3].0 + pts[4].0);
        let m1 = w0m * pts[0].1 + wi * (pts[1].1 + pts[2].1 + pts[3].1 + pts[4].1);
        let (mut c00, mut c01, mut c11) = (0.0, 0.0, 0.0);
        for (i, p) in pts.iter().enumerate() {
            let w = if i == 0 { w0c } else { wi };
            let (d0, d1) = (p.0 - m0, p.1 - m1);
            c00 += w * d0 * d0;
            c01 += w * d0 * d1;
            c11 += w * d1 * d1;
        }
        self.e.x0 = m0;
        self.e.x1 = m1;
        self.e.p00 = c00 + self.e.q00;
        self.e.p01 = c01 + self.e.q01;
        self.e.p11 = c11 + self.e.q11;
    }
    #[inline]
    fn update(&mut self, z: f64) {
        let (w0m, w0c, wi) = (1.0 / 3.0, 7.0 / 3.0, 1.0 / 6.0);
        let (l00, l10, l11) = self.spread();
        let e = self.e;
        // h(χ) = θ: the points' first components.
        let zs = [e.x0, e.x0 + l00, e.x0, e.x0 - l00, e.x0];
        let dx = [
            (0.0, 0.0),
            (l00, l10),
            (0.0, l11),
            (-l00, -l10),
            (0.0, -l11),
        ];
        let zhat = w0m * zs[0] + wi * (zs[1] + zs[2] + zs[3] + zs[4]);
        let (mut s, mut c0, mut c1) = (R, 0.0, 0.0);
        for i in 0..5 {
            let w = if i == 0 { w0c } else { wi };
            let dz = zs[i] - zhat;
            s += w * dz * dz;
            c0 += w * dx[i].0 * dz;
            c1 += w * dx[i].1 * dz;
        }
        let (k0, k1) = (c0 / s, c1 / s);
        let nu = z - zhat;
        self.e.x0 += k0 * nu;
        self.e.x1 += k1 * nu;
        self.e.p00 -= k0 * k0 * s;
        self.e.p01 -= k0 * k1 * s;
        self.e.p11 -= k1 * k1 * s;
    }
}

/// The floors must compute what the estimators compute, or they are no floor.
fn check_floors(zs: &[f64], us: &[f64]) {
    let (mut ekf, mut ukf) = (build("ekf-analytic"), build("ukf"));
    let (mut fe, mut fu) = (
        ScalarEkf::new(),
        ScalarUkf {
            e: ScalarEkf::new(),
        },
    );
    for k in 0..50 {
        ekf.update(&Vector1::new(zs[k])).ok();
        ukf.update(&Vector1::new(zs[k])).ok();
        fe.update(zs[k]);
        fu.update(zs[k]);
        for s in 0..5 {
            let u = us[5 * k + s];
            ekf.predict(u).ok();
            ukf.predict(u).ok();
            fe.predict(u);
            fu.predict(u);
        }
    }
    for (name, est, f) in [("ekf", &ekf, &fe), ("ukf", &ukf, &fu.e)] {
        let (x, p) = (est.state(), est.covariance());
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs().max(1.0);
        assert!(
            close(x[0], f.x0)
                && close(x[1], f.x1)
                && close(p[(0, 0)], f.p00)
                && close(p[(0, 1)], f.p01)
                && close(p[(1, 1)], f.p11),
            "the scalar {name} floor diverged from the estimator: {x} {p} vs {} {} {} {} {}",
            f.x0,
            f.x1,
            f.p00,
            f.p01,
            f.p11
        );
    }
}

fn step_benchmarks(c: &mut Criterion) {
    let seq = common::recorded_sequence();
    let zs: Vec<f64> = seq.iter().map(|s| s.0).filter(|z| z.is_finite()).collect();
    let us: Vec<f64> = seq.iter().map(|s| s.1).collect();
    check_floors(&zs, &us);
    let mut group = c.benchmark_group("step");
    for name in ["ekf-analytic", "ekf-fd", "ukf", "naive-diff"] {
        let mut est = build(name);
        let mut i = 0usize;
        group.bench_function(format!("{name}/predict"), |b| {
            b.iter(|| {
                i = (i + 1) % us.len();
                est.predict(black_box(us[i])).ok();
            })
        });
        // Updates from a fresh prediction each time, so P does not collapse.
        let mut j = 0usize;
        group.bench_function(format!("{name}/update"), |b| {
            b.iter_batched_ref(
                || {
                    let mut e = build(name);
                    e.predict(0.0).ok();
                    e
                },
                |e| {
                    j = (j + 1) % zs.len();
                    black_box(e.update(&Vector1::new(black_box(zs[j]))).ok());
                },
                BatchSize::SmallInput,
            )
        });
        group.throughput(Throughput::Elements(5));
        let mut est = build(name);
        let mut k = 0usize;
        group.bench_function(format!("{name}/cycle"), |b| {
            b.iter(|| {
                k = (k + 1) % zs.len();
                est.update(&Vector1::new(black_box(zs[k]))).ok();
                for s in 0..5 {
                    est.predict(black_box(us[(5 * k + s) % us.len()])).ok();
                }
            })
        });
        group.throughput(Throughput::Elements(1));
    }
    let mut ekf = ScalarEkf::new();
    let mut i = 0usize;
    group.bench_function("floor-ekf/predict", |b| {
        b.iter(|| {
            i = (i + 1) % us.len();
            ekf.predict(black_box(us[i]));
        })
    });
    let mut j = 0usize;
    group.bench_function("floor-ekf/update", |b| {
        b.iter_batched_ref(
            || {
                let mut e = ScalarEkf::new();
                e.predict(0.0);
                e
            },
            |e| {
                j = (j + 1) % zs.len();
                e.update(black_box(zs[j]));
                black_box(e.p00);
            },
            BatchSize::SmallInput,
        )
    });
    group.throughput(Throughput::Elements(5));
    let mut ekf = ScalarEkf::new();
    let mut k = 0usize;
    group.bench_function("floor-ekf/cycle", |b| {
        b.iter(|| {
            k = (k + 1) % zs.len();
            ekf.update(black_box(zs[k]));
            for s in 0..5 {
                ekf.predict(black_box(us[(5 * k + s) % us.len()]));
            }
            black_box(ekf.p00);
        })
    });
    let mut ukf = ScalarUkf {
        e: ScalarEkf::new(),
    };
    let mut k = 0usize;
    group.bench_function("floor-ukf/cycle", |b| {
        b.iter(|| {
            k = (k + 1) % zs.len();
            ukf.update(black_box(zs[k]));
            for s in 0..5 {
                ukf.predict(black_box(us[(5 * k + s) % us.len()]));
            }
            black_box(ukf.e.p00);
        })
    });
    group.throughput(Throughput::Elements(1));
    let mut ukf = ScalarUkf {
        e: ScalarEkf::new(),
    };
    let mut i = 0usize;
    group.bench_function("floor-ukf/predict", |b| {
        b.iter(|| {
            i = (i + 1) % us.len();
            ukf.predict(black_box(us[i]));
        })
    });
    group.finish();
}

criterion_group!(benches, step_benchmarks);
criterion_main!(benches);
