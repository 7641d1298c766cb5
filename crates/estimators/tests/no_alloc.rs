//! A 2-state predict or update allocates nothing: counted by a global allocator.

mod common;
use common::{DT, model_based, naive};
use estlab_model::{Pendulum, PendulumParams, white_accel_q};
use nalgebra::Vector1;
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

#[test]
fn predict_and_update_do_not_allocate() {
    let model = Pendulum::new(PendulumParams::default(), DT);
    let mut all = model_based(model, white_accel_q(0.2, DT), 0.0036);
    all.push(naive(0.0036));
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
