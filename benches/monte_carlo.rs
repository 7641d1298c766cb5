//! Whole closed-loop runs of the kick scenario per second (four estimators per
//! run, recording off), on one worker thread and on all cores: the parallel
//! efficiency of the runner.

#[macro_use]
mod common;

use criterion::{Criterion, Throughput, criterion_group};
use estlab_sim::drive;
use std::hint::black_box;
use std::sync::atomic::AtomicBool;

const RUNS: u64 = 32;

fn monte_carlo(c: &mut Criterion) {
    let exp = common::kick();
    let cancel = AtomicBool::new(false);
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut g = c.benchmark_group("monte_carlo");
    g.sample_size(10);
    g.throughput(Throughput::Elements(RUNS));
    for threads in [1, cores] {
        g.bench_function(format!("kick/{threads}-threads"), |b| {
            b.iter(|| {
                let mut steps = 0usize;
                drive(
                    &exp,
                    0..RUNS,
                    threads,
                    &cancel,
                    |_| Ok(()),
                    |out, ()| {
                        steps += out.traces.iter().map(|t| t.len()).sum::<usize>();
                        Ok(())
                    },
                )
                .ok();
                black_box(steps)
            })
        });
    }
    g.finish();
}

criterion_group!(benches, monte_carlo);
criterion_main_with_font!(benches);
