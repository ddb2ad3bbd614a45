//! Solver iterations allocate nothing: every buffer is preallocated when the solver is built
//! (the model/data split). A counting global allocator proves it for HDDP and weighted iLQR
//! on CoMan, with the generated dynamics and with the native model.
//!
//! The allocator counts per thread, and only while the thread is inside [`allocations`]: the
//! test harness (and anything else running beside the test) allocates on other threads, which
//! a process-wide counter would blame on the solver.

use hddp::dynamics::{ModelFrame, SemiImplicitEuler};
use hddp::experiments::paper::{self, Ending};
use hddp::problem::{ControlBounds, Problem};
use hddp::robots;
use hddp::solver::{Hddp, Ilqr, Settings};
use hddp::tasks::{Effort, FrameReach, Quadratic, Task, Timing};
use std::cell::Cell;

thread_local! {
    /// Whether this thread is being counted, and how many allocations it made meanwhile.
    /// Const-initialised cells without destructors: reading them never allocates.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<usize> = const { Cell::new(0) };
}

fn record() {
    // `try_with`: a thread being torn down has no thread-locals left; it is not counted.
    if COUNTING.try_with(Cell::get).unwrap_or(false) {
        let _ = COUNT.try_with(|c| c.set(c.get() + 1));
    }
}

#[path = "common/counting.rs"]
mod counting;

#[global_allocator]
static GLOBAL: counting::Counting = counting::Counting { record };

/// Allocations made by `f` on this thread.
fn allocations(f: impl FnOnce()) -> usize {
    COUNT.with(|c| c.set(0));
    COUNTING.with(|c| c.set(true));
    f();
    COUNTING.with(|c| c.set(false));
    COUNT.with(Cell::get)
}

const ITERATIONS: usize = 15;

fn settings() -> Settings {
    Settings::builder().max_iterations(100).build().unwrap()
}

#[test]
fn hddp_and_ilqr_iterations_on_generated_dynamics_allocate_nothing() {
    let robot = robots::robot("coman").unwrap();
    let test = paper::test2();

    let mut hddp = Hddp::new(
        paper::problem(robot, paper::hierarchy(robot, &test, &[], Ending::Paper).unwrap()).unwrap(),
        settings(),
    )
    .unwrap();
    hddp.reset().unwrap();
    let n = allocations(|| {
        for _ in 0..ITERATIONS {
            hddp.iterate().unwrap();
        }
    });
    assert_eq!(n, 0, "HDDP with generated dynamics allocated {n} times in {ITERATIONS} iterations");

    let mut ilqr =
        Ilqr::new(paper::problem(robot, paper::weighted(robot, &test, &[], 100.0).unwrap()).unwrap(), settings())
            .unwrap();
    ilqr.reset().unwrap();
    let n = allocations(|| {
        for _ in 0..ITERATIONS {
            ilqr.iterate().unwrap();
        }
    });
    assert_eq!(n, 0, "weighted iLQR allocated {n} times in {ITERATIONS} iterations");
}

#[test]
fn bounded_hddp_iterations_allocate_nothing() {
    let robot = robots::robot("coman").unwrap();
    let test = paper::test2();
    // Below the torques of the final pull's interpolated start (up to 22 N m), so that the
    // clamps act, and that start, outside the bounds, is refused (the nominal restored).
    let limit = 5.0;
    let nu = robot.nv();
    let bounds = ControlBounds::new(vec![-limit; nu], vec![limit; nu], nu).unwrap();
    let problem = paper::problem(robot, paper::hierarchy(robot, &test, &[], Ending::Paper).unwrap())
        .unwrap()
        .with_control_bounds(bounds)
        .unwrap();
    let mut hddp = Hddp::new(problem, settings()).unwrap();
    hddp.reset().unwrap();
    let n = allocations(|| {
        for _ in 0..ITERATIONS {
            hddp.iterate().unwrap();
        }
    });
    // The bounds must have been met, or the clamps' code did not run.
    let at_bound = hddp.current().0.controls.iter().flat_map(|u| u.iter()).filter(|v| v.abs() >= limit).count();
    assert!(at_bound > 0, "no control reached the {limit} N m bounds in {ITERATIONS} iterations");
    assert_eq!(n, 0, "bounded HDDP allocated {n} times in {ITERATIONS} iterations");
}

/// Allocations of `iterations` iterations of `hddp` after a reset.
fn allocations_of_iterations<D: hddp::dynamics::DiscreteDynamics>(hddp: &mut Hddp<D>, iterations: usize) -> usize {
    hddp.reset().unwrap();
    allocations(|| {
        for _ in 0..iterations {
            hddp.iterate().unwrap();
        }
    })
}

#[test]
fn hddp_iterations_with_the_tolerance_slack_allocate_nothing() {
    let robot = robots::robot("coman").unwrap();
    let problem = paper::problem(robot, paper::hierarchy(robot, &paper::test1(), &[], Ending::Paper).unwrap()).unwrap();
    // Without the target's descent, which has its own test: its rounds outlast the 40 iterations.
    let settings = Settings::builder().max_iterations(100).use_slack(true).pull_descent(false).build().unwrap();
    let mut hddp = Hddp::new(problem, settings).unwrap();
    let iterations = 40;
    let n = allocations_of_iterations(&mut hddp, iterations);
    // Task 1 on its tolerance, not at a quarter of it: the shifts ran.
    let task1 = hddp.current().1[0];
    assert!(task1 > 0.5 * 1e-8 && task1 <= 1e-8, "task 1 at {task1:e}: no target shift ran");
    assert_eq!(n, 0, "HDDP with the slack allocated {n} times in {iterations} iterations");
}

#[test]
fn hddp_iterations_with_the_best_measured_settings_allocate_nothing() {
    // The released floor, hold_level, restore_level and gradient_in_range (docs/results.md),
    // on Test 2, whose task 2 carries gradient outside its curvature's range.
    let robot = robots::robot("coman").unwrap();
    let problem = paper::problem(robot, paper::hierarchy(robot, &paper::test2(), &[], Ending::Paper).unwrap()).unwrap();
    let settings = Settings::builder()
        .max_iterations(100)
        .lambda_min(1e-2)
        .release_floor(true)
        .hold_level(1.0)
        .restore_level(0.9)
        .gradient_in_range(true)
        .build()
        .unwrap();
    let mut hddp = Hddp::new(problem, settings).unwrap();
    let iterations = 40;
    let n = allocations_of_iterations(&mut hddp, iterations);
    assert_eq!(n, 0, "HDDP with the best measured settings allocated {n} times in {iterations} iterations");
}

#[test]
fn hddp_iterations_on_the_native_model_allocate_nothing() {
    // ABA rollouts, finite-difference Jacobians, native frame kinematics.
    let robot = robots::robot("coman").unwrap();
    let model = robot.native_model().unwrap();
    let tasks: Vec<Box<dyn Task>> = vec![
        Box::new(
            FrameReach::new(ModelFrame::new(&model, "l_wrist").unwrap(), [0.25, 0.2, 0.1], Timing::Final, 1.0).unwrap(),
        ),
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

/// Effort whose derivative evaluation allocates a scratch vector: a real allocation inside an
/// iteration, which the counter must see.
struct AllocatingEffort(Effort);

impl Task for AllocatingEffort {
    fn name(&self) -> &str {
        "allocating effort"
    }

    fn timing(&self) -> Timing {
        self.0.timing()
    }

    fn running_cost(&mut self, i: usize, x: &[f64], u: &[f64]) -> hddp::Result<f64> {
        self.0.running_cost(i, x, u)
    }

    fn add_running_derivatives(
        &mut self,
        i: usize,
        x: &[f64],
        u: &[f64],
        scale: f64,
        out: &mut Quadratic,
    ) -> hddp::Result<()> {
        let copy = std::hint::black_box(u.to_vec());
        self.0.add_running_derivatives(i, x, &copy, scale, out)
    }
}

#[test]
fn the_counter_sees_an_allocation_inside_an_iteration() {
    let robot = robots::robot("coman").unwrap();
    let test = paper::test3();
    let mut tasks = paper::reach_tasks(robot, &test, &[], Timing::Final).unwrap();
    tasks.push(Box::new(AllocatingEffort(Effort::new(robot.nv(), 1e-3).unwrap())));
    let mut hddp = Hddp::new(paper::problem(robot, tasks).unwrap(), settings()).unwrap();
    hddp.reset().unwrap();
    let n = allocations(|| {
        hddp.iterate().unwrap();
    });
    assert!(n >= paper::HORIZON, "one allocation per running-derivative evaluation: counted {n}");
}

#[test]
fn hddp_iterations_that_set_the_final_state_lock_allocate_nothing() {
    // Test 1, 100 iterations of which the last 60 are locked: 70 iterations set the lock at
    // the 40th and run 30 locked ones.
    let robot = robots::robot("coman").unwrap();
    let problem = paper::problem(robot, paper::hierarchy(robot, &paper::test1(), &[], Ending::Paper).unwrap()).unwrap();
    let settings = Settings::builder()
        .max_iterations(100)
        .lock_final_state(true)
        .lock_iterations(60)
        .pull_descent(false) // its rounds would end the solve before the lock
        .build()
        .unwrap();
    let mut hddp = Hddp::new(problem, settings).unwrap();
    let iterations = 70;
    let n = allocations_of_iterations(&mut hddp, iterations);
    let log = hddp.log();
    let locked = log.iter().filter(|e| e.locked).count();
    assert!(!log[39].locked && log[40].locked, "the lock was not set after the 40th iteration");
    assert_eq!(locked, log.len() - 40, "{locked} locked iterations of {}", log.len());
    assert_eq!(n, 0, "HDDP with the final-state lock allocated {n} times in {iterations} iterations");
}

/// Test 1 of the paper solved with `settings`, one iteration at a time: the log, the
/// allocations of each iteration and the final status.
fn allocations_of_test1(
    settings: Settings,
) -> (Vec<hddp::solver::IterationLog>, Vec<usize>, Option<hddp::solver::Status>) {
    let robot = robots::robot("coman").unwrap();
    let problem = paper::problem(robot, paper::hierarchy(robot, &paper::test1(), &[], Ending::Paper).unwrap()).unwrap();
    let mut hddp = Hddp::new(problem, settings).unwrap();
    hddp.reset().unwrap();
    let mut counts = Vec::new();
    let mut status = None;
    while status.is_none() {
        counts.push(allocations(|| status = hddp.iterate().unwrap()));
    }
    (hddp.log().to_vec(), counts, status)
}

#[test]
fn hddp_iterations_of_the_final_pull_allocate_nothing() {
    // Test 1 with the final pull alone, begun late (after its 22nd iteration, when the reaches
    // settle) and early (after the first): the target task and its buffers are the solver's
    // from the start, so no iteration allocates, before the pull, pulled, or when it ends.
    for early in [false, true] {
        let settings =
            Settings::builder().max_iterations(100).lagrangian_curvature(false).pull_early(early).build().unwrap();
        let (log, counts, status) = allocations_of_test1(settings);
        let first = log.iter().position(|e| e.pulled).expect("the pull never began");
        assert_eq!(status, Some(hddp::solver::Status::Converged));
        assert_eq!(first == 1, early, "the pull began after iteration {first}");
        assert!(log.len() > first + 10, "{} pulled iterations", log.len() - first);
        for (i, &n) in counts.iter().enumerate() {
            assert_eq!(n, 0, "iteration {} allocated {n} times (the pull began after iteration {first})", i + 1);
        }
    }
}

#[test]
fn hddp_iterations_with_the_lagrangian_curvature_allocate_nothing() {
    // Test 1 with the defaults (the early pull, the lowest task's Lagrangian curvature and the
    // target's descent): the multipliers' buffers are sized for both hierarchies, with and
    // without the pull's target, when the solver is built, and the descent's (the best pull, the
    // static optima's path) with the pull; no iteration allocates, with the curvature or
    // without, nor one that ends a round of the descent.
    let (log, counts, status) = allocations_of_test1(Settings::builder().max_iterations(100).build().unwrap());
    let pull = log.iter().position(|e| e.pulled).expect("the pull never began");
    let curved = log.iter().position(|e| e.curvature > 0.0).expect("the curvature never applied");
    assert_eq!(status, Some(hddp::solver::Status::Converged));
    // From the interpolated start the target is met at once: curved from the first pulled
    // iteration on.
    assert!(
        curved >= pull && log.len() > curved + 5,
        "pull after {pull}, curvature from {curved}, {} iterations",
        log.len()
    );
    let rounds = log.iter().map(|e| e.descent_round).max().unwrap_or(0);
    assert!(rounds >= 3, "{rounds} rounds of the target's descent");
    for (i, &n) in counts.iter().enumerate() {
        assert_eq!(n, 0, "iteration {} allocated {n} times (pull after {pull}, curvature from {})", i + 1, curved + 1);
    }
}

/// A problem file of the project (`path` from the crate's root), resolved.
fn problem_file(path: &str) -> hddp::problem::file::ProblemSpec {
    let path = format!("{}/{path}", env!("CARGO_MANIFEST_DIR"));
    hddp::problem::file::parse(&std::fs::read_to_string(path).unwrap())
        .unwrap()
        .resolve(hddp::problem::file::Overrides::default())
        .unwrap()
}

/// The allocations of every iteration of `hddp` from a reset until it stops, and its status.
fn allocations_until_done<D: hddp::dynamics::DiscreteDynamics>(
    hddp: &mut Hddp<D>,
) -> (Vec<usize>, hddp::solver::Status) {
    hddp.reset().unwrap();
    let mut counts = Vec::new();
    let mut status = None;
    while status.is_none() {
        counts.push(allocations(|| status = hddp.iterate().unwrap()));
    }
    (counts, status.unwrap())
}

#[test]
fn hddp_iterations_with_the_curvature_at_met_reaches_allocate_nothing() {
    // Table I's Test 3 trial 7 (tests/reference/tables/): once both reaches are met, outside
    // any pull, the effort steps with its Lagrangian curvature and the reaches' own residual
    // curvature (central differences of their Jacobians at x_N, into preallocated buffers).
    let spec = problem_file("tests/reference/tables/test3_trial7.toml");
    let mut hddp = Hddp::new(spec.problem().unwrap(), spec.settings.clone()).unwrap();
    let (counts, _) = allocations_until_done(&mut hddp);
    let log = hddp.log();
    assert!(log.iter().all(|e| !e.pulled), "Test 3 is not pulled");
    let curved = log.iter().filter(|e| e.curvature > 0.0).count();
    assert!(curved >= 5, "the curvature applied in {curved} iterations only");
    for (i, &n) in counts.iter().enumerate() {
        assert_eq!(n, 0, "iteration {} allocated {n} times", i + 1);
    }
}

#[test]
fn hddp_and_ilqr_iterations_with_the_euler_structure_allocate_nothing() {
    // `Settings::euler_structure` on the nominal Test 3 (tests/reference_optimum.rs): the
    // Euler-structured Q-functions in every pass, and, once every trial is rejected while a met
    // reach pulls back to its hold level, the convergence check with that reach holding.
    let mut spec = problem_file("examples/test3.toml");
    spec.settings.euler_structure = true;
    let mut hddp = Hddp::new(spec.problem().unwrap(), spec.settings.clone()).unwrap();
    let (counts, status) = allocations_until_done(&mut hddp);
    assert_eq!(status, hddp::solver::Status::Converged);
    assert!(hddp.log().iter().any(|e| !e.accepted), "no iteration rejected every trial");
    for (i, &n) in counts.iter().enumerate() {
        assert_eq!(n, 0, "iteration {} allocated {n} times", i + 1);
    }
    let robot = robots::robot("coman").unwrap();
    let test = paper::test2();
    let st = Settings::builder().euler_structure(true).build().unwrap();
    let mut ilqr =
        Ilqr::new(paper::problem(robot, paper::weighted(robot, &test, &[], 100.0).unwrap()).unwrap(), st).unwrap();
    ilqr.reset().unwrap();
    let n = allocations(|| {
        for _ in 0..ITERATIONS {
            ilqr.iterate().unwrap();
        }
    });
    assert_eq!(n, 0, "weighted iLQR with the Euler structure allocated {n} times in {ITERATIONS} iterations");
}

#[test]
fn hddp_iterations_under_joint_limits_held_one_sidedly_allocate_nothing() {
    // The physical Test 2 (joint limits as task 1, torque limits, N = 100): every pass records
    // the tasks' push on the limits, the hold is checked against the pass's step and the
    // pass solved again where it frees a joint that the step takes past its bound.
    let spec = problem_file("tests/reference/problems/test2_limits.toml");
    let mut hddp = Hddp::new(spec.problem().unwrap(), spec.settings.clone()).unwrap();
    let (counts, status) = allocations_until_done(&mut hddp);
    assert_eq!(status, hddp::solver::Status::Converged);
    assert!(hddp.log().iter().any(|e| e.pulled), "the pull never began");
    assert!(hddp.log().iter().any(|e| e.holds_again > 0), "no pass was solved again for the hold");
    for (i, &n) in counts.iter().enumerate() {
        assert_eq!(n, 0, "iteration {} allocated {n} times", i + 1);
    }
}
