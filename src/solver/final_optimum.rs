//! The static lexicographic optimum of the final least-squares tasks over the final state
//! (`docs/hddp-derivation.md` section 6.7): the target of the final pull
//! (`Settings::final_pull`, `final_pull.rs`).
//!
//! The final-only tasks right above the lowest have final costs only, `c_k = |r_k(x_N)|^2`: their
//! lexicographic optimum is a problem over `x_N` alone, a prioritized inverse kinematics of
//! nx unknowns, which the trajectory then only has to reach. Solved here by hierarchical
//! Newton steps from the nominal's final state, task by task in priority order, each in the
//! directions the tasks above it leave free:
//! - a task within `tol_abs` at the start is a constraint: a Gauss-Newton step to its target
//!   residual `rho_k` (zero, or the point on `LEVEL tol_abs` where the next unmet task gains
//!   most to first order, as `use_slack` puts it, §6.4), and it pins the range of its
//!   Jacobian;
//! - an unmet task takes a Newton step on its Lagrangian, `|r_k|^2` less the met tasks'
//!   multipliers times their residuals, whose curvature (by central differences of the exact
//!   Jacobians) sees what Gauss-Newton does not: the negative curvature of the saddles where
//!   the free iterations of the conflicting tests stall (`docs/results.md`). Levenberg
//!   damping keeps the step a descent one; the task pins the directions its curvature's
//!   pivoted Cholesky factor takes (positive pivots above `PIN`: for an indefinite curvature
//!   the directions of negative curvature are left to the tasks below, whose steps along them
//!   the search judges).
//!
//! Each task's step is taken with the sequential lexicographic search on the real costs: the
//! task must fall by more than `tol_abs` while every task above it stays within its bound (the
//! met ones within `tol_abs`), every trial first corrected back onto the met tasks' targets.

use super::linalg::{
    cholesky_in_place, cholesky_solve, gemm_tr, matmul, outer_products, range_basis, ridged_solve, transpose_into,
    RangeWorkspace,
};
use super::line_search::higher_bound;
use crate::error::Result;
use crate::tasks::{Task, HOLD_ZONE};
use nalgebra::{DMatrix, DVector};
use std::ops::Range;

/// Step of the central differences of the exact Jacobians that give an unmet task's
/// Lagrangian curvature (state units: rad, rad/s). Truncation `~h^2`, round-off `~1e-16 / h`.
const STEP: f64 = 1e-5;

/// A task pins the free directions where its curvature exceeds `PIN` times its largest there.
const PIN: f64 = 1e-6;

/// The least Levenberg damping of a Newton step, relative to the task's largest curvature: a
/// proximal term that keeps the step out of the flat directions (an arm's swivel), where the
/// gradient is round-off and an undamped step would wander; it slows the convergence along
/// the weakest curved directions of the reaches (1e-3 of the largest on CoMan) by a tenth.
const PROXIMAL: f64 = 1e-4;

/// The fraction of `tol_abs` a met task's target residual lies on: the margin absorbs the
/// second-order error with which the trajectory reaches the static optimum.
const LEVEL: f64 = 0.98;

/// The longest Newton step (state units): the step's model holds only near the iterate.
const MAX_STEP: f64 = 0.2;

/// Gauss-Newton passes of the second-order correction of a trial (each squares the error).
const CORRECTIONS: usize = 3;

/// Newton iterations per solve, and halvings per line search.
const ITERATIONS: usize = 100;

/// The target's descent ([`FinalOptimum::descend`]): the longest sub-step of its path (state
/// units), the shortest relative to the path's length before it stops, the curvature below
/// which (relative to a task's largest) a direction counts as free for it (between the
/// solve's `PIN`, at which the static optima's flat directions still show the curvature of
/// the differences, and 1e-3, at which weakly curved ones join them and the corrections
/// fail: measured on Tests 1 and 2, the same results at 3e-5, Test 2's effort 3% higher at
/// 3e-4), and the part of
/// `tol_abs` an unmet task may stay above its level after a correction.
const DESCENT_STEP: f64 = 0.25;
const DESCENT_SHORTEST: f64 = 1e-3;
const DESCENT_PIN: f64 = 1e-4;
const LEVEL_MARGIN: f64 = 0.5;

/// How much lower (relative) a task's cost must be for a second static solve's result to
/// replace the first's ([`FinalOptimum::solve`]): the trajectory reaches the static optimum's
/// unmet costs only to about 0.1-0.2% (Table I's Test 2 against its references).
const SECOND_SOLVE_MARGIN: f64 = 1e-3;

/// Whether the block's costs `a` are lexicographically lower than `b`: the first task whose
/// costs differ by more than `tol_abs` and [`SECOND_SOLVE_MARGIN`] of `b`'s (two costs within
/// `tol_abs` count as equal) is lower in `a`.
fn lexicographically_lower(a: &[f64], b: &[f64], tol_abs: f64) -> bool {
    for (&x, &y) in a.iter().zip(b) {
        if !(x.is_finite() && y.is_finite()) {
            return x.is_finite() && !y.is_finite();
        }
        if (x < tol_abs && y < tol_abs) || (x - y).abs() <= tol_abs.max(SECOND_SOLVE_MARGIN * y) {
            continue;
        }
        return x < y;
    }
    false
}

/// Halvings of a descent's level correction whose cost did not fall.
const CORRECTION_HALVINGS: usize = 8;

/// Whether a cost `c` is within its descent level `l`: below `tol_abs` for a met task, at
/// most `tol_abs` above its level for an unmet one.
pub(crate) fn within_level(c: f64, l: f64, tol_abs: f64) -> bool {
    c.is_finite() && if l < tol_abs { c < tol_abs } else { c <= l + tol_abs }
}

/// Passes of a solve: a pass ends when no task falls; the next starts from there if a task
/// unmet at its start is met at its end (from a start far from the optimum, where the first
/// task is met only on the way, the tasks below then see its multipliers).
const PASSES: usize = 4;
const HALVINGS: usize = 12;

/// Buffers of the static optimum of one block of final least-squares tasks (allocated once).
#[derive(Clone, Debug)]
pub(crate) struct FinalOptimum {
    block: Range<usize>,
    /// Per block task: residual and Jacobian at the iterate, and at a displaced state.
    residuals: Vec<DVector<f64>>,
    jacobians: Vec<DMatrix<f64>>,
    displaced_residuals: Vec<DVector<f64>>,
    displaced_jacobians: Vec<DMatrix<f64>>,
    /// Per block task: its target residual (zero unless met), and whether it is a constraint.
    targets: Vec<DVector<f64>>,
    met: Vec<bool>,
    /// Per block task: its cost at the start of the solve, the lowest since, at the iterate
    /// and at the trial.
    start_costs: Vec<f64>,
    lowest: Vec<f64>,
    costs: Vec<f64>,
    trial_costs: Vec<f64>,
    /// Per block task: its part of the hierarchical step.
    task_steps: Vec<DVector<f64>>,
    /// The costs the sequential search compares with, and the point it has reached.
    reference_costs: Vec<f64>,
    base: DVector<f64>,
    /// The iterate, the trial, a displaced state, the step.
    x: DVector<f64>,
    trial: DVector<f64>,
    displaced: DVector<f64>,
    step: DVector<f64>,
    /// Scratch vectors of nx entries, and one of the longest residual's length.
    plus: DVector<f64>,
    minus: DVector<f64>,
    gradient: DVector<f64>,
    error: DVector<f64>,
    /// Gram matrix and right-hand side of a met task's correction.
    correction_gram: DMatrix<f64>,
    correction: DMatrix<f64>,
    /// The met tasks' multipliers (stacked), their Jacobians' transposes and Gram matrix.
    multipliers: DMatrix<f64>,
    at: DMatrix<f64>,
    gram: DMatrix<f64>,
    /// A task's curvature over the state, over the free directions, and its factor.
    curvature: DMatrix<f64>,
    reduced: DMatrix<f64>,
    factor: DMatrix<f64>,
    solution: DMatrix<f64>,
    /// The free directions (the first `free` columns) and scratch of the same size.
    free: DMatrix<f64>,
    scratch: DMatrix<f64>,
    basis: DMatrix<f64>,
    range: RangeWorkspace,
    /// How many columns of `free` the last hierarchical step left (the directions no task of
    /// the block pins: at the optimum, the tangent of the set of static optima).
    free_dims: usize,
    /// The descent's direction over the free directions, and the coordinates it pins at a bound
    /// ([`Self::pin_outward`]).
    direction: DVector<f64>,
    pinned: Vec<bool>,
    /// Per block task: its cost at the static optimum a descent starts from
    /// ([`Self::descend`]), the level it is held to.
    levels: Vec<f64>,
    /// Newton iterations of the last solve.
    pub(crate) iterations: usize,
    /// A first solve's result and the block's costs there, while a second one runs.
    first: DVector<f64>,
    first_costs: Vec<f64>,
}

impl FinalOptimum {
    /// Buffers for the tasks `block` (each a final least-squares task) of a state of `nx`.
    pub(crate) fn new(tasks: &[Box<dyn Task>], block: Range<usize>, nx: usize) -> Self {
        let lens: Vec<usize> = block.clone().map(|k| tasks[k].final_constraint_len()).collect();
        let rows: usize = lens.iter().sum();
        let longest = lens.iter().copied().max().unwrap_or(0);
        let vectors = || lens.iter().map(|&m| DVector::zeros(m)).collect::<Vec<_>>();
        let matrices = || lens.iter().map(|&m| DMatrix::zeros(m, nx)).collect::<Vec<_>>();
        let square = || DMatrix::zeros(nx, nx);
        FinalOptimum {
            residuals: vectors(),
            jacobians: matrices(),
            displaced_residuals: vectors(),
            displaced_jacobians: matrices(),
            targets: vectors(),
            met: vec![false; lens.len()],
            start_costs: vec![0.0; lens.len()],
            lowest: vec![0.0; lens.len()],
            costs: vec![0.0; lens.len()],
            trial_costs: vec![0.0; lens.len()],
            task_steps: lens.iter().map(|_| DVector::zeros(nx)).collect(),
            reference_costs: vec![0.0; lens.len()],
            base: DVector::zeros(nx),
            x: DVector::zeros(nx),
            trial: DVector::zeros(nx),
            displaced: DVector::zeros(nx),
            step: DVector::zeros(nx),
            plus: DVector::zeros(nx),
            minus: DVector::zeros(nx),
            gradient: DVector::zeros(nx),
            error: DVector::zeros(longest),
            correction_gram: DMatrix::zeros(longest, longest),
            correction: DMatrix::zeros(longest, 1),
            multipliers: DMatrix::zeros(rows, 1),
            at: DMatrix::zeros(nx, rows),
            gram: DMatrix::zeros(rows, rows),
            curvature: square(),
            reduced: square(),
            factor: square(),
            solution: DMatrix::zeros(nx, 1),
            free: square(),
            scratch: square(),
            basis: square(),
            range: RangeWorkspace::new(nx),
            free_dims: 0,
            direction: DVector::zeros(nx),
            pinned: vec![false; nx],
            levels: vec![0.0; lens.len()],
            iterations: 0,
            first: DVector::zeros(nx),
            first_costs: vec![0.0; lens.len()],
            block,
        }
    }

    /// Whether every task of the block has a residual (else there is no static optimum, and no
    /// pull).
    pub(crate) fn applies(tasks: &[Box<dyn Task>], block: Range<usize>) -> bool {
        block.into_iter().all(|k| tasks[k].final_constraint_len() > 0)
    }

    /// The static lexicographic optimum of the block nearest `x0`, written into `out`; tasks
    /// within `tol_abs` at `x0` are the constraints. Never lexicographically worse than `x0`.
    ///
    /// A solve that spends its `ITERATIONS` is done again with every task met on the way a
    /// constraint at once ([`Self::passes`]), and the second result kept if it is
    /// lexicographically lower ([`lexicographically_lower`]). Measured on Table I's 300 trials:
    /// 10 first solves spent their iterations, a task met on the way held under its bound as
    /// an objective while the tasks below crept along that bound (Test 1 trial 0: task 2 5.1%
    /// above the IPOPT cascade's stage optimum, which the second solve reaches in 25). Making
    /// such a task a constraint at once in every solve reaches the same costs at other points
    /// of the static optima, from which the target's descent ends the nominal Test 1's effort
    /// 2.7% higher (0.7698) and the nominal at-rest Test 2's 1.85 times higher (9.84), Table
    /// I's means within 0.05%.
    pub(crate) fn solve(
        &mut self,
        tasks: &mut [Box<dyn Task>],
        x0: &DVector<f64>,
        tol_abs: f64,
        out: &mut DVector<f64>,
    ) -> Result<()> {
        self.passes(tasks, x0, tol_abs, false)?;
        if self.iterations >= ITERATIONS {
            let spent = self.iterations;
            self.first.copy_from(&self.x);
            self.first_costs.copy_from_slice(&self.costs);
            self.passes(tasks, x0, tol_abs, true)?;
            if !lexicographically_lower(&self.costs, &self.first_costs, tol_abs) {
                self.x.copy_from(&self.first);
                self.costs.copy_from_slice(&self.first_costs);
            }
            self.iterations += spent;
        }
        out.copy_from(&self.x);
        Ok(())
    }

    /// The hierarchical Newton iterations of [`Self::solve`] from `x0`, in passes: a task met
    /// on the way is a constraint from the next pass on, with its multipliers in the curvature
    /// of the tasks below; with `at_once`, such a task ends its pass at once, else the pass
    /// goes on until no task falls.
    fn passes(&mut self, tasks: &mut [Box<dyn Task>], x0: &DVector<f64>, tol_abs: f64, at_once: bool) -> Result<()> {
        self.x.copy_from(x0);
        self.iterations = 0;
        for pass in 0..PASSES {
            self.evaluate(tasks)?;
            for p in 0..self.met.len() {
                // A task met only on the way goes to LEVEL tol_abs like the others (its cost
                // then is wherever the last step of its own search left it).
                if pass == 0 || !self.met[p] {
                    self.start_costs[p] = if pass == 0 { self.costs[p] } else { 0.0 };
                }
                self.met[p] = self.costs[p] < tol_abs;
            }
            self.lowest.copy_from_slice(&self.costs);
            while self.iterations < ITERATIONS {
                self.iterations += 1;
                self.targets(tol_abs);
                self.newton_step(tasks, PIN)?;
                if !self.search(tasks, tol_abs)? || (at_once && self.met_on_the_way(tol_abs)) {
                    break;
                }
            }
            if !self.met_on_the_way(tol_abs) {
                break;
            }
        }
        Ok(())
    }

    /// Whether a task unmet at the start of this pass is within `tol_abs` now.
    fn met_on_the_way(&self, tol_abs: f64) -> bool {
        (0..self.met.len()).any(|p| !self.met[p] && self.costs[p] < tol_abs)
    }

    /// Whether a task of the block is outside `tol_abs` at the last solve's optimum: the
    /// block's tasks conflict there.
    pub(crate) fn unmet(&self, tol_abs: f64) -> bool {
        self.costs.iter().any(|&c| !(c < tol_abs))
    }

    /// The lowest task's move along the static optima (`docs/hddp-derivation.md` 6.7, the
    /// target's descent): from the static optimum `x_star`, where the block's costs are
    /// `levels`, a path of length `radius` downhill for `gradient` (the gradient of the lowest
    /// task's optimal cost with respect to the target). Each sub-step (at most `DESCENT_STEP`)
    /// goes against `gradient` projected on the directions no task of the block pins
    /// ([`Self::newton_step`] at `DESCENT_PIN`), and is corrected back onto the block
    /// ([`Self::correct_to_levels`]); it is kept if then every met task is within `tol_abs`
    /// and every unmet one at most `tol_abs` above its level, and it went downhill, else it is
    /// halved. With `bounds` (the state box `(lower, upper)` the tasks above keep), a
    /// coordinate within [`HOLD_ZONE`] of a bound that a sub-step's direction takes outwards is
    /// pinned too ([`Self::pin_outward`]: the projected gradient of the box). The end goes into
    /// `out`; returns the decrease `-gradient . (out - x_star)` that the gradient predicts
    /// (zero, `out = x_star`, where no sub-step was kept).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn descend(
        &mut self,
        tasks: &mut [Box<dyn Task>],
        x_star: &DVector<f64>,
        gradient: &DVector<f64>,
        levels: &[f64],
        radius: f64,
        tol_abs: f64,
        bounds: Option<(&[f64], &[f64])>,
        out: &mut DVector<f64>,
    ) -> Result<f64> {
        self.keep_levels_of(tasks, x_star, levels, tol_abs)?;
        let nx = self.x.len();
        let mut remaining = radius;
        let mut sub = radius.min(DESCENT_STEP);
        while remaining > 0.0 && sub >= DESCENT_SHORTEST * radius {
            sub = sub.min(remaining);
            self.evaluate(tasks)?;
            self.newton_step(tasks, DESCENT_PIN)?;
            if let Some((lower, upper)) = bounds {
                self.pin_outward(gradient, lower, upper);
            }
            let free = self.free_dims;
            if free == 0 {
                break;
            }
            let z = self.free.columns(0, free);
            gemm_tr(1.0, &z, gradient, 0.0, &mut self.solution.rows_mut(0, free));
            let norm = self.solution.rows(0, free).norm();
            if !(norm > 0.0 && norm.is_finite()) {
                break;
            }
            self.trial.copy_from(&self.x);
            self.trial.gemv(-sub / norm, &z, &self.solution.column(0).rows(0, free), 1.0);
            for _ in 0..CORRECTIONS {
                self.correct_to_levels(tasks, LEVEL_MARGIN * tol_abs)?;
            }
            self.evaluate_trial(tasks)?;
            let fine = self.trial_costs.iter().zip(levels).all(|(&c, &l)| within_level(c, l, tol_abs));
            let downhill: f64 = (0..nx).map(|i| -gradient[i] * (self.trial[i] - self.x[i])).sum();
            if fine && downhill > 0.0 {
                self.x.copy_from(&self.trial);
                remaining -= sub;
            } else {
                sub *= 0.5;
            }
        }
        self.evaluate(tasks)?;
        out.copy_from(&self.x);
        let predicted: f64 = (0..nx).map(|i| -gradient[i] * (out[i] - x_star[i])).sum();
        Ok(if predicted.is_finite() { predicted } else { 0.0 })
    }

    /// Removes from the free directions `Z` every coordinate `j` within [`HOLD_ZONE`] of its
    /// bound in `lower`/`upper` that the descent's direction `-Z Z^T gradient` takes outwards,
    /// and again for the direction that is left, until it takes none outwards. A coordinate on
    /// its bound whose move the corrections would only undo then does not take the sub-step's
    /// length from the others (the physical Test 3 with velocity limits: every sub-step down to
    /// 2^-9 of the radius was refused with joints pushed past their position limits).
    /// Allocates nothing.
    fn pin_outward(&mut self, gradient: &DVector<f64>, lower: &[f64], upper: &[f64]) {
        let nx = self.x.len().min(lower.len());
        self.pinned.fill(false);
        loop {
            let free = self.free_dims;
            if free == 0 {
                return;
            }
            let z = self.free.columns(0, free);
            gemm_tr(1.0, &z, gradient, 0.0, &mut self.solution.rows_mut(0, free));
            self.direction.gemv(-1.0, &z, &self.solution.column(0).rows(0, free), 0.0);
            // A component below round-off of the largest is no move.
            let noise = 1e-12 * self.direction.amax();
            let mut reduced = self.reduced.view_mut((0, 0), (free, free));
            reduced.fill(0.0);
            let mut any = false;
            for j in 0..nx {
                let (s, d) = (self.x[j], self.direction[j]);
                let outwards = (s > upper[j] - HOLD_ZONE && d > noise) || (s < lower[j] + HOLD_ZONE && d < -noise);
                if outwards && !self.pinned[j] {
                    self.pinned[j] = true;
                    any = true;
                    // Z^T e_j e_j^T Z: the pinned coordinate's row of Z, squared.
                    for a in 0..free {
                        for b in 0..free {
                            reduced[(a, b)] += z[(j, a)] * z[(j, b)];
                        }
                    }
                }
            }
            if !any {
                return;
            }
            // Z becomes Z times the null space of the pinned rows (their Gram matrix has
            // entries of order 1: `PIN` relative to it separates range from null space).
            let rank = range_basis(&self.reduced, free, PIN, &mut self.range, &mut self.basis);
            let rest = free - rank;
            let z = self.free.columns(0, free);
            matmul(1.0, &z, &self.basis.view((0, rank), (free, rest)), 0.0, &mut self.scratch.columns_mut(0, rest));
            self.free.columns_mut(0, rest).copy_from(&self.scratch.columns(0, rest));
            self.free_dims = rest;
        }
    }

    /// The corrections' goals for a move from `x_star`, where the block's costs are `levels`:
    /// the tasks within `tol_abs` there are met and keep their residuals at `x_star` (a target
    /// residual that moved with the iterate would move the corrections with it), the others
    /// their levels. Leaves `x` at `x_star`, evaluated.
    fn keep_levels_of(
        &mut self,
        tasks: &mut [Box<dyn Task>],
        x_star: &DVector<f64>,
        levels: &[f64],
        tol_abs: f64,
    ) -> Result<()> {
        self.levels.copy_from_slice(levels);
        for p in 0..self.met.len() {
            self.met[p] = levels[p] < tol_abs;
        }
        self.x.copy_from(x_star);
        self.evaluate(tasks)?;
        for p in 0..self.met.len() {
            self.targets[p].copy_from(&self.residuals[p]);
        }
        Ok(())
    }

    /// The repair of a round whose pull ended with a task of the block just above its level
    /// (`docs/hddp-derivation.md` 6.7): the pull's final state `x_end` corrected back onto the
    /// block, the met tasks to their residuals at the round's target `x_star`, each unmet task
    /// above its level to that level ([`Self::correct_to_levels`] with no margin: the pull
    /// spends its target's tolerance again). The corrected point goes into `out`; `false`
    /// (`out` untouched) if it is not within the levels.
    pub(crate) fn repair(
        &mut self,
        tasks: &mut [Box<dyn Task>],
        x_star: &DVector<f64>,
        x_end: &DVector<f64>,
        levels: &[f64],
        tol_abs: f64,
        out: &mut DVector<f64>,
    ) -> Result<bool> {
        self.keep_levels_of(tasks, x_star, levels, tol_abs)?;
        self.trial.copy_from(x_end);
        for _ in 0..CORRECTIONS {
            self.correct_to_levels(tasks, 0.0)?;
        }
        self.evaluate_trial(tasks)?;
        let fine = self.trial_costs.iter().zip(levels).all(|(&c, &l)| within_level(c, l, tol_abs))
            && self.trial.iter().all(|v| v.is_finite());
        if fine {
            out.copy_from(&self.trial);
        }
        Ok(fine)
    }

    /// The correction of a descent's trial: the met tasks back onto their targets
    /// ([`Self::correct`]), then each unmet task more than `LEVEL_MARGIN tol_abs` above its
    /// level back to that by one Gauss-Newton step on its cost along its gradient, projected
    /// off the met tasks' Jacobians and the gradients of the unmet tasks above it (to first
    /// order the step moves none of them).
    fn correct_to_levels(&mut self, tasks: &mut [Box<dyn Task>], margin: f64) -> Result<()> {
        self.correct(tasks)?;
        let start = self.block.start;
        let mut m = 0;
        for p in 0..self.met.len() {
            let (r, jac) = (&mut self.displaced_residuals[p], &mut self.displaced_jacobians[p]);
            tasks[start + p].final_constraint(self.trial.as_slice(), r, jac)?;
            if self.met[p] {
                m = transpose_into(jac, &mut self.at, m);
                continue;
            }
            let excess = r.norm_squared() - self.levels[p] - margin;
            self.gradient.gemv_tr(2.0, jac, r, 0.0);
            if excess > 0.0 {
                self.plus.copy_from(&self.gradient);
                if m > 0 {
                    let at = self.at.columns(0, m);
                    gemm_tr(1.0, &at, &at, 0.0, &mut self.gram.view_mut((0, 0), (m, m)));
                    gemm_tr(1.0, &at, &self.gradient, 0.0, &mut self.multipliers.view_mut((0, 0), (m, 1)));
                    if ridged_solve(&mut self.gram, m, &mut self.multipliers) {
                        self.plus.gemv(-1.0, &at, &self.multipliers.column(0).rows(0, m), 1.0);
                    }
                }
                let norm2 = self.plus.norm_squared();
                if norm2 > 0.0 && norm2.is_finite() {
                    // Near the task's optimum its gradient is small and the step's curvature
                    // term can outweigh the decrease: halved until the cost falls.
                    let cost = excess + self.levels[p] + margin;
                    let mut t = excess / norm2;
                    for _ in 0..CORRECTION_HALVINGS {
                        self.minus.copy_from(&self.trial);
                        self.minus.axpy(-t, &self.plus, 1.0);
                        let (r, jac) = (&mut self.displaced_residuals[p], &mut self.displaced_jacobians[p]);
                        tasks[start + p].final_constraint(self.minus.as_slice(), r, jac)?;
                        if r.norm_squared() < cost {
                            self.trial.copy_from(&self.minus);
                            break;
                        }
                        t *= 0.5;
                    }
                }
            }
            self.at.column_mut(m).copy_from(&self.gradient);
            m += 1;
        }
        Ok(())
    }

    /// Residuals, Jacobians and costs of the block at `trial` (into the displaced buffers and
    /// `trial_costs`).
    fn evaluate_trial(&mut self, tasks: &mut [Box<dyn Task>]) -> Result<()> {
        let (residuals, jacobians) = (&mut self.displaced_residuals, &mut self.displaced_jacobians);
        evaluate_at(tasks, &self.block, &self.trial, residuals, jacobians, &mut self.trial_costs)
    }

    /// Residuals, Jacobians and costs of the block at `x`.
    fn evaluate(&mut self, tasks: &mut [Box<dyn Task>]) -> Result<()> {
        evaluate_at(tasks, &self.block, &self.x, &mut self.residuals, &mut self.jacobians, &mut self.costs)
    }

    /// The met tasks' multipliers `lambda` on the stationarity of the first unmet task `p`
    /// below them (`A A^T lambda = A g_p`, `A` their stacked Jacobians, `g_p = 2 J_p^T r_p`),
    /// written into `multipliers`; returns how many rows (0: no met task above `p`).
    fn multipliers(&mut self, p: usize) -> usize {
        let mut m = 0;
        for q in (0..p).filter(|&q| self.met[q]) {
            m = transpose_into(&self.jacobians[q], &mut self.at, m);
        }
        if m == 0 {
            return 0;
        }
        self.gradient.gemv_tr(2.0, &self.jacobians[p], &self.residuals[p], 0.0);
        let at = self.at.columns(0, m);
        gemm_tr(1.0, &at, &at, 0.0, &mut self.gram.view_mut((0, 0), (m, m)));
        gemm_tr(1.0, &at, &self.gradient, 0.0, &mut self.multipliers.view_mut((0, 0), (m, 1)));
        if !ridged_solve(&mut self.gram, m, &mut self.multipliers) {
            self.multipliers.fill(0.0);
        }
        m
    }

    /// The met tasks' target residuals: on `LEVEL tol_abs` (or on the cost at the start, if
    /// higher: a met task is not pulled deeper at the expense of the next), along minus their multipliers in
    /// the first unmet task's stationarity (where that task gains most), or zero if none is
    /// unmet.
    fn targets(&mut self, tol_abs: f64) {
        for t in &mut self.targets {
            t.fill(0.0);
        }
        let Some(p) = self.met.iter().position(|&m| !m) else {
            return;
        };
        let m = self.multipliers(p);
        let mut offset = 0;
        for q in (0..p).filter(|&q| self.met[q]) {
            let radius = (LEVEL * tol_abs).max(self.start_costs[q]).sqrt();
            let len = self.targets[q].len();
            let mu = self.multipliers.view((offset, 0), (len, 1));
            let norm = mu.norm();
            if norm > 0.0 && norm.is_finite() && m > 0 {
                for i in 0..len {
                    self.targets[q][i] = -radius * mu[(i, 0)] / norm;
                }
            }
            offset += len;
        }
    }

    /// Writes into `curvature` half the Lagrangian curvature of the unmet task `p` at `x`:
    /// the Hessian of `|r_p|^2 / 2 - lambda^T r_met / 2`, `lambda` the multipliers of
    /// `|r_p|^2`'s stationarity on the met tasks above ([`Self::multipliers`]), by central
    /// differences of its gradient `J_p^T r_p - A^T lambda / 2` with `lambda` fixed; only over
    /// the coordinates the residuals depend on.
    fn lagrangian_curvature(&mut self, tasks: &mut [Box<dyn Task>], p: usize) -> Result<()> {
        let nx = self.x.len();
        let start = self.block.start;
        self.multipliers(p);
        self.curvature.fill(0.0);
        for c in 0..nx {
            let depends = |jac: &DMatrix<f64>| jac.column(c).iter().any(|&v| v != 0.0);
            if !(depends(&self.jacobians[p]) || (0..p).any(|q| self.met[q] && depends(&self.jacobians[q]))) {
                continue;
            }
            for side in [1.0, -1.0] {
                self.displaced.copy_from(&self.x);
                self.displaced[c] += side * STEP;
                let (rs, js) = (&mut self.displaced_residuals, &mut self.displaced_jacobians);
                let g = if side > 0.0 { &mut self.plus } else { &mut self.minus };
                tasks[start + p].final_constraint(self.displaced.as_slice(), &mut rs[p], &mut js[p])?;
                g.gemv_tr(1.0, &js[p], &rs[p], 0.0);
                let mut offset = 0;
                for q in (0..p).filter(|&q| self.met[q]) {
                    tasks[start + q].final_constraint(self.displaced.as_slice(), &mut rs[q], &mut js[q])?;
                    let len = rs[q].len();
                    g.gemv_tr(-0.5, &js[q], &self.multipliers.column(0).rows(offset, len), 1.0);
                    offset += len;
                }
            }
            for i in 0..nx {
                self.curvature[(i, c)] = (self.plus[i] - self.minus[i]) / (2.0 * STEP);
            }
        }
        for i in 0..nx {
            for j in 0..i {
                let mean = 0.5 * (self.curvature[(i, j)] + self.curvature[(j, i)]);
                self.curvature[(i, j)] = mean;
                self.curvature[(j, i)] = mean;
            }
        }
        Ok(())
    }

    /// The hierarchical Newton step at `x` into `step` (see the module docs).
    fn newton_step(&mut self, tasks: &mut [Box<dyn Task>], pin: f64) -> Result<()> {
        let nx = self.x.len();
        self.free.fill(0.0);
        self.free.fill_diagonal(1.0);
        self.step.fill(0.0);
        for d in &mut self.task_steps {
            d.fill(0.0);
        }
        let mut free = nx;
        self.free_dims = free;
        for p in 0..self.met.len() {
            if free == 0 {
                break;
            }
            // The task's curvature C (nx x nx) and gradient g at x + step, for |r - rho|^2 / 2
            // (the curvature first: its multipliers use `gradient` as scratch).
            if self.met[p] {
                gemm_tr(1.0, &self.jacobians[p], &self.jacobians[p], 0.0, &mut self.curvature);
            } else {
                self.lagrangian_curvature(tasks, p)?;
            }
            let len = self.residuals[p].len();
            let mut e = self.error.rows_mut(0, len);
            e.copy_from(&self.residuals[p]);
            e -= &self.targets[p];
            e.gemv(1.0, &self.jacobians[p], &self.step, 1.0);
            self.gradient.gemv_tr(1.0, &self.jacobians[p], &self.error.rows(0, len), 0.0);
            if !self.met[p] {
                // The Newton gradient at x + step: J^T r + (C - J^T J) step.
                self.scratch.copy_from(&self.curvature);
                gemm_tr(-1.0, &self.jacobians[p], &self.jacobians[p], 1.0, &mut self.scratch);
                self.gradient.gemv(1.0, &self.scratch, &self.step, 1.0);
            }
            // Over the free directions Z: Z^T C Z and Z^T g.
            let z = self.free.columns(0, free);
            matmul(1.0, &self.curvature, &z, 0.0, &mut self.scratch.columns_mut(0, free));
            gemm_tr(1.0, &z, &self.scratch.columns(0, free), 0.0, &mut self.reduced.view_mut((0, 0), (free, free)));
            gemm_tr(1.0, &z, &self.gradient, 0.0, &mut self.solution.rows_mut(0, free));
            let top = (0..free).map(|i| self.reduced[(i, i)]).fold(0.0, f64::max);
            if !(top > 0.0) {
                continue;
            }
            // (Z^T C Z + tau I) y = -Z^T g.
            if !self.damped_solve(free, top) {
                return Ok(());
            }
            let z = self.free.columns(0, free);
            self.task_steps[p].gemv(-1.0, &z, &self.solution.column(0).rows(0, free), 0.0);
            self.step += &self.task_steps[p];
            // Z becomes Z times the null space of the task's curvature there.
            let rank = range_basis(&self.reduced, free, pin * top, &mut self.range, &mut self.basis);
            let rest = free - rank;
            let z = self.free.columns(0, free);
            matmul(1.0, &z, &self.basis.view((0, rank), (free, rest)), 0.0, &mut self.scratch.columns_mut(0, rest));
            self.free.columns_mut(0, rest).copy_from(&self.scratch.columns(0, rest));
            free = rest;
            self.free_dims = free;
        }
        Ok(())
    }

    /// Solves `(reduced[..n, ..n] + tau I) y = solution[..n]` in place (the right-hand side
    /// negated into the step by the caller), `tau` the least Levenberg damping from `PROXIMAL
    /// top` up (times 10) that makes it positive definite; false if none up to `1e3 top`.
    fn damped_solve(&mut self, n: usize, top: f64) -> bool {
        let mut tau = PROXIMAL * top;
        loop {
            for j in 0..n {
                for i in 0..n {
                    self.factor[(i, j)] = self.reduced[(i, j)] + if i == j { tau } else { 0.0 };
                }
            }
            if cholesky_in_place(&mut self.factor, n) {
                break;
            }
            tau *= 10.0;
            if tau > 1e3 * top {
                return false;
            }
        }
        cholesky_solve(&self.factor, n, &mut self.solution, 1);
        true
    }

    /// The sequential lexicographic search of §IV.B of the paper, on the static problem: from
    /// `x` plus the met tasks' steps, each unmet task's step in priority order (at most
    /// `MAX_STEP` long) is backtracked until that task falls while none above it gets worse,
    /// every trial corrected back onto the met tasks' targets. Moves `x` and returns true if
    /// any task fell; false means `x` is the optimum as far as these steps see.
    fn search(&mut self, tasks: &mut [Box<dyn Task>], tol_abs: f64) -> Result<bool> {
        self.base.copy_from(&self.x);
        for (d, _) in self.task_steps.iter().zip(&self.met).filter(|(_, &m)| m) {
            self.base += d;
        }
        self.reference_costs.copy_from_slice(&self.costs);
        let mut moved = false;
        for p in 0..self.met.len() {
            if self.met[p] {
                continue;
            }
            let norm = self.task_steps[p].norm();
            if !(norm > 0.0 && norm.is_finite()) {
                continue;
            }
            let mut alpha = (MAX_STEP / norm).min(1.0);
            for _ in 0..HALVINGS {
                self.trial.copy_from(&self.base);
                self.trial.axpy(alpha, &self.task_steps[p], 1.0);
                for _ in 0..CORRECTIONS {
                    self.correct(tasks)?;
                }
                self.evaluate_trial(tasks)?;
                if self.better_at(p, tol_abs) {
                    self.base.copy_from(&self.trial);
                    self.reference_costs.copy_from_slice(&self.trial_costs);
                    moved = true;
                    break;
                }
                alpha *= 0.5;
            }
        }
        if moved {
            self.x.copy_from(&self.base);
            self.evaluate(tasks)?;
            for (low, &c) in self.lowest.iter_mut().zip(&self.costs) {
                *low = low.min(c);
            }
        }
        Ok(moved)
    }

    /// Whether the trial lowers the unmet task `p` by more than `tol_abs` (the resolution at
    /// which the hierarchy compares a task's costs, as the solver's line search) while every
    /// task above it
    /// stays within `tol_abs` (met) or within the line search's bound of the solver
    /// ([`higher_bound`]: its cost before, or its lowest plus `tol_abs`, the cascade's slack).
    fn better_at(&self, p: usize, tol_abs: f64) -> bool {
        for q in 0..=p {
            let (now, trial) = (self.reference_costs[q], self.trial_costs[q]);
            if !trial.is_finite() {
                return false;
            }
            let fine = match (q == p, self.met[q]) {
                (true, _) => now - trial > tol_abs,
                (false, true) => trial < tol_abs,
                (false, false) => trial <= higher_bound(now, now, self.lowest[q], tol_abs),
            };
            if !fine {
                return false;
            }
        }
        true
    }

    /// The second-order correction of a trial: each met task, in priority order, back to its
    /// target residual by one minimum-norm Gauss-Newton step, `-J^T (J J^T)^-1 (r - rho)` at
    /// the trial (the Newton step keeps a met task to first order only; its second-order
    /// violation would otherwise cut every step to the tolerance, as in filter SQP).
    fn correct(&mut self, tasks: &mut [Box<dyn Task>]) -> Result<()> {
        for (p, k) in self.block.clone().enumerate().filter(|&(p, _)| self.met[p]) {
            let (r, jac) = (&mut self.displaced_residuals[p], &mut self.displaced_jacobians[p]);
            tasks[k].final_constraint(self.trial.as_slice(), r, jac)?;
            let m = r.len();
            outer_products(jac, jac, &mut self.correction_gram.view_mut((0, 0), (m, m)));
            for d in 0..m {
                self.correction[(d, 0)] = r[d] - self.targets[p][d];
            }
            if !ridged_solve(&mut self.correction_gram, m, &mut self.correction) {
                continue;
            }
            self.trial.gemv_tr(-1.0, jac, &self.correction.column(0).rows(0, m), 1.0);
        }
        Ok(())
    }
}

/// Residuals, Jacobians and costs (`|r|^2`) of the tasks `block` at the final state `x`.
fn evaluate_at(
    tasks: &mut [Box<dyn Task>],
    block: &Range<usize>,
    x: &DVector<f64>,
    residuals: &mut [DVector<f64>],
    jacobians: &mut [DMatrix<f64>],
    costs: &mut [f64],
) -> Result<()> {
    for (p, k) in block.clone().enumerate() {
        tasks[k].final_constraint(x.as_slice(), &mut residuals[p], &mut jacobians[p])?;
        costs[p] = residuals[p].norm_squared();
    }
    Ok(())
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::problem::file::{parse, Overrides, ProblemSpec};

    /// The problem of `examples/{name}.toml`.
    pub(crate) fn example(name: &str) -> ProblemSpec {
        let path = format!("{}/examples/{name}.toml", env!("CARGO_MANIFEST_DIR"));
        parse(&std::fs::read_to_string(path).unwrap()).unwrap().resolve(Overrides::default()).unwrap()
    }

    /// The stage optima of the IPOPT cascade of `tests/reference/` (`scripts/codegen reference`).
    fn stage_optima(name: &str) -> Vec<f64> {
        let path = format!("{}/tests/reference/{name}.json", env!("CARGO_MANIFEST_DIR"));
        let reference: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        reference["stages"].as_array().unwrap().iter().map(|s| s["optimum"].as_f64().unwrap()).collect()
    }

    /// The tasks of an example, the static optimum of its block, the optimum, the block's costs
    /// there and `tol_abs` ([`from_rest`]).
    type FromRest = (Vec<Box<dyn Task>>, FinalOptimum, DVector<f64>, Vec<f64>, f64);

    /// The tasks of `examples/{name}.toml`, the static optimum of its reaches from the arms
    /// hanging (the block: every task above the effort), that optimum, the reaches' costs
    /// there and `tol_abs`.
    fn from_rest(name: &str) -> FromRest {
        let spec = example(name);
        let mut tasks = spec.build_tasks().unwrap();
        let (tol_abs, nx, block) = (spec.settings.tol_abs, 22, 0..tasks.len() - 1);
        let mut optimum = FinalOptimum::new(&tasks, block.clone(), nx);
        let mut x_star = DVector::zeros(nx);
        optimum.solve(&mut tasks, &DVector::zeros(nx), tol_abs, &mut x_star).unwrap();
        let levels = block.map(|k| tasks[k].final_cost(x_star.as_slice()).unwrap()).collect();
        (tasks, optimum, x_star, levels, tol_abs)
    }

    #[test]
    fn a_descent_moves_along_the_static_optima_downhill_and_keeps_the_reaches() {
        // From the static optimum of Tests 1 and 2 (from the arms hanging), a descent of 1 rad
        // against a seeded gradient on the posture: every reach stays within its level (task 1
        // within tol_abs, the unmet ones at most tol_abs above their cost there), the path goes
        // downhill as predicted, the velocities stay, and with a zero gradient nothing moves.
        use rand::{RngExt, SeedableRng};
        for name in ["test1", "test2"] {
            let (mut tasks, mut optimum, x_star, levels, tol_abs) = from_rest(name);
            let (nx, block) = (x_star.len(), 0..tasks.len() - 1);
            let mut rng = rand::rngs::StdRng::seed_from_u64(7);
            let mut moved_far = 0;
            for _ in 0..3 {
                let mut gradient = DVector::zeros(nx);
                for j in 0..nx / 2 {
                    gradient[j] = rng.random_range(-1.0..1.0);
                }
                let mut out = DVector::zeros(nx);
                let predicted =
                    optimum.descend(&mut tasks, &x_star, &gradient, &levels, 1.0, tol_abs, None, &mut out).unwrap();
                let along = -gradient.dot(&(&out - &x_star));
                assert!(
                    predicted > 0.0 && (predicted - along).abs() <= 1e-12 * along.abs(),
                    "{name}: {predicted} {along}"
                );
                for (p, k) in block.clone().enumerate() {
                    let c = tasks[k].final_cost(out.as_slice()).unwrap();
                    assert!(
                        within_level(c, levels[p], tol_abs),
                        "{name}: task {} at {c:e}, level {:e}",
                        k + 1,
                        levels[p]
                    );
                }
                assert_eq!(out.rows(nx / 2, nx / 2), x_star.rows(nx / 2, nx / 2), "{name}: the velocities moved");
                let length = (&out - &x_star).norm();
                assert!(length <= 1.0 + 1e-3, "{name}: moved {length} rad on a path of 1");
                moved_far += usize::from(length > 0.1);
            }
            assert!(moved_far >= 2, "{name}: only {moved_far} of 3 descents moved more than 0.1 rad");
            let mut out = DVector::zeros(nx);
            let zero = DVector::zeros(nx);
            assert_eq!(
                optimum.descend(&mut tasks, &x_star, &zero, &levels, 1.0, tol_abs, None, &mut out).unwrap(),
                0.0
            );
            assert_eq!(out, x_star, "{name}: a zero gradient moved the target");
        }
    }

    #[test]
    fn in_a_box_a_descent_pins_the_coordinates_it_would_push_out_and_moves_the_others() {
        // A met task holds x_0 at 0.5; the gradient pulls x_1 and x_2 up. x_1 is 0.005 below
        // its upper bound, x_2 0.005 above its lower one (up is inwards for it). Without the
        // box, the path of length 1 goes diagonally and takes x_1 0.7 past its bound; with it,
        // x_1 is pinned and x_2 takes the whole path, as predicted.
        use crate::tasks::{StatePosture, Timing};
        let held = StatePosture::new("p", Timing::Final, vec![0.5, 0.0, 0.0], vec![1.0, 0.0, 0.0]).unwrap();
        let mut tasks: Vec<Box<dyn Task>> = vec![Box::new(held)];
        let tol_abs = 1e-8;
        let x_star = DVector::from_vec(vec![0.5, 0.295, -0.295]);
        let levels = [tasks[0].final_cost(x_star.as_slice()).unwrap()];
        let gradient = DVector::from_vec(vec![0.0, -1.0, -1.0]);
        let (lower, upper) = ([f64::NEG_INFINITY, f64::NEG_INFINITY, -0.3], [f64::INFINITY, 0.3, f64::INFINITY]);
        let mut optimum = FinalOptimum::new(&tasks, 0..1, 3);
        let mut out = DVector::zeros(3);
        optimum.descend(&mut tasks, &x_star, &gradient, &levels, 1.0, tol_abs, None, &mut out).unwrap();
        assert!(out[1] > 0.3 + 0.6, "unboxed, x_1 only at {}", out[1]);
        let bounds = Some((&lower[..], &upper[..]));
        let predicted =
            optimum.descend(&mut tasks, &x_star, &gradient, &levels, 1.0, tol_abs, bounds, &mut out).unwrap();
        assert_eq!((out[0], out[1]), (0.5, 0.295), "boxed: {out:?}");
        assert!((out[2] - 0.705).abs() < 1e-12 && (predicted - 1.0).abs() < 1e-12, "boxed: {out:?}, {predicted}");
    }

    #[test]
    fn a_repair_brings_a_posture_just_above_a_level_back_onto_the_levels_nearby() {
        // Test 2's static optimum from the arms hanging; a final posture displaced from it along
        // the gradient of task 2 (the first unmet reach) until that task is 1.5 tol_abs above
        // its level (as a pull that spent its target's tolerance along it ends): the repair
        // brings every task back within its level (task 2 to it, no margin), moves the posture
        // by far less than the displacement's scale, and leaves the velocities alone.
        let (mut tasks, mut optimum, x_star, levels, tol_abs) = from_rest("test2");
        let (nx, block) = (x_star.len(), 0..tasks.len() - 1);
        assert!(levels[0] < tol_abs && levels[1] > tol_abs, "levels {levels:?}");
        let (mut r, mut jac) = (DVector::zeros(3), DMatrix::zeros(3, nx));
        tasks[1].final_constraint(x_star.as_slice(), &mut r, &mut jac).unwrap();
        let up = jac.tr_mul(&r) * 2.0;
        let mut x_end = x_star.clone();
        for (j, g) in up.iter().enumerate() {
            x_end[j] += 1.5 * tol_abs * g / up.norm_squared();
        }
        x_end[nx - 1] = 0.3;
        let raised = tasks[1].final_cost(x_end.as_slice()).unwrap();
        assert!(raised > levels[1] + tol_abs, "task 2 only {:e} above its level", raised - levels[1]);
        let mut out = DVector::zeros(nx);
        assert!(optimum.repair(&mut tasks, &x_star, &x_end, &levels, tol_abs, &mut out).unwrap());
        for (p, k) in block.clone().enumerate() {
            let c = tasks[k].final_cost(out.as_slice()).unwrap();
            assert!(within_level(c, levels[p], tol_abs), "task {} at {c:e}, level {:e}", k + 1, levels[p]);
        }
        let repaired = tasks[1].final_cost(out.as_slice()).unwrap();
        assert!(repaired <= levels[1] + 0.5 * tol_abs, "task 2 {:e} above its level", repaired - levels[1]);
        let moved = (&out - &x_end).norm();
        assert!(moved > 0.0 && moved < 1e-5, "the repair moved the posture by {moved:e}");
        assert_eq!(out[nx - 1], 0.3, "a velocity moved");
    }

    #[test]
    fn on_linear_residuals_one_newton_step_is_the_lexicographic_optimum() {
        // Task 1 holds x_0 at 0.5 (met at the start: a constraint, its target residual on 0.98
        // of the tolerance, on the side task 2 gains); task 2 wants (x_0, x_1) at (0.55, 0.31),
        // x_2 is free. Linear residuals: the model is exact, so the first step reaches the
        // optimum up to its proximal damping (1e-4 of the step) and the second finds nothing
        // better by more than tol_abs; x_2 does not move.
        use crate::tasks::{StatePosture, Timing};
        let posture = |reference: Vec<f64>, weights: Vec<f64>| -> Box<dyn Task> {
            Box::new(StatePosture::new("p", Timing::Final, reference, weights).unwrap())
        };
        let mut tasks = vec![
            posture(vec![0.5, 0.0, 0.0], vec![1.0, 0.0, 0.0]),
            posture(vec![0.55, 0.31, 0.0], vec![1.0, 1.0, 0.0]),
        ];
        let tol = 1e-8;
        let x0 = DVector::from_vec(vec![0.5, 0.2, 0.7]);
        let mut optimum = FinalOptimum::new(&tasks, 0..2, 3);
        let mut x = DVector::zeros(3);
        optimum.solve(&mut tasks, &x0, tol, &mut x).unwrap();
        assert_eq!(optimum.iterations, 2, "{} Newton iterations", optimum.iterations);
        let x_0 = 0.5 + (LEVEL * tol).sqrt();
        assert!((x[0] - x_0).abs() < 1e-12, "x_0 = {}, expected {x_0} (task 1 on 0.98 of its tolerance)", x[0]);
        let (task2, best) = (tasks[1].final_cost(x.as_slice()).unwrap(), (0.55 - x_0).powi(2));
        assert!(task2 >= best && task2 <= best + tol, "task 2 at {task2:e}, its optimum {best:e}");
        assert!((x[1] - 0.31).abs() < 2e-4 * 0.11, "x_1 = {}", x[1]);
        assert_eq!(x[2], 0.7);
        // The first Newton step itself: task 2's part is the exact step in x_1 (0.11), damped
        // by 1e-4, and nothing in the direction task 1 holds.
        optimum.x.copy_from(&x0);
        optimum.evaluate(&mut tasks).unwrap();
        optimum.targets(tol);
        optimum.newton_step(&mut tasks, PIN).unwrap();
        let d = &optimum.task_steps[1];
        assert!((d[1] - 0.11 / (1.0 + PROXIMAL)).abs() < 1e-12, "task 2's step in x_1: {}", d[1]);
        assert!(d[0].abs() < 1e-15 && d[2] == 0.0, "task 2's step: {d:?}");
    }

    #[test]
    fn from_where_hddps_reaches_settle_the_static_optimum_is_the_references() {
        // The final states where the reaches of Tests 1 and 2 first settle under HDDP's
        // defaults (task 2 at 1.71e-2 and 2.54e-2, 5% and 55% above its optimum; measured,
        // docs/results.md). From there the static optimum meets task 1 (at 0.98 of its
        // tolerance, which costs task 2 2.1e-5, relative) and takes task 2 to the stage optimum
        // of the independent IPOPT cascade within the solver's tol_rel, in 5 and 16 Newton
        // iterations. Test 2's task 3 ends 0.16% above the cascade's, which spends task 2's
        // tolerance on it (the static optimum gives task 3 only the directions task 2 leaves
        // flat; IPOPT on the static problem: 3.84217e-2 with task 2 allowed 1e-8 above its
        // optimum, 3.84825e-2 with 1e-12; docs/hddp-derivation.md 6.7).
        for (name, iterations, task3) in [("test1", 22, None), ("test2", 32, Some(0.002))] {
            let mut spec = example(name);
            spec.settings.max_iterations = iterations;
            spec.settings.final_pull = false;
            spec.settings.lagrangian_curvature = false;
            let solution = spec.solve().unwrap();
            let x_n = solution.trajectory.states.last().unwrap().clone();
            let mut tasks = spec.build_tasks().unwrap();
            let (tol_abs, tol_rel) = (spec.settings.tol_abs, spec.settings.tol_rel);
            let mut optimum = FinalOptimum::new(&tasks, 0..tasks.len() - 1, x_n.len());
            let mut x = DVector::zeros(x_n.len());
            optimum.solve(&mut tasks, &x_n, tol_abs, &mut x).unwrap();
            assert!(optimum.iterations <= 20, "{name}: {} Newton iterations", optimum.iterations);
            let cost =
                |tasks: &mut [Box<dyn Task>], k: usize, x: &DVector<f64>| tasks[k].final_cost(x.as_slice()).unwrap();
            let optima = stage_optima(name);
            let start = cost(&mut tasks, 1, &x_n);
            assert!(start > 1.04 * optima[1], "{name}: task 2 already at {start:e} where the reaches settled");
            assert!(cost(&mut tasks, 0, &x) < tol_abs, "{name}: task 1 at {:e}", cost(&mut tasks, 0, &x));
            let task2 = cost(&mut tasks, 1, &x);
            assert!(
                task2 <= optima[1] * (1.0 + tol_rel) && task2 >= optima[1] * (1.0 - 1e-9),
                "{name}: task 2 at {task2:e}, the reference's stage optimum {:e}",
                optima[1]
            );
            if let Some(rel) = task3 {
                let task3 = cost(&mut tasks, 2, &x);
                assert!(
                    (task3 - optima[2]).abs() <= rel * optima[2],
                    "{name}: task 3 at {task3:e}, the reference's {:e}",
                    optima[2]
                );
            }
            // Only the posture moves: the reaches do not depend on the velocities.
            let nq = x.len() / 2;
            assert_eq!(x.rows(nq, nq), x_n.rows(nq, nq), "{name}: the velocities moved");
        }
    }

    #[test]
    fn from_the_arms_hanging_the_static_optimum_is_the_references_too() {
        // Where the early pull (Settings::pull_early) solves it: from x0, where no reach is met.
        // Task 1 is met only on the way, so a further pass makes it a constraint whose
        // multipliers task 2's Newton steps see; the stage optima of the IPOPT cascade as
        // above (task 1 held at 0.98 of its tolerance costs task 2 2.1e-5, relative).
        for name in ["test1", "test2"] {
            let spec = example(name);
            let mut tasks = spec.build_tasks().unwrap();
            let (tol_abs, tol_rel) = (spec.settings.tol_abs, spec.settings.tol_rel);
            let x0 = DVector::from_vec(spec.x0.clone());
            let mut optimum = FinalOptimum::new(&tasks, 0..tasks.len() - 1, x0.len());
            let mut x = DVector::zeros(x0.len());
            optimum.solve(&mut tasks, &x0, tol_abs, &mut x).unwrap();
            let optima = stage_optima(name);
            let mut cost = |k: usize| tasks[k].final_cost(x.as_slice()).unwrap();
            assert!(cost(0) < tol_abs, "{name}: task 1 at {:e}", cost(0));
            let task2 = cost(1);
            assert!(
                task2 <= optima[1] * (1.0 + tol_rel) && task2 >= optima[1] * (1.0 - 1e-9),
                "{name}: task 2 at {task2:e}, the reference's stage optimum {:e}",
                optima[1]
            );
            if name == "test2" {
                let task3 = cost(2);
                assert!(
                    (task3 - optima[2]).abs() <= 0.002 * optima[2],
                    "task 3 at {task3:e}, the reference's {:e}",
                    optima[2]
                );
            }
            assert!(optimum.unmet(tol_abs), "{name}: task 2 conflicts with task 1");
        }
    }

    #[test]
    fn a_solve_that_spends_its_iterations_is_done_again_with_the_met_tasks_as_constraints() {
        // Table I's Test 1 trial 0, from where HDDP's first iteration ends (no reach met):
        // task 1 is met after about 20 Newton iterations. The first solve's pass goes on with it
        // as an objective held under its bound, creeps along that bound and spends the 100
        // iterations with task 2 at 2.479e-2, 5.1% above the IPOPT cascade's stage optimum;
        // the second, with task 1 a constraint as soon as it is met (its multipliers in task
        // 2's curvature), reaches that optimum in 25 more.
        let path = format!("{}/tests/reference/tables/test1_trial0.toml", env!("CARGO_MANIFEST_DIR"));
        let mut spec = parse(&std::fs::read_to_string(path).unwrap()).unwrap().resolve(Overrides::default()).unwrap();
        let optimum2 = stage_optima("tables/test1_trial0")[1];
        spec.settings.max_iterations = 1;
        let x_1 = spec.solve().unwrap().trajectory.states.last().unwrap().clone();
        let mut tasks = spec.build_tasks().unwrap();
        let (tol_abs, tol_rel) = (spec.settings.tol_abs, spec.settings.tol_rel);
        let mut optimum = FinalOptimum::new(&tasks, 0..2, x_1.len());
        let mut x = DVector::zeros(x_1.len());
        optimum.solve(&mut tasks, &x_1, tol_abs, &mut x).unwrap();
        let mut cost = |k: usize, x: &DVector<f64>| tasks[k].final_cost(x.as_slice()).unwrap();
        assert!(cost(0, &x_1) > 1e3 * tol_abs, "task 1 already met at the start: {:e}", cost(0, &x_1));
        assert!(cost(0, &x) < tol_abs, "task 1 at {:e}", cost(0, &x));
        let task2 = cost(1, &x);
        assert!(
            task2 <= optimum2 * (1.0 + tol_rel) && task2 >= optimum2 * (1.0 - 1e-9),
            "task 2 at {task2:e}, the reference's stage optimum {optimum2:e}"
        );
        assert!(optimum.iterations <= ITERATIONS + 40, "{} Newton iterations", optimum.iterations);
    }
}
