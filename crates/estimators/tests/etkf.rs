//! The square-root ensemble filters (`etkf`, `letkf`) against the Kalman
//! update of their own sample moments, on linear models where it is exact.
//!
//! For a linear `h` the ETKF's analysis must give, to round-off: the mean
//! `x̄ + K(z − Hx̄)` and the sample covariance `(I − KH)P`, with `P` the
//! forecast sample covariance and `K = PHᵀ(HPHᵀ + R)⁻¹` — whatever the
//! ensemble. Inflation scales the anomalies and the rotation keeps both
//! moments. The LETKF with every reading in range at full weight (step taper,
//! a radius covering the ring) is the ETKF, state by state.

use estlab_estimators::{
    Estimator, Etkf, EtkfParams, Letkf, LetkfParams, Taper, estimator_rng, ring_distance,
};
use estlab_model::LinearModel;
use nalgebra::{SMatrix, SVector};

fn model3() -> LinearModel<3, 2> {
    LinearModel {
        a: SMatrix::<f64, 3, 3>::new(1.0, 0.05, 0.0, -0.1, 0.98, 0.02, 0.0, 0.03, 0.99),
        b: SVector::<f64, 3>::new(0.0, 0.1, 0.0),
        c: SMatrix::<f64, 2, 3>::new(1.0, 0.0, 0.5, 0.0, 1.0, -0.3),
        dt: 0.05,
    }
}

fn r2() -> SMatrix<f64, 2, 2> {
    SMatrix::<f64, 2, 2>::new(0.04, 0.01, 0.01, 0.09)
}

fn prior3() -> (SVector<f64, 3>, SMatrix<f64, 3, 3>) {
    (
        SVector::<f64, 3>::new(0.3, -0.2, 1.0),
        SMatrix::<f64, 3, 3>::new(0.5, 0.1, 0.0, 0.1, 0.4, 0.05, 0.0, 0.05, 0.3),
    )
}

fn moments<const N: usize>(xs: &[SVector<f64, N>]) -> (SVector<f64, N>, SMatrix<f64, N, N>) {
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<SVector<f64, N>>() / n;
    let mut p = SMatrix::<f64, N, N>::zeros();
    for x in xs {
        p += (x - mean) * (x - mean).transpose();
    }
    (mean, p / (n - 1.0))
}

fn close<const R: usize, const C: usize>(
    a: &SMatrix<f64, R, C>,
    b: &SMatrix<f64, R, C>,
    tol: f64,
    what: &str,
) {
    let scale = b.amax().max(1.0);
    assert!(
        (a - b).amax() <= tol * scale,
        "{what}: {a} vs {b} (max diff {:e})",
        (a - b).amax()
    );
}

fn etkf(params: EtkfParams, seed: u64) -> Etkf<LinearModel<3, 2>, 3, 2> {
    let (x0, p0) = prior3();
    Etkf::new(
        model3(),
        params,
        SMatrix::zeros(),
        r2(),
        x0,
        p0,
        estimator_rng(seed, "etkf"),
    )
    .unwrap()
}

/// The Kalman update of `(x̄, P)` by the readings `present` of `z`.
fn kalman(
    x: &SVector<f64, 3>,
    p: &SMatrix<f64, 3, 3>,
    z: &SVector<f64, 2>,
    present: [bool; 2],
) -> (SVector<f64, 3>, SMatrix<f64, 3, 3>) {
    let rows: Vec<usize> = (0..2).filter(|&j| present[j]).collect();
    let h = nalgebra::DMatrix::from_fn(rows.len(), 3, |i, k| model3().c[(rows[i], k)]);
    let r = nalgebra::DMatrix::from_fn(rows.len(), rows.len(), |i, k| r2()[(rows[i], rows[k])]);
    let pd = nalgebra::DMatrix::from_column_slice(3, 3, p.as_slice());
    let s = &h * &pd * h.transpose() + r;
    let k = &pd * h.transpose() * s.try_inverse().unwrap();
    let nu = nalgebra::DVector::from_fn(rows.len(), |i, _| z[rows[i]])
        - &h * nalgebra::DVector::from_column_slice(x.as_slice());
    let dx = &k * nu;
    let pp = (nalgebra::DMatrix::identity(3, 3) - &k * &h) * &pd;
    (
        x + SVector::<f64, 3>::from_column_slice(dx.as_slice()),
        SMatrix::<f64, 3, 3>::from_column_slice(pp.as_slice()),
    )
}

#[test]
fn the_etkf_analysis_is_the_kalman_update_of_its_sample_moments() {
    let z = SVector::<f64, 2>::new(0.55, -0.1);
    for (members, seed) in [(4usize, 1u64), (8, 2), (50, 3)] {
        for present in [[true, true], [true, false], [false, true]] {
            let mut f = etkf(
                EtkfParams {
                    members,
                    ..EtkfParams::default()
                },
                seed,
            );
            f.predict(&SVector::<f64, 1>::new(0.2)).unwrap();
            let (xf, pf) = moments(f.members());
            let (xa, pa) = kalman(&xf, &pf, &z, present);
            f.update_masked(&z, &present).unwrap();
            let (xm, pm) = moments(f.members());
            close(
                &xm,
                &xa,
                1e-12,
                &format!("mean, {members} members, {present:?}"),
            );
            close(
                &pm,
                &pa,
                1e-12,
                &format!("covariance, {members} members, {present:?}"),
            );
            // The reported moments are the members'.
            close(&f.state(), &xm, 1e-14, "state()");
            close(&f.covariance(), &pm, 1e-14, "covariance()");
        }
    }
}

#[test]
fn inflation_scales_the_anomalies_and_the_rotation_keeps_both_moments() {
    let z = SVector::<f64, 2>::new(0.55, -0.1);
    let plain = |p: EtkfParams| {
        let mut f = etkf(p, 7);
        f.predict(&SVector::<f64, 1>::new(0.0)).unwrap();
        f.update(&z).unwrap();
        moments(f.members())
    };
    let base = EtkfParams {
        members: 9,
        ..EtkfParams::default()
    };
    let (x1, p1) = plain(base);
    let (x2, p2) = plain(EtkfParams {
        inflation: 1.3,
        ..base
    });
    close(&x2, &x1, 1e-12, "inflated mean");
    close(&p2, &(p1 * 1.69), 1e-12, "inflated covariance");
    let (x3, p3) = plain(EtkfParams {
        rotate: true,
        ..base
    });
    close(&x3, &x1, 1e-12, "rotated mean");
    close(&p3, &p1, 1e-12, "rotated covariance");
}

#[test]
fn the_letkf_with_every_reading_at_full_weight_is_the_etkf() {
    // A ring of 5 states, each read directly (C = I), R diagonal (the LETKF
    // needs uncorrelated readings).
    let a = SMatrix::<f64, 5, 5>::from_fn(|i, k| {
        if i == k {
            0.97
        } else if (i + 1) % 5 == k {
            0.05
        } else {
            0.0
        }
    });
    let model = LinearModel {
        a,
        b: SVector::<f64, 5>::zeros(),
        c: SMatrix::<f64, 5, 5>::identity(),
        dt: 0.05,
    };
    let r = SMatrix::<f64, 5, 5>::from_fn(|i, k| if i == k { 0.5 } else { 0.0 });
    let x0 = SVector::<f64, 5>::new(1.0, 0.0, -0.5, 0.2, 0.3);
    let p0 = SMatrix::<f64, 5, 5>::identity() * 0.4;
    let z = SVector::<f64, 5>::new(0.8, 0.1, -0.3, 0.0, 0.6);
    let members = 7;
    let mut e = Etkf::new(
        model,
        EtkfParams {
            members,
            ..EtkfParams::default()
        },
        SMatrix::zeros(),
        r,
        x0,
        p0,
        estimator_rng(5, "x"),
    )
    .unwrap();
    let mut l = Letkf::new(
        model,
        LetkfParams {
            members,
            radius: 10.0,
            taper: Taper::Step,
            ..LetkfParams::default()
        },
        [0, 1, 2, 3, 4],
        SMatrix::zeros(),
        r,
        x0,
        p0,
        estimator_rng(5, "x"),
    )
    .unwrap();
    for step in 0..4 {
        e.predict(&SVector::<f64, 1>::zeros()).unwrap();
        l.predict(&SVector::<f64, 1>::zeros()).unwrap();
        e.update(&z).unwrap();
        l.update(&z).unwrap();
        close(
            &l.state(),
            &e.state(),
            1e-12,
            &format!("mean at step {step}"),
        );
        close(
            &l.covariance(),
            &e.covariance(),
            1e-12,
            &format!("covariance at step {step}"),
        );
    }
}

#[test]
fn the_tapers_and_the_ring_distance() {
    assert_eq!(ring_distance(0, 39, 40), 1.0);
    assert_eq!(ring_distance(3, 23, 40), 20.0);
    assert_eq!(ring_distance(5, 5, 40), 0.0);
    let gc = Taper::GaspariCohn;
    assert_eq!(gc.weight(0.0, 4.0), 1.0);
    // Continuous where the two pieces meet (z = 1, d = 1.82·radius) and zero
    // from z = 2 on; decreasing in between.
    let c = 4.0 * 1.82;
    assert!((gc.weight(c * (1.0 - 1e-12), 4.0) - gc.weight(c * (1.0 + 1e-12), 4.0)).abs() < 1e-9);
    assert!(gc.weight(2.0 * c, 4.0).abs() < 1e-12);
    assert_eq!(gc.weight(2.0 * c + 0.1, 4.0), 0.0);
    let mut last = 1.0;
    for k in 1..60 {
        let w = gc.weight(f64::from(k) * 0.25, 4.0);
        assert!(w <= last && w >= 0.0, "not decreasing at {k}");
        last = w;
    }
    // Gaspari & Cohn's value at z = 1: 1 − 5/3 + 5/8 + 1/2 − 1/4 = 5/24.
    assert!((gc.weight(c, 4.0) - 5.0 / 24.0).abs() < 1e-12);
    assert_eq!(Taper::Step.weight(4.0, 4.0), 1.0);
    assert_eq!(Taper::Step.weight(4.01, 4.0), 0.0);
}

/// Each state's local analysis is an ETKF whose reading `j` has the variance
/// `R_jj/ρ_j`: so, state by state, the LETKF's analysis mean and variance are
/// those of the Kalman update of the forecast sample moments with that R
/// (over the readings with ρ > 10⁻³), which is computed here independently.
#[test]
fn each_local_analysis_is_the_kalman_update_with_the_tapered_variances() {
    const N: usize = 8;
    let a = SMatrix::<f64, N, N>::from_fn(|i, k| {
        if i == k {
            0.95
        } else if (i + 1) % N == k {
            0.08
        } else {
            0.0
        }
    });
    let model = LinearModel {
        a,
        b: SVector::<f64, N>::zeros(),
        c: SMatrix::<f64, N, N>::identity(),
        dt: 0.05,
    };
    let r_diag: [f64; N] = [0.3, 0.5, 0.2, 0.4, 0.6, 0.3, 0.25, 0.45];
    let r = SMatrix::<f64, N, N>::from_fn(|i, k| if i == k { r_diag[i] } else { 0.0 });
    let x0 = SVector::<f64, N>::from_fn(|i, _| (i as f64 * 0.7).sin());
    let p0 = SMatrix::<f64, N, N>::from_fn(|i, k| if i == k { 0.5 } else { 0.1 });
    let z =
        SVector::<f64, N>::from_fn(|i, _| (i as f64 * 0.7).sin() + 0.3 * (i as f64 - 3.5) / 4.0);
    let (radius, taper) = (1.0, Taper::GaspariCohn);
    let mut l = Letkf::new(
        model,
        LetkfParams {
            members: 12,
            radius,
            taper,
            ..LetkfParams::default()
        },
        std::array::from_fn(|j| j),
        SMatrix::zeros(),
        r,
        x0,
        p0,
        estimator_rng(3, "l"),
    )
    .unwrap();
    l.predict(&SVector::<f64, 1>::zeros()).unwrap();
    let (xf, pf) = moments(l.members());
    l.update(&z).unwrap();
    let (xa, pa) = moments(l.members());
    for k in 0..N {
        // The readings in range of state k and their tapered variances.
        let near: Vec<(usize, f64)> = (0..N)
            .map(|j| (j, taper.weight(ring_distance(k, j, N), radius)))
            .filter(|&(_, rho)| rho > 1e-3)
            .collect();
        assert!(near.len() < N, "the radius should leave some readings out");
        let h = nalgebra::DMatrix::from_fn(
            near.len(),
            N,
            |i, c| if c == near[i].0 { 1.0 } else { 0.0 },
        );
        let rt = nalgebra::DMatrix::from_fn(near.len(), near.len(), |i, c| {
            if i == c {
                r_diag[near[i].0] / near[i].1
            } else {
                0.0
            }
        });
        let p = nalgebra::DMatrix::from_column_slice(N, N, pf.as_slice());
        let s = &h * &p * h.transpose() + rt;
        let gain = &p * h.transpose() * s.try_inverse().unwrap();
        let nu = nalgebra::DVector::from_fn(near.len(), |i, _| z[near[i].0] - xf[near[i].0]);
        let mean = xf[k] + (&gain * nu)[k];
        let var = ((nalgebra::DMatrix::identity(N, N) - &gain * &h) * &p)[(k, k)];
        assert!(
            (xa[k] - mean).abs() < 1e-12,
            "state {k}: mean {} vs {mean}",
            xa[k]
        );
        assert!(
            (pa[(k, k)] - var).abs() < 1e-12,
            "state {k}: variance {} vs {var}",
            pa[(k, k)]
        );
    }
}
