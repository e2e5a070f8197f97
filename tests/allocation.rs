//! The native integrators allocate nothing per step: a counting global allocator counts
//! heap allocations (and reallocations) made by the current thread during `step` calls
//! after `init`, and the count must be exactly zero. A count, not a timing.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use flexarm::ClosedLoop;
use flexarm::integrate::{ExplicitRk, Exponential, Integrator, Linearisation, Sdirk4, SemiImplicitEuler};
use flexarm::model::{Gravity, HModel, HSum, SineViscous};
use flexarm::paper::Fig5Bench;

struct Counting;

thread_local! {
    // Per thread, so allocations by the test harness or other tests running in parallel
    // are not counted. `const` initialisation: no lazy allocation inside the allocator.
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn bump() {
    // `try_with`: the slot may be gone while the thread shuts down.
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        bump();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        bump();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        bump();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> u64 {
    ALLOCATIONS.with(Cell::get)
}

/// Allocations made by `steps` calls of `step` after `init` on the fig5-bench loop with `n`
/// segments and h-model `h`; also checks the run advanced.
fn allocations_in_steps(integ: &mut dyn Integrator, n: usize, h: &dyn HModel, steps: usize) -> u64 {
    let p = Fig5Bench::new(n).unwrap();
    let mut sys = ClosedLoop::new(p.arm(), h, p.controller()).unwrap();
    let y0 = vec![0.0; p.arm().state_dim()];
    integ.init(&mut sys, 0.0, &y0).unwrap();
    let before = allocations();
    for _ in 0..steps {
        integ.step(&mut sys, 10.0).unwrap();
    }
    let count = allocations() - before;
    assert!(integ.t() > 0.0, "{} did not advance", integ.name());
    count
}

fn fig5_h() -> SineViscous {
    Fig5Bench::h()
}

#[test]
fn counting_allocator_sees_allocations() {
    let before = allocations();
    let v = std::hint::black_box(vec![1.0f64; 16]);
    assert_eq!(v.len(), 16);
    assert!(allocations() > before);
}

#[test]
fn adaptive_dopri5_steps_allocate_nothing() {
    let mut i = ExplicitRk::dopri5(1e-6, 1e-9).unwrap();
    // 150 steps include rejections and step-size growth at the start of the run.
    assert_eq!(allocations_in_steps(&mut i, 2, &fig5_h(), 150), 0);
}

#[test]
fn adaptive_dopri5_steps_with_gravity_allocate_nothing() {
    let mut i = ExplicitRk::dopri5(1e-8, 1e-10).unwrap();
    let h = HSum(fig5_h(), Gravity::new(0.2).unwrap());
    assert_eq!(allocations_in_steps(&mut i, 50, &h, 100), 0);
}

#[test]
fn adaptive_dop853_steps_allocate_nothing() {
    let mut i = ExplicitRk::dop853(1e-8, 1e-10).unwrap();
    assert_eq!(allocations_in_steps(&mut i, 2, &fig5_h(), 60), 0);
}

#[test]
fn fixed_dop853_steps_allocate_nothing() {
    let mut i = ExplicitRk::dop853_fixed(1e-2).unwrap();
    assert_eq!(allocations_in_steps(&mut i, 2, &fig5_h(), 500), 0);
}

#[test]
fn fixed_rk4_steps_allocate_nothing() {
    let mut i = ExplicitRk::rk4(1e-3).unwrap();
    assert_eq!(allocations_in_steps(&mut i, 2, &fig5_h(), 1000), 0);
}

#[test]
fn fixed_dopri5_steps_allocate_nothing() {
    let mut i = ExplicitRk::dopri5_fixed(1e-2).unwrap();
    assert_eq!(allocations_in_steps(&mut i, 2, &fig5_h(), 500), 0);
}

#[test]
fn semi_implicit_euler_steps_allocate_nothing() {
    let mut i = SemiImplicitEuler::new(1e-3).unwrap();
    assert_eq!(allocations_in_steps(&mut i, 2, &fig5_h(), 1000), 0);
}

#[test]
fn adaptive_sdirk4_steps_allocate_nothing() {
    let mut i = Sdirk4::new(1e-6, 1e-9).unwrap();
    assert_eq!(allocations_in_steps(&mut i, 2, &fig5_h(), 100), 0);
}

#[test]
fn fixed_sdirk4_steps_allocate_nothing() {
    let mut i = Sdirk4::fixed(1e-2).unwrap();
    assert_eq!(allocations_in_steps(&mut i, 2, &fig5_h(), 100), 0);
}

#[test]
fn adaptive_exponential_steps_allocate_nothing() {
    // 50 segments: after the first step the refreshed linear part has one block per
    // component, and the φ-functions one set per block.
    let mut i = Exponential::new(1e-6, 1e-9).unwrap();
    assert_eq!(allocations_in_steps(&mut i, 50, &fig5_h(), 10), 0);
}

#[test]
fn fixed_exponential_steps_allocate_nothing() {
    let mut i = Exponential::fixed(1e-2).unwrap().with_linearisation(Linearisation::Fixed);
    assert_eq!(allocations_in_steps(&mut i, 2, &fig5_h(), 500), 0);
}

#[test]
fn exponential_dense_output_allocates_nothing() {
    // 50 segments, refreshed linear part: one block per component after the first step, so
    // the dense output's φ-functions of the output spacing fill one set per block.
    let p = Fig5Bench::new(50).unwrap();
    let h = fig5_h();
    let mut sys = ClosedLoop::new(p.arm(), &h, p.controller()).unwrap();
    let mut i = Exponential::new(1e-6, 1e-9).unwrap();
    let mut y = vec![0.0; p.arm().state_dim()];
    i.init(&mut sys, 0.0, &y.clone()).unwrap();
    let before = allocations();
    let mut k = 1;
    while i.t() < 10.0 {
        i.step(&mut sys, 10.0).unwrap();
        while (k as f64) * 1e-3 < i.t() {
            i.interpolate(k as f64 * 1e-3, &mut y);
            k += 1;
        }
    }
    assert_eq!(k, 10_000);
    assert_eq!(allocations() - before, 0);
}
