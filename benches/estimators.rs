//! Cost of a step of the estimators added after the first four, as the runner
//! builds them from kick.yaml's settings (registry, `dyn Estimator`), driven
//! through the recorded closed-loop sequence: `estimators/<label>/cycle` is one
//! update and five predicts, reported per step (50 Hz steps, a reading every
//! fifth). The UKF is here too, so that CKF ÷ UKF comes from one run.
//!
//! `per-particle/<pf|enkf>/<N>` is the same cycle at N particles (members),
//! with criterion's throughput set to 5·N elements: its "elements/s" is
//! particles × steps per second, the inverse of the cost per particle per step
//! (progressive correction included for the PF).

#[macro_use]
mod common;

use criterion::{Criterion, Throughput, criterion_group};
use estlab_estimators::Estimator;
use estlab_sim::plants::PlantSpec;
use estlab_sim::{Experiment, Registry, config};
use nalgebra::Vector1;
use std::hint::black_box;

/// kick.yaml with `estimators` replaced.
fn kick_with(estimators: &str) -> Experiment {
    let path = common::manifest_dir().join("experiments/kick.yaml");
    let text = std::fs::read_to_string(path)
        .expect("experiments/kick.yaml")
        .replace("runs: 100", &format!("runs: 1\nestimators: {estimators}"));
    config::parse("kick", &text, &Registry::builtin()).unwrap_or_else(|e| panic!("{e:?}"))
}

fn build(exp: &Experiment, e: usize) -> Box<dyn Estimator<2, 1>> {
    let PlantSpec::Pendulum(plant) = &exp.plant else {
        panic!("kick.yaml is a pendulum experiment")
    };
    estlab_sim::runner::build_estimator(exp, plant, 0, e, exp.seed).expect("estimator builds")
}

/// The cycle over the recorded sequence; a filter that fails (a numerical
/// error) is rebuilt from the prior, and how often that happened is printed.
fn cycle(
    c: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    name: &str,
    exp: &Experiment,
    e: usize,
    zs: &[f64],
    us: &[f64],
) {
    let mut f = build(exp, e);
    let (mut k, mut rebuilt) = (0usize, 0u64);
    c.bench_function(name, |b| {
        b.iter(|| {
            k = (k + 1) % zs.len();
            let mut ok = f.update(&Vector1::new(black_box(zs[k]))).is_ok();
            for s in 0..5 {
                let u = us[(5 * k + s) % us.len()];
                ok &= f.predict(&Vector1::new(black_box(u))).is_ok();
            }
            if !ok {
                f = build(exp, e);
                rebuilt += 1;
            }
            black_box(&f);
        })
    });
    if rebuilt > 0 {
        println!("{name}: rebuilt after a numerical failure {rebuilt} times");
    }
}

fn benchmarks(c: &mut Criterion) {
    let seq = common::recorded_sequence();
    let zs: Vec<f64> = seq.iter().map(|s| s.0).filter(|z| z.is_finite()).collect();
    let us: Vec<f64> = seq.iter().map(|s| s.1).collect();
    let labels = [
        "ukf",
        "ckf",
        "iekf",
        "enkf",
        "pf",
        "pf-bootstrap",
        "ekf-sage-husa",
        "ekf-akhlaghi",
    ];
    let exp = kick_with(
        "[ukf, ckf, iekf, enkf, pf, { name: pf, scheme: bootstrap, label: pf-bootstrap }, ekf-sage-husa, ekf-akhlaghi]",
    );
    let mut group = c.benchmark_group("estimators");
    group.throughput(Throughput::Elements(5));
    for (e, label) in labels.iter().enumerate() {
        cycle(&mut group, &format!("{label}/cycle"), &exp, e, &zs, &us);
    }
    group.finish();
    let mut group = c.benchmark_group("per-particle");
    for n in [100u64, 1_000, 10_000] {
        let exp = kick_with(&format!(
            "[{{ name: pf, particles: {n} }}, {{ name: enkf, members: {n} }}]"
        ));
        group.throughput(Throughput::Elements(5 * n));
        if n == 10_000 {
            group.sample_size(20);
        }
        cycle(&mut group, &format!("pf/{n}"), &exp, 0, &zs, &us);
        cycle(&mut group, &format!("enkf/{n}"), &exp, 1, &zs, &us);
    }
    group.finish();
}

criterion_group!(benches, benchmarks);
criterion_main_with_font!(benches);
