//! Solver iterations allocate nothing: every buffer is preallocated when the solver is built
//! (the model/data split). A counting global allocator proves it for HDDP and weighted iLQR
//! on CoMan, with the generated dynamics and with the native model.

use hddp::dynamics::SemiImplicitEuler;
use hddp::generated;
use hddp::paper::{self, Ending};
use hddp::problem::Problem;
use hddp::solver::{Hddp, Ilqr, Settings};
use hddp::tasks::{Effort, FrameReach, Task, Timing};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations made by `f`.
fn allocations(f: impl FnOnce()) -> usize {
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    f();
    ALLOCATIONS.load(Ordering::Relaxed) - before
}

const ITERATIONS: usize = 15;

fn settings() -> Settings {
    Settings::builder().max_iterations(100).build().unwrap()
}

// One test only: the counter is global, and tests of one binary run in parallel threads.
#[test]
fn solver_iterations_allocate_nothing() {
    let robot = generated::robot("coman").unwrap();
    let test = paper::test2();

    let mut hddp = Hddp::new(paper::problem(robot, paper::hierarchy(robot, &test, &[], Ending::Paper).unwrap()).unwrap(), settings()).unwrap();
    hddp.reset().unwrap();
    let n = allocations(|| {
        for _ in 0..ITERATIONS {
            hddp.iterate().unwrap();
        }
    });
    assert_eq!(n, 0, "HDDP with generated dynamics allocated {n} times in {ITERATIONS} iterations");

    let mut ilqr = Ilqr::new(paper::problem(robot, paper::weighted(robot, &test, &[], 100.0).unwrap()).unwrap(), settings()).unwrap();
    ilqr.reset().unwrap();
    let n = allocations(|| {
        for _ in 0..ITERATIONS {
            ilqr.iterate().unwrap();
        }
    });
    assert_eq!(n, 0, "weighted iLQR allocated {n} times in {ITERATIONS} iterations");

    // The native model: ABA rollouts, finite-difference Jacobians, native frame kinematics.
    let model = robot.native_model().unwrap();
    let tasks: Vec<Box<dyn Task>> = vec![
        Box::new(FrameReach::native(&model, "l_wrist", [0.25, 0.2, 0.1], Timing::Final, 1.0).unwrap()),
        Box::new(Effort::new(model.nv(), 1e-3).unwrap()),
    ];
    let x0 = vec![0.0; 2 * model.nv()];
    let u0 = robot.gravity_compensation(&x0).unwrap();
    let dynamics = SemiImplicitEuler::new(model, robot.dt()).unwrap();
    let mut native = Hddp::new(Problem::new(dynamics, x0, 20, tasks, u0).unwrap(), settings()).unwrap();
    native.reset().unwrap();
    let n = allocations(|| {
        for _ in 0..5 {
            native.iterate().unwrap();
        }
    });
    assert_eq!(n, 0, "HDDP with native dynamics allocated {n} times in 5 iterations");
}
