//! The published benchmarks' cost: one observation cycle of every estimator of
//! `experiments/lorenz63.yaml` (25 predicts of 0.01 and one update of the three
//! readings) and `experiments/lorenz96.yaml` (one predict of 0.05 and one update
//! of the 40 readings), each on its model file, as the experiments build them.
//!
//! Each iteration runs the filter from its prior through the first `CYCLES`
//! cycles of the readings recorded by run 0 of the experiment, so the figure is
//! the filter alone (no truth, no tables), per cycle: what
//! `tools/dapper_lorenz.py` times for DAPPER's `assimilate`
//! (reports/bench/README.md puts the two side by side).

#[macro_use]
mod common;

use criterion::{BatchSize, Criterion, Throughput, criterion_group};
use estlab_sim::noise::NoiseTape;
use estlab_sim::plants::PlantSpec;
use estlab_sim::{Experiment, Registry, config};
use nalgebra::SVector;
use std::hint::black_box;

/// Observation cycles per iteration.
const CYCLES: usize = 40;

fn experiment(name: &str) -> Experiment {
    let path = common::manifest_dir().join(format!("experiments/{name}.yaml"));
    let text = std::fs::read_to_string(&path).expect("the experiment file");
    config::parse_in(
        name,
        &text.replace("runs: 10", "runs: 1"),
        &Registry::builtin(),
        &common::manifest_dir().join("experiments"),
    )
    .unwrap_or_else(|e| panic!("{e:?}"))
}

/// The readings of run 0 of estimator `e`, step by step (`None` where none
/// arrived; an autonomous plant's are every estimator's), or `None` when that
/// run did not complete (`ekf-analytic` on Lorenz-63 stops at t ≈ 1.2: its
/// covariance loses positive definiteness, docs/estimators.md).
fn readings<const M: usize>(exp: &Experiment, e: usize) -> Option<Vec<Option<SVector<f64, M>>>> {
    let layout = exp.layout();
    let tape = NoiseTape::draw(exp.run_seed(0), exp.steps, layout.n(), layout.m());
    let trace = estlab_sim::simulate(exp, 0, e, 0, &tape);
    if trace.outcome != estlab_sim::Outcome::Completed {
        eprintln!(
            "{}: {} did not complete run 0 ({:?}); not benchmarked",
            exp.name, exp.estimators[e].label, trace.outcome
        );
        return None;
    }
    let z = (0..trace.z[0].len())
        .map(|k| {
            trace.z[0][k].map(|_| SVector::<f64, M>::from_fn(|j, _| trace.z[j][k].unwrap_or(0.0)))
        })
        .collect();
    Some(z)
}

macro_rules! bench_plant {
    ($c:expr, $name:literal, $variant:ident, $n:literal, $m:literal) => {{
        let exp = experiment($name);
        let PlantSpec::$variant(plant) = &exp.plant else {
            panic!("{} is a model file of {} states", $name, $n);
        };
        let every = exp.scenarios[0].sensors[0].every as usize;
        let steps = CYCLES * every;
        let mut group = $c.benchmark_group(concat!("lorenz/", $name));
        group.throughput(Throughput::Elements(CYCLES as u64));
        group.sample_size(10);
        for (e, spec) in exp.estimators.iter().enumerate() {
            let Some(z) = readings::<$m>(&exp, e) else {
                continue;
            };
            let build = || {
                estlab_sim::runner::build_estimator(&exp, plant, 0, e, exp.seed)
                    .expect("the estimator builds")
            };
            let all = [true; $m];
            let u = SVector::<f64, 0>::zeros();
            group.bench_function(format!("{}/{CYCLES}-cycles", spec.label), |b| {
                b.iter_batched(
                    build,
                    |mut f| {
                        for zk in &z[..steps] {
                            if let Some(zk) = zk {
                                black_box(f.update_masked(zk, &all).ok());
                            }
                            black_box(f.predict(&u).ok());
                        }
                        black_box(f.state())
                    },
                    BatchSize::LargeInput,
                );
            });
        }
        group.finish();
    }};
}

fn bench(c: &mut Criterion) {
    bench_plant!(c, "lorenz63", Model3x3x0, 3, 3);
    bench_plant!(c, "lorenz96", Model40x40x0, 40, 40);
}

criterion_group!(benches, bench);
criterion_main_with_font!(benches);
