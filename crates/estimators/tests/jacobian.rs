//! The analytical Jacobian against finite differences, and the finite differences'
//! error against its closed form.

mod common;
use common::{DT, rng};
use estlab_estimators::{FdScheme, fd_jacobian, fd_jacobian_with_step};
use estlab_model::{Model, Pendulum, PendulumParams};
use nalgebra::Vector2;
use rand::RngExt;

#[test]
fn analytic_jacobian_equals_central_differences_at_random_states() {
    let model = Pendulum::new(PendulumParams::default(), DT);
    let mut rng = rng(2);
    let mut worst = 0.0_f64;
    for _ in 0..1000 {
        let x = Vector2::new(rng.random_range(-3.2..3.2), rng.random_range(-20.0..20.0));
        let u = rng.random_range(-15.0..15.0);
        let analytic = model.transition_jacobian(&x, &nalgebra::Vector1::new(u));
        let fd = fd_jacobian(&model, &x, &nalgebra::Vector1::new(u), FdScheme::Central);
        let rel = (fd - analytic).abs().max() / analytic.abs().max();
        worst = worst.max(rel);
    }
    assert!(worst <= 1e-7, "worst relative difference {worst:e}");
}

/// The only non-trivial entry is ∂f₂/∂θ = (g/L)·cos θ·dt; the ω and u terms of f₂
/// cancel in a difference along θ, so the difference quotients have closed forms:
/// central `(g/L)·dt·cos θ·sin h / h`, forward `(g/L)·dt·(sin(θ+h) − sin θ)/h`.
#[test]
fn finite_difference_error_follows_its_closed_form() {
    let p = PendulumParams::default();
    let model = Pendulum::new(p, DT);
    let x: Vector2<f64> = Vector2::new(0.7, -1.3);
    let c = p.g / p.length * DT;
    let exact = c * x[0].cos();
    for rel_step in [1e-1, 3e-2, 1e-2, 3e-3, 1e-3] {
        let h = rel_step; // max(|0.7|, 1) = 1
        let central = fd_jacobian_with_step(
            &model,
            &x,
            &nalgebra::Vector1::new(0.0),
            FdScheme::Central,
            rel_step,
        )[(1, 0)];
        let predicted = c * x[0].cos() * (h.sin() / h) - exact;
        let ratio = (central - exact) / predicted;
        assert!(
            (ratio - 1.0).abs() < 1e-3,
            "central, h = {h}: error ratio {ratio}"
        );

        let forward = fd_jacobian_with_step(
            &model,
            &x,
            &nalgebra::Vector1::new(0.0),
            FdScheme::Forward,
            rel_step,
        )[(1, 0)];
        let predicted = c * ((x[0] + h).sin() - x[0].sin()) / h - exact;
        let ratio = (forward - exact) / predicted;
        assert!(
            (ratio - 1.0).abs() < 1e-3,
            "forward, h = {h}: error ratio {ratio}"
        );
    }
}

#[test]
fn truncation_error_shrinks_at_the_theoretical_rate_until_round_off() {
    let model = Pendulum::new(PendulumParams::default(), DT);
    let x = Vector2::new(0.7, -1.3);
    let exact = model.transition_jacobian(&x, &nalgebra::Vector1::new(2.0))[(1, 0)];
    let err = |scheme, h| {
        (fd_jacobian_with_step(&model, &x, &nalgebra::Vector1::new(2.0), scheme, h)[(1, 0)] - exact)
            .abs()
    };
    // Central: O(h²) → ×100 per decade; forward: O(h) → ×10 per decade.
    for h in [1e-1, 1e-2] {
        let r = err(FdScheme::Central, h) / err(FdScheme::Central, h / 10.0);
        assert!((95.0..105.0).contains(&r), "central ratio at h = {h}: {r}");
        let r = err(FdScheme::Forward, h) / err(FdScheme::Forward, h / 10.0);
        assert!((9.0..11.0).contains(&r), "forward ratio at h = {h}: {r}");
    }
    // Past the balance point round-off takes over: a tiny step is worse than the
    // default step, for both schemes.
    for scheme in [FdScheme::Central, FdScheme::Forward] {
        let default = err(scheme, scheme.default_relative_step());
        let tiny = err(scheme, 1e-13);
        assert!(
            tiny > 10.0 * default,
            "{scheme:?}: tiny-step error {tiny:e} vs default {default:e}"
        );
    }
    // And the default steps reach the errors theory predicts: ~ε^(2/3) and ~ε^(1/2).
    assert!(err(FdScheme::Central, FdScheme::Central.default_relative_step()) < 1e-10);
    assert!(err(FdScheme::Forward, FdScheme::Forward.default_relative_step()) < 1e-7);
}

#[test]
fn chain_jacobian_equals_central_differences() {
    use estlab_model::PendulumChain;
    let chain = PendulumChain::<8, 4>::new(PendulumParams::default(), 2.5, DT).unwrap();
    let mut rng = rng(8);
    for _ in 0..200 {
        let x = nalgebra::SVector::<f64, 8>::from_fn(|_, _| rng.random_range(-2.0..2.0));
        let analytic = chain.transition_jacobian(&x, &nalgebra::Vector1::new(1.5));
        let fd = fd_jacobian(&chain, &x, &nalgebra::Vector1::new(1.5), FdScheme::Central);
        let rel = (fd - analytic).abs().max() / analytic.abs().max();
        assert!(rel <= 1e-7, "relative difference {rel:e}");
    }
    assert!(PendulumChain::<8, 3>::new(PendulumParams::default(), 1.0, DT).is_none());
}
