//! The lowest task's Lagrangian curvature (`Settings::lagrangian_curvature`,
//! `docs/hddp-derivation.md` section 6.8).
//!
//! While the final pull stands in and every task above the lowest is within its tolerance
//! (the solver's `mark_curvature`), the lowest task (the effort)
//! steps in the null space of their models: to first order it keeps the final residuals
//! `r(x_N)` of those tasks where they are, so for it they are equality constraints. Its
//! Gauss-Newton model has no curvature of the constraints, nor of the dynamics, along that
//! null space; on the final pull of Test 2 the true curvature of the effort along its step was
//! 5 to 9 times its model's, and the line search cut the step to 1/4 or 1/8 in every
//! iteration. The model here is the Lagrangian of its subproblem, `E(U) + nu^T r(x_N(U))`,
//! as in DDP with its second-order terms:
//! - the multipliers solve the least-squares stationarity `min |grad_U E + J^T nu|`,
//!   `J = dr(x_N)/dU`, by adjoint sweeps through the linearization ([`Lagrangian::multipliers`]);
//! - the Lagrangian's costate is the task's value gradient `V_x` plus the constraints' part,
//!   `J_x^T nu` at `x_N` carried back under the policy's closed loop (`(fx + fu B)^T`), kept
//!   apart so that the task's gradient, and with it its first-order step, are unchanged;
//! - its model at step `i` gains `w . d2f/dz2` (`z = (x, u)`, `w` that costate at `i + 1`), from
//!   central differences of the exact Jacobians ([`Lagrangian::differentiate`]). The residuals'
//!   own curvature (`nu . d2r/dx_N2`) is not added: it is zero for the final pull's target,
//!   which is linear in the state.

use super::linalg::{ridged_solve, transpose_into};
use super::parallel::{lock, Disjoint, Workers};
use super::trajectory::Trajectory;
use crate::dynamics::DiscreteDynamics;
use crate::error::Result;
use crate::tasks::{is_final_square, Quadratic, Task};
use nalgebra::{DMatrix, DVector};
use std::sync::Mutex;

/// Relative central-difference step of the dynamics' second derivatives: the truncation error
/// (`h^2`) and the round-off (`eps / h`) of the Jacobians' differences meet near `1e-10`.
const STEP: f64 = 1e-5;

/// The lowest task's Lagrangian curvature of one linearization: the dynamics' second
/// derivatives along the nominal and the constraints' costate at `x_N`.
pub(crate) struct Lagrangian {
    nx: usize,
    nu: usize,
    /// Whether this linearization has the curvature (set by the solver before it).
    pub(crate) active: bool,
    /// The factor of the added curvature, 1 unless the solver halved it to keep the lowest
    /// task's model positive on its range.
    pub(crate) weight: f64,
    /// `J_x^T nu`: the constraints' part of the Lagrangian's costate at `x_N`.
    pub(crate) final_costate: DVector<f64>,
    /// Per step and per coordinate `j` of `z = (x, u)`: `d [fx fu] / dz_j`, `nx x (nx + nu)`.
    second: Vec<Vec<DMatrix<f64>>>,
    /// The differences' scratch, one per thread of the linearization.
    scratch: Vec<Mutex<Differences>>,
    /// Per task position, a final residual and its Jacobian for each residual length seen
    /// there (the final pull swaps the tasks and back: after both, nothing is allocated).
    buffers: Vec<Vec<(DVector<f64>, DMatrix<f64>)>>,
    /// With `d` the constraints' dimension: `J_x^T` at `x_N` (`nx x d`), `(dr/dx_i)^T` swept
    /// backwards (`nx x d`, two buffers), `(dr/du_i)^T` (`nu x d`), the normal equations.
    jt: DMatrix<f64>,
    sens: [DMatrix<f64>; 2],
    sens_u: DMatrix<f64>,
    gram: DMatrix<f64>,
    rhs: DMatrix<f64>,
    costate: [DVector<f64>; 2],
    grad_u: DVector<f64>,
}

impl Lagrangian {
    /// The buffers for `horizon` steps of a system with `nx` states and `nu` controls,
    /// linearized on `threads` threads.
    pub(crate) fn new(nx: usize, nu: usize, horizon: usize, threads: usize) -> Self {
        let nz = nx + nu;
        Lagrangian {
            nx,
            nu,
            active: false,
            weight: 1.0,
            final_costate: DVector::zeros(nx),
            second: vec![vec![DMatrix::zeros(nx, nz); nz]; horizon],
            scratch: (0..threads).map(|_| Mutex::new(Differences::new(nx, nu))).collect(),
            buffers: Vec::new(),
            jt: DMatrix::zeros(nx, 0),
            sens: [DMatrix::zeros(nx, 0), DMatrix::zeros(nx, 0)],
            sens_u: DMatrix::zeros(nu, 0),
            gram: DMatrix::zeros(0, 0),
            rhs: DMatrix::zeros(0, 1),
            costate: [DVector::zeros(nx), DVector::zeros(nx)],
            grad_u: DVector::zeros(nu),
        }
    }

    /// The dynamics' second derivatives at every step of `traj`, by central differences of
    /// the exact Jacobians along each coordinate of `z = (x, u)`, the steps shared out to
    /// `workers`' threads like the Jacobians (each thread with its own scratch: the same bits
    /// for any thread count).
    pub(crate) fn differentiate<D: DiscreteDynamics>(
        &mut self,
        workers: &Workers<D>,
        dynamics: &D,
        traj: &Trajectory,
    ) -> Result<()> {
        let (second, scratch) = (Disjoint::new(&mut self.second), &self.scratch);
        workers.for_each_step(traj.controls.len(), &|t, slot, i| {
            // SAFETY: `for_each_step` hands out each step once.
            let out = unsafe { second.get(i) };
            lock(&scratch[t]).step(dynamics, &mut slot.ws, &traj.states[i], &traj.controls[i], out)
        })
    }

    /// Sizes the multipliers' buffers for the constraints of `tasks` (the final residuals of
    /// the tasks above the lowest), reallocating only what changed; their dimension `d`.
    pub(crate) fn fit(&mut self, tasks: &[Box<dyn Task>]) -> usize {
        let (nx, nu) = (self.nx, self.nu);
        let low = tasks.len().saturating_sub(1);
        let d: usize =
            tasks[..low].iter().filter(|t| is_final_square(t.as_ref())).map(|t| t.final_residual_len()).sum();
        // The buffers only grow; the constraints use their first d columns.
        if self.jt.ncols() < d {
            self.jt = DMatrix::zeros(nx, d);
            self.sens = [DMatrix::zeros(nx, d), DMatrix::zeros(nx, d)];
            self.sens_u = DMatrix::zeros(nu, d);
            self.gram = DMatrix::zeros(d, d);
            self.rhs = DMatrix::zeros(d, 1);
        }
        if self.buffers.len() < low {
            self.buffers.resize_with(low, Vec::new);
        }
        for (k, task) in tasks[..low].iter().enumerate() {
            let l = task.final_residual_len();
            if is_final_square(task.as_ref()) && !self.buffers[k].iter().any(|(r, _)| r.len() == l) {
                self.buffers[k].push((DVector::zeros(l), DMatrix::zeros(l, nx)));
            }
        }
        d
    }

    /// The multipliers of the lowest task's stationarity on the final residuals of the tasks
    /// above it (`min |grad_U E + J^T nu|`, ridged normal equations), and the constraints'
    /// costate `J_x^T nu` at `x_N`. `false` (and nothing to add) if no task above has a final
    /// residual or the normal equations are singular.
    pub(crate) fn multipliers(
        &mut self,
        tasks: &mut [Box<dyn Task>],
        x_n: &[f64],
        fx: &[DMatrix<f64>],
        fu: &[DMatrix<f64>],
        running: Option<&[Quadratic]>,
        final_: &Quadratic,
    ) -> Result<bool> {
        let d = self.fit(tasks);
        self.final_costate.fill(0.0);
        if d == 0 {
            return Ok(false);
        }
        let (mut m, low) = (0, tasks.len() - 1);
        for (k, task) in tasks[..low].iter_mut().enumerate() {
            if !is_final_square(task.as_ref()) {
                continue;
            }
            let l = task.final_residual_len();
            let (r, jx) = self.buffers[k].iter_mut().find(|(r, _)| r.len() == l).expect("fitted");
            task.final_residual(x_n, r, jx)?;
            m = transpose_into(jx, &mut self.jt, m);
        }
        // Backwards: S_N = J_x^T, (dr/du_i)^T = fu_i^T S_{i+1}, S_i = fx_i^T S_{i+1}; the
        // task's own costate p alongside, grad_{u_i} E = l_u + fu_i^T p_{i+1}.
        let jt = self.jt.columns(0, d);
        let [s0, s1] = &mut self.sens;
        let (mut s, mut s_next) = (s0.columns_mut(0, d), s1.columns_mut(0, d));
        let mut sens_u = self.sens_u.columns_mut(0, d);
        let mut gram = self.gram.view_mut((0, 0), (d, d));
        let mut rhs = self.rhs.view_mut((0, 0), (d, 1));
        s.copy_from(&jt);
        self.costate[0].copy_from(&final_.x);
        gram.fill(0.0);
        rhs.fill(0.0);
        for i in (0..fx.len()).rev() {
            let [p, p_next] = &mut self.costate;
            sens_u.gemm_tr(1.0, &fu[i], &s, 0.0);
            self.grad_u.gemv_tr(1.0, &fu[i], p, 0.0);
            p_next.gemv_tr(1.0, &fx[i], p, 0.0);
            if let Some(running) = running {
                self.grad_u += &running[i].u;
                *p_next += &running[i].x;
            }
            gram.gemm_tr(1.0, &sens_u, &sens_u, 1.0);
            rhs.column_mut(0).gemv_tr(-1.0, &sens_u, &self.grad_u, 1.0);
            s_next.gemm_tr(1.0, &fx[i], &s, 0.0);
            std::mem::swap(&mut s, &mut s_next);
            self.costate.swap(0, 1);
        }
        if !ridged_solve(&mut self.gram, d, &mut self.rhs) {
            return Ok(false);
        }
        self.final_costate.gemv(1.0, &self.jt.columns(0, d), &self.rhs.view((0, 0), (d, 1)).column(0), 0.0);
        Ok(true)
    }

    /// Adds `weight * w . d2f/dz2` at step `i` to the quadratic model `q` (`w`: the
    /// Lagrangian's costate at step `i + 1`), symmetrised; `hessian` (`nz x nz`) and `row`
    /// (`nz`) are scratch.
    pub(crate) fn add_curvature(
        &self,
        i: usize,
        w: &DVector<f64>,
        q: &mut Quadratic,
        hessian: &mut DMatrix<f64>,
        row: &mut DVector<f64>,
    ) {
        let nx = self.nx;
        let nz = nx + self.nu;
        for (j, d) in self.second[i].iter().enumerate() {
            row.gemv_tr(1.0, d, w, 0.0);
            hessian.row_mut(j).tr_copy_from(row);
        }
        let half = 0.5 * self.weight;
        for c in 0..nz {
            for r in c..nz {
                let h = half * (hessian[(r, c)] + hessian[(c, r)]);
                match (r < nx, c < nx) {
                    (true, true) => {
                        q.xx[(r, c)] += h;
                        if r != c {
                            q.xx[(c, r)] += h;
                        }
                    }
                    (false, true) => q.ux[(r - nx, c)] += h,
                    (false, false) => {
                        q.uu[(r - nx, c - nx)] += h;
                        if r != c {
                            q.uu[(c - nx, r - nx)] += h;
                        }
                    }
                    (true, false) => unreachable!("r >= c"),
                }
            }
        }
    }
}

/// Scratch of the central differences of one step (one per thread of a linearization).
struct Differences {
    fx: [DMatrix<f64>; 2],
    fu: [DMatrix<f64>; 2],
    x: Vec<f64>,
    u: Vec<f64>,
    x_next: Vec<f64>,
}

impl Differences {
    fn new(nx: usize, nu: usize) -> Self {
        Differences {
            fx: [DMatrix::zeros(nx, nx), DMatrix::zeros(nx, nx)],
            fu: [DMatrix::zeros(nx, nu), DMatrix::zeros(nx, nu)],
            x: vec![0.0; nx],
            u: vec![0.0; nu],
            x_next: vec![0.0; nx],
        }
    }

    /// `out[j] = d [fx fu] / dz_j` at `(x, u)` for every coordinate `j` of `z = (x, u)`, by
    /// central differences of the exact Jacobians (step `STEP max(1, |z_j|)`).
    fn step<D: DiscreteDynamics>(
        &mut self,
        dynamics: &D,
        ws: &mut D::Workspace,
        x: &DVector<f64>,
        u: &DVector<f64>,
        out: &mut [DMatrix<f64>],
    ) -> Result<()> {
        let (nx, nu) = (self.x.len(), self.u.len());
        self.x.copy_from_slice(x.as_slice());
        self.u.copy_from_slice(u.as_slice());
        for (j, d) in out.iter_mut().enumerate().take(nx + nu) {
            let at = if j < nx { self.x[j] } else { self.u[j - nx] };
            let h = STEP * at.abs().max(1.0);
            for (s, sign) in [1.0, -1.0].into_iter().enumerate() {
                let moved = if j < nx { &mut self.x[j] } else { &mut self.u[j - nx] };
                *moved = at + sign * h;
                dynamics.derivatives(ws, &self.x, &self.u, &mut self.x_next, &mut self.fx[s], &mut self.fu[s])?;
            }
            if j < nx {
                self.x[j] = at;
            } else {
                self.u[j - nx] = at;
            }
            let inv = 0.5 / h;
            d.columns_mut(0, nx).zip_zip_apply(&self.fx[0], &self.fx[1], |e, p, m| *e = (p - m) * inv);
            d.columns_mut(nx, nu).zip_zip_apply(&self.fu[0], &self.fu[1], |e, p, m| *e = (p - m) * inv);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solver::final_optimum::tests::example;

    /// CoMan's dynamics, a state (q, v) and controls away from zero, where the arm is
    /// nonlinear, and the second derivatives there.
    fn differentiated() -> (crate::problem::Problem<crate::robots::RobotDynamics>, Vec<f64>, Vec<f64>, Lagrangian) {
        let problem = example("test1").problem().unwrap();
        let dynamics = &problem.dynamics;
        let (nx, nu) = (dynamics.nx(), dynamics.nu());
        let nq = nx / 2;
        let x: Vec<f64> = (0..nx).map(|j| (0.7 * j as f64).sin() * if j < nq { 0.6 } else { 8.0 }).collect();
        let u: Vec<f64> = (0..nu).map(|j| 3.0 * (1.3 * j as f64).cos()).collect();
        let mut lag = Lagrangian::new(nx, nu, 1, 1);
        let mut traj = Trajectory::zeros(nx, nu, 1);
        traj.states[0].copy_from_slice(&x);
        traj.controls[0].copy_from_slice(&u);
        lag.differentiate(&Workers::new(dynamics, 1).unwrap(), dynamics, &traj).unwrap();
        (problem, x, u, lag)
    }

    #[test]
    fn the_dynamics_curvature_matches_second_differences_of_the_next_state() {
        // An independent check: d^T (w . d2f/dz2) d from the Jacobians' differences against
        // w . (f(z + t d) - 2 f(z) + f(z - t d)) / t^2 from the next states alone.
        let (problem, x, u, lag) = differentiated();
        let dynamics = &problem.dynamics;
        let (nx, nu) = (dynamics.nx(), dynamics.nu());
        let mut ws = dynamics.workspace().unwrap();
        let w = DVector::from_fn(nx, |j, _| (2.1 * j as f64).cos());
        let mut q = Quadratic::zeros(nx, nu);
        let (mut hessian, mut row) = (DMatrix::zeros(nx + nu, nx + nu), DVector::zeros(nx + nu));
        lag.add_curvature(0, &w, &mut q, &mut hessian, &mut row);
        let next = |ws: &mut _, dz: &[f64], t: f64| -> DVector<f64> {
            let xs: Vec<f64> = (0..nx).map(|j| x[j] + t * dz[j]).collect();
            let us: Vec<f64> = (0..nu).map(|j| u[j] + t * dz[nx + j]).collect();
            let mut out = vec![0.0; nx];
            dynamics.step(ws, &xs, &us, &mut out).unwrap();
            DVector::from_vec(out)
        };
        for seed in 0..4 {
            let dz: Vec<f64> = (0..nx + nu).map(|j| (0.37 * (j + 5 * seed) as f64).sin()).collect();
            let (dx, du) = (DVector::from_column_slice(&dz[..nx]), DVector::from_column_slice(&dz[nx..]));
            let model = dx.dot(&(&q.xx * &dx)) + 2.0 * du.dot(&(&q.ux * &dx)) + du.dot(&(&q.uu * &du));
            let t = 1e-3;
            let second = (next(&mut ws, &dz, t) - 2.0 * next(&mut ws, &dz, 0.0) + next(&mut ws, &dz, -t)) / (t * t);
            let direct = w.dot(&second);
            assert!((model - direct).abs() <= 1e-4 * direct.abs().max(1e-3), "seed {seed}: {model} against {direct}");
        }
    }

    #[test]
    fn the_curvature_is_symmetric_and_the_controls_enter_the_arm_linearly() {
        // ABA is affine in the torques: d2f/du2 = 0 (measured exactly 0, the differences of
        // equal Jacobians; held to 1e-9 of the scale), and the mixed derivatives agree in
        // either order.
        let (problem, _, _, lag) = differentiated();
        let (nx, nu) = (problem.dynamics.nx(), problem.dynamics.nu());
        let d = &lag.second[0];
        let (mut asymmetry, mut scale, mut uu) = (0.0_f64, 0.0_f64, 0.0_f64);
        for j in 0..nx + nu {
            for c in 0..nx + nu {
                for r in 0..nx {
                    asymmetry = asymmetry.max((d[j][(r, c)] - d[c][(r, j)]).abs());
                    scale = scale.max(d[j][(r, c)].abs());
                    if j >= nx && c >= nx {
                        uu = uu.max(d[j][(r, c)].abs());
                    }
                }
            }
        }
        assert!(asymmetry <= 1e-8 * scale, "asymmetry {asymmetry:e} of {scale:e}");
        assert!(scale > 0.0 && uu <= 1e-9 * scale, "d2f/du2 {uu:e} of {scale:e}");
    }
}
