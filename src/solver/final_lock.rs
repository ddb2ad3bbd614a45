//! The final-state lock (`Settings::lock_final_state`, `docs/hddp-derivation.md` section 6.6):
//! for the last `lock_iterations` of a solve, once the tasks above the lowest have settled, the
//! block of final-only tasks right above the lowest is replaced, in the backward pass, by one
//! lock on the final-state coordinates those tasks depend on, `|x_N - x_N*|^2` over those
//! coordinates with `x_N*` the nominal's final state at each linearization.
//!
//! Why: a task with a final cost only is a function of `x_N` alone, so any trajectory that ends
//! at `x_N*` gives it the same cost; fixing those coordinates keeps every locked task where
//! it settled while the tasks below move. The locked reaches' own constraints are
//! degenerate near their lexicographic optimum (an arm at the edge of its workspace: a
//! near-singular direction whose effect is second order), and the lower tasks' first-order
//! steps in their null space violate them at second order, so the line search shrinks those
//! steps to nothing. The lock's constraint is linear in `x_N`: the steps below it are Newton
//! steps again, and only its round-off drift is left for the line search to judge, on the real
//! costs of the locked tasks.
//!
//! Only the backward pass sees the lock: the line search, the restorations and the stopping
//! rules judge every task's real cost, so priorities hold as without it.

use crate::error::Result;
use crate::tasks::{Quadratic, Task};
use nalgebra::DVector;
use std::ops::Range;

/// The run of final-only tasks right above the lowest task of `tasks` (`None` if there is none):
/// the tasks that depend on the final state alone, which the lock holds and the final pull
/// (`final_pull.rs`) takes to their static optimum.
pub(crate) fn final_block(tasks: &[Box<dyn Task>]) -> Option<Range<usize>> {
    let lowest = tasks.len().checked_sub(1)?;
    let final_only = |k: usize| tasks[k].timing().final_() && !tasks[k].timing().running();
    let start = (0..lowest).rev().take_while(|&k| final_only(k)).last()?;
    Some(start..lowest)
}

/// Whether a task of `block` is outside `tol_abs`, the tasks' costs being `costs`.
pub(crate) fn any_unmet(costs: &[f64], block: &Range<usize>, tol_abs: f64) -> bool {
    costs[block.clone()].iter().any(|&c| c >= tol_abs)
}

/// Marks in `coords` the state coordinates on which a task of `block` has a non-zero final
/// gradient or diagonal curvature at `x_n` (`probe`: scratch for the derivatives).
pub(crate) fn final_coords(
    tasks: &mut [Box<dyn Task>],
    block: &Range<usize>,
    x_n: &[f64],
    probe: &mut Quadratic,
    coords: &mut [bool],
) -> Result<()> {
    coords.fill(false);
    for k in block.clone() {
        probe.clear();
        tasks[k].add_final_derivatives(x_n, 1.0, probe)?;
        for (c, marked) in coords.iter_mut().enumerate() {
            *marked |= probe.x[c] != 0.0 || probe.xx[(c, c)] != 0.0;
        }
    }
    Ok(())
}

/// The lock of one problem: which tasks it replaces, on which coordinates, around which state.
#[derive(Clone, Debug)]
pub(crate) struct FinalLock {
    /// The locked tasks: the final-only tasks right above the lowest (empty if none).
    block: Range<usize>,
    /// Per state coordinate: whether a locked task depends on it.
    coords: Vec<bool>,
    /// `x_N*`, the final state the lock holds.
    target: DVector<f64>,
    /// Scratch of [`Self::activate`], the locked tasks' final derivatives.
    probe: Quadratic,
    /// Whether the lock replaces its tasks in this linearization.
    pub(crate) active: bool,
}

impl FinalLock {
    /// The lock of a hierarchy (`None` if no final-only task sits right above the lowest).
    pub(crate) fn new(tasks: &[Box<dyn Task>], nx: usize, nu: usize) -> Option<Self> {
        Some(FinalLock {
            block: final_block(tasks)?,
            coords: vec![false; nx],
            target: DVector::zeros(nx),
            probe: Quadratic::zeros(nx, nu),
            active: false,
        })
    }

    /// Whether locking now is worth it, the tasks' costs being `costs`: some locked task is
    /// outside its tolerance `tol_abs`. A met reach constrains the posture only where its
    /// residual vanishes, a well-conditioned constraint that leaves the posture's other
    /// freedoms to the tasks below (the compatible Test 3 keeps them, and converges without
    /// the lock); an unmet one at its optimum pins the posture at second order.
    pub(crate) fn worth_it(&self, costs: &[f64], tol_abs: f64) -> bool {
        any_unmet(costs, &self.block, tol_abs)
    }

    /// Locks at the final state `x_n`: the coordinates on which a locked task's gradient or
    /// curvature there is non-zero.
    pub(crate) fn activate(&mut self, tasks: &mut [Box<dyn Task>], x_n: &DVector<f64>) -> Result<()> {
        final_coords(tasks, &self.block, x_n.as_slice(), &mut self.probe, &mut self.coords)?;
        self.target.copy_from(x_n);
        self.active = true;
        Ok(())
    }

    /// Holds the final state `x_n` from now on (the nominal's, at each linearization): the
    /// lock keeps the final state where the last accepted iterate left it, so its model has
    /// no step of its own at the nominal and only its feedback acts. Holding the state where
    /// the lock was set instead would pull every iterate back there, against the line search,
    /// which refuses an unmet locked task any rise beyond round-off (measured on Test 2: every
    /// trial of a locked phase rejected for a rise of 2e-11 in task 2).
    pub(crate) fn hold_at(&mut self, x_n: &DVector<f64>) {
        self.target.copy_from(x_n);
    }

    /// Takes the state of `other` (the restorations' linearization follows the iteration's).
    pub(crate) fn follow(&mut self, other: &FinalLock) {
        self.coords.copy_from_slice(&other.coords);
        self.target.copy_from(&other.target);
        self.active = other.active;
    }

    /// Whether task `k` is the one whose model holds the lock (it steps with its whole pull).
    pub(crate) fn leads(&self, k: usize) -> bool {
        self.active && k == self.block.start
    }

    /// Whether task `k` is locked in this linearization (its regularization is switched off:
    /// the lock has no step of its own to damp, and its feedback must cancel exactly).
    pub(crate) fn holds(&self, k: usize) -> bool {
        self.active && self.block.contains(&k)
    }

    /// Replaces the final models of the locked tasks at the final state `x_n`: the first takes
    /// the lock's, `|x_N - x_N*|^2` on the locked coordinates, the others none.
    pub(crate) fn apply(&self, x_n: &[f64], final_: &mut [Quadratic]) {
        if !self.active {
            return;
        }
        for q in &mut final_[self.block.clone()] {
            q.clear();
        }
        let q = &mut final_[self.block.start];
        for (c, _) in self.coords.iter().enumerate().filter(|(_, &locked)| locked) {
            q.x[c] = 2.0 * (x_n[c] - self.target[c]);
            q.xx[(c, c)] = 2.0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tasks::{Effort, StatePosture, Timing};
    use nalgebra::DMatrix;

    fn posture(timing: Timing, weights: Vec<f64>) -> Box<dyn Task> {
        let n = weights.len();
        Box::new(StatePosture::new("posture", timing, vec![0.5; n], weights).unwrap())
    }

    #[test]
    fn the_block_is_the_run_of_final_only_tasks_right_above_the_lowest() {
        let (nx, nu) = (4, 2);
        let effort = || -> Box<dyn Task> { Box::new(Effort::new(nu, 1.0).unwrap()) };
        let fin = || posture(Timing::Final, vec![1.0, 0.0, 0.0, 0.0]);
        let run = || posture(Timing::Running, vec![1.0, 0.0, 0.0, 0.0]);
        let both = || posture(Timing::Both, vec![1.0, 0.0, 0.0, 0.0]);
        let block = |tasks: Vec<Box<dyn Task>>| FinalLock::new(&tasks, nx, nu).map(|l| l.block);
        assert_eq!(block(vec![fin(), fin(), effort()]), Some(0..2));
        assert_eq!(block(vec![run(), fin(), fin(), effort()]), Some(1..3));
        assert_eq!(block(vec![fin(), run(), effort()]), None, "a running task right above the lowest");
        assert_eq!(block(vec![fin(), both(), effort()]), None, "a task with a running cost too");
        assert_eq!(block(vec![effort()]), None, "a lone task");
        assert_eq!(block(vec![fin()]), None, "a lone final task is the lowest");
    }

    #[test]
    fn the_lock_holds_only_the_coordinates_its_tasks_depend_on() {
        let (nx, nu) = (4, 2);
        let mut tasks =
            vec![posture(Timing::Final, vec![1.0, 0.0, 0.0, 0.0]), posture(Timing::Final, vec![0.0, 0.0, 2.0, 0.0])];
        tasks.push(Box::new(Effort::new(nu, 1.0).unwrap()));
        let mut lock = FinalLock::new(&tasks, nx, nu).unwrap();
        let target = DVector::from_vec(vec![0.1, 0.2, 0.3, 0.4]);
        let mut final_ = vec![Quadratic::zeros(nx, nu); 3];
        final_[1].x.fill(7.0);
        final_[2].x.fill(7.0);
        lock.apply(target.as_slice(), &mut final_);
        assert!(final_[1].x.iter().all(|&v| v == 7.0), "an inactive lock changed a model");
        lock.activate(&mut tasks, &target).unwrap();
        assert_eq!(lock.coords, vec![true, false, true, false]);
        assert!(lock.leads(0) && !lock.leads(1) && lock.holds(1) && !lock.holds(2));
        // |x - x*|^2 on coordinates 0 and 2, at x = x* + (1, 1, 1, 1).
        let x: Vec<f64> = target.iter().map(|v| v + 1.0).collect();
        lock.apply(&x, &mut final_);
        assert_eq!(final_[0].x.as_slice(), &[2.0, 0.0, 2.0, 0.0]);
        assert_eq!(final_[0].xx, DMatrix::from_diagonal(&DVector::from_vec(vec![2.0, 0.0, 2.0, 0.0])));
        assert!(final_[1].x.iter().all(|&v| v == 0.0) && final_[1].xx.iter().all(|&v| v == 0.0));
        assert!(final_[2].x.iter().all(|&v| v == 7.0), "the lowest task's model changed");
    }
}
