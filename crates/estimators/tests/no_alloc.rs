//! A predict or update allocates nothing: counted by a global allocator, for every
//! estimator on the 2-state pendulum and for the faer filters on the 20- and
//! 64-state chains too (where faer's products are blocked).
//!
//! The count is the calling thread's own: libtest's main thread allocates now
//! and then while a test runs (about one run in 150 saw 2–4 such allocations
//! land inside a counting window), and every filter here runs on the thread
//! that calls it (faer with `Par::Seq`, `docs/estimators.md`).
// A counting global allocator needs `unsafe` (GlobalAlloc); it only forwards
// to the system allocator.
#![allow(unsafe_code)]

mod common;
use common::{DT, model_based, naive};
use estlab_estimators::{Estimator, FaerEkf, FaerUkf, SrCkf, SrEkf, SrUkf, UkfParams};
use estlab_model::{Pendulum, PendulumChain, PendulumParams, white_accel_q};
use nalgebra::{SMatrix, SVector, Vector1};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    /// Allocations made by this thread (const-initialised: no allocation of its own).
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

/// This thread's allocations so far.
fn allocations() -> usize {
    ALLOCATIONS.with(Cell::get)
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // `try_with`: a thread being torn down has no counter left.
        let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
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
    let before = allocations();
    for k in 0..200 {
        match k % 3 {
            0 => est.update(&z).map(|_| ()).unwrap(),
            1 => est.update_masked(&z, &partial).map(|_| ()).unwrap(),
            _ => {}
        }
        est.predict(&Vector1::new(0.1)).unwrap();
    }
    allocations() - before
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
    // The counter sees an allocation on this thread.
    let before = allocations();
    drop(std::hint::black_box(vec![0u8; 16]));
    assert_eq!(
        allocations() - before,
        1,
        "the counting allocator missed a Vec"
    );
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
        let before = allocations();
        for k in 0..1000 {
            if k % 5 == 0 {
                est.update(&Vector1::new(0.1 + 1e-3 * f64::from(k % 7)))
                    .unwrap();
            }
            est.predict(&nalgebra::Vector1::new(-2.0)).unwrap();
        }
        let after = allocations();
        assert_eq!(
            after - before,
            0,
            "{} allocated {} times in 1000 steps",
            est.name(),
            after - before
        );
    }
}
