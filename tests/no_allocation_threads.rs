//! Iterations with a multi-threaded linearization allocate nothing, on any thread.
//!
//! The linearization's threads are not the caller's, so a per-thread counter (as in
//! `no_allocation.rs`) would not see them; this binary runs without the test harness
//! (`harness = false`): its only threads are `main` and the solver's, and a process-wide
//! counter blames nobody else.

use hddp::experiments::paper::{self, Ending};
use hddp::robots;
use hddp::solver::{Hddp, Settings};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

static COUNTING: AtomicBool = AtomicBool::new(false);
static COUNT: AtomicUsize = AtomicUsize::new(0);

fn record() {
    if COUNTING.load(Ordering::Relaxed) {
        COUNT.fetch_add(1, Ordering::Relaxed);
    }
}

#[path = "common/counting.rs"]
mod counting;

#[global_allocator]
static GLOBAL: counting::Counting = counting::Counting { record };

const ITERATIONS: usize = 15;

fn main() {
    let robot = robots::robot("coman").unwrap();
    let problem = paper::problem(robot, paper::hierarchy(robot, &paper::test2(), &[], Ending::Paper).unwrap()).unwrap();
    let settings = Settings::builder().max_iterations(100).threads(2).build().unwrap();
    let mut hddp = Hddp::new(problem, settings).unwrap();
    hddp.reset().unwrap();
    // `Hddp::new` returned once its linearization thread had started (its start-up is spent
    // there), so every iteration below is counted, from the first.

    // The counter must see an allocation made on another thread than main's.
    let go = std::sync::Arc::new(std::sync::Barrier::new(2));
    let other = {
        let go = go.clone();
        std::thread::spawn(move || {
            go.wait();
            let before = COUNT.load(Ordering::SeqCst);
            let v = std::hint::black_box(vec![1u8; 64]);
            let seen = COUNT.load(Ordering::SeqCst) - before;
            drop(v);
            seen
        })
    };
    COUNTING.store(true, Ordering::SeqCst);
    go.wait();
    let seen = other.join().unwrap();
    COUNTING.store(false, Ordering::SeqCst);
    assert!(seen >= 1, "the counter did not see another thread's allocation");

    COUNT.store(0, Ordering::SeqCst);
    COUNTING.store(true, Ordering::SeqCst);
    for _ in 0..ITERATIONS {
        hddp.iterate().unwrap();
    }
    COUNTING.store(false, Ordering::SeqCst);
    let n = COUNT.load(Ordering::SeqCst);
    assert_eq!(n, 0, "HDDP with 2 linearization threads allocated {n} times in {ITERATIONS} iterations");
    println!("no_allocation_threads: {ITERATIONS} iterations with 2 threads, 0 allocations on any thread");
}
