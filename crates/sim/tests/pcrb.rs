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

/// `precision.yaml`'s angle, σ = 3e-10 rad against a prior variance of
/// 0.01 rad²: after the first reading the bound on θ is
/// `σ²·P₀/(P₀ + σ²)` to 1e-9 relative (the plain `B − B·hᵀ·h·B/s` leaves
/// 0 or less there), and read at every step for 100 steps it stays positive
/// and at most σ², with ω's positive.
#[test]
fn a_reading_far_more_precise_than_the_prior_does_not_cancel_the_bound() {
    let dt = 0.02;
    let model = Pendulum::new(PendulumParams::default(), dt);
    let sigma = 3e-10_f64;
    let p0 = SMatrix::<f64, 2, 2>::new(0.01, 0.0, 0.0, 0.25);
    let mut bounds = Vec::new();
    pcrb_path::<_, 2, 1, 1>(
        &model,
        &white_accel_q(0.05, dt),
        &p0,
        100,
        |k| Vector2::new(0.1 * (0.3 * k as f64).sin(), 0.0),
        |_| Vector1::zeros(),
        |_, _| Some(sigma * sigma),
        |_, b| bounds.push(*b),
    );
    let s2 = sigma * sigma;
    let first = s2 * 0.01 / (0.01 + s2);
    assert!(
        ((bounds[0][(0, 0)] - first) / first).abs() < 1e-9,
        "{:e} against {first:e}",
        bounds[0][(0, 0)]
    );
    for (k, b) in bounds.iter().enumerate() {
        assert!(
            b[(0, 0)] > 0.0 && b[(0, 0)] <= s2 * (1.0 + 1e-9) && b[(1, 1)] > 0.0,
            "step {k}: {b}"
        );
    }
}

/// The bound of a simulated run (`bound_diagonal`), on the unicycle model
/// file, whose `F` depends on the input (the speed) and whose `H` (range and
/// bearing to a landmark) on the state: against the recursion written out
/// here in one batch per step, `B⁻ = F(x_{k−1}, u_{k−1})·B·Fᵀ + Q_true`,
/// `K = B⁻·Hᵀ·(H·B⁻·Hᵀ + R)⁻¹`, `B = (I − K·H)·B⁻` with `H` at `x_k` and
/// `R` the truth's σ² of the readings that arrived, to 1e-9 relative over
/// the run. Taking `F` at the step's own input or `H` at the previous state
/// fails it.
#[test]
// `k` is the step: it indexes the truth, the inputs, the readings and the bound.
#[allow(clippy::needless_range_loop)]
fn a_runs_bound_is_the_recursion_along_its_truth_and_inputs() {
    use estlab_sim::plants::{Plant, PlantSpec};
    let path = format!(
        "{}/../../experiments/unicycle.yaml",
        env!("CARGO_MANIFEST_DIR")
    );
    let exp = estlab_sim::config::load(
        std::path::Path::new(&path),
        &estlab_sim::Registry::builtin(),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let PlantSpec::Model3x2x2(plant) = &exp.plant else {
        panic!("the unicycle is a model file of 3 states, 2 readings, 2 inputs");
    };
    let run = estlab_sim::simulate_run(&exp, 0);
    let trace = &run.traces[0];
    assert_eq!(trace.outcome, estlab_sim::Outcome::Completed);
    let steps = trace.len();
    let got = estlab_sim::pcrb::bound_diagonal(&exp, trace, steps).unwrap();
    let model = plant.model();
    let sc = &exp.scenarios[trace.scenario];
    let x = |k: usize| Vector3::from_fn(|i, _| trace.truth[i][k]);
    let u = |k: usize| SVector::<f64, 2>::from_fn(|i, _| trace.u[i][k]);
    let mut b = SMatrix::<f64, 3, 3>::from_row_slice(&sc.prior.cov);
    let q = plant.q_true();
    let mut worst = 0.0f64;
    let mut readings = 0;
    for k in 0..steps {
        if k > 0 {
            let f = model.transition_jacobian(&x(k - 1), &u(k - 1));
            b = f * b * f.transpose() + q;
        }
        let present: Vec<usize> = (0..2).filter(|&j| trace.z[j][k].is_some()).collect();
        if !present.is_empty() {
            readings += 1;
            let h_all = model.measurement_jacobian(&x(k));
            let h = nalgebra::DMatrix::from_fn(present.len(), 3, |r, c| h_all[(present[r], c)]);
            let r = nalgebra::DMatrix::from_fn(present.len(), present.len(), |i, j| {
                if i == j {
                    sc.sensor_at(present[i], k as u64).sigma.powi(2)
                } else {
                    0.0
                }
            });
            let bd = nalgebra::DMatrix::from_fn(3, 3, |i, j| b[(i, j)]);
            let s = &h * &bd * h.transpose() + r;
            let gain = &bd * h.transpose() * s.try_inverse().unwrap();
            let post = (nalgebra::DMatrix::identity(3, 3) - gain * &h) * &bd;
            b = SMatrix::<f64, 3, 3>::from_fn(|i, j| 0.5 * (post[(i, j)] + post[(j, i)]));
        }
        for i in 0..3 {
            worst = worst.max((got[i][k] - b[(i, i)]).abs() / b[(i, i)]);
        }
    }
    assert!(readings > 50, "{readings} steps with readings");
    assert!(worst < 1e-9, "largest relative difference {worst:e}");
}
