//! The benchmark settings DAPPER's published tables use, each against its
//! definition: `inflation` on `ekf-analytic` and `sr-ekf` (per unit time,
//! `P⁻ = λ^dt·F·P·Fᵀ + Q`), on `enkf` (the anomalies times λ after each
//! analysis), and the bootstrap particle filter's `ner` and `reg`.

mod common;
use common::{DT, SIGMA_Z, prior};
use estlab_estimators::{
    Ekf, Enkf, EnkfParams, Estimator, JacobianSource, Pf, PfParams, PfScheme, SrEkf, estimator_rng,
};
use estlab_model::{LinearModel, PendulumParams, white_accel_q};
use nalgebra::{Matrix1, Matrix2, Vector1};

fn model() -> LinearModel<2, 1> {
    LinearModel::small_angle_pendulum(&PendulumParams::default(), DT)
}

#[test]
fn ekf_inflation_multiplies_the_propagated_covariance_by_lambda_to_the_dt() {
    let (x0, p0) = prior();
    let q = white_accel_q(0.2, DT);
    let r = Matrix1::new(SIGMA_Z * SIGMA_Z);
    let lambda: f64 = 180.0;
    let a = model().a;
    let factor = lambda.powf(DT);
    let mut ekf = Ekf::new("ekf", model(), JacobianSource::Analytic, q, r, x0, p0)
        .unwrap()
        .with_inflation(lambda);
    let mut sr = SrEkf::new(model(), q, r, x0, p0)
        .unwrap()
        .with_inflation(lambda);
    let mut p = p0;
    for k in 0..20 {
        let u = Vector1::new(0.1 * f64::from(k));
        ekf.predict(&u).unwrap();
        sr.predict(&u).unwrap();
        p = a * p * a.transpose() * factor + q;
        let tol = 1e-13 * p.amax();
        assert!((ekf.covariance() - p).amax() <= tol, "ekf step {k}");
        assert!(
            (sr.covariance() - p).amax() <= 1e-12 * p.amax(),
            "sr-ekf step {k}"
        );
        if k % 5 == 0 {
            let z = Vector1::new(0.05);
            ekf.update(&z).unwrap();
            sr.update(&z).unwrap();
            p = ekf.covariance();
        }
    }
    // λ = 1 is no inflation: the plain filter is the one without the factor.
    let mut none = Ekf::new("ekf", model(), JacobianSource::Analytic, q, r, x0, p0).unwrap();
    let mut one = Ekf::new("ekf", model(), JacobianSource::Analytic, q, r, x0, p0)
        .unwrap()
        .with_inflation(1.0);
    for _ in 0..10 {
        none.predict(&Vector1::new(0.3)).unwrap();
        one.predict(&Vector1::new(0.3)).unwrap();
    }
    assert_eq!(none.covariance(), one.covariance());
}

#[test]
fn enkf_inflation_scales_the_analysis_anomalies() {
    let (x0, p0) = prior();
    let q = white_accel_q(0.2, DT);
    let r = Matrix1::new(SIGMA_Z * SIGMA_Z);
    let run = |inflation: f64| {
        let mut f = Enkf::new(
            model(),
            EnkfParams {
                members: 30,
                inflation,
            },
            q,
            r,
            x0,
            p0,
            estimator_rng(4, "enkf"),
        )
        .unwrap();
        f.predict(&Vector1::new(0.0)).unwrap();
        f.update(&Vector1::new(0.02)).unwrap();
        (f.state(), f.covariance())
    };
    let (x1, p1) = run(1.0);
    let (x2, p2) = run(1.25);
    assert!((x2 - x1).amax() < 1e-14);
    assert!((p2 - p1 * 1.5625).amax() < 1e-14 * p1.amax().max(1.0));
}

#[test]
fn the_bootstrap_resamples_below_ner_and_jitters_only_copies() {
    let (x0, p0) = prior();
    // No process noise, as on Lorenz-63: copies stay copies unless jittered.
    let q = Matrix2::zeros();
    let r = Matrix1::new(SIGMA_Z * SIGMA_Z);
    let pf = |ner: f64, reg: f64| {
        Pf::new(
            model(),
            PfParams {
                particles: 400,
                scheme: PfScheme::Bootstrap,
                ner,
                reg,
                ..PfParams::default()
            },
            q,
            r,
            x0,
            p0,
            estimator_rng(8, "pf"),
        )
        .unwrap()
    };
    let distinct = |f: &Pf<LinearModel<2, 1>, 2, 1>| {
        let (xs, _) = f.cloud();
        let mut v: Vec<[u64; 2]> = xs
            .iter()
            .map(|x| [x[0].to_bits(), x[1].to_bits()])
            .collect();
        v.sort_unstable();
        v.dedup();
        v.len()
    };
    // A reading that leaves the ESS far below 400 and one that hardly moves it.
    let sharp = Vector1::new(x0[0] + 0.3);
    // ner = 1: every update resamples; with reg = 0 copies remain.
    let mut plain = pf(1.0, 0.0);
    plain.update(&sharp).unwrap();
    assert_eq!(plain.resamplings(), 1);
    assert!(distinct(&plain) < 400, "resampling made no copies");
    // reg > 0: every copy is moved, so all 400 are distinct again, and the
    // particles drawn once are left where they were (bit for bit).
    let mut reg = pf(1.0, 0.9);
    let bits = |x: &nalgebra::Vector2<f64>| [x[0].to_bits(), x[1].to_bits()];
    let before: std::collections::HashSet<[u64; 2]> = reg.cloud().0.iter().map(bits).collect();
    reg.update(&sharp).unwrap();
    assert_eq!(reg.resamplings(), 1);
    assert_eq!(distinct(&reg), 400);
    let kept = reg
        .cloud()
        .0
        .iter()
        .filter(|x| before.contains(&bits(x)))
        .count();
    assert!(kept > 0, "no particle was drawn exactly once");
    assert!(kept < 400, "no copy was jittered");
    // ner = 0.2 with a likelihood nearly flat over the cloud (R = 100 against
    // the prior's spread of about 0.1): the ESS stays near N, above 0.2·N,
    // so there is no resampling; a reading 0.4 (7 σ_z) off leaves few
    // particles with weight in the sharp filter, which then resamples.
    let r_wide = Matrix1::new(100.0);
    let mut lazy = Pf::new(
        model(),
        PfParams {
            particles: 400,
            scheme: PfScheme::Bootstrap,
            ner: 0.2,
            ..PfParams::default()
        },
        q,
        r_wide,
        x0,
        p0,
        estimator_rng(8, "pf"),
    )
    .unwrap();
    lazy.update(&sharp).unwrap();
    assert_eq!(lazy.resamplings(), 0, "resampled with ESS above 0.2·N");
    let mut eager = pf(0.2, 0.0);
    eager.update(&Vector1::new(x0[0] + 0.4)).unwrap();
    assert_eq!(eager.resamplings(), 1, "did not resample a collapsed cloud");
}
