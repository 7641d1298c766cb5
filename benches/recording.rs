//! Timesteps written to an `.rrd` per second: one run recording of the kick
//! scenario (four estimators × 500 steps), so logging never dominates.

#[macro_use]
mod common;

use criterion::{Criterion, Throughput, criterion_group};
use estlab_sim::simulate_run;

fn recording(c: &mut Criterion) {
    let exp = common::kick();
    let out = simulate_run(&exp, 0);
    let steps: usize = out.traces.iter().map(|t| t.len()).sum();
    let path = std::env::temp_dir().join(format!("estlab-bench-{}.rrd", std::process::id()));
    let mut g = c.benchmark_group("recording");
    g.sample_size(10);
    g.throughput(Throughput::Elements(steps as u64));
    // As in an experiment: the chunks every recording shares are encoded
    // once, by the first.
    let cache = estlab_recording::EncodedChunks::default();
    let resolved = exp.resolved_yaml();
    g.bench_function("kick-run", |b| {
        b.iter(|| {
            if let Err(e) =
                estlab_recording::write_run(&exp, &resolved, &out, 0, &path, false, &cache)
            {
                panic!("{e}");
            }
        })
    });
    g.finish();
    let _ = std::fs::remove_file(&path);
}

criterion_group!(benches, recording);
criterion_main_with_font!(benches);
