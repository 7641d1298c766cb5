//! The faer filters compute what the nalgebra filters compute: on the 20-state
//! chain of coupled pendulums (10 angles measured), over 300 steps with full,
//! partial (every other sensor) and missing readings, `ekf-faer` equals
//! `ekf-analytic` and `ukf-faer` equals `ukf` to ≤ 1e-10 (relative to max(1, |b|)),
//! in the state, the covariance, ν and S.

mod common;
use common::assert_close;
use estlab_estimators::{Ekf, Estimator, FaerEkf, FaerUkf, JacobianSource, Ukf, UkfParams};
use estlab_model::{PendulumChain, PendulumParams};
use nalgebra::{SMatrix, SVector, Vector1};

const N: usize = 20;
const M: usize = 10;
const TOL: f64 = 1e-10;

fn chain() -> PendulumChain<N, M> {
    PendulumChain::new(PendulumParams::default(), 2.0, 0.02).unwrap()
}

fn prior() -> (SVector<f64, N>, SMatrix<f64, N, N>) {
    let x0 = SVector::<f64, N>::from_fn(|i, _| {
        if i % 2 == 0 {
            0.05 * ((i / 2) as f64 + 1.0).sin()
        } else {
            0.02 * (i as f64).cos()
        }
    });
    // A full (not diagonal) prior, so every product has work to do.
    let a = SMatrix::<f64, N, N>::from_fn(|i, j| 0.01 * (((i * 7 + j * 3) % 11) as f64 - 5.0));
    let p0 = a * a.transpose() + SMatrix::<f64, N, N>::identity() * 0.01;
    (x0, p0)
}

fn compare(a: &mut dyn Estimator<N, M>, b: &mut dyn Estimator<N, M>) {
    for k in 0..300usize {
        let z = SVector::<f64, M>::from_fn(|i, _| 0.05 * ((k * 7 + i * 3) as f64 * 0.01).sin());
        let present: [bool; M] = std::array::from_fn(|i| match k % 3 {
            0 => true,
            1 => i % 2 == 0,
            _ => false,
        });
        if present.iter().any(|p| *p) {
            let ia = a.update_masked(&z, &present).unwrap();
            let ib = b.update_masked(&z, &present).unwrap();
            let what = format!("{} vs {} step {k}", a.name(), b.name());
            assert_close(
                ia.nu.as_slice(),
                ib.nu.as_slice(),
                TOL,
                &format!("{what} ν"),
            );
            assert_close(ia.s.as_slice(), ib.s.as_slice(), TOL, &format!("{what} S"));
        }
        let what = format!("{} vs {} step {k}", a.name(), b.name());
        assert_close(
            a.state().as_slice(),
            b.state().as_slice(),
            TOL,
            &format!("{what} x"),
        );
        assert_close(
            a.covariance().as_slice(),
            b.covariance().as_slice(),
            TOL,
            &format!("{what} P"),
        );
        let u = Vector1::new(0.5 * (k as f64 * 0.05).sin());
        a.predict(&u).unwrap();
        b.predict(&u).unwrap();
    }
}

#[test]
fn faer_and_nalgebra_ekfs_agree_on_20_states() {
    let (x0, p0) = prior();
    let q = SMatrix::<f64, N, N>::identity() * 1e-4;
    let r = SMatrix::<f64, M, M>::identity() * 0.0036;
    let mut nalg = Ekf::new(
        "ekf-analytic",
        chain(),
        JacobianSource::Analytic,
        q,
        r,
        x0,
        p0,
    )
    .unwrap();
    let mut faer = FaerEkf::new(chain(), q, r, x0, p0).unwrap();
    compare(&mut faer, &mut nalg);
}

#[test]
fn faer_and_nalgebra_ukfs_agree_on_20_states() {
    let (x0, p0) = prior();
    let q = SMatrix::<f64, N, N>::identity() * 1e-4;
    let r = SMatrix::<f64, M, M>::identity() * 0.0036;
    // κ = 0: the default κ = 3 − n would give a negative centre weight at n = 20.
    let params = UkfParams {
        alpha: 1.0,
        beta: 2.0,
        kappa: Some(0.0),
    };
    let mut nalg = Ukf::new(chain(), params, q, r, x0, p0).unwrap();
    let mut faer = FaerUkf::new(chain(), params, q, r, x0, p0).unwrap();
    compare(&mut faer, &mut nalg);
}

#[test]
fn faer_filters_refuse_what_the_nalgebra_filters_refuse() {
    let (x0, p0) = prior();
    let q = SMatrix::<f64, N, N>::identity() * 1e-4;
    let r = SMatrix::<f64, M, M>::identity() * 0.0036;
    let mut bad = p0;
    bad[(3, 3)] = -1.0;
    let e = FaerEkf::new(chain(), q, r, x0, bad).unwrap_err();
    let n = Ekf::new(
        "ekf-analytic",
        chain(),
        JacobianSource::Analytic,
        q,
        r,
        x0,
        bad,
    )
    .unwrap_err();
    assert_eq!(e, n);
    let e = FaerUkf::new(chain(), UkfParams::default(), q, -r, x0, p0).unwrap_err();
    let n = Ukf::new(chain(), UkfParams::default(), q, -r, x0, p0).unwrap_err();
    assert_eq!(e, n);
    let mut f = FaerEkf::new(chain(), q, r, x0, p0).unwrap();
    let z = SVector::<f64, M>::from_fn(|i, _| if i == 2 { f64::NAN } else { 0.0 });
    assert!(f.update(&z).is_err(), "a NaN reading must be an error");
}
