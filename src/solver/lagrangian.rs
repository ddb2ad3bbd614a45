//! The lowest task's Lagrangian curvature (`Settings::lagrangian_curvature`,
//! `docs/hddp-derivation.md` section 6.8).
//!
//! Once every task above the lowest is within its tolerance (the solver's `mark_curvature`:
//! in the final pull, or with met reaches near the lowest task's optimum), the lowest task
//! (the effort) steps in the null space of their models: to first order it keeps the final residuals
//! `r(x_N)` of those tasks where they are, so for it they are equality constraints. Its
//! Gauss-Newton model has no curvature of the constraints, nor of the dynamics, along that
//! null space; on the final pull of Test 2 the true curvature of the effort along its step was
//! 5 to 9 times its model's, and the line search cut the step to 1/4 or 1/8 in every
//! iteration. The model here is the Lagrangian of its subproblem, `E(U) + nu^T r(x_N(U))`,
//! with the second-order terms of Newton's method in the controls (Pantoja's stagewise
//! Newton):
//! - the multipliers solve the least-squares stationarity `min |grad_U E + J^T nu|`,
//!   `J = dr(x_N)/dU`, by adjoint sweeps through the linearization ([`Lagrangian::multipliers`]);
//! - the Lagrangian's adjoint, `lambda_N = E_x(x_N) + J_x^T nu`, `lambda_i = E_x(x_i) +
//!   fx_i^T lambda_{i+1}`, weighs the dynamics' second derivatives: the model at step `i`
//!   gains `lambda_{i+1} . d2f/dz2` (`z = (x, u)`), exact where the dynamics have them
//!   ([`DiscreteDynamics::curvature`]: the generated robots), else from central differences
//!   of the exact Jacobians ([`Lagrangian::differentiate`]);
//! - the constraints' own curvature, `nu . d2r/dx_N2`, joins the task's final value Hessian,
//!   from central differences of the residuals' exact Jacobians (exactly zero for the final
//!   pull's target, which is linear in the state).
//!
//! The task's gradient, and with it its first-order step, are unchanged.

use super::linalg::{gemm_tr, ridged_solve, transpose_into};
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
    /// The factor of the added curvature: the trust the solver carries from one iteration to
    /// the next, halved by a pass that found the lowest task's model not positive on its range.
    pub(crate) weight: f64,
    /// The weight of the last halving when the pass fell back to Gauss-Newton (0 otherwise):
    /// the trust the next linearization starts from.
    pub(crate) fallback_weight: f64,
    /// `J_x^T nu`: the constraints' part of the Lagrangian's costate at `x_N`.
    pub(crate) final_costate: DVector<f64>,
    /// Per step `i`: the Lagrangian's adjoint at the next step, `lambda_{i+1}`.
    adjoints: Vec<DVector<f64>>,
    /// Per step `i`: `lambda_{i+1} . d2f/dz2`, `nz x nz`, symmetric.
    hessians: Vec<DMatrix<f64>>,
    /// `nu . d2r/dx_N2`: the constraints' own curvature at `x_N`, `nx x nx`, symmetric (zero
    /// for a residual linear in the state, as the final pull's target).
    pub(crate) final_hessian: DMatrix<f64>,
    /// Whether `final_hessian` has a non-zero entry.
    pub(crate) final_curved: bool,
    /// Scratch of `final_hessian`'s differences: the perturbed final state.
    probe_x: Vec<f64>,
    /// The differences' scratch, one per thread of the linearization.
    scratch: Vec<Mutex<Differences>>,
    /// Per task position, a final residual and its Jacobian for each residual length seen
    /// there (the final pull swaps the tasks and back: after both, nothing is allocated), with
    /// the Jacobians at the two sides of a central difference.
    buffers: Vec<Vec<Residual>>,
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
            fallback_weight: 0.0,
            weight: 1.0,
            final_costate: DVector::zeros(nx),
            adjoints: vec![DVector::zeros(nx); horizon],
            hessians: vec![DMatrix::zeros(nz, nz); horizon],
            final_hessian: DMatrix::zeros(nx, nx),
            final_curved: false,
            probe_x: vec![0.0; nx],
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

    /// The dynamics' curvature along the adjoint at every step of `traj` (after
    /// [`Self::multipliers`]), exact where `dynamics` has it, else by central differences of
    /// the Jacobians `fx`, `fu` along each coordinate of `z = (x, u)`; the steps shared out to
    /// `workers`' threads like the Jacobians (each thread with its own scratch: the same bits
    /// for any thread count).
    pub(crate) fn differentiate<D: DiscreteDynamics>(
        &mut self,
        workers: &Workers<D>,
        dynamics: &D,
        traj: &Trajectory,
        fx: &[DMatrix<f64>],
        fu: &[DMatrix<f64>],
    ) -> Result<()> {
        let (hessians, scratch, adjoints) = (Disjoint::new(&mut self.hessians), &self.scratch, &self.adjoints);
        workers.for_each_step(traj.controls.len(), &|t, slot, i| {
            // SAFETY: `for_each_step` hands out each step once.
            let out = unsafe { hessians.get(i) };
            let (x, u, w) = (traj.states[i].as_slice(), traj.controls[i].as_slice(), adjoints[i].as_slice());
            let next = traj.states[i + 1].as_slice();
            if !dynamics.curvature(&mut slot.ws, x, u, next, &fx[i], &fu[i], w, out)? {
                lock(&scratch[t]).step(dynamics, &mut slot.ws, x, u, w, out)?;
            }
            Ok(())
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
            if is_final_square(task.as_ref()) && !self.buffers[k].iter().any(|b| b.r.len() == l) {
                self.buffers[k].push(Residual::new(l, nx));
            }
        }
        d
    }

    /// The multipliers of the lowest task's stationarity on the final residuals of the tasks
    /// above it (`min |grad_U E + J^T nu|`, ridged normal equations), and the constraints'
    /// costate `J_x^T nu` at `x_N`, over `n` steps whose Jacobians `(fx_i, fu_i)` `jacobians(i)`
    /// gives (asked for from the last step down; `None`: not available, the linearization
    /// failed there). `false` (and nothing to add) if no task above has a final residual, the
    /// normal equations are singular, or a step's Jacobians were not available.
    pub(crate) fn multipliers<'j>(
        &mut self,
        tasks: &mut [Box<dyn Task>],
        x_n: &[f64],
        n: usize,
        jacobians: &mut dyn FnMut(usize) -> Option<(&'j DMatrix<f64>, &'j DMatrix<f64>)>,
        running: Option<&[Quadratic]>,
        final_: &Quadratic,
    ) -> Result<bool> {
        let d = self.fit(tasks);
        self.final_costate.fill(0.0);
        if d == 0 {
            return Ok(false);
        }
        let mut m = 0;
        for (task, b) in constraints(tasks, &mut self.buffers) {
            task.final_residual(x_n, &mut b.r, &mut b.jx)?;
            m = transpose_into(&b.jx, &mut self.jt, m);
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
        for i in (0..n).rev() {
            let Some((fx, fu)) = jacobians(i) else { return Ok(false) };
            let [p, p_next] = &mut self.costate;
            gemm_tr(1.0, fu, &s, 0.0, &mut sens_u);
            gemm_tr(1.0, fu, p, 0.0, &mut self.grad_u);
            gemm_tr(1.0, fx, p, 0.0, p_next);
            if let Some(running) = running {
                self.grad_u += &running[i].u;
                *p_next += &running[i].x;
            }
            gemm_tr(1.0, &sens_u, &sens_u, 1.0, &mut gram);
            gemm_tr(-1.0, &sens_u, &self.grad_u, 1.0, &mut rhs);
            gemm_tr(1.0, fx, &s, 0.0, &mut s_next);
            std::mem::swap(&mut s, &mut s_next);
            self.costate.swap(0, 1);
        }
        if !ridged_solve(&mut self.gram, d, &mut self.rhs) {
            return Ok(false);
        }
        self.final_costate.gemv(1.0, &self.jt.columns(0, d), &self.rhs.view((0, 0), (d, 1)).column(0), 0.0);
        self.residual_curvature(tasks, x_n)?;
        // The Lagrangian's adjoint, backwards from lambda_N = E_x(x_N) + J_x^T nu.
        let [lambda, lambda_prev] = &mut self.costate;
        lambda.copy_from(&final_.x);
        *lambda += &self.final_costate;
        for i in (0..n).rev() {
            let Some((fx, _)) = jacobians(i) else { return Ok(false) };
            self.adjoints[i].copy_from(lambda);
            gemm_tr(1.0, fx, lambda, 0.0, lambda_prev);
            if let Some(running) = running {
                *lambda_prev += &running[i].x;
            }
            std::mem::swap(lambda, lambda_prev);
        }
        Ok(true)
    }

    /// `nu . d2r/dx_N2` into `final_hessian` (after the multipliers, in `rhs`): row `j` by
    /// central differences of the exact residual Jacobians along `x_N`'s coordinate `j` (step
    /// `STEP max(1, |x_j|)`), then symmetrised. A residual linear in the state (the final
    /// pull's target) gives exact zeros.
    fn residual_curvature(&mut self, tasks: &mut [Box<dyn Task>], x_n: &[f64]) -> Result<()> {
        let nx = self.nx;
        self.final_hessian.fill(0.0);
        let mut m = 0;
        for (task, b) in constraints(tasks, &mut self.buffers) {
            let l = b.r.len();
            let nu = self.rhs.view((m, 0), (l, 1));
            m += l;
            self.probe_x.copy_from_slice(x_n);
            for j in 0..nx {
                let h = STEP * x_n[j].abs().max(1.0);
                self.probe_x[j] = x_n[j] + h;
                task.final_residual(&self.probe_x, &mut b.r, &mut b.plus)?;
                self.probe_x[j] = x_n[j] - h;
                task.final_residual(&self.probe_x, &mut b.r, &mut b.minus)?;
                self.probe_x[j] = x_n[j];
                for c in 0..nx {
                    let along: f64 = (0..l).map(|i| nu[i] * (b.plus[(i, c)] - b.minus[(i, c)])).sum();
                    self.final_hessian[(j, c)] += along * 0.5 / h;
                }
            }
        }
        symmetrise(&mut self.final_hessian);
        self.final_curved = self.final_hessian.iter().any(|&v| v != 0.0);
        Ok(())
    }

    /// Adds `weight * nu . d2r/dx_N2` to the lowest task's final value Hessian `vxx`.
    pub(crate) fn add_final_curvature(&self, vxx: &mut DMatrix<f64>) {
        if self.final_curved {
            let weight = self.weight;
            vxx.zip_apply(&self.final_hessian, |e, v| *e += weight * v);
        }
    }

    /// Adds `weight * lambda_{i+1} . d2f/dz2` of step `i` to the quadratic model `q`.
    pub(crate) fn add_curvature(&self, i: usize, q: &mut Quadratic) {
        let (nx, h, weight) = (self.nx, &self.hessians[i], self.weight);
        q.xx.zip_apply(&h.view((0, 0), (nx, nx)), |e, v| *e += weight * v);
        q.ux.zip_apply(&h.view((nx, 0), (self.nu, nx)), |e, v| *e += weight * v);
        q.uu.zip_apply(&h.view((nx, nx), (self.nu, self.nu)), |e, v| *e += weight * v);
    }
}

/// The tasks above the lowest that constrain it (final least-squares tasks), in order, each
/// with the buffers [`Lagrangian::fit`] gave its residual length.
fn constraints<'t>(
    tasks: &'t mut [Box<dyn Task>],
    buffers: &'t mut [Vec<Residual>],
) -> impl Iterator<Item = (&'t mut Box<dyn Task>, &'t mut Residual)> {
    let low = tasks.len() - 1;
    tasks[..low].iter_mut().zip(buffers.iter_mut()).filter(|(task, _)| is_final_square(task.as_ref())).map(
        |(task, buffers)| {
            let l = task.final_residual_len();
            (task, buffers.iter_mut().find(|b| b.r.len() == l).expect("fitted"))
        },
    )
}

/// Replaces each off-diagonal pair of the square `m` by its mean: the symmetric part of a
/// Hessian assembled row by row from central differences.
fn symmetrise(m: &mut DMatrix<f64>) {
    let n = m.nrows();
    for c in 0..n {
        for r in c + 1..n {
            let mean = 0.5 * (m[(r, c)] + m[(c, r)]);
            m[(r, c)] = mean;
            m[(c, r)] = mean;
        }
    }
}

/// A task's final residual, its Jacobian, and the Jacobians of a central difference.
struct Residual {
    r: DVector<f64>,
    jx: DMatrix<f64>,
    plus: DMatrix<f64>,
    minus: DMatrix<f64>,
}

impl Residual {
    fn new(len: usize, nx: usize) -> Self {
        Residual {
            r: DVector::zeros(len),
            jx: DMatrix::zeros(len, nx),
            plus: DMatrix::zeros(len, nx),
            minus: DMatrix::zeros(len, nx),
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

    /// `out = w . d2f/dz2` at `(x, u)`: row `j` is `w . d [fx fu] / dz_j` by central
    /// differences of the exact Jacobians (step `STEP max(1, |z_j|)`), then symmetrised.
    fn step<D: DiscreteDynamics>(
        &mut self,
        dynamics: &D,
        ws: &mut D::Workspace,
        x: &[f64],
        u: &[f64],
        w: &[f64],
        out: &mut DMatrix<f64>,
    ) -> Result<()> {
        let (nx, nu) = (self.x.len(), self.u.len());
        self.x.copy_from_slice(x);
        self.u.copy_from_slice(u);
        for j in 0..nx + nu {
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
            for c in 0..nx + nu {
                let (plus, minus) = match c < nx {
                    true => (self.fx[0].column(c), self.fx[1].column(c)),
                    false => (self.fu[0].column(c - nx), self.fu[1].column(c - nx)),
                };
                out[(j, c)] = (0..nx).map(|r| w[r] * (plus[r] - minus[r])).sum::<f64>() * inv;
            }
        }
        symmetrise(out);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solver::final_optimum::tests::example;

    /// CoMan's dynamics at a state (q, v) and controls away from zero, where the arm is
    /// nonlinear, a costate `w`, and the curvature `w . d2f/dz2` there: exact (generated) and
    /// by central differences of the Jacobians.
    #[allow(clippy::type_complexity)]
    fn curvatures(
    ) -> (crate::problem::Problem<crate::robots::RobotDynamics>, Vec<f64>, Vec<f64>, Vec<f64>, DMatrix<f64>, DMatrix<f64>)
    {
        let problem = example("test1").problem().unwrap();
        let dynamics = &problem.dynamics;
        let (nx, nu) = (dynamics.nx(), dynamics.nu());
        let nq = nx / 2;
        let x: Vec<f64> = (0..nx).map(|j| (0.7 * j as f64).sin() * if j < nq { 0.6 } else { 8.0 }).collect();
        let u: Vec<f64> = (0..nu).map(|j| 3.0 * (1.3 * j as f64).cos()).collect();
        let w: Vec<f64> = (0..nx).map(|j| (2.1 * j as f64).cos()).collect();
        let mut ws = dynamics.workspace().unwrap();
        let (mut next, mut fx, mut fu) = (vec![0.0; nx], DMatrix::zeros(nx, nx), DMatrix::zeros(nx, nu));
        dynamics.derivatives(&mut ws, &x, &u, &mut next, &mut fx, &mut fu).unwrap();
        let (mut exact, mut differenced) = (DMatrix::zeros(nx + nu, nx + nu), DMatrix::zeros(nx + nu, nx + nu));
        assert!(dynamics.curvature(&mut ws, &x, &u, &next, &fx, &fu, &w, &mut exact).unwrap());
        Differences::new(nx, nu).step(dynamics, &mut ws, &x, &u, &w, &mut differenced).unwrap();
        (problem, x, u, w, exact, differenced)
    }

    #[test]
    fn the_dynamics_curvature_matches_second_differences_of_the_next_state() {
        // An independent check of both: d^T (w . d2f/dz2) d against
        // w . (f(z + t d) - 2 f(z) + f(z - t d)) / t^2 from the next states alone.
        let (problem, x, u, w, exact, differenced) = curvatures();
        let dynamics = &problem.dynamics;
        let (nx, nu) = (dynamics.nx(), dynamics.nu());
        let mut ws = dynamics.workspace().unwrap();
        let next = |ws: &mut _, dz: &[f64], t: f64| -> DVector<f64> {
            let xs: Vec<f64> = (0..nx).map(|j| x[j] + t * dz[j]).collect();
            let us: Vec<f64> = (0..nu).map(|j| u[j] + t * dz[nx + j]).collect();
            let mut out = vec![0.0; nx];
            dynamics.step(ws, &xs, &us, &mut out).unwrap();
            DVector::from_vec(out)
        };
        let w = DVector::from_vec(w);
        for seed in 0..4 {
            let dz = DVector::from_fn(nx + nu, |j, _| (0.37 * (j + 5 * seed) as f64).sin());
            let t = 1e-3;
            let second = (next(&mut ws, dz.as_slice(), t) - 2.0 * next(&mut ws, dz.as_slice(), 0.0)
                + next(&mut ws, dz.as_slice(), -t))
                / (t * t);
            let direct = w.dot(&second);
            for (what, h) in [("exact", &exact), ("differenced", &differenced)] {
                let model = dz.dot(&(h * &dz));
                assert!(
                    (model - direct).abs() <= 1e-4 * direct.abs().max(1e-3),
                    "{what}, seed {seed}: {model} against {direct}"
                );
            }
        }
    }

    #[test]
    fn the_exact_curvature_is_the_differences_and_the_controls_enter_the_arm_linearly() {
        // The generated RNEA Hessian assembled against central differences of the generated
        // Jacobians (measured 1e-9 of the scale); ABA is affine in the torques, so d2f/du2 is
        // exactly 0 in the exact curvature, and the assembly is symmetric.
        let (problem, _, _, _, exact, differenced) = curvatures();
        let nx = problem.dynamics.nx();
        let scale = exact.amax();
        assert!(scale > 0.0);
        let gap = (&exact - &differenced).amax();
        assert!(gap <= 1e-7 * scale, "exact and differenced differ by {gap:e} of {scale:e}");
        assert_eq!(exact.view((nx, nx), (nx / 2, nx / 2)).amax(), 0.0, "d2f/du2");
        assert!((&exact - exact.transpose()).amax() <= 1e-14 * scale);
    }

    /// The stacked final residuals of `tasks[..low]` weighted by `nu`: `nu . r(x)`.
    fn weighted_residuals(tasks: &mut [Box<dyn Task>], low: usize, nu: &[f64], x: &[f64]) -> f64 {
        let (mut m, mut total) = (0, 0.0);
        for task in tasks[..low].iter_mut() {
            let l = task.final_residual_len();
            let (mut r, mut jx) = (DVector::zeros(l), DMatrix::zeros(l, x.len()));
            task.final_residual(x, &mut r, &mut jx).unwrap();
            total += (0..l).map(|i| nu[m + i] * r[i]).sum::<f64>();
            m += l;
        }
        total
    }

    #[test]
    fn the_constraints_curvature_matches_second_differences_of_their_residuals() {
        // Test 1's two reaches at a bent posture, arbitrary multipliers: d^T H d against
        // nu . (r(x + t d) - 2 r(x) + r(x - t d)) / t^2 from the residuals alone.
        let spec = example("test1");
        let mut tasks = spec.build_tasks().unwrap();
        let (nx, nu) = (22, 11);
        let mut lag = Lagrangian::new(nx, nu, 5, 1);
        assert_eq!(lag.fit(&tasks), 6);
        let multipliers: Vec<f64> = (0..6).map(|j| (1.7 * j as f64).cos()).collect();
        for (j, &v) in multipliers.iter().enumerate() {
            lag.rhs[(j, 0)] = v;
        }
        let x: Vec<f64> = (0..nx).map(|j| if j < nu { 0.6 * (0.9 * j as f64).sin() } else { 0.3 }).collect();
        lag.residual_curvature(&mut tasks, &x).unwrap();
        assert!(lag.final_curved);
        let h = &lag.final_hessian;
        let scale = h.amax();
        assert!(scale > 0.0);
        assert!((h - h.transpose()).amax() <= 1e-14 * scale, "not symmetric");
        for seed in 0..4 {
            let d: Vec<f64> = (0..nx).map(|j| (0.37 * (j + 5 * seed) as f64).sin()).collect();
            let t = 1e-3;
            let at = |s: f64| -> Vec<f64> { x.iter().zip(&d).map(|(a, b)| a + s * b).collect() };
            let w = |tasks: &mut [Box<dyn Task>], y: &[f64]| weighted_residuals(tasks, 2, &multipliers, y);
            let direct = (w(&mut tasks, &at(t)) - 2.0 * w(&mut tasks, &x) + w(&mut tasks, &at(-t))) / (t * t);
            let dv = DVector::from_column_slice(&d);
            let model = dv.dot(&(h * &dv));
            assert!((model - direct).abs() <= 1e-4 * direct.abs().max(1e-3), "seed {seed}: {model} against {direct}");
        }
    }

    #[test]
    fn a_residual_linear_in_the_state_adds_no_curvature() {
        // The final pull's target is a final posture: its Jacobian is constant, so the
        // differences are exactly zero and the pulled iterates are those without the term.
        use crate::tasks::{Effort, StatePosture, Timing};
        let (nx, nu) = (4, 2);
        let posture = StatePosture::new("p", Timing::Final, vec![0.1; nx], vec![3.0; nx]).unwrap();
        let mut tasks: Vec<Box<dyn Task>> = vec![Box::new(posture), Box::new(Effort::new(nu, 1.0).unwrap())];
        let mut lag = Lagrangian::new(nx, nu, 3, 1);
        let d = lag.fit(&tasks);
        assert_eq!(d, nx);
        for j in 0..d {
            lag.rhs[(j, 0)] = 1.0 + j as f64;
        }
        lag.residual_curvature(&mut tasks, &[0.3, -0.2, 1.5, 2.0]).unwrap();
        assert!(!lag.final_curved);
        assert_eq!(lag.final_hessian.amax(), 0.0);
    }
}
