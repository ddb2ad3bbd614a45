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
use super::final_optimum::{within_level, FinalOptimum};
use super::line_search::{higher_bound, negligible};
use super::trajectory::{task_costs, Trajectory};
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

/// The target's descent (`Settings::pull_descent`, `docs/hddp-derivation.md` 6.7): the
/// length of the target's path per round (state units: rad) where its trust region starts and
/// which it never exceeds (from 1/4, the regions of Table I's trials grew to it in two rounds);
/// the radius below which the descent ends; the most rounds per pull; and the least decrease
/// of the lowest task a move must predict, relative to its cost (below it the descent is
/// over: the last rounds above 1e-4 gained 0.02% in 5 more iterations on Table I's Tests 1
/// and 2).
const DESCENT_RADIUS: f64 = 1.0;
const DESCENT_MIN_RADIUS: f64 = 1e-3;
const DESCENT_ROUNDS: usize = 12;
const DESCENT_STOP: f64 = 1e-3;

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
    /// The tasks of the static problem that places the target: the block, and every task
    /// above it if each has a final part with a residual the final posture must respect
    /// ([`Task::final_constraint`]: joint limits on top), as its constraints.
    static_block: Range<usize>,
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
    /// The target's descent: the best converged pull (its nominal, costs, gains, target and
    /// the lowest task's gradient with respect to the target there), the block's real costs at
    /// the first converged pull, scratch for a pull's real costs, the trust region's radius,
    /// the decrease the last round's move predicted, and the rounds so far.
    best: Trajectory,
    best_costs: Vec<f64>,
    best_gains: Vec<DMatrix<f64>>,
    best_target: DVector<f64>,
    best_gradient: DVector<f64>,
    first_costs: Vec<f64>,
    round_costs: Vec<f64>,
    radius: f64,
    predicted: f64,
    pub(crate) rounds: usize,
    /// Whether the last move's pull was repaired ([`Round::Repaired`]), and the repaired target.
    repaired: bool,
    repaired_target: DVector<f64>,
    /// Whether the descent is over in this pull.
    pub(crate) descent_over: bool,
    /// The state box the tasks above the block keep ([`Task::state_bounds`], their
    /// intersection; infinite: none), which [`Self::shift`] keeps the moved path inside.
    lower: Vec<f64>,
    upper: Vec<f64>,
    /// The costs of the tasks above the block at a shifted nominal ([`Self::shift`]).
    above_costs: Vec<f64>,
}

/// What a round of the target's descent did ([`FinalPull::descent_round`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Round {
    /// The target moved along the static optima: the caller shifts the nominal onto it.
    Moved,
    /// The pull ended lower but with a task of the block just above its level: the target is
    /// the pull's final posture corrected back onto the levels, and the pull goes on from its
    /// nominal.
    Repaired,
    /// The descent is over; the best pull is the nominal.
    Over,
}

impl FinalPull {
    /// The pull of a hierarchy: `None` unless a run of final-only least-squares tasks sits
    /// right above the lowest task.
    pub(crate) fn new(tasks: &[Box<dyn Task>], nx: usize, nu: usize, horizon: usize) -> Option<Self> {
        let block = final_block(tasks)?;
        let above = block.start;
        if !FinalOptimum::applies(tasks, block.clone()) {
            return None;
        }
        let above_final = (0..block.start).all(|k| tasks[k].timing().final_());
        let static_block =
            if above_final && FinalOptimum::applies(tasks, 0..block.start) { 0..block.end } else { block.clone() };
        let (mut lower, mut upper) = (vec![f64::NEG_INFINITY; nx], vec![f64::INFINITY; nx]);
        for (lo, hi) in tasks[..block.start].iter().filter_map(|t| t.state_bounds()) {
            for j in 0..nx.min(lo.len()).min(hi.len()) {
                lower[j] = lower[j].max(lo[j]);
                upper[j] = upper[j].min(hi[j]);
            }
        }
        // Its reference and weights are placeholders until a pull begins.
        let posture = StatePosture::new("final pull", Timing::Final, vec![0.0; nx], vec![PULL_WEIGHT; nx]).ok()?;
        let target_posture = Arc::new(Mutex::new(posture));
        Some(FinalPull {
            target_task: Box::new(Target(target_posture.clone())),
            target_posture,
            weights: vec![0.0; nx],
            optimum: FinalOptimum::new(tasks, static_block.clone(), nx),
            static_block,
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
            best: Trajectory::zeros(nx, nu, horizon),
            best_costs: vec![0.0; tasks.len()],
            best_gains: vec![DMatrix::zeros(nu, nx); horizon],
            best_target: DVector::zeros(nx),
            best_gradient: DVector::zeros(nx),
            first_costs: vec![0.0; tasks.len()],
            round_costs: vec![0.0; tasks.len()],
            radius: DESCENT_RADIUS,
            predicted: 0.0,
            rounds: 0,
            repaired: false,
            repaired_target: DVector::zeros(nx),
            descent_over: false,
            lower,
            upper,
            above_costs: vec![0.0; above],
        })
    }

    /// Whether pulling is worth it: some task of the block is outside `tol_abs` (met reaches
    /// leave the final state's other freedoms to the tasks below, which a target would take).
    pub(crate) fn worth_it(&self, costs: &[f64], tol_abs: f64) -> bool {
        any_unmet(costs, &self.block, tol_abs)
    }

    /// Whether the static problem covers the whole hierarchy above the lowest task (no task
    /// above it whose cost the static optimum would ignore): the block is on top, or every
    /// task above it is a constraint of the static problem (joint limits).
    pub(crate) fn on_top(&self) -> bool {
        self.static_block.start == 0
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
        self.publish_target();
        self.stand_in(tasks);
        self.before.copy_from(nominal);
        self.before_costs.copy_from_slice(costs);
        for (mine, theirs) in self.before_gains.iter_mut().zip(gains) {
            mine.copy_from(theirs);
        }
        self.before_settled = settled;
        self.state = PullState::Pulling;
        self.rounds = 0;
        self.repaired = false;
        self.descent_over = false;
        self.radius = DESCENT_RADIUS;
        Ok(())
    }

    /// Replaces `nominal` by a smooth motion from the start to the target's posture
    /// (`docs/hddp-derivation.md` 6.7): per joint `q_i = q_0 + (q* - q_0) s(i / N)` with
    /// `s(t) = (3 t^2 - t^3) / 2`, the cubic of least squared acceleration from rest that ends
    /// with zero acceleration and a free velocity, and the controls that realise it exactly
    /// with semi-implicit Euler (`v_{i+1} = (q_{i+1} - q_i) / dt`), by Newton steps on `dv'/du`
    /// (exact after one for dynamics affine in the controls), each step's velocity clamped into
    /// the state box's velocity bounds (the shortfall left to the steps after it). The target
    /// is then met exactly where the box allows. `false`, nothing changed, unless the dynamics
    /// are semi-implicit Euler, fully actuated, the motion starts at rest, the target leaves
    /// the final velocities free (a target at rest, measured with a smoothstep to rest,
    /// converged in 4 and 2 of 10 Table I trials), and the controls stay finite and within the
    /// problem's bounds. Must follow
    /// [`Self::begin`], whose copy of the nominal it restores when it refuses half-way (on an
    /// error of the dynamics the solve ends with it). Allocates nothing.
    pub(crate) fn interpolate<D: crate::dynamics::DiscreteDynamics>(
        &mut self,
        problem: &crate::problem::Problem<D>,
        ws: &mut D::Workspace,
        nominal: &mut Trajectory,
    ) -> Result<bool> {
        self.realise(problem, ws, nominal, false)
    }

    /// The nominal moved smoothly onto a moved target (the target's descent): per joint
    /// `q_i = q_i^best + (q* - q_N^best) s(i / N)`, the best pull's path plus the interpolated
    /// start's cubic of the target's move, kept inside the state box of the tasks above the
    /// block (joint limits) wherever the best pull's path and the target are, its velocities
    /// inside the box's velocity bounds wherever the best pull's are, with the controls that
    /// realise it, as [`Self::interpolate`] and under its conditions; the target is met where
    /// the box allows and the lowest task starts near the best pull's. `false` leaves the
    /// nominal the best pull's: also when the moved path puts a task above the block outside
    /// `tol_abs` and above its cost at the best pull (a bound the box does not hold). (Unclamped,
    /// the physical Test 2's first move of 0.97 rad took joints that rode their limits 1.6 rad
    /// past them, and HDDP did not bring them back in 450 iterations; with its velocities
    /// unclamped, every move of the velocity-limited physical Test 3 was refused.)
    pub(crate) fn shift<D: crate::dynamics::DiscreteDynamics>(
        &mut self,
        problem: &mut crate::problem::Problem<D>,
        ws: &mut D::Workspace,
        nominal: &mut Trajectory,
        tol_abs: f64,
    ) -> Result<bool> {
        if !self.realise(problem, ws, nominal, true)? {
            return Ok(false);
        }
        let above = self.block.start;
        task_costs(&mut problem.tasks[..above], nominal, &mut self.above_costs)?;
        if (0..above).all(|k| self.above_costs[k] <= tol_abs.max(self.best_costs[k])) {
            return Ok(true);
        }
        nominal.copy_from(&self.best);
        Ok(false)
    }

    /// Whether the nominal can be moved onto the target by [`Self::shift`] (the conditions of
    /// [`Self::interpolate`]): the target's descent needs it.
    pub(crate) fn shiftable<D: crate::dynamics::DiscreteDynamics>(&self, problem: &crate::problem::Problem<D>) -> bool {
        self.smooth_path_dt(problem).is_some()
    }

    /// The time step of a smooth path's semi-implicit Euler steps, if the dynamics are such,
    /// fully actuated, start at rest, and the target leaves the final velocities free.
    fn smooth_path_dt<D: crate::dynamics::DiscreteDynamics>(
        &self,
        problem: &crate::problem::Problem<D>,
    ) -> Option<f64> {
        let dynamics = problem.dynamics();
        let (nx, nu) = (dynamics.nx(), dynamics.nu());
        let dt = dynamics.semi_implicit_euler_dt()?;
        let n = nx / 2;
        let at_rest = problem.x0.rows(n, n).iter().all(|&v| v == 0.0);
        let free_end = self.weights[n..].iter().all(|&w| w == 0.0);
        (nx % 2 == 0 && nu == n && at_rest && free_end).then_some(dt)
    }

    /// The path of [`Self::interpolate`] (`shifted` false: from rest at `x0`) or of
    /// [`Self::shift`] (true: the best pull's path plus the target's move), realised by the
    /// controls of semi-implicit Euler steps; on a refusal the nominal is restored (from the
    /// pull's beginning, or from the best pull).
    fn realise<D: crate::dynamics::DiscreteDynamics>(
        &mut self,
        problem: &crate::problem::Problem<D>,
        ws: &mut D::Workspace,
        nominal: &mut Trajectory,
        shifted: bool,
    ) -> Result<bool> {
        use super::linalg::{cholesky_in_place, cholesky_solve};
        let Some(dt) = self.smooth_path_dt(problem) else { return Ok(false) };
        let dynamics = problem.dynamics();
        let (nx, horizon) = (dynamics.nx(), problem.horizon);
        let n = nx / 2;
        let FinalPull {
            target,
            best,
            before,
            start_fx,
            start_fu,
            start_next,
            start_factor,
            start_rhs,
            lower,
            upper,
            ..
        } = self;
        let restore = if shifted { &*best } else { &*before };
        // The velocity that reaches the path's next position, within the box's velocity
        // bounds (for a shift, as far as the best pull's own velocity allows), the shortfall
        // left to the steps after it. (Unclamped, every move of the physical Test 3 with
        // velocity limits was refused: the moved path took joints that ride their 4 rad/s
        // past them.)
        let reachable = |i: usize, j: usize, v: f64| {
            let (lo, hi) = (lower[n + j], upper[n + j]);
            if shifted {
                let b = best.states[i + 1][n + j];
                v.clamp(lo.min(b), hi.max(b))
            } else {
                v.clamp(lo, hi)
            }
        };
        let q = |i: usize, j: usize| {
            let t = i as f64 / horizon as f64;
            if shifted {
                let (b, goal) = (best.states[i][j], target[j]);
                let moved = b + (goal - best.states[horizon][j]) * 0.5 * t * t * (3.0 - t);
                moved.clamp(lower[j].min(b).min(goal), upper[j].max(b).max(goal))
            } else {
                problem.x0[j] + (target[j] - problem.x0[j]) * 0.5 * t * t * (3.0 - t)
            }
        };
        nominal.states[0].copy_from(&problem.x0);
        for i in 0..horizon {
            for _ in 0..3 {
                let (x, u) = (nominal.states[i].as_slice(), nominal.controls[i].as_slice());
                dynamics.derivatives(ws, x, u, start_next, start_fx, start_fu)?;
                // The velocity that reaches q_{i+1} from the step's position q_i + dt v'.
                for j in 0..n {
                    let v_next = reachable(i, j, (q(i + 1, j) - nominal.states[i][j]) / dt);
                    start_rhs[(j, 0)] = v_next - start_next[n + j];
                }
                start_factor.copy_from(&start_fu.rows(n, n));
                if !cholesky_in_place(start_factor, n) {
                    nominal.copy_from(restore);
                    return Ok(false);
                }
                cholesky_solve(start_factor, n, start_rhs, 1);
                for j in 0..n {
                    nominal.controls[i][j] += start_rhs[(j, 0)];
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
                nominal.copy_from(restore);
                return Ok(false);
            }
            let (x, u) = (nominal.states[i].as_slice(), nominal.controls[i].as_slice());
            dynamics.step(ws, x, u, start_next)?;
            nominal.states[i + 1].as_mut_slice().copy_from_slice(start_next);
        }
        Ok(true)
    }

    /// One round of the target's descent (`Settings::pull_descent`, `docs/hddp-derivation.md`
    /// 6.7), after the pulled hierarchy converged at `nominal` (costs `costs`, gains `gains`;
    /// `costate`: `J_x^T nu`, the constraints' part of the lowest task's Lagrangian costate at
    /// `x_N` in that iterate's linearization, so that the lowest task's optimal cost has the
    /// gradient `-costate` with respect to the target). Keeps the converged pull if it is the
    /// best so far (the lowest task lower than the best's and the block's real costs within
    /// the levels of the first, [`within_level`]). A pull that ended lower with a task of the
    /// block at most `tol_abs` beyond its level (its effort spent the target's tolerance along
    /// that task's gradient) is repaired once per move: the target becomes its final posture
    /// corrected back onto the levels ([`FinalOptimum::repair`]) and the pull goes on from
    /// `nominal` ([`Round::Repaired`]). Otherwise it writes the best back into `nominal`,
    /// `costs` and `gains` and shrinks the trust region; a kept round's decrease against the
    /// one its move predicted widens the region (above 3/4) or narrows it (below 1/4). Then it
    /// moves the target along the block's static optima ([`FinalOptimum::descend`]),
    /// [`Round::Moved`], unless the rounds are spent, the region is too small, or no move
    /// predicts a decrease above `DESCENT_STOP` of the lowest task's cost: [`Round::Over`], the descent is over, the best
    /// pull is the nominal and the target is its own. The caller then shifts the nominal onto
    /// the moved target ([`Self::shift`]). Allocates nothing.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn descent_round(
        &mut self,
        tasks: &mut [Box<dyn Task>],
        nominal: &mut Trajectory,
        costs: &mut [f64],
        gains: &mut [DMatrix<f64>],
        costate: Option<&DVector<f64>>,
        tol_abs: f64,
    ) -> Result<Round> {
        let low = costs.len() - 1;
        self.real_costs(nominal, costs)?;
        let first = self.rounds == 0;
        if first {
            self.first_costs.copy_from_slice(&self.round_costs);
        }
        let better = first || self.beats_best(costs, tol_abs);
        let was_repaired = std::mem::replace(&mut self.repaired, false);
        if !better && !was_repaired && self.repairable(costs, tol_abs) {
            let x_end = &nominal.states[nominal.controls.len()];
            self.stand_out(tasks);
            let levels = &self.first_costs[self.static_block.clone()];
            let fine = self.optimum.repair(tasks, &self.target, x_end, levels, tol_abs, &mut self.repaired_target);
            self.stand_in(tasks);
            if fine? {
                self.repaired = true;
                self.target.copy_from(&self.repaired_target);
                self.publish_target();
                return Ok(Round::Repaired);
            }
        }
        match costate {
            Some(c) if better => {
                if !first {
                    let actual = self.best_costs[low] - costs[low];
                    if actual > 0.75 * self.predicted {
                        self.radius = (2.0 * self.radius).min(DESCENT_RADIUS);
                    } else if actual < 0.25 * self.predicted {
                        self.radius *= 0.5;
                    }
                }
                self.best.copy_from(nominal);
                self.best_costs.copy_from_slice(costs);
                for (mine, theirs) in self.best_gains.iter_mut().zip(gains.iter()) {
                    mine.copy_from(theirs);
                }
                self.best_target.copy_from(&self.target);
                self.best_gradient.copy_from(c);
                self.best_gradient.neg_mut();
            }
            // No gradient at the first converged pull: nothing to descend along.
            None if first => return Ok(Round::Over),
            _ => {
                self.restore_best(nominal, costs, gains);
                self.radius *= 0.25;
            }
        }
        self.rounds += 1;
        if self.rounds > DESCENT_ROUNDS {
            return Ok(Round::Over);
        }
        Ok(if self.next_move(tasks, tol_abs)? { Round::Moved } else { Round::Over })
    }

    /// Whether a pull that is not the best (costs `costs`, the block's real ones in
    /// `round_costs`) is worth a repair: the lowest task lower than the best's, and every task
    /// of the block within `tol_abs` of what [`Self::beats_best`] allows.
    fn repairable(&self, costs: &[f64], tol_abs: f64) -> bool {
        let low = costs.len() - 1;
        let near = self
            .static_block
            .clone()
            .all(|k| within_level(self.round_costs[k], self.first_costs[k] + tol_abs, tol_abs));
        near && costs[low] < self.best_costs[low] - negligible(costs[low])
    }

    /// After [`Self::shift`] refused the move (a control beyond the bounds or not finite): a
    /// move a quarter as long from the best pull, as [`Self::descent_round`]'s.
    pub(crate) fn shorter_move(&mut self, tasks: &mut [Box<dyn Task>], tol_abs: f64) -> Result<bool> {
        self.radius *= 0.25;
        self.next_move(tasks, tol_abs)
    }

    /// The target moved from the best pull's by the trust region's radius along the static
    /// optima ([`FinalOptimum::descend`]; where that move predicts less than `DESCENT_STOP` and
    /// the tasks above keep a state box, the move again with the box's bounds pinned where it
    /// pushes outwards); false (the target the best's) if the radius is below
    /// `DESCENT_MIN_RADIUS` or the move predicts less than `DESCENT_STOP`.
    fn next_move(&mut self, tasks: &mut [Box<dyn Task>], tol_abs: f64) -> Result<bool> {
        // A move pays if it predicts more than DESCENT_STOP of the lowest task's cost.
        let stop = DESCENT_STOP * self.best_costs[self.best_costs.len() - 1];
        if self.radius < DESCENT_MIN_RADIUS {
            self.set_target_from_best();
            return Ok(false);
        }
        self.stand_out(tasks);
        let levels = &self.first_costs[self.static_block.clone()];
        let (target, gradient, radius) = (&self.best_target, &self.best_gradient, self.radius);
        let mut moved = self.optimum.descend(tasks, target, gradient, levels, radius, tol_abs, None, &mut self.target);
        // Where that finds no move and the tasks above keep a state box: the descent with the
        // box's bounds pinned where it pushes outwards (FinalOptimum::descend).
        let bounds = (&self.lower[..], &self.upper[..]);
        let boxed = bounds.0.iter().chain(bounds.1).any(|b| b.is_finite());
        if boxed && matches!(moved, Ok(p) if !(p > stop)) {
            moved =
                self.optimum.descend(tasks, target, gradient, levels, radius, tol_abs, Some(bounds), &mut self.target);
        }
        self.stand_in(tasks);
        self.predicted = moved?;
        if !(self.predicted > stop) {
            self.set_target_from_best();
            return Ok(false);
        }
        self.publish_target();
        Ok(true)
    }

    /// When the pull stops during a round of the descent (the iteration limit, no progress):
    /// the best pull back into `nominal`, `costs` and `gains`, with its target, unless the
    /// nominal is better by [`Self::descent_round`]'s test; the descent is then over. `true`:
    /// the best pull is back, a converged one.
    pub(crate) fn keep_best(
        &mut self,
        nominal: &mut Trajectory,
        costs: &mut [f64],
        gains: &mut [DMatrix<f64>],
        tol_abs: f64,
    ) -> Result<bool> {
        if self.rounds == 0 || self.descent_over {
            return Ok(false);
        }
        self.descent_over = true;
        self.real_costs(nominal, costs)?;
        if self.beats_best(costs, tol_abs) {
            return Ok(false);
        }
        self.restore_best(nominal, costs, gains);
        Ok(true)
    }

    /// `costs` with the block's entries replaced by the block's real costs at `nominal`'s final
    /// state, into `round_costs`.
    fn real_costs(&mut self, nominal: &Trajectory, costs: &[f64]) -> Result<()> {
        let mut real = std::mem::take(&mut self.round_costs);
        real.copy_from_slice(costs);
        let evaluated = self.own_costs(nominal.states[nominal.controls.len()].as_slice(), &mut real);
        self.round_costs = real;
        evaluated
    }

    /// Whether a pull with costs `costs` (the block's real ones in `round_costs`) is better than
    /// the best: the lowest task lower, the block's tasks within the levels of the first.
    fn beats_best(&self, costs: &[f64], tol_abs: f64) -> bool {
        let low = costs.len() - 1;
        let within = self.static_block.clone().all(|k| within_level(self.round_costs[k], self.first_costs[k], tol_abs));
        within && costs[low] < self.best_costs[low] - negligible(costs[low])
    }

    /// The best pull back into `nominal`, `costs` and `gains`, with its target.
    fn restore_best(&mut self, nominal: &mut Trajectory, costs: &mut [f64], gains: &mut [DMatrix<f64>]) {
        nominal.copy_from(&self.best);
        costs.copy_from_slice(&self.best_costs);
        for (theirs, mine) in gains.iter_mut().zip(&self.best_gains) {
            theirs.copy_from(mine);
        }
        self.set_target_from_best();
    }

    /// The target task holds `target` (on the block's coordinates, `weights`).
    fn publish_target(&self) {
        self.target_posture
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .set_reference(self.target.as_slice(), &self.weights);
    }

    /// The length of the target's last move (state units) and the decrease of the lowest task
    /// it predicted: what a verbose solve reports of a round.
    pub(crate) fn last_move(&self) -> (f64, f64) {
        (self.target.metric_distance(&self.best_target), self.predicted)
    }

    /// The lowest task's cost at the best pull of the descent so far.
    pub(crate) fn best_cost(&self) -> f64 {
        self.best_costs[self.best_costs.len() - 1]
    }

    /// Ends the descent (the nominal is the best pull's: [`Self::descent_round`] returned
    /// false, or [`Self::shift`] refused the move and restored it): the target back at the
    /// best pull's, and no further round in this pull.
    pub(crate) fn end_descent(&mut self) {
        if self.rounds > 0 {
            self.set_target_from_best();
        }
        self.descent_over = true;
    }

    /// The target back at the best pull's.
    fn set_target_from_best(&mut self) {
        self.target.copy_from(&self.best_target);
        self.publish_target();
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
