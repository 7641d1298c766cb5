//! A model file against the built-in plant it reproduces: one full 50 Hz
//! filter cycle (a predict, and an update where a reading arrives) of
//! `ekf-analytic` and `ukf` on kick.yaml, once with the built-in pendulum and
//! once with `plants/pendulum.yaml`, in the same run and on the same recorded
//! readings and torques (docs/plants/model-files.md: the budget is 3×).

#[macro_use]
mod common;

use criterion::{BatchSize, Criterion, criterion_group};
use estlab_estimators::Estimator;
use estlab_sim::plants::PlantSpec;
use estlab_sim::{Experiment, Registry, config};
use nalgebra::{Vector1, Vector2};
use std::hint::black_box;

/// kick.yaml with `runs: 1`, two estimators, and the plant `plant` (YAML).
fn kick(plant: &str) -> Experiment {
    let path = common::manifest_dir().join("experiments/kick.yaml");
    let text = std::fs::read_to_string(path)
        .expect("experiments/kick.yaml")
        .replace(
            "runs: 100",
            &format!("runs: 1\nestimators: [ekf-analytic, ukf]\n{plant}"),
        );
    config::parse_in(
        "kick",
        &text,
        &Registry::builtin(),
        &common::manifest_dir().join("experiments"),
    )
    .unwrap_or_else(|e| panic!("{e:?}"))
}

fn build(exp: &Experiment, e: usize) -> Box<dyn Estimator<2, 1>> {
    let built = match &exp.plant {
        PlantSpec::Pendulum(p) => estlab_sim::runner::build_estimator(exp, p, 0, e, exp.seed),
        PlantSpec::Model2x1x1(p) => estlab_sim::runner::build_estimator(exp, p, 0, e, exp.seed),
        _ => panic!("a pendulum"),
    };
    built.expect("estimator builds")
}

fn bench(c: &mut Criterion) {
    let seq = common::recorded_sequence();
    let mut group = c.benchmark_group("model_file");
    for (plant, yaml) in [
        ("builtin", String::new()),
        (
            "file",
            "plant: { file: ../plants/pendulum.yaml }\n".to_string(),
        ),
    ] {
        let exp = kick(&yaml);
        for (e, name) in [(0, "ekf-analytic"), (1, "ukf")] {
            // The first second of the recorded run: 50 predicts, 10 updates.
            group.bench_function(format!("{name}/{plant}/50-steps"), |b| {
                b.iter_batched(
                    || build(&exp, e),
                    |mut f| {
                        for &(z, u) in &seq[..50] {
                            if z.is_finite() {
                                black_box(f.update_masked(&Vector1::new(z), &[true]).ok());
                            }
                            black_box(f.predict(&Vector1::new(u)).ok());
                        }
                        black_box(f.state() + Vector2::zeros())
                    },
                    BatchSize::SmallInput,
                );
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main_with_font!(benches);
