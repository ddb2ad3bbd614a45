//! The solvers on the CoMan upper body (generated derivatives), the paper's setting:
//! N = 50, dt = 5 ms, gravity-compensation initial guess, effort at the bottom.

use hddp::problem::Problem;
use hddp::robots::{self, Robot};
use hddp::solver::{higher_bound, Hddp, Ilqr, Settings, Status};
use hddp::tasks::{Effort, FrameReach, Task, Timing, WeightedSum};

fn coman() -> Robot {
    robots::robot("coman").unwrap()
}

fn reach(robot: Robot, frame: &str, target: [f64; 3]) -> Box<dyn Task> {
    Box::new(FrameReach::new(robot.frame(frame).unwrap(), target, Timing::Final, 1.0).unwrap())
}

/// A Test 2-like hierarchy: left wrist, right wrist (reachable together), the top of the
/// torso (conflicting with them), then effort.
fn test2_tasks(robot: Robot) -> Vec<Box<dyn Task>> {
    vec![
        reach(robot, "l_wrist", [0.25, 0.3, 0.1]),
        reach(robot, "r_wrist", [0.25, -0.3, 0.1]),
        reach(robot, "torso", [0.1, 0.0, 0.2]),
        Box::new(Effort::new(robot.nv(), 1e-3).unwrap()),
    ]
}

/// The paper's setting: x0 = 0, N = 50, gravity compensation as initial controls.
fn problem(robot: Robot, tasks: Vec<Box<dyn Task>>) -> Problem<hddp::robots::RobotDynamics> {
    hddp::experiments::paper::problem(robot, tasks).unwrap()
}

#[test]
fn with_one_task_hddp_and_ilqr_give_the_same_iterates() {
    // The paper: for a single task the hierarchical pass coincides with DDP. Here: from the
    // same trajectory, one HDDP iteration and one iLQR iteration (Cholesky instead of the
    // projected pseudoinverse) choose the same step sizes and reach the same cost. Checked at
    // several points of a solve; comparing from one point at a time keeps round-off from
    // accumulating along two separate runs.
    let robot = coman();
    let weighted = || -> Vec<Box<dyn Task>> {
        let mut t = test2_tasks(robot);
        let effort = t.pop().unwrap();
        vec![Box::new(WeightedSum::of_hierarchy(10.0, t, effort).unwrap())]
    };
    let one = Settings::builder().max_iterations(1).tol_abs(0.0).tol_rel(0.0).build().unwrap();
    let (mut hddp, mut ilqr) = (
        Hddp::new(problem(robot, weighted()), one.clone()).unwrap(),
        Ilqr::new(problem(robot, weighted()), one).unwrap(),
    );
    hddp.reset().unwrap();
    let mut controls = hddp.current().0.controls.clone();
    let mut accepted = 0;
    for point in 0..12 {
        hddp.problem_mut().set_initial_controls(&controls).unwrap();
        ilqr.problem_mut().set_initial_controls(&controls).unwrap();
        let (h, i) = (hddp.solve().unwrap(), ilqr.solve().unwrap());
        let (a, b) = (&h.log[0], &i.log[0]);
        assert_eq!((a.accepted, &a.steps), (b.accepted, &b.steps), "point {point}");
        let rel = (a.costs[0] - b.costs[0]).abs() / b.costs[0];
        assert!(rel < 1e-9, "point {point}: HDDP {:e} vs iLQR {:e}", a.costs[0], b.costs[0]);
        accepted += usize::from(a.accepted);
        // The next point: where this HDDP iteration went.
        controls = h.trajectory.controls;
    }
    assert!(accepted > 5, "a real path, not a stationary point: {accepted} accepted steps");
}

#[test]
fn a_lone_tasks_line_search_only_backtracks() {
    // iLQR's line search (Tassa et al.): a trial that does not decrease the cost enough is
    // halved, nothing else. A restoration (a linearization, a pass and one more rollout at the
    // trial) is for the tasks above the lowest; a lone task has none, so an iteration that
    // accepted step size beta^m ran exactly m + 1 rollouts. Table II's Test 2 at w = 10, where
    // the steps are cut to 2^-3 and below.
    let robot = coman();
    let paper = hddp::experiments::paper::test2();
    let weighted = hddp::experiments::paper::weighted(robot, &paper, &[], 10.0).unwrap();
    let settings = Settings::builder().max_iterations(40).build().unwrap();
    let beta = settings.step_beta;
    let solution = Ilqr::new(problem(robot, weighted), settings).unwrap().solve().unwrap();
    let mut backtracked = 0;
    for entry in solution.log.iter().filter(|e| e.accepted) {
        let cuts = (entry.steps[0].ln() / beta.ln()).round() as usize;
        assert_eq!(entry.rollouts, cuts + 1, "iteration {}: step {}", entry.iteration, entry.steps[0]);
        backtracked += usize::from(cuts > 0);
    }
    assert!(backtracked > 5, "the line search was exercised: {backtracked} iterations backtracked");
}

#[test]
fn test2_reaches_task_one_and_never_trades_a_higher_task_for_a_lower_one() {
    let robot = coman();
    // The bottom (effort) task of the paper's final-cost formulation converges slowly (the
    // paper reports about 400 iterations); 150 are enough for the priorities to show.
    let settings = Settings::builder().max_iterations(150).build().unwrap();
    let tol = settings.tol_abs;
    let solution = Hddp::new(problem(robot, test2_tasks(robot)), settings).unwrap().solve().unwrap();
    assert!(matches!(solution.status, Status::Converged | Status::IterationLimit), "{}", solution.status);
    assert!(solution.costs[0] < tol, "task 1 cost {:e}", solution.costs[0]);
    assert!(solution.costs[1] < tol, "task 2 (compatible with task 1 here) cost {:e}", solution.costs[1]);
    assert!(solution.costs[2] > 1e-3, "task 3 conflicts with tasks 1-2: {:e}", solution.costs[2]);
    // The early final pull converges here with less effort than the start's gravity
    // compensation: the torso reach ends at a worse local optimum of its static problem (3.3e-2
    // m^2) than the late pull's, after free iterations (8.5e-3, with more effort than the
    // start's; docs/results.md).
    assert!(solution.costs[2] < 3.5e-2, "task 3 at {:e}", solution.costs[2]);
    let initial = &solution.log[0].costs_before;
    let late = Settings::builder().max_iterations(150).pull_early(false).build().unwrap();
    let late = Hddp::new(problem(robot, test2_tasks(robot)), late).unwrap().solve().unwrap();
    assert!(late.costs[0] < tol && late.costs[1] < tol, "the late pull: {:?}", late.costs);
    assert!(late.costs[2] < 1e-2, "the late pull: task 3 at {:e}", late.costs[2]);
    assert!(late.costs[3] > initial[3], "the late pull: the effort pays for the reaching tasks above it");
    // The lowest cost of every task so far: a higher task may rise to it plus its tolerance.
    let mut best = initial.clone();
    for e in solution.log.iter().filter(|e| e.accepted) {
        // after_task[k][j]: task j once tasks 1..=k chose their steps. A lower task k never
        // leaves a higher task j worse than before its step or at the iteration start (up to
        // round-off), or than its best cost so far plus its tolerance.
        for k in 1..e.steps.len() {
            for j in 0..k {
                let bound = higher_bound(e.after_task[k - 1][j], e.costs_before[j], best[j], tol);
                assert!(
                    e.after_task[k][j] <= bound,
                    "iteration {}: task {} raised task {} to {:e} (bound {bound:e})",
                    e.iteration,
                    k + 1,
                    j + 1,
                    e.after_task[k][j]
                );
            }
        }
        // Task 1 is only made worse within its bound: its best cost so far plus its tolerance
        // (each of the K - 1 lower steps may add round-off of COST_ROUNDOFF).
        let slack = (1.0 + hddp::solver::COST_ROUNDOFF).powi(e.steps.len() as i32 - 1);
        let bound = higher_bound(e.costs_before[0], e.costs_before[0], best[0], tol) * slack;
        assert!(e.costs[0] <= bound, "iteration {}: task 1 {:e} > {bound:e}", e.iteration, e.costs[0]);
        for (b, c) in best.iter_mut().zip(&e.costs) {
            *b = b.min(*c);
        }
    }
}
