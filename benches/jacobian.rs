//! The transition Jacobian alone: analytical against central and forward
//! differences (2N and N extra evaluations of f).

#[macro_use]
mod common;

use criterion::{Criterion, criterion_group};
use estlab_estimators::{FdScheme, fd_jacobian};
use estlab_model::{Model, Pendulum, PendulumParams};
use nalgebra::{Vector1, Vector2};
use std::hint::black_box;

fn jacobians(c: &mut Criterion) {
    let model = Pendulum::new(PendulumParams::default(), 0.02);
    // States along a swing, so cos θ sees varied arguments.
    let states: Vec<Vector2<f64>> = (0..256)
        .map(|i| Vector2::new(0.6 * (i as f64 * 0.05).sin(), 2.0 * (i as f64 * 0.07).cos()))
        .collect();
    let mut g = c.benchmark_group("jacobian");
    let mut i = 0;
    g.bench_function("analytic", |b| {
        b.iter(|| {
            i = (i + 1) % states.len();
            black_box(model.transition_jacobian(black_box(&states[i]), &Vector1::new(1.0)))
        })
    });
    for (name, scheme) in [
        ("central", FdScheme::Central),
        ("forward", FdScheme::Forward),
    ] {
        let mut i = 0;
        g.bench_function(name, |b| {
            b.iter(|| {
                i = (i + 1) % states.len();
                black_box(fd_jacobian(
                    &model,
                    black_box(&states[i]),
                    &Vector1::new(1.0),
                    scheme,
                ))
            })
        });
    }
    let mut i = 0;
    g.bench_function("transition", |b| {
        b.iter(|| {
            i = (i + 1) % states.len();
            black_box(model.transition(black_box(&states[i]), &Vector1::new(1.0)))
        })
    });
    g.finish();
}

criterion_group!(benches, jacobians);
criterion_main_with_font!(benches);
