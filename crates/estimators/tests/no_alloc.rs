//! A predict or update allocates nothing: counted by a global allocator, for every
//! estimator on the 2-state pendulum and for the faer filters on the 20- and
//! 64-state chains too (where faer's products are blocked). One test function,
//! so no other test thread allocates while it counts.
// A counting global allocator needs `unsafe` (GlobalAlloc); it only forwards
// to the system allocator.
#![allow(unsafe_code)]

mod common;
use common::{DT, model_based, naive};
use estlab_estimators::{Estimator, FaerEkf, FaerUkf, SrCkf, SrEkf, SrUkf, UkfParams};
use estlab_model::{Pendulum, PendulumChain, PendulumParams, white_accel_q};
use nalgebra::{SMatrix, SVector, Vector1};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations during 200 steps of `est` after a warm-up step.
fn chain_allocations<const N: usize, const M: usize>(est: &mut dyn Estimator<N, M>) -> usize {
    let z = SVector::<f64, M>::from_element(0.01);
    let mut partial = [true; M];
    partial[0] = false;
    est.update(&z).unwrap();
    est.update_masked(&z, &partial).unwrap();
    est.predict(&Vector1::new(0.1)).unwrap();
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    for k in 0..200 {
        match k % 3 {
            0 => est.update(&z).map(|_| ()).unwrap(),
            1 => est.update_masked(&z, &partial).map(|_| ()).unwrap(),
            _ => {}
        }
        est.predict(&Vector1::new(0.1)).unwrap();
    }
    ALLOCATIONS.load(Ordering::SeqCst) - before
}

fn faer_filters<const N: usize, const M: usize>() -> Vec<Box<dyn Estimator<N, M>>> {
    let chain = PendulumChain::<N, M>::new(PendulumParams::default(), 2.0, DT).unwrap();
    let q = SMatrix::<f64, N, N>::identity() * 1e-4;
    let r = SMatrix::<f64, M, M>::identity() * 0.0036;
    let (x0, p0) = (
        SVector::<f64, N>::zeros(),
        SMatrix::<f64, N, N>::identity() * 0.01,
    );
    let ukf = UkfParams {
        kappa: Some(0.0),
        ..UkfParams::default()
    };
    vec![
        Box::new(FaerEkf::new(chain, q, r, x0, p0).unwrap()),
        Box::new(FaerUkf::new(chain, ukf, q, r, x0, p0).unwrap()),
    ]
}

/// The square-root filters (nalgebra, one pre-array buffer allocated at
/// construction) on the chain.
fn sr_filters<const N: usize, const M: usize>() -> Vec<Box<dyn Estimator<N, M>>> {
    let chain = PendulumChain::<N, M>::new(PendulumParams::default(), 2.0, DT).unwrap();
    let q = SMatrix::<f64, N, N>::identity() * 1e-4;
    let r = SMatrix::<f64, M, M>::identity() * 0.0036;
    let (x0, p0) = (
        SVector::<f64, N>::zeros(),
        SMatrix::<f64, N, N>::identity() * 0.01,
    );
    let ukf = UkfParams {
        kappa: Some(0.0),
        ..UkfParams::default()
    };
    vec![
        Box::new(SrUkf::new(chain, ukf, q, r, x0, p0).unwrap()),
        Box::new(SrCkf::new(chain, q, r, x0, p0).unwrap()),
        Box::new(SrEkf::new(chain, q, r, x0, p0).unwrap()),
    ]
}

#[test]
fn predict_and_update_do_not_allocate() {
    for est in faer_filters::<20, 10>().iter_mut() {
        let n = chain_allocations(est.as_mut());
        assert_eq!(
            n,
            0,
            "{} (20 states) allocated {n} times in 200 steps",
            est.name()
        );
    }
    for est in sr_filters::<20, 10>().iter_mut() {
        let n = chain_allocations(est.as_mut());
        assert_eq!(
            n,
            0,
            "{} (20 states) allocated {n} times in 200 steps",
            est.name()
        );
    }
    for est in faer_filters::<64, 32>().iter_mut() {
        let n = chain_allocations(est.as_mut());
        assert_eq!(
            n,
            0,
            "{} (64 states) allocated {n} times in 200 steps",
            est.name()
        );
    }
    let model = Pendulum::new(PendulumParams::default(), DT);
    let mut all = model_based(model, white_accel_q(0.2, DT), 0.0036);
    all.push(naive(0.0036));
    let (q, r) = (white_accel_q(0.2, DT), nalgebra::Matrix1::new(0.0036));
    let (x0, p0) = common::prior();
    all.push(Box::new(
        SrUkf::new(model, UkfParams::default(), q, r, x0, p0).unwrap(),
    ));
    all.push(Box::new(SrCkf::new(model, q, r, x0, p0).unwrap()));
    all.push(Box::new(SrEkf::new(model, q, r, x0, p0).unwrap()));
    for est in all.iter_mut() {
        // Warm up (first calls may touch lazily initialised state elsewhere).
        est.update(&Vector1::new(0.1)).unwrap();
        est.predict(&nalgebra::Vector1::new(1.0)).unwrap();
        let before = ALLOCATIONS.load(Ordering::SeqCst);
        for k in 0..1000 {
            if k % 5 == 0 {
                est.update(&Vector1::new(0.1 + 1e-3 * f64::from(k % 7)))
                    .unwrap();
            }
            est.predict(&nalgebra::Vector1::new(-2.0)).unwrap();
        }
        let after = ALLOCATIONS.load(Ordering::SeqCst);
        assert_eq!(
            after - before,
            0,
            "{} allocated {} times in 1000 steps",
            est.name(),
            after - before
        );
    }
}
