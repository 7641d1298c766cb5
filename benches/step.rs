//! Cost of one filter step for each estimator on the pendulum: predict alone,
//! update alone, and a full 50 Hz cycle (five predicts and one update), against
//! hand-unrolled scalar implementations of the same EKF and UKF steps (the floor),
//! and those floors behind `dyn Estimator` (`floor-ekf-dyn`, `floor-ukf-dyn`), which
//! split an estimator's distance from its floor into what the interface costs and
//! what the generic arithmetic and its checks cost.
//!
//! The estimators are kick.yaml's four and those added after them (`imm` with its
//! default two modes, `sr-ukf`, `sr-ckf`, `sr-ekf`), each built with kick.yaml's
//! settings.
//!
//! Predict and update alone start from the filter's own states along the recorded
//! closed-loop run (saved before every step of it), not from wherever repeated
//! calls would take it: a filter that only predicts drifts within thousands of
//! calls to an angle of several radians and a covariance of 10⁶, where the trig
//! functions and the numbers are nothing like a running filter's.

#[macro_use]
mod common;

use criterion::measurement::WallTime;
use criterion::{BatchSize, BenchmarkGroup, Criterion, Throughput, criterion_group};
use estlab_estimators::{
    Ekf, Estimator, FdScheme, Imm, ImmParams, Innovation, JacobianSource, NaiveDiff, SrCkf, SrEkf,
    SrUkf, Ukf, UkfParams,
};
use estlab_model::white_accel_q;
use estlab_sim::plants::pendulum::PendulumModel;
use estlab_sim::plants::{Plant, PlantSpec};
use estlab_sim::{Experiment, Registry, config};
use nalgebra::{Matrix1, Matrix2, Vector1, Vector2};
use std::hint::black_box;

const DT: f64 = 0.02;
const R: f64 = 0.0036;

/// The estimators benchmarked, by registry name: kick.yaml's default four first
/// (so their builds are the ones kick.yaml makes), then those added after them.
const ESTIMATORS: &str = "[ekf-analytic, ekf-fd, ukf, naive-diff, imm, sr-ukf, sr-ckf, sr-ekf]";

/// kick.yaml with `estimators` set to [`ESTIMATORS`].
fn kick() -> Experiment {
    let path = common::manifest_dir().join("experiments/kick.yaml");
    let text = std::fs::read_to_string(path)
        .expect("experiments/kick.yaml")
        .replace("runs: 100", &format!("runs: 1\nestimators: {ESTIMATORS}"));
    config::parse("kick", &text, &Registry::builtin()).unwrap_or_else(|e| panic!("{e:?}"))
}

/// What kick.yaml's estimator `name` is built from, as the runner builds it.
struct BuildContext {
    model: PendulumModel,
    q: Matrix2<f64>,
    r: f64,
    mean: Vector2<f64>,
    cov: Matrix2<f64>,
    params: estlab_estimators::Params,
}

/// Calls `make` with the context of kick.yaml's estimator `name`.
fn with_context<T>(name: &str, make: impl FnOnce(&BuildContext) -> T) -> T {
    let exp = kick();
    let spec = exp
        .estimators
        .iter()
        .find(|e| e.label == name)
        .expect("estimator in kick.yaml");
    let PlantSpec::Pendulum(plant) = &exp.plant else {
        panic!("kick.yaml is a pendulum experiment")
    };
    let prior = &exp.scenarios[0].prior;
    make(&BuildContext {
        model: plant.model(),
        q: plant.q_true() * spec.q_scale,
        r: plant.r()[(0, 0)],
        mean: Vector2::from_column_slice(&prior.mean),
        cov: Matrix2::from_row_slice(&prior.cov),
        params: spec.params.clone(),
    })
}

/// kick.yaml's estimator `name` as the registry builds it.
fn build(name: &str) -> Box<dyn Estimator<2, 1>> {
    let exp = kick();
    let PlantSpec::Pendulum(plant) = &exp.plant else {
        panic!("kick.yaml is a pendulum experiment")
    };
    let e = exp
        .estimators
        .iter()
        .position(|e| e.label == name)
        .expect("estimator in kick.yaml");
    estlab_sim::runner::build_estimator(&exp, plant, 0, e, exp.seed).expect("estimator builds")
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
    /// The update; returns the innovation and its variance `(ν, s)`.
    #[inline]
    fn update(&mut self, z: f64) -> (f64, f64) {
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
        (nu, s)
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
    /// The update; returns the innovation and its variance `(ν, s)`.
    #[inline]
    fn update(&mut self, z: f64) -> (f64, f64) {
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
        (nu, s)
    }
}

/// A floor behind `dyn Estimator`, called and read as the estimators are
/// (`floor-ekf-dyn`, `floor-ukf-dyn`): the floor's arithmetic with the
/// interface's costs (dispatch, the typed results, the innovation returned,
/// the estimate copied out), and none of the generic code's. Its cycle over
/// the floor's is what the interface costs; the estimator's cycle over it is
/// what the generic arithmetic and the checks cost.
trait Floor: Copy + Send {
    fn step_predict(&mut self, u: f64);
    fn step_update(&mut self, z: f64) -> (f64, f64);
    fn numbers(&self) -> [f64; 5];
}

impl Floor for ScalarEkf {
    fn step_predict(&mut self, u: f64) {
        self.predict(u);
    }
    fn step_update(&mut self, z: f64) -> (f64, f64) {
        self.update(z)
    }
    fn numbers(&self) -> [f64; 5] {
        [self.x0, self.x1, self.p00, self.p01, self.p11]
    }
}

impl Floor for ScalarUkf {
    fn step_predict(&mut self, u: f64) {
        self.predict(u);
    }
    fn step_update(&mut self, z: f64) -> (f64, f64) {
        self.update(z)
    }
    fn numbers(&self) -> [f64; 5] {
        Floor::numbers(&self.e)
    }
}

/// A [`Floor`] as an [`Estimator`].
#[derive(Clone, Copy)]
struct DynFloor<F>(F);

impl<F: Floor> Estimator<2, 1> for DynFloor<F> {
    fn name(&self) -> &str {
        "floor"
    }
    fn predict(&mut self, u: &Vector1<f64>) -> Result<(), estlab_estimators::EstimatorError> {
        self.0.step_predict(u[0]);
        Ok(())
    }
    fn update_masked(
        &mut self,
        z: &Vector1<f64>,
        present: &[bool; 1],
    ) -> Result<Innovation<1>, estlab_estimators::EstimatorError> {
        let (nu, s) = self.0.step_update(z[0]);
        Ok(Innovation {
            nu: Vector1::new(nu),
            s: Matrix1::new(s),
            present: *present,
        })
    }
    fn state(&self) -> Vector2<f64> {
        let n = self.0.numbers();
        Vector2::new(n[0], n[1])
    }
    fn covariance(&self) -> Matrix2<f64> {
        let n = self.0.numbers();
        Matrix2::new(n[2], n[3], n[3], n[4])
    }
    fn last_innovation(&self) -> Option<Innovation<1>> {
        None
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
    let mut dyn_floors: [Box<dyn Estimator<2, 1>>; 2] = [
        Box::new(DynFloor(ScalarEkf::new())),
        Box::new(DynFloor(ScalarUkf {
            e: ScalarEkf::new(),
        })),
    ];
    for k in 0..50 {
        for f in &mut dyn_floors {
            f.update(&Vector1::new(zs[k])).ok();
            for s in 0..5 {
                f.predict(&Vector1::new(us[5 * k + s])).ok();
            }
        }
        ekf.update(&Vector1::new(zs[k])).ok();
        ukf.update(&Vector1::new(zs[k])).ok();
        fe.update(zs[k]);
        fu.update(zs[k]);
        for s in 0..5 {
            let u = us[5 * k + s];
            ekf.predict(&nalgebra::Vector1::new(u)).ok();
            ukf.predict(&nalgebra::Vector1::new(u)).ok();
            fe.predict(u);
            fu.predict(u);
        }
    }
    for (name, floor, f) in [("ekf", &dyn_floors[0], &fe), ("ukf", &dyn_floors[1], &fu.e)] {
        let (x, p) = (floor.state(), floor.covariance());
        assert_eq!(
            [x[0], x[1], p[(0, 0)], p[(0, 1)], p[(1, 1)]],
            Floor::numbers(f),
            "the {name} floor behind dyn Estimator computes other numbers than the floor"
        );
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

/// One filter, as the benchmark drives it: a step taken from a saved state (when
/// it is `Clone`), or the loop run continuously.
trait Step {
    fn predict(&mut self, u: f64);
    fn update(&mut self, z: f64);
    /// The state and covariance `[x0, x1, p00, p01, p11]`.
    fn numbers(&self) -> [f64; 5];
    /// Reads the estimate as the runner does once per step, to log it and
    /// hand it to the controller (through `dyn Estimator` for an estimator).
    fn read(&self) {
        black_box(self.numbers());
    }
}

/// An estimator of the crate, held by its concrete (cloneable) type and called
/// through `dyn Estimator` as the runner calls it (`black_box` keeps the call
/// from being devirtualised and inlined).
#[derive(Clone)]
struct Est<E>(E);

impl<E: Estimator<2, 1>> Est<E> {
    #[inline]
    fn dyn_mut(&mut self) -> &mut dyn Estimator<2, 1> {
        black_box(&mut self.0 as &mut dyn Estimator<2, 1>)
    }
}

impl<E: Estimator<2, 1>> Step for Est<E> {
    #[inline]
    fn predict(&mut self, u: f64) {
        black_box(self.dyn_mut().predict(&nalgebra::Vector1::new(u)).is_ok());
    }
    #[inline]
    fn update(&mut self, z: f64) {
        black_box(self.dyn_mut().update(&Vector1::new(z)).is_ok());
    }
    fn numbers(&self) -> [f64; 5] {
        let (x, p) = (self.0.state(), self.0.covariance());
        [x[0], x[1], p[(0, 0)], p[(0, 1)], p[(1, 1)]]
    }
    #[inline]
    fn read(&self) {
        let e = black_box(&self.0 as &dyn Estimator<2, 1>);
        black_box((e.state(), e.covariance()));
    }
}

impl Step for ScalarEkf {
    #[inline]
    fn predict(&mut self, u: f64) {
        ScalarEkf::predict(self, u);
    }
    #[inline]
    fn update(&mut self, z: f64) {
        ScalarEkf::update(self, z);
    }
    fn numbers(&self) -> [f64; 5] {
        Floor::numbers(self)
    }
}

impl Step for ScalarUkf {
    #[inline]
    fn predict(&mut self, u: f64) {
        ScalarUkf::predict(self, u);
    }
    #[inline]
    fn update(&mut self, z: f64) {
        ScalarUkf::update(self, z);
    }
    fn numbers(&self) -> [f64; 5] {
        Floor::numbers(self)
    }
}

/// The recorded loop: update with `zs[k]`, then predict with `us[5k .. 5k + 5]`.
fn input(us: &[f64], k: usize, s: usize) -> f64 {
    us[(5 * k + s) % us.len()]
}

/// The filter's states along the recorded loop, each with the input of the step
/// taken from it: `(before every update, before every predict)`.
type Saved<S> = (Vec<(S, f64)>, Vec<(S, f64)>);

fn saved_states<S: Step + Clone>(mut f: S, zs: &[f64], us: &[f64]) -> Saved<S> {
    let (mut before_update, mut before_predict) = (Vec::new(), Vec::new());
    for (k, &z) in zs.iter().enumerate() {
        before_update.push((f.clone(), z));
        f.update(z);
        for s in 0..5 {
            let u = input(us, k, s);
            before_predict.push((f.clone(), u));
            f.predict(u);
        }
    }
    (before_update, before_predict)
}

/// `name/predict`, `name/update` (each from the saved states in turn) and
/// `name/cycle` (the loop run continuously, reported per step).
fn bench_filter<S: Step + Clone>(
    group: &mut BenchmarkGroup<'_, WallTime>,
    name: &str,
    f: S,
    zs: &[f64],
    us: &[f64],
) {
    let (before_update, before_predict) = saved_states(f.clone(), zs, us);
    let mut i = 0usize;
    group.bench_function(format!("{name}/predict"), |b| {
        b.iter_batched_ref(
            || {
                i = (i + 1) % before_predict.len();
                before_predict[i].clone()
            },
            |(f, u)| {
                f.predict(black_box(*u));
                black_box(f);
            },
            BatchSize::SmallInput,
        )
    });
    let mut j = 0usize;
    group.bench_function(format!("{name}/update"), |b| {
        b.iter_batched_ref(
            || {
                j = (j + 1) % before_update.len();
                before_update[j].clone()
            },
            |(f, z)| {
                f.update(black_box(*z));
                black_box(f);
            },
            BatchSize::SmallInput,
        )
    });
    bench_cycle(group, name, f, zs, us);
}

/// `name/cycle`, the last of [`bench_filter`]'s three: one update and five
/// predicts, as the 50 Hz loop with its 10 Hz sensor runs them, with the
/// estimate read before each predict as the runner reads it (for most filters
/// a copy; the IMM combines its modes then).
fn bench_cycle<S: Step>(
    group: &mut BenchmarkGroup<'_, WallTime>,
    name: &str,
    mut f: S,
    zs: &[f64],
    us: &[f64],
) {
    group.throughput(Throughput::Elements(5));
    let mut k = 0usize;
    group.bench_function(format!("{name}/cycle"), |b| {
        b.iter(|| {
            k = (k + 1) % zs.len();
            f.update(black_box(zs[k]));
            for s in 0..5 {
                f.read();
                f.predict(black_box(input(us, k, s)));
            }
            black_box(&f);
        })
    });
    group.throughput(Throughput::Elements(1));
}

/// The estimators of kick.yaml by their concrete types (so their states can be
/// saved), checked to compute exactly what the registry's builds compute.
fn concrete<E: Estimator<2, 1> + Clone>(
    name: &str,
    make: impl FnOnce(&BuildContext) -> E,
    zs: &[f64],
    us: &[f64],
) -> Est<E> {
    let est = Est(with_context(name, make));
    check_registry(name, est.clone(), zs, us);
    est
}

/// Checks that `a` computes exactly what the registry's build of `name`
/// computes over the first 50 sensor periods of the recorded loop.
fn check_registry<S: Step>(name: &str, mut a: S, zs: &[f64], us: &[f64]) {
    let mut b = build(name);
    for (k, &z) in zs.iter().take(50).enumerate() {
        a.update(z);
        b.update(&Vector1::new(z)).ok();
        for s in 0..5 {
            a.predict(input(us, k, s));
            b.predict(&Vector1::new(input(us, k, s))).ok();
        }
    }
    let (x, p) = (b.state(), b.covariance());
    assert_eq!(
        a.numbers(),
        [x[0], x[1], p[(0, 0)], p[(0, 1)], p[(1, 1)]],
        "the benchmarked {name} differs from the registry's"
    );
}

fn step_benchmarks(c: &mut Criterion) {
    let seq = common::recorded_sequence();
    let zs: Vec<f64> = seq.iter().map(|s| s.0).filter(|z| z.is_finite()).collect();
    let us: Vec<f64> = seq.iter().map(|s| s.1).collect();
    check_floors(&zs, &us);
    let r = |ctx: &BuildContext| Matrix1::new(ctx.r);
    let ekf = |name: &'static str| {
        move |ctx: &BuildContext| {
            let jacobian = match ctx.params.get::<FdScheme>() {
                Some(scheme) => JacobianSource::FiniteDifference(*scheme),
                None => JacobianSource::Analytic,
            };
            Ekf::new(name, ctx.model, jacobian, ctx.q, r(ctx), ctx.mean, ctx.cov).expect("builds")
        }
    };
    let mut group = c.benchmark_group("step");
    let e = concrete("ekf-analytic", ekf("ekf-analytic"), &zs, &us);
    let e_for_overhead = e.clone();
    bench_filter(&mut group, "ekf-analytic", e, &zs, &us);
    let e = concrete("ekf-fd", ekf("ekf-fd"), &zs, &us);
    bench_filter(&mut group, "ekf-fd", e, &zs, &us);
    let ukf = |ctx: &BuildContext| {
        let params = ctx.params.get::<UkfParams>().copied().unwrap_or_default();
        Ukf::new(ctx.model, params, ctx.q, r(ctx), ctx.mean, ctx.cov).expect("builds")
    };
    bench_filter(&mut group, "ukf", concrete("ukf", ukf, &zs, &us), &zs, &us);
    let imm = |ctx: &BuildContext| {
        let params = ctx.params.get::<ImmParams>().cloned().unwrap_or_default();
        Imm::new(ctx.model, &params, ctx.q, r(ctx), ctx.mean, ctx.cov).expect("builds")
    };
    let e = concrete("imm", imm, &zs, &us);
    bench_filter(&mut group, "imm", e, &zs, &us);
    let sr_ukf = |ctx: &BuildContext| {
        let params = ctx.params.get::<UkfParams>().copied().unwrap_or_default();
        SrUkf::new(ctx.model, params, ctx.q, r(ctx), ctx.mean, ctx.cov).expect("builds")
    };
    let e = concrete("sr-ukf", sr_ukf, &zs, &us);
    bench_filter(&mut group, "sr-ukf", e, &zs, &us);
    let sr_ckf = |ctx: &BuildContext| {
        SrCkf::new(ctx.model, ctx.q, r(ctx), ctx.mean, ctx.cov).expect("builds")
    };
    let e = concrete("sr-ckf", sr_ckf, &zs, &us);
    bench_filter(&mut group, "sr-ckf", e, &zs, &us);
    let sr_ekf = |ctx: &BuildContext| {
        SrEkf::new(ctx.model, ctx.q, r(ctx), ctx.mean, ctx.cov).expect("builds")
    };
    let e = concrete("sr-ekf", sr_ekf, &zs, &us);
    bench_filter(&mut group, "sr-ekf", e, &zs, &us);
    let naive = |ctx: &BuildContext| {
        NaiveDiff::pendulum(ctx.model.dt, ctx.r, ctx.mean, ctx.cov).expect("builds")
    };
    let e = concrete("naive-diff", naive, &zs, &us);
    bench_filter(&mut group, "naive-diff", e, &zs, &us);
    bench_filter(&mut group, "floor-ekf", ScalarEkf::new(), &zs, &us);
    let floor_ukf = ScalarUkf {
        e: ScalarEkf::new(),
    };
    bench_filter(&mut group, "floor-ukf", floor_ukf, &zs, &us);
    let dyn_ekf = Est(DynFloor(ScalarEkf::new()));
    bench_filter(&mut group, "floor-ekf-dyn", dyn_ekf, &zs, &us);
    let dyn_ukf = Est(DynFloor(floor_ukf));
    bench_filter(&mut group, "floor-ukf-dyn", dyn_ukf, &zs, &us);
    // What predict and update alone include besides the step: criterion handing
    // the routine one saved state after another (here the EKF's, doing nothing).
    let (_, saved) = saved_states(e_for_overhead, &zs, &us);
    let mut i = 0usize;
    group.bench_function("overhead/saved-state", |b| {
        b.iter_batched_ref(
            || {
                i = (i + 1) % saved.len();
                saved[i].clone()
            },
            |state| {
                black_box(state);
            },
            BatchSize::SmallInput,
        )
    });
    group.finish();
}

criterion_group!(benches, step_benchmarks);
criterion_main_with_font!(benches);
