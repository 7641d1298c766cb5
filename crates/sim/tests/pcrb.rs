//! The posterior Cramér–Rao bound (`estlab_sim::pcrb`) against two
//! independent computations: the Kalman filter's covariance on a
//! linear-Gaussian model, where the bound is attained and so equals it; and
//! the information recursion of Tichavský, Muravchik & Nehorai (1998) as
//! written, with explicit inverses, along a nonlinear pendulum's truth.

use estlab_estimators::{Ekf, Estimator, JacobianSource};
use estlab_model::{LinearModel, Model, Pendulum, PendulumParams, rk4, white_accel_q};
use estlab_sim::pcrb::pcrb_path;
use nalgebra::{Matrix3, SMatrix, SVector, Vector1, Vector2, Vector3};

/// Largest entry of `|a − b|` over the largest entry of `|b|`.
fn rel_diff<const N: usize>(a: &SMatrix<f64, N, N>, b: &SMatrix<f64, N, N>) -> f64 {
    (a - b).abs().max() / b.abs().max()
}

/// Three states, two sensors at different rates, readings missing at some
/// steps and present at step 0: over 300 steps the bound equals the Kalman
/// filter's `P_{k|k}` (estlab's EKF, which on a linear model is the Kalman
/// filter, tested so in estimators/tests/linear_equivalence.rs) to 1e-12.
/// The truth the bound is taken along is arbitrary: a linear model's
/// Jacobians do not depend on it.
#[test]
fn the_bound_is_the_kalman_filters_covariance_on_a_linear_gaussian_model() {
    let dt = 0.05;
    let model = LinearModel::<3, 2> {
        a: Matrix3::new(
            1.0,
            dt,
            0.0,
            -0.4 * dt,
            1.0 - 0.1 * dt,
            0.3 * dt,
            0.0,
            0.0,
            0.98,
        ),
        b: Vector3::new(0.0, dt, 0.5 * dt),
        c: SMatrix::<f64, 2, 3>::new(1.0, 0.0, 0.0, 0.0, 0.5, 1.0),
        dt,
    };
    let l = Matrix3::new(0.02, 0.0, 0.0, 0.01, 0.05, 0.0, -0.02, 0.01, 0.03);
    let q = l * l.transpose();
    let (s0, s1) = (0.05_f64, 0.2_f64);
    let r = SMatrix::<f64, 2, 2>::new(s0 * s0, 0.0, 0.0, s1 * s1);
    let p0 = Matrix3::new(0.3, 0.05, 0.0, 0.05, 0.5, -0.1, 0.0, -0.1, 0.4);
    let present = |k: usize| {
        [
            k.is_multiple_of(2) && !(40..60).contains(&k),
            k.is_multiple_of(3),
        ]
    };
    let variance = |k: usize, j: usize| present(k)[j].then_some([s0 * s0, s1 * s1][j]);
    let steps = 300;
    let mut bounds = Vec::new();
    pcrb_path::<_, 3, 2, 1>(
        &model,
        &q,
        &p0,
        steps,
        |k| Vector3::new((k as f64).sin(), 3.0, -(k as f64)),
        |k| Vector1::new((0.1 * k as f64).cos()),
        variance,
        |_, b| bounds.push(*b),
    );
    assert_eq!(bounds.len(), steps);
    let mut kf = Ekf::new(
        "kf",
        model,
        JacobianSource::Analytic,
        q,
        r,
        Vector3::new(0.1, -0.2, 0.3),
        p0,
    )
    .unwrap();
    let mut worst = 0.0f64;
    for (k, b) in bounds.iter().enumerate() {
        let mask = present(k);
        if mask.iter().any(|p| *p) {
            kf.update_masked(&SVector::<f64, 2>::new(0.4, -0.1), &mask)
                .unwrap();
        }
        worst = worst.max(rel_diff(b, &kf.covariance()));
        kf.predict(&Vector1::new((0.1 * k as f64).cos())).unwrap();
    }
    assert!(worst < 1e-12, "largest relative difference {worst:e}");
}

/// The pendulum's truth with process noise, every fifth step read: the
/// covariance form `pcrb_path` runs and the information recursion
/// `J_{k+1} = (Q + F·J_k⁻¹·Fᵀ)⁻¹ + Hᵀ·R⁻¹·H` run with explicit inverses
/// agree to 1e-9 over 500 steps, with `Q > 0`, and with `Q = 0`, where the
/// recursion's first term is `(F·J_k⁻¹·Fᵀ)⁻¹`, over 100 steps.
#[test]
fn the_covariance_form_is_the_information_recursion_along_a_nonlinear_truth() {
    let dt = 0.02;
    let params = PendulumParams::default();
    let model = Pendulum::new(params, dt);
    let sigma = 0.05_f64;
    let p0 = SMatrix::<f64, 2, 2>::new(0.04, 0.0, 0.0, 0.25);
    // Balanced by a PD law on the truth (the bound needs only the inputs
    // applied), with the truth's process noise.
    let mut truth = vec![Vector2::new(0.2, -0.3)];
    let mut inputs = Vec::new();
    let w = white_accel_q(0.2, dt).cholesky().unwrap().l();
    for k in 0..500 {
        let x = truth[k];
        inputs.push(Vector1::new(-30.0 * x[0] - 8.0 * x[1]));
        let noise = Vector2::new((1.3 * k as f64).sin(), (2.1 * k as f64).cos());
        truth.push(rk4(&params, &x, &inputs[k], dt, 1) + w * noise);
    }
    // Upright throughout, but far enough from θ = 0 for cos θ to vary.
    assert!(truth.iter().all(|x| x[0].abs() < 0.5));
    assert!(truth.iter().any(|x| x[0].abs() > 0.1));
    let input = |k: usize| inputs[k];
    let read = |k: usize| k.is_multiple_of(5);
    for (q, steps) in [(white_accel_q(0.2, dt), 500), (SMatrix::zeros(), 100)] {
        let mut bounds = Vec::new();
        pcrb_path::<_, 2, 1, 1>(
            &model,
            &q,
            &p0,
            steps,
            |k| truth[k],
            input,
            |k, _| read(k).then_some(sigma * sigma),
            |_, b| bounds.push(*b),
        );
        let info = |x: &Vector2<f64>| {
            let h = model.measurement_jacobian(x);
            h.transpose() * h / (sigma * sigma)
        };
        let mut j = p0.try_inverse().unwrap();
        let mut worst = 0.0f64;
        for (k, b) in bounds.iter().enumerate() {
            if k > 0 {
                let f = model.transition_jacobian(&truth[k - 1], &input(k - 1));
                let prior = q + f * j.try_inverse().unwrap() * f.transpose();
                j = prior.try_inverse().unwrap();
            }
            if read(k) {
                j += info(&truth[k]);
            }
            worst = worst.max(rel_diff(b, &j.try_inverse().unwrap()));
        }
        assert!(
            worst < 1e-9,
            "Q = {q}: largest relative difference {worst:e}"
        );
    }
}

/// A reading arrives and is used once: the bound after it is below the
/// bound before it, by the scalar update's exact amount, and a step
/// without a reading only predicts.
#[test]
fn one_reading_shrinks_the_bound_by_the_scalar_update() {
    let dt = 0.1;
    let model = Pendulum::new(PendulumParams::default(), dt);
    let p0 = SMatrix::<f64, 2, 2>::new(0.5, 0.1, 0.1, 0.8);
    let mut bounds = Vec::new();
    pcrb_path::<_, 2, 1, 1>(
        &model,
        &SMatrix::zeros(),
        &p0,
        2,
        |_| Vector2::zeros(),
        |_| Vector1::zeros(),
        |k, _| (k == 0).then_some(0.25),
        |_, b| bounds.push(*b),
    );
    // h = [1, 0]: B = P₀ − P₀·hᵀ·h·P₀ / (P₀₀ + σ²).
    let s = 0.5 + 0.25;
    let expected = p0 - SMatrix::<f64, 2, 2>::new(0.25, 0.05, 0.05, 0.01) / s;
    assert!(rel_diff(&bounds[0], &expected) < 1e-15);
    let f = model.transition_jacobian(&Vector2::zeros(), &Vector1::zeros());
    assert!(rel_diff(&bounds[1], &(f * expected * f.transpose())) < 1e-15);
}
