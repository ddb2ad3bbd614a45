//! The release of held coordinates (`Settings::release_holds`, `docs/hddp-derivation.md` 2.7).
//!
//! A task may hold a coordinate its cost does not see yet: the band of
//! [`crate::tasks::JointLimits`] inside each limit has the hinge's curvature but no gradient,
//! so the task's range holds the coordinate and the tasks below cannot push it out of its
//! limit in one step. That hold works in both directions, a limit in one only: a coordinate
//! in the band stays there even where every task below would move it inward (with the holds
//! alone, the physical Test 3's elbows, which start at their upper limit, stayed within
//! 0.01 rad of it for 99 of 101 states). Per linearization, the holds are lifted, the hierarchy's step
//! without them is taken in the linear model (one backward pass and a linear rollout from
//! `dx_0 = 0`), and each hold is put back only where that step moves its coordinate towards
//! its bound: one active-set step of the limits' inequalities, whose multiplier signs the
//! step's direction stands in for.

use super::linearize::Linearization;
use super::trajectory::{Policy, Trajectory};
use crate::dynamics::DiscreteDynamics;
use crate::problem::Problem;
use nalgebra::DVector;

/// One held coordinate at the nominal.
#[derive(Clone, Copy, Debug)]
struct Hold {
    task: usize,
    /// The state `x_i` it is held at (`1..=N`; `x_0` is fixed).
    state: usize,
    coordinate: usize,
    /// The model's curvature there, signed by its bound's side (`+` upper, `-` lower).
    curvature: f64,
}

/// Workspace of the releases, allocated once.
pub(crate) struct HoldRelease {
    holds: Vec<Hold>,
    signed: Vec<f64>,
    /// `dx_i` of the step without holds, `i = 0..=N`.
    moves: Vec<DVector<f64>>,
    du: DVector<f64>,
}

impl HoldRelease {
    pub(crate) fn new<D: DiscreteDynamics>(problem: &Problem<D>) -> Self {
        let (nx, nu, n) = (problem.dynamics.nx(), problem.dynamics.nu(), problem.horizon);
        HoldRelease {
            holds: Vec::with_capacity(problem.tasks.len() * n * nx),
            signed: vec![0.0; nx],
            moves: vec![DVector::zeros(nx); n + 1],
            du: DVector::zeros(nu),
        }
    }

    /// Finds every hold along `nominal` and lifts it from `lin` (its curvature taken out of
    /// the model it was added to); `false` if there is none.
    pub(crate) fn lift<D: DiscreteDynamics>(
        &mut self,
        problem: &Problem<D>,
        nominal: &Trajectory,
        lin: &mut Linearization,
    ) -> bool {
        self.holds.clear();
        let n = problem.horizon;
        for (k, task) in problem.tasks.iter().enumerate() {
            let timing = task.timing();
            for i in 1..=n {
                let modelled = if i < n { timing.running() } else { timing.final_() };
                if !modelled || !task.holds(nominal.states[i].as_slice(), &mut self.signed) {
                    continue;
                }
                for (c, &curvature) in self.signed.iter().enumerate().filter(|(_, c)| **c != 0.0) {
                    self.holds.push(Hold { task: k, state: i, coordinate: c, curvature });
                }
            }
        }
        for h in &self.holds {
            *model_xx(lin, h, n) -= h.curvature.abs();
        }
        !self.holds.is_empty()
    }

    /// The states' deviations `dx_i` of `policy`'s full step in `lin`'s linear model.
    pub(crate) fn simulate(&mut self, lin: &Linearization, policy: &Policy) {
        let n = self.moves.len() - 1;
        self.moves[0].fill(0.0);
        for i in 0..n {
            self.du.gemv(1.0, &policy.gains[i], &self.moves[i], 0.0);
            for task in &policy.feedforward {
                self.du += &task[i];
            }
            let (done, rest) = self.moves.split_at_mut(i + 1);
            rest[0].gemv(1.0, &lin.fx[i], &done[i], 0.0);
            rest[0].gemv(1.0, &lin.fu[i], &self.du, 1.0);
        }
    }

    /// Puts back the holds whose coordinate the simulated step moves towards its bound (every
    /// hold if `all`, when the step could not be computed). A hold is released however small
    /// the move away: keeping those that move less than 1e-5 rad left the physical Test 3 at
    /// the iteration limit with its reaches unmet (`docs/results.md`).
    pub(crate) fn restore(&mut self, lin: &mut Linearization, all: bool) {
        let n = self.moves.len() - 1;
        for h in &self.holds {
            let towards = h.curvature.signum() * self.moves[h.state][h.coordinate];
            if all || towards > 0.0 {
                *model_xx(lin, h, n) += h.curvature.abs();
            }
        }
    }
}

/// The diagonal entry of the model a hold's curvature was added to.
fn model_xx<'a>(lin: &'a mut Linearization, h: &Hold, n: usize) -> &'a mut f64 {
    let model = match h.state < n {
        true => &mut lin.running[h.task].as_mut().expect("a held task has running models")[h.state],
        false => &mut lin.final_[h.task],
    };
    &mut model.xx[(h.coordinate, h.coordinate)]
}

#[cfg(test)]
mod tests {
    use crate::dynamics::LinearSystem;
    use crate::problem::Problem;
    use crate::solver::{Hddp, Settings};
    use crate::tasks::{JointLimits, LinearResidual, Task, Timing};
    use nalgebra::{DMatrix, DVector};

    /// A unit mass on a line, `x = (q, v)`, starting at rest on its upper position limit
    /// `q <= 0`; task 2 wants it at `q = -1` at the end, task 3 is its effort.
    fn at_its_limit() -> Problem<LinearSystem> {
        let dt = 0.1;
        let a = DMatrix::from_row_slice(2, 2, &[1.0, dt, 0.0, 1.0]);
        let b = DMatrix::from_row_slice(2, 1, &[dt * dt, dt]);
        let system = LinearSystem::new(a, b, DVector::zeros(2)).unwrap();
        let limits = JointLimits::new(Timing::Both, 1.0, vec![-10.0, f64::NEG_INFINITY], vec![0.0, f64::INFINITY]);
        let target = DMatrix::from_row_slice(1, 2, &[1.0, 0.0]);
        let reach = LinearResidual::new(
            "reach",
            Timing::Final,
            target,
            DMatrix::zeros(1, 1),
            DVector::from_element(1, -1.0),
            1.0,
        );
        let effort = LinearResidual::new(
            "effort",
            Timing::Running,
            DMatrix::zeros(1, 2),
            DMatrix::identity(1, 1),
            DVector::zeros(1),
            1e-3,
        );
        let tasks: Vec<Box<dyn Task>> =
            vec![Box::new(limits.unwrap()), Box::new(reach.unwrap()), Box::new(effort.unwrap())];
        Problem::new(system, vec![0.0, 0.0], 20, tasks, vec![0.0]).unwrap()
    }

    #[test]
    fn a_hold_is_released_where_the_step_moves_away_from_the_bound() {
        let solve = |release: bool| {
            let settings = Settings::builder().release_holds(release).max_iterations(100).build().unwrap();
            Hddp::new(at_its_limit(), settings).unwrap().solve().unwrap()
        };
        // Held in both directions, the mass cannot leave the band at its limit.
        let held = solve(false);
        assert!(held.costs[1] > 0.9, "reach at {:e} with the holds", held.costs[1]);
        // Released, it moves inward to the target, and never beyond the limit.
        let released = solve(true);
        assert_eq!(released.status.to_string(), "converged", "{:?}", released.costs);
        assert!(released.costs[0] <= 1e-8 && released.costs[1] <= 1e-8, "{:?}", released.costs);
        assert!(released.trajectory.states.iter().all(|x| x[0] <= 1e-4), "beyond the limit");
    }
}
