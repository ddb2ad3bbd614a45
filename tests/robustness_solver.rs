//! The solver under hard problems and faults: unreachable targets, singular hierarchies, long
//! horizons, tiny and large time steps, badly scaled costs, extreme initial guesses and
//! divergent rollouts. In every case the solve ends with a [`Status`] (or an error that says
//! why), never panics, never returns NaN, and strict priorities hold in every accepted
//! iteration. See `docs/robustness.md` for the table of cases.
//!
//! Property tests keep their case counts small (the CI machine is slow); every case is a
//! short horizon with a small iteration limit.

use hddp::dynamics::{self, DiscreteDynamics, LinearSystem, ModelFrame, SemiImplicitEuler};
use hddp::experiments::paper::{self, Ending, PaperTest};
use hddp::problem::Problem;
use hddp::robots::{self, Robot};
use hddp::solver::{higher_bound, Hddp, Ilqr, Settings, Solution, Status};
use hddp::tasks::{Effort, FrameReach, LinearResidual, Quadratic, Task, Timing};
use hddp::Error;
use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;
use proptest::test_runner::{Config, FileFailurePersistence};

// ---------------------------------------------------------------------------------------------
// What every solve must satisfy.

/// A solve that ended: finite everything, a consistent log, and strict priorities in every
/// accepted iteration (`after_task[k][j] <= higher_bound(after_task[k-1][j], costs_before[j],
/// best[j], tol_abs)` for `j < k`, `best[j]` the lowest cost of task `j` so far).
fn assert_sane(what: &str, s: &Solution, settings: &Settings) {
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    assert!(finite(&s.costs) && s.costs.iter().all(|&c| c >= 0.0), "{what}: costs {:?}", s.costs);
    for (i, x) in s.trajectory.states.iter().enumerate() {
        assert!(finite(x.as_slice()), "{what}: state {i} is not finite");
        assert!(x.amax() <= settings.state_bound, "{what}: state {i} beyond the state bound");
    }
    for (i, u) in s.trajectory.controls.iter().enumerate() {
        assert!(finite(u.as_slice()), "{what}: control {i} is not finite");
    }
    assert!(s.gains.iter().all(|k| finite(k.as_slice())), "{what}: non-finite feedback gain");
    assert_eq!(s.iterations, s.log.len(), "{what}");
    assert!(s.iterations <= settings.max_iterations, "{what}");
    assert!(!s.log.is_empty(), "{what}: no iteration logged");
    // The lowest cost of every task so far: a higher task may rise to it plus tol_abs. The final
    // pull stands other tasks in (its entries are flagged `pulled`): a new hierarchy, from the
    // costs its first iteration starts from.
    let mut best = s.log[0].costs_before.clone();
    let mut pulled = false;
    // The tasks' own costs after the last free iteration, where a pull begins: where it ends
    // must be no worse.
    let mut before_pull = best.clone();
    for e in &s.log {
        let it = e.iteration;
        if e.pulled != pulled {
            if pulled {
                assert!(
                    lexicographically_no_worse(&e.costs_before, &before_pull, settings.tol_abs),
                    "{what}: the pull ended at {:?}, worse than where it began, {before_pull:?}",
                    e.costs_before
                );
            }
            best.clone_from(&e.costs_before);
            pulled = e.pulled;
        }
        if !e.pulled {
            assert_eq!(e.task_costs, e.costs, "{what}: iteration {it}: an unpulled entry's own task costs");
            before_pull.clone_from(&e.costs);
        }
        assert!(finite(&e.costs_before) && finite(&e.costs), "{what}: iteration {it} costs");
        assert!(e.after_task.iter().all(|r| finite(r)), "{what}: iteration {it} after_task {:?}", e.after_task);
        assert!(
            finite(&e.lambda) && finite(&e.mu) && finite(&e.predicted),
            "{what}: iteration {it} regularization or prediction"
        );
        assert!(e.steps.iter().all(|&nu| (0.0..=1.0).contains(&nu)), "{what}: iteration {it} steps {:?}", e.steps);
        if !e.accepted {
            assert_eq!(e.costs, e.costs_before, "{what}: rejected iteration {it} changed the costs");
            continue;
        }
        for k in 1..e.steps.len() {
            for j in 0..k {
                let bound = higher_bound(e.after_task[k - 1][j], e.costs_before[j], best[j], settings.tol_abs);
                assert!(
                    e.after_task[k][j] <= bound,
                    "{what}: iteration {it}: task {} raised task {} to {:e} (bound {bound:e})",
                    k + 1,
                    j + 1,
                    e.after_task[k][j]
                );
            }
        }
        assert_eq!(e.costs.as_slice(), e.after_task.last().unwrap().as_slice(), "{what}: iteration {it}");
        for (b, c) in best.iter_mut().zip(&e.costs) {
            *b = b.min(*c);
        }
    }
    // A solve that ended in the pull has the tasks' own costs, its last entry the pull's: kept,
    // they are the entry's own task costs, or, stopped during a round of the target's descent,
    // those of an entry of an earlier round (the best round's pull); undone, every task's cost
    // from before the pull. Either way no worse than where the pull began.
    let last = s.log.last().unwrap();
    if last.pulled {
        let earlier_round =
            s.log.iter().any(|e| e.pulled && e.descent_round < last.descent_round && s.costs == e.task_costs);
        assert!(
            s.costs == last.task_costs || earlier_round || s.costs == before_pull,
            "{what}: the solution's costs {:?}, the last pulled entry's own {:?}, before the pull {before_pull:?}",
            s.costs,
            last.task_costs
        );
        assert!(lexicographically_no_worse(&s.costs, &before_pull, settings.tol_abs), "{what}: {:?}", s.costs);
    } else {
        assert_eq!(s.costs, last.costs, "{what}: the solution's costs are the last log entry's");
    }
}

/// Whether `after` is no worse than `before` in the hierarchy's order: each task within the
/// line search's bound of its cost before, until one has fallen by more than `tol_abs`.
fn lexicographically_no_worse(after: &[f64], before: &[f64], tol_abs: f64) -> bool {
    for (&a, &b) in after.iter().zip(before) {
        if a > higher_bound(b, b, b, tol_abs) {
            return false;
        }
        if a < b - tol_abs {
            return true;
        }
    }
    true
}

/// Either a sane solution, or the one error a diverging *initial* rollout gives.
fn assert_sane_or_initial_divergence(what: &str, r: hddp::Result<Solution>, settings: &Settings) -> Option<Solution> {
    match r {
        Ok(s) => {
            assert_sane(what, &s, settings);
            eprintln!("{what}: {} after {} iterations, costs {:?}", s.status, s.iterations, s.costs);
            Some(s)
        }
        Err(Error::Numerical { what: w, message }) if w == "initial rollout" => {
            assert!(message.contains("drive the state beyond"), "{what}: {message}");
            eprintln!("{what}: refused: {message}");
            None
        }
        Err(e) => panic!("{what}: unexpected error {e}"),
    }
}

fn settings(max_iterations: usize) -> Settings {
    Settings::builder().max_iterations(max_iterations).build().unwrap()
}

/// `n` cases (`HDDP_PROPTEST_CASES` overrides it, for a thorough run); failures are reported
/// with their input, not written to a regressions file.
fn cases(n: u32) -> Config {
    let n = std::env::var("HDDP_PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(n);
    // A fixed seed: the same cases on every run (a test must not pass or fail by the draw).
    Config {
        cases: n,
        failure_persistence: Some(Box::new(FileFailurePersistence::Off)),
        rng_seed: proptest::test_runner::RngSeed::Fixed(2015),
        ..Config::default()
    }
}

// ---------------------------------------------------------------------------------------------
// Linear-quadratic building blocks (fast).

/// Semi-implicit Euler of `M qdd = u` for `joints` joints with a fixed, well-conditioned `M`.
fn double_integrator(joints: usize, dt: f64) -> LinearSystem {
    let m_inv = DMatrix::from_fn(joints, joints, |r, c| if r == c { 1.0 } else { 0.2 / (1.0 + (r + c) as f64) });
    LinearSystem::double_integrator(&m_inv, dt).unwrap()
}

/// `w |C q - r|^2` at the final state (a linear "reach" of `rows` rows on the positions).
fn final_reach(name: &str, joints: usize, rows: usize, seed: u64, target: f64, w: f64) -> LinearResidual {
    let c = DMatrix::from_fn(rows, 2 * joints, |r, k| {
        if k < joints {
            (seed as f64 + 1.3 * r as f64 + 0.7 * k as f64).sin()
        } else {
            0.0
        }
    });
    let r = DVector::from_fn(rows, |i, _| target * (seed as f64 + i as f64).cos());
    LinearResidual::new(name, Timing::Final, c, DMatrix::zeros(rows, joints), r, w).unwrap()
}

fn boxed<T: Task + 'static>(t: T) -> Box<dyn Task> {
    Box::new(t)
}

fn lq_problem(system: LinearSystem, horizon: usize, tasks: Vec<Box<dyn Task>>) -> Problem<LinearSystem> {
    let (nx, nu) = (system.nx(), system.nu());
    let x0 = (0..nx).map(|i| 0.05 * (i as f64 + 1.0).sin()).collect();
    Problem::new(system, x0, horizon, tasks, vec![0.0; nu]).unwrap()
}

/// A running cost `g . u` with a gradient and no curvature at all.
struct LinearCost {
    g: Vec<f64>,
}

impl Task for LinearCost {
    fn name(&self) -> &str {
        "linear cost (zero curvature)"
    }
    fn timing(&self) -> Timing {
        Timing::Running
    }
    fn running_cost(&mut self, _i: usize, _x: &[f64], u: &[f64]) -> hddp::Result<f64> {
        // Kept >= 0 by an offset: costs are non-negative by convention.
        Ok(100.0 + u.iter().zip(&self.g).map(|(a, b)| a * b).sum::<f64>())
    }
    fn add_running_derivatives(
        &mut self,
        _i: usize,
        _x: &[f64],
        _u: &[f64],
        scale: f64,
        out: &mut Quadratic,
    ) -> hddp::Result<()> {
        for (k, g) in self.g.iter().enumerate() {
            out.u[k] += scale * g;
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// CoMan (generated derivatives, the paper's setting).

fn coman() -> Robot {
    robots::robot("coman").unwrap()
}

fn coman_problem(test: &PaperTest, horizon: usize) -> Problem<robots::RobotDynamics> {
    let robot = coman();
    let tasks = paper::hierarchy(robot, test, &[], Ending::Paper).unwrap();
    paper::problem_with_horizon(robot, tasks, horizon).unwrap()
}

// ---------------------------------------------------------------------------------------------
// Unreachable targets.

#[test]
fn an_unreachable_target_ends_with_a_status_and_finite_costs() {
    // Linear: task 1 asks for a state the controls cannot move (an uncontrollable, autonomous
    // mode), so its cost cannot decrease; task 2 is reachable and must still be solved.
    let joints = 2;
    let plant = double_integrator(joints, 0.05);
    let nx = 2 * joints + 1; // the last coordinate stays put whatever the controls
    let mut a = DMatrix::identity(nx, nx);
    a.view_mut((0, 0), (2 * joints, 2 * joints)).copy_from(plant.a());
    let mut b = DMatrix::zeros(nx, joints);
    b.view_mut((0, 0), (2 * joints, joints)).copy_from(plant.b());
    let system = LinearSystem::new(a, b, DVector::zeros(nx)).unwrap();
    let mut c = DMatrix::zeros(1, nx);
    c[(0, nx - 1)] = 1.0;
    let unreachable = LinearResidual::new(
        "unreachable",
        Timing::Final,
        c,
        DMatrix::zeros(1, joints),
        DVector::from_element(1, 5.0),
        1.0,
    )
    .unwrap();
    let mut c2 = DMatrix::zeros(joints, nx);
    c2.view_mut((0, 0), (joints, joints)).fill_with_identity();
    let reachable = LinearResidual::new(
        "reachable",
        Timing::Final,
        c2,
        DMatrix::zeros(joints, joints),
        DVector::from_element(joints, 0.3),
        1.0,
    )
    .unwrap();
    let tasks = vec![boxed(unreachable), boxed(reachable), boxed(Effort::new(joints, 1e-3).unwrap())];
    let st = settings(30);
    let s = Hddp::new(lq_problem(system, 20, tasks), st.clone()).unwrap().solve().unwrap();
    assert_sane("linear unreachable", &s, &st);
    assert_eq!(s.status, Status::Converged, "the best reachable point is a converged solve");
    let initial = s.log[0].costs_before[0];
    assert!(
        (s.costs[0] - initial).abs() <= 1e-12 * initial,
        "the unreachable task cannot change: {} -> {}",
        initial,
        s.costs[0]
    );
    assert!(s.costs[1] < st.tol_abs, "the reachable task below it is still solved: {:e}", s.costs[1]);

    // CoMan: both wrists sent 3 m away (the arms are about 0.5 m long).
    let far = PaperTest {
        number: 0,
        description: "unreachable",
        reaches: vec![("l_wrist", [3.0, 1.0, 1.0]), ("r_wrist", [3.0, -1.0, 1.0])],
    };
    let st = settings(40);
    let s = Hddp::new(coman_problem(&far, paper::HORIZON), st.clone()).unwrap().solve().unwrap();
    assert_sane("CoMan unreachable", &s, &st);
    assert!(matches!(s.status, Status::Converged | Status::IterationLimit | Status::NoProgress | Status::Diverged));
    assert!(s.costs[0] < s.log[0].costs_before[0], "task 1 moves toward its target");
    assert!(s.costs[0] > 1.0, "and cannot reach it: {}", s.costs[0]);
}

// ---------------------------------------------------------------------------------------------
// Singular hierarchies.

#[derive(Clone, Copy, Debug)]
enum Singular {
    /// Task 2 is a copy of task 1.
    Identical,
    /// Task 1 is already at zero cost.
    Satisfied,
    /// Task 1 has a gradient and no curvature.
    ZeroCurvature,
    /// Task 1 is a constant: no gradient, no curvature.
    Constant,
}

fn singular_problem(kind: Singular, seed: u64) -> Problem<LinearSystem> {
    let joints = 3;
    let system = double_integrator(joints, 0.05);
    let reach = |s: u64| final_reach("reach", joints, 2, s, 0.4, 1.0);
    let nx = 2 * joints;
    let top: Vec<Box<dyn Task>> = match kind {
        Singular::Identical => vec![boxed(reach(seed)), boxed(reach(seed))],
        Singular::Satisfied => vec![boxed(satisfied_final(joints, seed)), boxed(reach(seed + 1))],
        Singular::ZeroCurvature => vec![
            boxed(LinearCost { g: (0..joints).map(|i| (seed as f64 + i as f64).sin()).collect() }),
            boxed(reach(seed)),
        ],
        Singular::Constant => {
            let constant = LinearResidual::new(
                "constant",
                Timing::Running,
                DMatrix::zeros(1, nx),
                DMatrix::zeros(1, joints),
                DVector::from_element(1, 2.0),
                1.0,
            )
            .unwrap();
            vec![boxed(constant), boxed(reach(seed))]
        }
    };
    let mut tasks = top;
    tasks.push(boxed(Effort::new(joints, 1e-3).unwrap()));
    lq_problem(system, 15, tasks)
}

/// A final task that the zero-control rollout already satisfies: `C (x_N - x_N^0) = 0`.
fn satisfied_final(joints: usize, seed: u64) -> LinearResidual {
    let system = double_integrator(joints, 0.05);
    let p = lq_problem(system.clone(), 15, vec![boxed(Effort::new(joints, 1.0).unwrap())]);
    let mut x = p.x0().clone();
    for _ in 0..15 {
        let mut next = vec![0.0; x.len()];
        system.step(&mut (), x.as_slice(), &vec![0.0; joints], &mut next).unwrap();
        x = DVector::from_vec(next);
    }
    let c = DMatrix::from_fn(1, 2 * joints, |_, k| if k < joints { (seed as f64 + 2.0 * k as f64).cos() } else { 0.0 });
    let r = &c * &x;
    LinearResidual::new("satisfied", Timing::Final, c, DMatrix::zeros(1, joints), r, 1.0).unwrap()
}

proptest! {
    #![proptest_config(cases(12))]

    #[test]
    fn singular_hierarchies_end_with_a_status_and_keep_priorities(
        kind in prop_oneof![Just(Singular::Identical), Just(Singular::Satisfied), Just(Singular::ZeroCurvature), Just(Singular::Constant)],
        seed in 0u64..1000,
    ) {
        let st = settings(25);
        let s = Hddp::new(singular_problem(kind, seed), st.clone()).unwrap().solve().unwrap();
        let what = format!("{kind:?} (seed {seed})");
        assert_sane(&what, &s, &st);
        match kind {
            Singular::Identical => {
                prop_assert!((s.costs[0] - s.costs[1]).abs() <= 1e-12 * s.costs[0].max(1.0), "{}: {:?}", what, s.costs);
                prop_assert!(s.costs[0] < st.tol_abs, "{}: {:?}", what, s.costs);
                for e in s.log.iter().filter(|e| e.accepted) {
                    prop_assert!(e.predicted[1].abs() <= 1e-9 * e.costs_before[1].max(st.tol_abs), "{}: the copy has nothing left to do: {:?}", what, e.predicted);
                }
            }
            Singular::Satisfied => {
                prop_assert!(s.log.iter().all(|e| e.costs[0] <= st.tol_abs * (1.0 + 1e-9)), "{}: the satisfied task stays satisfied", what);
                prop_assert!(s.costs[1] < st.tol_abs, "{}: the task below is solved in the remaining freedom: {:?}", what, s.costs);
            }
            Singular::ZeroCurvature | Singular::Constant => {
                prop_assert!(s.log.iter().all(|e| e.steps[0] == 0.0), "{}: a task without curvature takes no step", what);
                // Never made worse than the round-off slack of `higher_bound` per accepted
                // iteration: the lower tasks may use that slack, and a task without curvature
                // takes no step to win it back, so it can drift by COST_ROUNDOFF per iteration.
                let accepted = s.log.iter().filter(|e| e.accepted).count() as i32;
                let drift = (1.0 + hddp::solver::COST_ROUNDOFF).powi(accepted);
                prop_assert!(s.costs[0] <= s.log[0].costs_before[0] * drift, "{}: and is never made worse: {} -> {}", what, s.log[0].costs_before[0], s.costs[0]);
            }
        }
        prop_assert!(matches!(s.status, Status::Converged | Status::IterationLimit | Status::NoProgress | Status::Diverged));
    }
}

#[test]
fn two_identical_reaches_on_coman_do_not_break_the_solve() {
    let robot = coman();
    let target = [0.25, 0.2, 0.1];
    let tasks: Vec<Box<dyn Task>> = vec![
        boxed(FrameReach::new(robot.frame("l_wrist").unwrap(), target, Timing::Final, 1.0).unwrap()),
        boxed(FrameReach::new(robot.frame("l_wrist").unwrap(), target, Timing::Final, 1.0).unwrap()),
        boxed(Effort::new(robot.nv(), paper::EFFORT_WEIGHT).unwrap()),
    ];
    let st = settings(30);
    let s = Hddp::new(paper::problem(robot, tasks).unwrap(), st.clone()).unwrap().solve().unwrap();
    assert_sane("CoMan identical reaches", &s, &st);
    assert!(s.costs[0] < st.tol_abs && s.costs[1] < st.tol_abs, "{:?}", s.costs);
}

// ---------------------------------------------------------------------------------------------
// Long horizons.

#[test]
fn a_horizon_of_2000_steps_solves_on_a_linear_system() {
    let joints = 2;
    let tasks = vec![
        boxed(final_reach("reach 1", joints, 1, 3, 0.5, 1.0)),
        boxed(final_reach("reach 2", joints, 1, 4, 0.5, 1.0)),
        boxed(Effort::new(joints, 1e-3).unwrap()),
    ];
    let st = settings(10);
    let s = Hddp::new(lq_problem(double_integrator(joints, 0.005), 2000, tasks), st.clone()).unwrap().solve().unwrap();
    assert_sane("linear N = 2000", &s, &st);
    assert_eq!(s.status, Status::Converged);
    assert!(s.costs[0] < st.tol_abs && s.costs[1] < st.tol_abs, "{:?}", s.costs);
}

#[test]
fn a_horizon_of_2000_steps_on_coman_is_solved_or_refused_with_the_reason() {
    // From the paper's start (torso upright, gravity compensation, open loop) the upright torso
    // is an unstable equilibrium: round-off grows ~e^(7.5 t) and, 6 s in, the falling robot
    // leaves the state bound. The solve must refuse that with the initial-rollout error.
    let st = settings(3);
    let err = Hddp::new(coman_problem(&paper::test1(), 2000), st.clone()).unwrap().solve().unwrap_err();
    assert!(matches!(&err, Error::Numerical { what, .. } if what == "initial rollout"), "{err}");
    assert!(
        err.to_string().contains("the initial controls drive the state beyond 1e8")
            && err.to_string().contains("the open-loop guess is unstable over this horizon"),
        "{err}"
    );

    // Hanging down (torso and arms below their joints) the posture is stable: N = 2000 solves.
    let robot = coman();
    let pi = std::f64::consts::PI;
    let mut x0 = vec![0.0; robot.nx()];
    for (i, q) in [(1, pi), (3, pi), (7, pi)] {
        x0[i] = q;
    }
    let g = robot.gravity_compensation(&x0).unwrap();
    let tasks = paper::hierarchy(robot, &paper::test3(), &[], Ending::Paper).unwrap();
    let problem = Problem::new(robot.dynamics(), x0, 2000, tasks, g).unwrap();
    let st = settings(4);
    let s = Hddp::new(problem, st.clone()).unwrap().solve().unwrap();
    assert_sane("CoMan N = 2000", &s, &st);
    assert!(s.costs[0] < s.log[0].costs_before[0]);
}

// ---------------------------------------------------------------------------------------------
// Tiny and large time steps (native model: the generated CoMan has a fixed dt of 5 ms).

fn native_problem(dt: f64, horizon: usize) -> Problem<SemiImplicitEuler> {
    let model = coman().native_model().unwrap();
    let n = model.nv();
    let g = dynamics::gravity_torques(&model, &mut model.create_data(), &vec![0.0; n]).unwrap().as_slice().to_vec();
    let tasks = vec![
        boxed(
            FrameReach::new(ModelFrame::new(&model, "l_wrist").unwrap(), [0.25, 0.2, 0.1], Timing::Final, 1.0).unwrap(),
        ),
        boxed(
            FrameReach::new(ModelFrame::new(&model, "r_wrist").unwrap(), [0.25, -0.2, 0.1], Timing::Final, 1.0)
                .unwrap(),
        ),
        boxed(Effort::new(n, paper::EFFORT_WEIGHT).unwrap()),
    ];
    Problem::new(SemiImplicitEuler::new(model, dt).unwrap(), vec![0.0; 2 * n], horizon, tasks, g).unwrap()
}

proptest! {
    #![proptest_config(cases(8))]

    #[test]
    fn any_time_step_from_10_us_to_200_ms_ends_with_a_status(log_dt in -5.0f64..-0.7) {
        let dt = 10f64.powf(log_dt);
        let st = settings(8);
        let r = Hddp::new(native_problem(dt, 12), st.clone()).unwrap().solve();
        assert_sane_or_initial_divergence(&format!("dt = {dt:e}"), r, &st);
    }
}

#[test]
fn the_extreme_time_steps_end_with_a_status() {
    for dt in [1e-5, 0.2] {
        let st = settings(8);
        let r = Hddp::new(native_problem(dt, 12), st.clone()).unwrap().solve();
        if let Some(s) = assert_sane_or_initial_divergence(&format!("dt = {dt:e}"), r, &st) {
            eprintln!("dt = {dt:e}: {} after {} iterations, costs {:?}", s.status, s.iterations, s.costs);
        }
    }
    let model = coman().native_model().unwrap();
    for dt in [0.0, -1e-3, f64::NAN, f64::INFINITY] {
        let e = SemiImplicitEuler::new(model.clone(), dt).unwrap_err().to_string();
        assert!(e.contains("the time step must be finite and > 0"), "{e}");
    }
}

// ---------------------------------------------------------------------------------------------
// Badly scaled costs.

fn scaled_problem(weights: [f64; 3], seed: u64) -> Problem<LinearSystem> {
    let joints = 3;
    let tasks = vec![
        boxed(final_reach("reach 1", joints, 2, seed, 0.4, weights[0])),
        boxed(final_reach("reach 2", joints, 2, seed + 7, 0.4, weights[1])),
        boxed(Effort::new(joints, weights[2]).unwrap()),
    ];
    lq_problem(double_integrator(joints, 0.05), 12, tasks)
}

fn controls(s: &Solution) -> DVector<f64> {
    DVector::from_iterator(
        s.trajectory.controls.len() * s.trajectory.controls[0].len(),
        s.trajectory.controls.iter().flat_map(|u| u.iter().copied()),
    )
}

proptest! {
    #![proptest_config(cases(12))]

    #[test]
    fn costs_scaled_from_1e_minus_12_to_1e12_keep_strict_priorities(
        exponents in prop::array::uniform3(-12.0f64..12.0),
        seed in 0u64..100,
    ) {
        let weights = exponents.map(|e| 10f64.powf(e));
        // A full solve: a status, finite values, priorities.
        let st = settings(20);
        let s = Hddp::new(scaled_problem(weights, seed), st.clone()).unwrap().solve().unwrap();
        assert_sane(&format!("weights {weights:?}"), &s, &st);
        // Strict priorities do not depend on the weights: without absolute tolerance (which is
        // not scale-free by definition), one iteration gives the same controls as unit weights.
        let exact = Settings::builder().max_iterations(1).tol_abs(0.0).tol_rel(0.0).build().unwrap();
        let scaled = Hddp::new(scaled_problem(weights, seed), exact.clone()).unwrap().solve().unwrap();
        let unit = Hddp::new(scaled_problem([1.0; 3], seed), exact.clone()).unwrap().solve().unwrap();
        assert_sane("one step, scaled", &scaled, &exact);
        let (a, b) = (controls(&scaled), controls(&unit));
        let gap = (&a - &b).norm() / b.norm();
        prop_assert!(gap < 1e-6, "weights {:?}: controls differ from the unit-weight ones by {:e}", weights, gap);
    }
}

#[test]
fn badly_scaled_coman_costs_keep_priorities() {
    let robot = coman();
    for (w_reach, w_effort) in [(1e12, 1e-12), (1e-6, 1e6)] {
        let tasks: Vec<Box<dyn Task>> = vec![
            boxed(FrameReach::new(robot.frame("l_wrist").unwrap(), [0.3, 0.1, 0.35], Timing::Final, w_reach).unwrap()),
            boxed(
                FrameReach::new(robot.frame("r_wrist").unwrap(), [0.3, -0.1, -0.45], Timing::Final, w_reach).unwrap(),
            ),
            boxed(Effort::new(robot.nv(), w_effort).unwrap()),
        ];
        let st = settings(25);
        let s = Hddp::new(paper::problem(robot, tasks).unwrap(), st.clone()).unwrap().solve().unwrap();
        assert_sane(&format!("CoMan reach weight {w_reach:e}, effort {w_effort:e}"), &s, &st);
        assert!(s.costs[0] < s.log[0].costs_before[0]);
    }
    // The weighted baseline with an extreme weight ratio.
    let tasks = paper::weighted(robot, &paper::test1(), &[], 1e6).unwrap();
    let st = settings(15);
    let s = Ilqr::new(paper::problem(robot, tasks).unwrap(), st.clone()).unwrap().solve().unwrap();
    assert_sane("iLQR weight 1e6", &s, &st);
}

// ---------------------------------------------------------------------------------------------
// Extreme initial guesses.

#[test]
fn zero_torques_as_initial_guess() {
    let mut p = coman_problem(&paper::test1(), paper::HORIZON);
    let nu = coman().nv();
    p = p.with_initial_controls(vec![vec![0.0; nu]; paper::HORIZON]).unwrap();
    let st = settings(30);
    let r = Hddp::new(p, st.clone()).unwrap().solve();
    let s = assert_sane_or_initial_divergence("zero torques", r, &st).expect("a 0.25 s fall stays bounded");
    assert!(s.costs[0] < s.log[0].costs_before[0]);
}

proptest! {
    #![proptest_config(cases(8))]

    #[test]
    fn random_torques_at_the_effort_limits_as_initial_guess(
        signs in prop::collection::vec(prop::bool::ANY, 11 * 50),
        fraction in prop_oneof![Just(1.0), Just(0.1), Just(0.02)],
    ) {
        let robot = coman();
        let model = robot.native_model().unwrap();
        let limits: Vec<f64> = model.joints().iter().map(|j| j.limits.effort).collect();
        prop_assert!(limits.iter().all(|l| l.is_finite() && *l > 0.0), "CoMan has effort limits: {:?}", limits);
        let controls: Vec<Vec<f64>> = signs.chunks(11).map(|c| c.iter().zip(&limits).map(|(&s, &l)| if s { fraction * l } else { -fraction * l }).collect()).collect();
        let p = coman_problem(&paper::test1(), paper::HORIZON).with_initial_controls(controls).unwrap();
        let st = settings(10);
        let r = Hddp::new(p, st.clone()).unwrap().solve();
        assert_sane_or_initial_divergence(&format!("torques at {fraction} x the limits"), r, &st);
    }
}

// ---------------------------------------------------------------------------------------------
// Divergent rollouts: the step is rejected and the regularization recovers.

/// A linear plant that "explodes" (every state to `blow_up`, or NaN) when a control leaves
/// `[-limit, limit]`; its derivatives are those of the linear model.
#[derive(Clone)]
struct Fragile {
    inner: LinearSystem,
    limit: f64,
    blow_up: f64,
}

impl DiscreteDynamics for Fragile {
    type Workspace = ();
    fn nx(&self) -> usize {
        self.inner.nx()
    }
    fn nu(&self) -> usize {
        self.inner.nu()
    }
    fn workspace(&self) -> hddp::Result<()> {
        Ok(())
    }
    fn step(&self, ws: &mut (), x: &[f64], u: &[f64], x_next: &mut [f64]) -> hddp::Result<()> {
        self.inner.step(ws, x, u, x_next)?;
        if u.iter().any(|v| v.abs() > self.limit) {
            x_next.fill(self.blow_up);
        }
        Ok(())
    }
    fn derivatives(
        &self,
        ws: &mut (),
        x: &[f64],
        u: &[f64],
        x_next: &mut [f64],
        fx: &mut DMatrix<f64>,
        fu: &mut DMatrix<f64>,
    ) -> hddp::Result<()> {
        self.inner.derivatives(ws, x, u, x_next, fx, fu)
    }
}

/// Final cost `(q_1^3 - 1)^2` with its Gauss-Newton model: from `q_1 = 0.2` the Gauss-Newton
/// step aims at `q_1 = 8.5` (the slope 3 q^2 is small there), far beyond the optimum `q_1 = 1`.
struct CubicReach;

impl Task for CubicReach {
    fn name(&self) -> &str {
        "cubic reach"
    }
    fn timing(&self) -> Timing {
        Timing::Final
    }
    fn final_cost(&mut self, x: &[f64]) -> hddp::Result<f64> {
        Ok((x[0].powi(3) - 1.0).powi(2))
    }
    fn add_final_derivatives(&mut self, x: &[f64], scale: f64, out: &mut Quadratic) -> hddp::Result<()> {
        let (r, j) = (x[0].powi(3) - 1.0, 3.0 * x[0] * x[0]);
        out.x[0] += scale * 2.0 * j * r;
        out.xx[(0, 0)] += scale * 2.0 * j * j;
        Ok(())
    }
}

fn fragile_problem(limit: f64, blow_up: f64) -> Problem<Fragile> {
    let joints = 2;
    let system = Fragile { inner: double_integrator(joints, 0.05), limit, blow_up };
    let tasks = vec![boxed(CubicReach), boxed(Effort::new(joints, 1e-3).unwrap())];
    Problem::new(system, vec![0.2, 0.0, 0.0, 0.0], 10, tasks, vec![0.0; joints]).unwrap()
}

/// Only full and half steps: the line search alone cannot shrink a step enough.
fn short_line_search(max_iterations: usize) -> Settings {
    Settings::builder().max_iterations(max_iterations).step_min(0.5).build().unwrap()
}

#[test]
fn a_blow_up_in_the_forward_pass_is_detected_and_the_step_rejected() {
    for blow_up in [1e300, f64::NAN, f64::INFINITY] {
        let mut solver = Hddp::new(fragile_problem(0.5, blow_up), short_line_search(40)).unwrap();
        solver.reset().unwrap();
        solver.linearize().unwrap();
        assert_eq!(solver.backward_pass().unwrap(), hddp::solver::BackwardOutcome::Solved);
        let costs = solver.forward_pass(&[1.0, 1.0]).unwrap().to_vec();
        assert!(
            costs.iter().all(|c| *c == f64::INFINITY),
            "blow-up {blow_up}: a divergent rollout costs infinity, got {costs:?}"
        );
        // The same policy with a zero step is the nominal trajectory: finite.
        let costs = solver.forward_pass(&[0.0, 0.0]).unwrap().to_vec();
        assert!(costs.iter().all(|c| c.is_finite()), "{costs:?}");
    }
}

#[test]
fn the_regularization_schedule_recovers_from_divergent_rollouts() {
    for blow_up in [1e300, f64::NAN] {
        // From no regularization (not the default lambda_init), so that the schedule must find
        // it: the Gauss-Newton full step (and the half step) overshoots 8 times and needs
        // torques that explode the plant; the optimum needs about a tenth of the limit.
        let st = Settings::builder().max_iterations(60).step_min(0.5).lambda_init(0.0).build().unwrap();
        let s = Hddp::new(fragile_problem(30.0, blow_up), st.clone()).unwrap().solve().unwrap();
        let what = format!("blow-up {blow_up}");
        assert_sane(&what, &s, &st);
        let first_accepted = s.log.iter().position(|e| e.accepted).expect("some step is accepted once regularized");
        assert!(first_accepted > 0, "{what}: the unregularized full step must have been rejected first");
        let (rejected, accepted) = (&s.log[first_accepted - 1], &s.log[first_accepted]);
        assert!(!rejected.accepted && rejected.rollouts > 0, "{what}: rejected after trying rollouts");
        assert!(
            accepted.lambda[0] > 0.0 && accepted.lambda[0] > s.log[0].lambda[0],
            "{what}: accepted with more regularization: {:?}",
            accepted.lambda
        );
        assert!(s.costs[0] < 1e-3 * s.log[0].costs_before[0], "{what}: task 1 converges anyway {:?}", s.costs);
        assert_eq!(s.status, Status::Converged, "{what}");
        let max_u = s.trajectory.controls.iter().map(|u| u.amax()).fold(0.0, f64::max);
        assert!(max_u <= 30.0, "{what}: the accepted trajectory stays where the plant is sane: {max_u}");
    }
}

#[test]
fn a_plant_that_diverges_for_any_change_ends_diverged() {
    // Every control change blows up: the regularization climbs to reg_max and the solve stops,
    // saying that every last rollout diverged.
    let st = short_line_search(200);
    let s = Hddp::new(fragile_problem(0.0, f64::NAN), st.clone()).unwrap().solve().unwrap();
    assert_sane("always divergent", &s, &st);
    assert_eq!(s.status, Status::Diverged);
    assert!(s.log.iter().all(|e| !e.accepted));
    assert!(s.log.windows(2).all(|w| w[1].lambda[0] > w[0].lambda[0]), "the regularization climbs at every rejection");
    assert!(s.iterations < 20, "and reaches reg_max quickly: {} iterations", s.iterations);
    assert_eq!(s.costs, s.log[0].costs_before, "the initial trajectory is returned unchanged");
}

#[test]
fn a_diverging_initial_guess_is_an_error_that_says_so() {
    // Controls beyond the plant's limit from the start: the initial rollout itself blows up.
    let p = fragile_problem(0.5, f64::NAN).with_initial_controls(vec![vec![1.0, 1.0]; 10]).unwrap();
    let err = Hddp::new(p, settings(5)).unwrap().solve().unwrap_err();
    assert!(
        err.to_string()
            .starts_with("numerical failure in initial rollout: the initial controls drive the state beyond 1e8"),
        "{err}"
    );
}

// ---------------------------------------------------------------------------------------------
// Non-finite derivatives (a bug in a user's task or dynamics).

/// Final cost `(x_1 - 1)^2` whose derivative code is broken: NaN gradient, and optionally NaN
/// curvature.
struct BrokenDerivatives {
    nan_hessian: bool,
}

impl Task for BrokenDerivatives {
    fn name(&self) -> &str {
        "broken derivatives"
    }
    fn timing(&self) -> Timing {
        Timing::Final
    }
    fn final_cost(&mut self, x: &[f64]) -> hddp::Result<f64> {
        Ok((x[0] - 1.0).powi(2))
    }
    fn add_final_derivatives(&mut self, _x: &[f64], scale: f64, out: &mut Quadratic) -> hddp::Result<()> {
        out.x[0] += f64::NAN;
        out.xx[(0, 0)] += if self.nan_hessian { f64::NAN } else { 2.0 * scale };
        Ok(())
    }
}

/// A linear plant whose Jacobian `fx` has a NaN entry at the states where `broken` says so
/// (its step is fine).
struct BrokenJacobian {
    system: LinearSystem,
    broken: fn(&[f64]) -> bool,
}

impl DiscreteDynamics for BrokenJacobian {
    type Workspace = ();
    fn nx(&self) -> usize {
        self.system.nx()
    }
    fn nu(&self) -> usize {
        self.system.nu()
    }
    fn workspace(&self) -> hddp::Result<()> {
        Ok(())
    }
    fn step(&self, ws: &mut (), x: &[f64], u: &[f64], x_next: &mut [f64]) -> hddp::Result<()> {
        self.system.step(ws, x, u, x_next)
    }
    fn derivatives(
        &self,
        ws: &mut (),
        x: &[f64],
        u: &[f64],
        x_next: &mut [f64],
        fx: &mut DMatrix<f64>,
        fu: &mut DMatrix<f64>,
    ) -> hddp::Result<()> {
        self.system.derivatives(ws, x, u, x_next, fx, fu)?;
        if (self.broken)(x) {
            fx[(0, 0)] = f64::NAN;
        }
        Ok(())
    }
}

/// What a solve with broken derivatives must give: an error that says which derivatives are
/// not finite, or (at the least) a solution without NaN that does not claim convergence.
fn assert_broken_derivatives_reported(what: &str, r: hddp::Result<Solution>, st: &Settings) {
    match r {
        Err(Error::Numerical { message, .. }) => assert!(message.contains("finite"), "{what}: {message}"),
        Err(e) => panic!("{what}: unexpected error {e}"),
        Ok(s) => {
            assert_sane(what, &s, st);
            assert_ne!(
                s.status,
                Status::Converged,
                "{what}: a solve whose derivatives are NaN did not converge (costs {:?})",
                s.costs
            );
        }
    }
}

#[test]
fn non_finite_derivatives_are_reported_not_taken_for_convergence() {
    let st = settings(30);
    for nan_hessian in [false, true] {
        let tasks = vec![boxed(BrokenDerivatives { nan_hessian }), boxed(Effort::new(2, 1e-3).unwrap())];
        let r = Hddp::new(lq_problem(double_integrator(2, 0.05), 10, tasks), st.clone()).unwrap().solve();
        assert_broken_derivatives_reported(&format!("task derivatives (NaN Hessian: {nan_hessian})"), r, &st);
    }
    let tasks = vec![boxed(final_reach("reach", 2, 1, 0, 0.5, 1.0)), boxed(Effort::new(2, 1e-3).unwrap())];
    let p = Problem::new(
        BrokenJacobian { system: double_integrator(2, 0.05), broken: |_| true },
        vec![0.1; 4],
        10,
        tasks,
        vec![0.0; 2],
    )
    .unwrap();
    assert_broken_derivatives_reported("dynamics Jacobian", Hddp::new(p, st.clone()).unwrap().solve(), &st);
}

#[test]
fn a_broken_jacobian_is_reported_at_its_first_step_for_any_thread_count() {
    // x = (position, clock): the clock counts the steps, so step i has x[1] = i; the Jacobians
    // are NaN from step 13 on, and the error must name step 13 whichever thread met it first.
    let a = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, 1.0]);
    let b = DMatrix::from_row_slice(2, 1, &[0.1, 0.0]);
    let c = DVector::from_vec(vec![0.0, 1.0]);
    let system = LinearSystem::new(a, b, c).unwrap();
    for threads in [1, 2, 4] {
        let reach = LinearResidual::new(
            "reach",
            Timing::Final,
            DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
            DMatrix::zeros(1, 1),
            DVector::from_vec(vec![1.0]),
            1.0,
        )
        .unwrap();
        let tasks = vec![boxed(reach), boxed(Effort::new(1, 1e-3).unwrap())];
        let dynamics = BrokenJacobian { system: system.clone(), broken: |x| x[1] >= 13.0 };
        let problem = Problem::new(dynamics, vec![0.0, 0.0], 40, tasks, vec![0.0]).unwrap();
        let settings = Settings::builder().threads(threads).build().unwrap();
        match Hddp::new(problem, settings).unwrap().solve() {
            Err(Error::Numerical { message, .. }) => {
                assert!(message.contains("step 13 "), "{threads} threads: {message}")
            }
            other => panic!("{threads} threads: expected a numerical error, got {other:?}"),
        }
    }
}
