//! The sampling filters (`enkf`, `pf`) on a linear-Gaussian model: their
//! means and covariances approach the Kalman filter's as the sample grows, with
//! the error falling as `1/√N` (a factor √10 ≈ 3.16 per decade of N).
//!
//! Setup: the small-angle pendulum, `Q = white_accel_q(0.2)`, σ_z = 0.06 at
//! 10 Hz, 100 steps of a fixed sequence of readings and inputs (made once by
//! a Kalman filter in closed loop). Each filter runs it with 20 seeds at
//! N = 100, 1,000 and 10,000. The error of one step is
//! `(x − x_KF)ᵀ P_KF⁻¹ (x − x_KF)` for the mean and `‖P − P_KF‖_F² / ‖P_KF‖_F²`
//! for the covariance; the reported error is the root of their average over
//! steps and seeds. Tolerance: each decade's ratio within a factor 1.35 of √10
//! (that is, in [2.34, 4.27]), which 20 seeds × 100 correlated steps meet with
//! room (measured ratios are printed).
//!
//! The regularised PF's covariance is the exception, by design: its kernel
//! jitter inflates the cloud by `h²·P` at every resampling, and
//! `h² = (4/(N(n+2)))^{2/(n+4)} ∝ N^{−1/3}` at n = 2. Its covariance error must
//! fall at that rate (10^{1/3} ≈ 2.15 per decade, within ×1.35; measured 2.83
//! and 2.43); its mean error, which that inflation reaches through later gains,
//! falls by √10 within ×1.35 (measured 2.71 and 2.72). The bootstrap scheme,
//! which does not jitter, shows √10 for both (3.75/3.10 and 3.35/3.23); the
//! EnKF 3.11/3.16 and 3.30/2.99.

mod common;
use common::{DT, SIGMA_Z, prior, rng};
use estlab_estimators::{
    Enkf, EnkfParams, Estimator, Pf, PfParams, PfScheme, estimator_rng, mahalanobis_sq,
};
use estlab_model::{LinearModel, PendulumParams, white_accel_q};
use nalgebra::{Matrix1, Matrix2, Vector1, Vector2};
use rand_distr::{Distribution, StandardNormal};

const STEPS: usize = 100;
const SEEDS: u64 = 20;

struct Sequence {
    z: Vec<Option<f64>>,
    u: Vec<f64>,
    /// The Kalman filter's posterior at every step.
    kf: Vec<(Vector2<f64>, Matrix2<f64>)>,
}

fn model() -> LinearModel<2, 1> {
    LinearModel::small_angle_pendulum(&PendulumParams::default(), DT)
}

fn q() -> Matrix2<f64> {
    white_accel_q(0.2, DT)
}

/// Readings and inputs from a closed loop on the Kalman filter, and its estimates.
fn sequence() -> Sequence {
    let m = model();
    let (q, r) = (q(), SIGMA_Z * SIGMA_Z);
    let (mut x, mut p) = prior();
    let mut truth = Vector2::new(0.12, -0.3);
    let mut rng = rng(11);
    let q_chol = q.cholesky().unwrap().unpack();
    let mut seq = Sequence {
        z: vec![],
        u: vec![],
        kf: vec![],
    };
    for k in 0..STEPS {
        let z = (k % 5 == 0).then(|| {
            let n: f64 = StandardNormal.sample(&mut rng);
            truth[0] + SIGMA_Z * n
        });
        if let Some(z) = z {
            let s = (m.c * p * m.c.transpose())[0] + r;
            let gain = p * m.c.transpose() / s;
            x += gain * (z - (m.c * x)[0]);
            p = (Matrix2::identity() - gain * m.c) * p;
        }
        seq.z.push(z);
        seq.kf.push((x, p));
        let u = (-30.0 * x[0] - 8.0 * x[1]).clamp(-15.0, 15.0);
        seq.u.push(u);
        x = m.a * x + m.b * u;
        p = m.a * p * m.a.transpose() + q;
        let w = q_chol
            * Vector2::new(
                StandardNormal.sample(&mut rng),
                StandardNormal.sample(&mut rng),
            );
        truth = m.a * truth + m.b * u + w;
    }
    seq
}

/// `(mean error, covariance error)` of `make(seed)` against the KF, as above.
fn errors(seq: &Sequence, make: impl Fn(u64) -> Box<dyn Estimator<2, 1>>) -> (f64, f64) {
    let (mut ex, mut ep, mut count) = (0.0, 0.0, 0.0);
    for seed in 0..SEEDS {
        let mut f = make(seed);
        for k in 0..STEPS {
            if let Some(z) = seq.z[k] {
                f.update(&Vector1::new(z)).unwrap();
            }
            let (x_kf, p_kf) = seq.kf[k];
            ex += mahalanobis_sq(&(f.state() - x_kf), &p_kf).unwrap();
            ep += (f.covariance() - p_kf).norm_squared() / p_kf.norm_squared();
            count += 1.0;
            f.predict(&Vector1::new(seq.u[k])).unwrap();
        }
    }
    ((ex / count).sqrt(), (ep / count).sqrt())
}

const SIZES: [usize; 3] = [100, 1_000, 10_000];
const SQRT10: f64 = 3.162_277_660_168_379_5;
const SLACK: f64 = 1.35;

fn check_rate(what: &str, errs: &[f64; 3], per_decade: f64) {
    for d in 0..2 {
        let ratio = errs[d] / errs[d + 1];
        println!(
            "{what}: N {} → {}: error {:.4e} → {:.4e}, ratio {ratio:.3} (expected {per_decade:.3})",
            SIZES[d],
            SIZES[d + 1],
            errs[d],
            errs[d + 1]
        );
        assert!(
            ratio >= per_decade / SLACK && ratio <= per_decade * SLACK,
            "{what}: the error fell by {ratio:.3} from N = {} to {}, expected {per_decade:.3} within ×{SLACK}",
            SIZES[d],
            SIZES[d + 1]
        );
    }
}

fn rates(
    seq: &Sequence,
    make: impl Fn(usize, u64) -> Box<dyn Estimator<2, 1>>,
) -> ([f64; 3], [f64; 3]) {
    let (mut ex, mut ep) = ([0.0; 3], [0.0; 3]);
    for (i, n) in SIZES.iter().enumerate() {
        (ex[i], ep[i]) = errors(seq, |seed| make(*n, seed));
    }
    (ex, ep)
}

#[test]
fn enkf_approaches_the_kalman_filter_as_one_over_root_n() {
    let seq = sequence();
    let (x0, p0) = prior();
    let (ex, ep) = rates(&seq, |members, seed| {
        let params = EnkfParams {
            members,
            ..EnkfParams::default()
        };
        Box::new(
            Enkf::new(
                model(),
                params,
                q(),
                Matrix1::new(SIGMA_Z * SIGMA_Z),
                x0,
                p0,
                estimator_rng(seed, "enkf"),
            )
            .unwrap(),
        )
    });
    check_rate("enkf mean", &ex, SQRT10);
    check_rate("enkf covariance", &ep, SQRT10);
    // And it is close at 10,000 members: within a few per cent of P.
    assert!(ex[2] < 0.05 && ep[2] < 0.05, "{ex:?} {ep:?}");
}

fn pf(scheme: PfScheme) -> impl Fn(usize, u64) -> Box<dyn Estimator<2, 1>> {
    move |particles, seed| {
        let (x0, p0) = prior();
        let params = PfParams {
            particles,
            scheme,
            ..PfParams::default()
        };
        Box::new(
            Pf::new(
                model(),
                params,
                q(),
                Matrix1::new(SIGMA_Z * SIGMA_Z),
                x0,
                p0,
                estimator_rng(seed, "pf"),
            )
            .unwrap(),
        )
    }
}

#[test]
fn bootstrap_pf_approaches_the_kalman_filter_as_one_over_root_n() {
    let seq = sequence();
    let (ex, ep) = rates(&seq, pf(PfScheme::Bootstrap));
    check_rate("pf bootstrap mean", &ex, SQRT10);
    check_rate("pf bootstrap covariance", &ep, SQRT10);
}

#[test]
fn regularised_pf_mean_as_one_over_root_n_covariance_at_the_kernel_rate() {
    let seq = sequence();
    let (ex, ep) = rates(&seq, pf(PfScheme::Regularised));
    check_rate("pf regularised mean", &ex, SQRT10);
    check_rate("pf regularised covariance", &ep, 10f64.powf(1.0 / 3.0));
}

#[test]
fn same_seed_and_label_same_draws_other_label_other_draws() {
    let seq = sequence();
    let run = |label: &str| {
        let (x0, p0) = prior();
        let mut f = Pf::new(
            model(),
            PfParams::default(),
            q(),
            Matrix1::new(SIGMA_Z * SIGMA_Z),
            x0,
            p0,
            estimator_rng(3, label),
        )
        .unwrap();
        for k in 0..STEPS {
            if let Some(z) = seq.z[k] {
                f.update(&Vector1::new(z)).unwrap();
            }
            f.predict(&Vector1::new(seq.u[k])).unwrap();
        }
        f.state()
    };
    assert_eq!(run("pf"), run("pf"));
    assert_ne!(run("pf"), run("pf@2"));
}

#[test]
fn progressive_correction_resamples_where_bootstrap_would_collapse() {
    // A reading 12 σ away from a confident prior: the bootstrap filter keeps a
    // handful of particles; progressive correction keeps the cloud spread
    // (ESS-limited stages, each followed by resampling and jitter).
    let (x0, _) = prior();
    let p0 = Matrix2::new(0.01f64.powi(2), 0.0, 0.0, 0.05f64.powi(2));
    let z = Vector1::new(x0[0] + 12.0 * 0.01);
    let spread = |scheme| {
        let params = PfParams {
            particles: 1_000,
            scheme,
            ..PfParams::default()
        };
        let mut f = Pf::new(
            model(),
            params,
            q(),
            Matrix1::new(0.01 * 0.01),
            x0,
            p0,
            estimator_rng(1, "pf"),
        )
        .unwrap();
        f.update(&z).unwrap();
        let (particles, _) = f.cloud();
        let mut distinct: Vec<_> = particles.iter().map(|p| p[0].to_bits()).collect();
        distinct.sort_unstable();
        distinct.dedup();
        (distinct.len(), f.resamplings(), f.state()[0])
    };
    let (boot, boot_resamplings, theta_boot) = spread(PfScheme::Bootstrap);
    let (reg, reg_resamplings, theta) = spread(PfScheme::Regularised);
    // The KF posterior mean here: x0 + P/(P+R)·(z − x0) = x0 + 6 σ, six prior
    // σ from the prior mean, where hardly a prior particle lies.
    let kf = x0[0] + 0.5 * 12.0 * 0.01;
    println!(
        "bootstrap: {boot} distinct particles, θ̂ {theta_boot:.4}; regularised: {reg} distinct, \
         {reg_resamplings} resamplings, θ̂ {theta:.4}; KF {kf:.4}"
    );
    assert_eq!(boot_resamplings, 1);
    assert!(boot < 50, "bootstrap kept {boot} distinct particles");
    assert!(reg_resamplings >= 2, "{reg_resamplings}");
    assert_eq!(reg, 1_000, "jitter makes every particle distinct");
    // Five stages move the cloud most of the way, not all of it (the last
    // stage applies what is left to a cloud still short of the posterior):
    // closer to the KF than the bootstrap filter, within 1.5 prior σ of it.
    assert!(
        (theta - kf).abs() < (theta_boot - kf).abs(),
        "{theta} vs {theta_boot}, KF {kf}"
    );
    assert!((theta - kf).abs() < 0.015, "{theta} vs {kf}");
}
