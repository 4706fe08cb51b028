//! No heap allocation in `update` and `accelerations` (counting global allocator).
#![allow(unsafe_code)]

mod multibody_common;
use multibody_common::*;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    // Only the test's own thread is counted: the harness's threads may allocate meanwhile.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

fn count() {
    if COUNTING.try_with(|c| c.get()).unwrap_or(false) {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: forwards to the system allocator unchanged, only counting calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc_zeroed(l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, s: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(p, l, s) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// 1000 update + tyre forces + accelerations calls of the closed-loop vehicle-shaped model
/// (RK4 with preallocated stage buffers) allocate nothing (counted on this thread only).
#[test]
fn update_and_accelerations_do_not_allocate() {
    let mut v = vehicle();
    let (mut q, mut qd) = initial_state(&v, 12.0);
    let mut rk = Rk4::new(q.len());
    let mut worst = 0.0_f64;
    // warm-up step outside the counted region
    rk.step(&mut v, &mut q, &mut qd, 1e-3, &mut |_| {});
    COUNTING.with(|c| c.set(true));
    let before = ALLOCS.load(Ordering::SeqCst);
    for _ in 0..250 {
        rk.step(&mut v, &mut q, &mut qd, 1e-3, &mut |m| {
            worst = worst.max(m.constraint_residual())
        });
    }
    let after = ALLOCS.load(Ordering::SeqCst);
    assert_eq!(
        after - before,
        0,
        "allocations in 1000 update+accelerations calls"
    );
    assert!(worst < 1e-10);
    // positive control: the counter does see allocations
    let x = std::hint::black_box(vec![1u8; 64]);
    assert!(ALLOCS.load(Ordering::SeqCst) > after && x.len() == 64);
}
