//! The final pull (`Settings::final_pull`, `docs/hddp-derivation.md` section 6.7): the
//! final-only least-squares tasks right above the lowest (the reaches) are brought to their
//! static lexicographic optimum, and the lowest task to its optimum given that final state;
//! after the first iteration if that optimum conflicts (`Settings::pull_early`), else once
//! the tasks above the lowest have settled.
//!
//! Those tasks depend on the final state alone, so their lexicographic optimum is a problem
//! over `x_N` ([`FinalOptimum`]): a prioritized inverse kinematics that Newton steps with
//! their exact curvature solve in a few iterations, where HDDP's Gauss-Newton steps creep
//! along the saddles of the conflicting reaches for hundreds. The solver then stands a
//! compatible hierarchy in for them: one final target on the coordinates they depend on, at
//! that optimum (`PULL_WEIGHT |x_N - x_N*|^2`), the others idle, the lowest task unchanged;
//! HDDP solves such a hierarchy in tens of iterations (the compatible Test 3 in 15). When it
//! ends, the tasks' own models and costs come back: reached, the target gives each of them its
//! static optimum's cost.
//!
//! The pull is judged on the tasks' real costs when it ends: if it ended lexicographically
//! worse than where it began (a pull that stopped half-way), the solver returns to where it
//! began and goes on without it.

use super::final_lock::{any_unmet, final_block, final_coords};
use super::final_optimum::FinalOptimum;
use super::line_search::higher_bound;
use super::trajectory::Trajectory;
use crate::error::Result;
use crate::tasks::{Quadratic, StatePosture, Task, Timing};
use nalgebra::{DMatrix, DVector};
use std::ops::Range;
use std::sync::{Arc, Mutex, MutexGuard};

/// Weight of the final target: its cost is below `tol_abs` only within `sqrt(tol_abs /
/// PULL_WEIGHT)` = 1e-6 (rad, rad/s) of it at the default 1e-8, where a reach's cost is its
/// optimum's to within about `2 |r| 1e-6` m^2 (2e-10 for a met reach); HDDP takes the target
/// far below its tolerance (to 1e-28 on the paper's tests), and the pull's end judges the
/// reaches' real costs.
const PULL_WEIGHT: f64 = 1e4;

/// Where the pull is in a solve.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum PullState {
    /// Not begun.
    Ready,
    /// The target stands in for the block's tasks.
    Pulling,
    /// Over (reached, or given up): not begun again in this solve.
    Done,
}

/// A task with no cost: it holds a place in the hierarchy while the pull stands in for it.
struct Idle;

impl Task for Idle {
    fn name(&self) -> &str {
        "idle (final pull)"
    }

    fn timing(&self) -> Timing {
        Timing::Final
    }
}

/// The pull's target task, `PULL_WEIGHT |x_N - x_N*|^2` on the block's coordinates: a final
/// posture whose reference the pull moves in place (shared with [`FinalPull`]), so that
/// beginning a pull allocates nothing.
struct Target(Arc<Mutex<StatePosture>>);

impl Target {
    fn posture(&self) -> MutexGuard<'_, StatePosture> {
        self.0.lock().unwrap_or_else(|e| e.into_inner())
    }
}

impl Task for Target {
    fn name(&self) -> &str {
        "final pull"
    }

    fn timing(&self) -> Timing {
        Timing::Final
    }

    fn final_cost(&mut self, x: &[f64]) -> Result<f64> {
        self.posture().final_cost(x)
    }

    fn add_final_derivatives(&mut self, x: &[f64], scale: f64, out: &mut Quadratic) -> Result<()> {
        self.posture().add_final_derivatives(x, scale, out)
    }

    fn final_residual_len(&self) -> usize {
        self.posture().final_residual_len()
    }

    fn final_residual(&mut self, x: &[f64], r: &mut DVector<f64>, jx: &mut DMatrix<f64>) -> Result<()> {
        self.posture().final_residual(x, r, jx)
    }
}

/// The final pull of one problem and what it needs to undo itself.
pub(crate) struct FinalPull {
    /// The pulled tasks: the final-only tasks right above the lowest.
    block: Range<usize>,
    optimum: FinalOptimum,
    /// `x_N*`, the static optimum the target holds, and whether [`Self::conflicting`] has just
    /// solved it from the final state the pull begins at.
    target: DVector<f64>,
    solved: bool,
    /// The block's tasks while the pull stands in for them (empty otherwise).
    saved: Vec<Box<dyn Task>>,
    /// The target task ([`Target`]) while the pull does not stand in, an idle one while it
    /// does; and the posture it holds.
    target_task: Box<dyn Task>,
    target_posture: Arc<Mutex<StatePosture>>,
    weights: Vec<f64>,
    /// The nominal, its task costs, its gains and whether the tasks had settled, when the pull
    /// began.
    before: Trajectory,
    before_costs: Vec<f64>,
    before_gains: Vec<DMatrix<f64>>,
    before_settled: bool,
    /// Scratch: a task's final derivatives, and the coordinates the block depends on.
    probe: Quadratic,
    coords: Vec<bool>,
    pub(crate) state: PullState,
    /// Scratch of [`Self::interpolate`]: a step's Jacobians, its next state, the factor of
    /// `dv'/du` and a right-hand side.
    start_fx: DMatrix<f64>,
    start_fu: DMatrix<f64>,
    start_next: Vec<f64>,
    start_factor: DMatrix<f64>,
    start_rhs: DMatrix<f64>,
}

impl FinalPull {
    /// The pull of a hierarchy: `None` unless a run of final-only least-squares tasks sits
    /// right above the lowest task.
    pub(crate) fn new(tasks: &[Box<dyn Task>], nx: usize, nu: usize, horizon: usize) -> Option<Self> {
        let block = final_block(tasks)?;
        if !FinalOptimum::applies(tasks, block.clone()) {
            return None;
        }
        // Its reference and weights are placeholders until a pull begins.
        let posture = StatePosture::new("final pull", Timing::Final, vec![0.0; nx], vec![PULL_WEIGHT; nx]).ok()?;
        let target_posture = Arc::new(Mutex::new(posture));
        Some(FinalPull {
            target_task: Box::new(Target(target_posture.clone())),
            target_posture,
            weights: vec![0.0; nx],
            optimum: FinalOptimum::new(tasks, block.clone(), nx),
            saved: Vec::with_capacity(block.len()),
            block,
            target: DVector::zeros(nx),
            solved: false,
            before: Trajectory::zeros(nx, nu, horizon),
            before_costs: vec![0.0; tasks.len()],
            before_gains: vec![DMatrix::zeros(nu, nx); horizon],
            before_settled: false,
            probe: Quadratic::zeros(nx, nu),
            coords: vec![false; nx],
            state: PullState::Ready,
            start_fx: DMatrix::zeros(nx, nx),
            start_fu: DMatrix::zeros(nx, nu),
            start_next: vec![0.0; nx],
            start_factor: DMatrix::zeros(nu, nu),
            start_rhs: DMatrix::zeros(nu, 1),
        })
    }

    /// Whether pulling is worth it: some task of the block is outside `tol_abs` (met reaches
    /// leave the final state's other freedoms to the tasks below, which a target would take).
    pub(crate) fn worth_it(&self, costs: &[f64], tol_abs: f64) -> bool {
        any_unmet(costs, &self.block, tol_abs)
    }

    /// Whether the block is the whole hierarchy above the lowest task (no task above it whose
    /// cost the static optimum would ignore).
    pub(crate) fn on_top(&self) -> bool {
        self.block.start == 0
    }

    /// Whether the block's static optimum nearest the final state `x_n` leaves one of its
    /// tasks outside `tol_abs`: the tasks conflict, the target would pin only what they pin
    /// anyway, and the pull can begin at once.
    /// A `true` leaves the optimum for the [`Self::begin`] that follows from the same state.
    pub(crate) fn conflicting(
        &mut self,
        tasks: &mut [Box<dyn Task>],
        x_n: &DVector<f64>,
        tol_abs: f64,
    ) -> Result<bool> {
        self.optimum.solve(tasks, x_n, tol_abs, &mut self.target)?;
        self.solved = self.optimum.unmet(tol_abs);
        Ok(self.solved)
    }

    /// Begins the pull from the nominal `nominal` with task costs `costs` and feedback gains
    /// `gains` (`settled`: whether the tasks above the lowest had settled): solves the block's
    /// static optimum from its final state (unless [`Self::conflicting`] just did) and stands
    /// the target in for the block's tasks. Allocates nothing.
    pub(crate) fn begin(
        &mut self,
        tasks: &mut [Box<dyn Task>],
        nominal: &Trajectory,
        costs: &[f64],
        gains: &[DMatrix<f64>],
        settled: bool,
        tol_abs: f64,
    ) -> Result<()> {
        let x_n = &nominal.states[nominal.states.len() - 1];
        if !std::mem::take(&mut self.solved) {
            self.optimum.solve(tasks, x_n, tol_abs, &mut self.target)?;
        }
        final_coords(tasks, &self.block, x_n.as_slice(), &mut self.probe, &mut self.coords)?;
        for (w, &c) in self.weights.iter_mut().zip(&self.coords) {
            *w = if c { PULL_WEIGHT } else { 0.0 };
        }
        self.target_posture
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .set_reference(self.target.as_slice(), &self.weights);
        self.stand_in(tasks);
        self.before.copy_from(nominal);
        self.before_costs.copy_from_slice(costs);
        for (mine, theirs) in self.before_gains.iter_mut().zip(gains) {
            mine.copy_from(theirs);
        }
        self.before_settled = settled;
        self.state = PullState::Pulling;
        Ok(())
    }

    /// Replaces `nominal` by a smooth motion from the start to the target's posture
    /// (`docs/hddp-derivation.md` 6.7): per joint `q_i = q_0 + (q* - q_0) s(i / N)` with
    /// `s(t) = (3 t^2 - t^3) / 2`, the cubic of least squared acceleration from rest that ends
    /// with zero acceleration and a free velocity, and the controls that realise it exactly
    /// with semi-implicit Euler (`v_{i+1} = (q_{i+1} - q_i) / dt`), by Newton steps on `dv'/du`
    /// (exact after one for dynamics affine in the controls). The target is then met exactly.
    /// `false`, nothing changed, unless the dynamics are semi-implicit Euler, fully actuated,
    /// the motion starts at rest, the target leaves the final velocities free (a target at
    /// rest, measured with a smoothstep to rest, converged in 4 and 2 of 10 Table I trials),
    /// and the controls stay finite and within the problem's bounds. Must follow
    /// [`Self::begin`], whose copy of the nominal it restores when it refuses half-way (on an
    /// error of the dynamics the solve ends with it). Allocates nothing.
    pub(crate) fn interpolate<D: crate::dynamics::DiscreteDynamics>(
        &mut self,
        problem: &crate::problem::Problem<D>,
        ws: &mut D::Workspace,
        nominal: &mut Trajectory,
    ) -> Result<bool> {
        use super::linalg::{cholesky_in_place, cholesky_solve};
        let dynamics = problem.dynamics();
        let (nx, nu, horizon) = (dynamics.nx(), dynamics.nu(), problem.horizon);
        let Some(dt) = dynamics.semi_implicit_euler_dt() else { return Ok(false) };
        let n = nx / 2;
        let at_rest = problem.x0.rows(n, n).iter().all(|&v| v == 0.0);
        if nx % 2 != 0 || nu != n || !at_rest || self.weights[n..].iter().any(|&w| w > 0.0) {
            return Ok(false);
        }
        let q = |i: usize, j: usize| {
            let t = i as f64 / horizon as f64;
            problem.x0[j] + (self.target[j] - problem.x0[j]) * 0.5 * t * t * (3.0 - t)
        };
        nominal.states[0].copy_from(&problem.x0);
        for i in 0..horizon {
            for _ in 0..3 {
                let (x, u) = (nominal.states[i].as_slice(), nominal.controls[i].as_slice());
                dynamics.derivatives(ws, x, u, &mut self.start_next, &mut self.start_fx, &mut self.start_fu)?;
                // The velocity that reaches q_{i+1} from the step's position q_i + dt v'.
                for j in 0..n {
                    let v_next = (q(i + 1, j) - nominal.states[i][j]) / dt;
                    self.start_rhs[(j, 0)] = v_next - self.start_next[n + j];
                }
                self.start_factor.copy_from(&self.start_fu.rows(n, n));
                if !cholesky_in_place(&mut self.start_factor, n) {
                    nominal.copy_from(&self.before);
                    return Ok(false);
                }
                cholesky_solve(&self.start_factor, n, &mut self.start_rhs, 1);
                for j in 0..n {
                    nominal.controls[i][j] += self.start_rhs[(j, 0)];
                }
            }
            // Finite and within the control bounds, or not at all (the pull then starts from the
            // nominal).
            let u = &nominal.controls[i];
            let outside = problem
                .bounds
                .as_ref()
                .is_some_and(|b| u.iter().zip(b.lower.iter().zip(&b.upper)).any(|(v, (lo, hi))| v < lo || v > hi));
            if outside || !u.iter().all(|v| v.is_finite()) {
                nominal.copy_from(&self.before);
                return Ok(false);
            }
            let (x, u) = (nominal.states[i].as_slice(), nominal.controls[i].as_slice());
            dynamics.step(ws, x, u, &mut self.start_next)?;
            nominal.states[i + 1].as_mut_slice().copy_from_slice(&self.start_next);
        }
        Ok(true)
    }

    /// Ends the pull: the block's own tasks come back. The caller then evaluates the nominal's
    /// real costs and asks [`Self::kept`] whether to keep it.
    pub(crate) fn end(&mut self, tasks: &mut [Box<dyn Task>]) {
        self.stand_out(tasks);
        self.state = PullState::Done;
    }

    /// The target and idle tasks in place of the block's (which it keeps); allocates nothing
    /// (`saved` has the block's capacity, an idle task has no size).
    fn stand_in(&mut self, tasks: &mut [Box<dyn Task>]) {
        self.saved.clear();
        for k in self.block.clone() {
            self.saved.push(std::mem::replace(&mut tasks[k], Box::new(Idle)));
        }
        std::mem::swap(&mut tasks[self.block.start], &mut self.target_task);
    }

    /// The block's own tasks back.
    fn stand_out(&mut self, tasks: &mut [Box<dyn Task>]) {
        std::mem::swap(&mut tasks[self.block.start], &mut self.target_task);
        for (k, task) in self.block.clone().zip(self.saved.drain(..)) {
            tasks[k] = task;
        }
    }

    /// Calls `f` with the pulled hierarchy (the target in, for sizing buffers ahead of a pull).
    pub(crate) fn with_target_in(&mut self, tasks: &mut [Box<dyn Task>], f: impl FnOnce(&[Box<dyn Task>])) {
        self.stand_in(tasks);
        f(tasks);
        self.stand_out(tasks);
    }

    /// Whether the pulled nominal, with real costs `costs`, is no worse lexicographically than
    /// where the pull began (each task within the line search's bound of its cost then, the
    /// first that changed significantly having fallen); if not, writes the beginning back into
    /// `nominal`, `costs` and `gains`.
    pub(crate) fn kept(
        &self,
        nominal: &mut Trajectory,
        costs: &mut [f64],
        gains: &mut [DMatrix<f64>],
        tol_abs: f64,
    ) -> bool {
        let before = &self.before_costs;
        let mut worse = false;
        for (&b, &c) in before.iter().zip(costs.iter()) {
            if !c.is_finite() || c > higher_bound(b, b, b, tol_abs) {
                worse = true;
                break;
            }
            if c < b - tol_abs {
                break;
            }
        }
        if worse {
            nominal.copy_from(&self.before);
            costs.copy_from_slice(before);
            for (g, b) in gains.iter_mut().zip(&self.before_gains) {
                g.copy_from(b);
            }
        }
        !worse
    }

    /// Whether the tasks above the lowest had settled when the pull began.
    pub(crate) fn settled_before(&self) -> bool {
        self.before_settled
    }

    /// Writes into `costs` the pulled tasks' own costs at the final state `x_n` while the pull
    /// stands in (they are final-only), leaving the other entries as they are.
    pub(crate) fn own_costs(&mut self, x_n: &[f64], costs: &mut [f64]) -> Result<()> {
        for (k, task) in self.block.clone().zip(self.saved.iter_mut()) {
            costs[k] = task.final_cost(x_n)?;
        }
        Ok(())
    }

    /// The target's position in the hierarchy while the pull stands in for the block.
    pub(crate) fn target_task(&self) -> Option<usize> {
        self.pulling().then_some(self.block.start)
    }

    /// Whether the pull stands in for the block's tasks now.
    pub(crate) fn pulling(&self) -> bool {
        self.state == PullState::Pulling
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solver::final_optimum::tests::example;
    use crate::solver::Hddp;
    use crate::tasks::Effort;

    #[test]
    fn only_final_least_squares_tasks_right_above_the_lowest_are_pulled() {
        let (nx, nu) = (4, 2);
        let effort = || -> Box<dyn Task> { Box::new(Effort::new(nu, 1.0).unwrap()) };
        let posture = || -> Box<dyn Task> {
            Box::new(StatePosture::new("p", Timing::Final, vec![0.0; nx], vec![1.0; nx]).unwrap())
        };
        assert!(FinalPull::new(&[Box::new(Idle), effort()], nx, nu, 5).is_none(), "a task without a residual");
        assert!(FinalPull::new(&[posture(), effort()], nx, nu, 5).is_some(), "a final posture");
        let running = || -> Box<dyn Task> {
            Box::new(StatePosture::new("p", Timing::Both, vec![0.0; nx], vec![1.0; nx]).unwrap())
        };
        assert!(FinalPull::new(&[running(), effort()], nx, nu, 5).is_none(), "a task with a running cost");
        assert!(FinalPull::new(&[effort()], nx, nu, 5).is_none(), "a lone task");
        let spec = example("test1");
        let tasks = spec.build_tasks().unwrap();
        let pull = FinalPull::new(&tasks, 22, 11, 50).expect("the reaches of Test 1");
        assert_eq!(pull.block, 0..2);
    }

    #[test]
    fn a_pull_that_ends_worse_is_undone_and_the_tasks_come_back() {
        let mut spec = example("test1");
        spec.settings.max_iterations = 21;
        let solution = spec.solve().unwrap();
        let mut tasks = spec.build_tasks().unwrap();
        let names: Vec<String> = tasks.iter().map(|t| t.name().to_string()).collect();
        let mut pull = FinalPull::new(&tasks, 22, 11, 50).unwrap();
        let costs = solution.costs.clone();
        pull.begin(&mut tasks, &solution.trajectory, &costs, &solution.gains, true, spec.settings.tol_abs).unwrap();
        assert!(pull.pulling());
        assert_eq!(tasks[0].name(), "final pull");
        assert_eq!(tasks[1].name(), "idle (final pull)");
        pull.end(&mut tasks);
        assert_eq!(tasks.iter().map(|t| t.name().to_string()).collect::<Vec<_>>(), names);
        let tol = spec.settings.tol_abs;
        // Task 2 lower by more than tol_abs, the effort higher: better, kept.
        let mut nominal = solution.trajectory.clone();
        nominal.controls[0][0] += 1.0;
        let mut better = costs.clone();
        better[1] -= 1e-6;
        better[2] *= 2.0;
        let mut gains = solution.gains.clone();
        gains[0][(0, 0)] += 1.0;
        assert!(pull.kept(&mut nominal, &mut better, &mut gains, tol));
        assert_eq!(gains[0][(0, 0)], solution.gains[0][(0, 0)] + 1.0);
        assert_eq!(nominal.controls[0][0], solution.trajectory.controls[0][0] + 1.0);
        // Task 1 beyond its tolerance: worse, undone (the nominal and costs of the beginning).
        let mut worse = costs.clone();
        worse[0] = 2.0 * tol;
        worse[1] -= 1e-3;
        assert!(!pull.kept(&mut nominal, &mut worse, &mut gains, tol));
        assert_eq!(nominal.controls, solution.trajectory.controls);
        assert_eq!(worse, costs);
        assert_eq!(gains, solution.gains);
        assert!(pull.settled_before());
    }

    #[test]
    fn a_solve_interrupted_during_the_pull_gives_the_problem_its_own_tasks_back() {
        let mut spec = example("test1");
        spec.settings.final_pull = true;
        let problem = spec.problem().unwrap();
        let names = problem.task_names();
        let mut solver = Hddp::new(problem, spec.settings.clone()).unwrap();
        let mut calls = 0;
        let err = solver.solve_interruptible(&mut || {
            calls += 1;
            calls <= 10
        });
        assert!(err.is_err(), "the solve was not interrupted");
        assert!(solver.log().iter().any(|e| e.pulled), "the pull had not begun after 10 iterations");
        assert_eq!(solver.problem().task_names(), names);
        let (_, costs) = solver.current();
        assert!(costs[1] > 1e-3, "task 2's cost is not its own: {costs:?}");
        assert_eq!(solver.into_problem().task_names(), names);
    }
}
