//! Weighted iLQR, the paper's baseline of Table II: one cost (a [`crate::tasks::WeightedSum`] of
//! the hierarchy), solved by standard iLQR (Todorov and Li 2005) with the regularization and
//! line search of Tassa et al. (2012). It shares the outer loop with HDDP, so that with one task
//! the two differ only in the backward pass: Cholesky here, the hierarchical pseudoinverse there.

use super::backward::{sealed, BackwardOutcome, TaskPass, TaskStats};
use super::linalg::{cholesky_in_place, cholesky_solve_wide};
use super::linearize::Linearization;
use super::qfunction::{levenberg_scale, q_terms, value_update, Scratch};
use super::settings::Settings;
use super::trajectory::Policy;
use crate::dynamics::DiscreteDynamics;
use crate::error::{Error, Result};
use crate::problem::Problem;
use crate::tasks::Quadratic;
use nalgebra::{DMatrix, DVector};

/// iLQR's backward pass for a single task (the Riccati recursion, solved by Cholesky): the
/// pass an [`super::Ilqr`] runs.
pub struct Riccati {
    vx: DVector<f64>,
    vxx: DMatrix<f64>,
    q: Quadratic,
    scratch: Scratch,
    fut_fu: DMatrix<f64>,
    fut_fx: DMatrix<f64>,
    quu_reg: DMatrix<f64>,
    qux_reg: DMatrix<f64>,
    rhs: DMatrix<f64>,
    /// Transposed right-hand sides of the solve ([`cholesky_solve_wide`]).
    solve_work: DMatrix<f64>,
    a: DVector<f64>,
    b: DMatrix<f64>,
    tmp_u: DVector<f64>,
    stats: Vec<TaskStats>,
}

impl Riccati {
    fn new(nx: usize, nu: usize) -> Self {
        Riccati {
            vx: DVector::zeros(nx),
            vxx: DMatrix::zeros(nx, nx),
            q: Quadratic::zeros(nx, nu),
            scratch: Scratch::new(nx, nu),
            fut_fu: DMatrix::zeros(nu, nu),
            fut_fx: DMatrix::zeros(nu, nx),
            quu_reg: DMatrix::zeros(nu, nu),
            qux_reg: DMatrix::zeros(nu, nx),
            rhs: DMatrix::zeros(nu, nx + 1),
            solve_work: DMatrix::zeros(nx + 1, nu),
            a: DVector::zeros(nu),
            b: DMatrix::zeros(nu, nx),
            tmp_u: DVector::zeros(nu),
            stats: vec![TaskStats::default()],
        }
    }
}

#[allow(private_interfaces)] // see backward::sealed
impl sealed::Pass for Riccati {
    /// Fails unless the problem has exactly one task.
    fn for_problem<D: DiscreteDynamics>(problem: &Problem<D>) -> Result<Self> {
        if problem.control_bounds().is_some() {
            return Err(crate::Error::invalid(
                "control bounds",
                "iLQR does not take control bounds; solve a bounded problem with HDDP (solver = \"hddp\"; with one task it is iLQR with a box-constrained step)",
            ));
        }
        if problem.num_tasks() != 1 {
            return Err(Error::invalid(
                "iLQR problem",
                format!(
                    "{} tasks; iLQR takes one cost: combine the hierarchy with tasks::WeightedSum",
                    problem.num_tasks()
                ),
            ));
        }
        Ok(Riccati::new(problem.dynamics().nx(), problem.dynamics().nu()))
    }

    fn run(
        &mut self,
        lin: &Linearization,
        reg: &[TaskPass],
        _settings: &Settings,
        policy: &mut Policy,
    ) -> Result<BackwardOutcome> {
        let (nx, nu) = (self.vx.len(), self.a.len());
        self.vx.copy_from(&lin.final_[0].x);
        self.vxx.copy_from(&lin.final_[0].xx);
        let mut stats = TaskStats::default();
        for i in (0..lin.fx.len()).rev() {
            let (fx, fu) = (&lin.fx[i], &lin.fu[i]);
            let running = lin.running[0].as_ref().map(|r| &r[i]);
            self.scratch.load(fx, fu, lin.euler_dt);
            q_terms(&mut self.q, &self.vx, &self.vxx, fx, fu, running, &mut self.scratch);
            // Tassa's state regularization (V_xx + lambda s I), then the damping mu.
            let lambda = reg[0].lambda * levenberg_scale(&self.vxx);
            self.quu_reg.copy_from(&self.q.uu);
            self.qux_reg.copy_from(&self.q.ux);
            if lambda > 0.0 {
                self.scratch.levenberg_products(fx, fu, &mut self.fut_fu, &mut self.fut_fx);
                self.quu_reg.zip_apply(&self.fut_fu, |a, b| *a += lambda * b);
                self.qux_reg.zip_apply(&self.fut_fx, |a, b| *a += lambda * b);
            }
            if reg[0].mu > 0.0 {
                let shift = reg[0].mu * self.quu_reg.trace() / nu as f64;
                for j in 0..nu {
                    self.quu_reg[(j, j)] += shift;
                }
            }
            self.rhs.column_mut(0).copy_from(&self.q.u);
            self.rhs.column_mut(0).scale_mut(reg[0].pull);
            self.rhs.columns_mut(1, nx).copy_from(&self.qux_reg);
            if !cholesky_in_place(&mut self.quu_reg, nu) {
                return Ok(BackwardOutcome::NotPositive { task: 0, step: i });
            }
            cholesky_solve_wide(&self.quu_reg, nu, &mut self.rhs, nx + 1, &mut self.solve_work);
            self.a.copy_from(&self.rhs.column(0));
            self.a.neg_mut();
            self.b.copy_from(&self.rhs.columns(1, nx));
            self.b.neg_mut();
            self.tmp_u.gemv(1.0, &self.q.uu, &self.a, 0.0);
            stats.dv_linear += self.q.u.dot(&self.a);
            stats.dv_quadratic += self.a.dot(&self.tmp_u);
            stats.max_rank = nu;
            policy.feedforward[0][i].copy_from(&self.a);
            policy.gains[i].copy_from(&self.b);
            policy.gains[i].neg_mut();
            self.b.transpose_to(self.scratch.bt_mut());
            value_update(&self.q, &self.a, &self.b, &mut self.vx, &mut self.vxx, &mut self.scratch);
        }
        self.stats[0] = stats;
        Ok(BackwardOutcome::Solved)
    }

    fn stats(&self) -> &[TaskStats] {
        &self.stats
    }
}
