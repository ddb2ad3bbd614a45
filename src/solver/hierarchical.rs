//! The hierarchical backward pass (Algorithm 1, eqs. 6-12): for every step, a sweep over the
//! tasks from the highest priority that builds each task's feed-forward term, its feedback and
//! the remaining null space, then the value-function update of every task under the policy of
//! the whole hierarchy. The derivation, with the corrected indices of eqs. (11)-(12), is in
//! `docs/hddp-derivation.md`.
//!
//! Parametrisation: after tasks `1..k-1` the control variation is `du = a + B dx + Z w` with
//! `Z` an orthonormal basis of what the higher tasks left free. Task `k` minimises its
//! quadratic model (6) over `w`; the range of its projected curvature `Z^T Quu Z` (rank from
//! the *undamped* curvature, threshold `rank_tol` times the largest `tr(Quu)` of the task at
//! this or later steps) gives the directions it
//! uses, and the others stay free for the tasks below. The step uses the Levenberg-regularised
//! curvature (lambda, section IV.A) and the damped pseudoinverse (mu).

use super::backward::{sealed, BackwardOutcome, TaskPass, TaskStats};
use super::linalg::{
    cholesky_in_place, cholesky_solve_wide, gemm_tr, matmul, outer_products, range_basis, reflect_onto_first,
    RangeWorkspace,
};
use super::linearize::Linearization;
use super::qfunction::{levenberg_scale, q_terms, value_update, Scratch};
use super::settings::Settings;
use super::trajectory::Policy;
use crate::dynamics::DiscreteDynamics;
use crate::error::Result;
use crate::problem::Problem;
use crate::tasks::Quadratic;
use nalgebra::{DMatrix, DVector};

/// A deliberately wrong variant, to prove that the tests can tell.
#[cfg(test)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Fault {
    None,
    /// Lower tasks are not restricted to the null space of the higher ones.
    NoProjection,
    /// The value functions ignore the feedback of the policy (eq. 10 without its K terms).
    NoFeedbackInValue,
}

/// HDDP's backward pass (Algorithm 1) and its preallocated buffers: the pass a
/// [`super::Hddp`] runs.
pub struct Hierarchical {
    nx: usize,
    nu: usize,
    vx: Vec<DVector<f64>>,
    vxx: Vec<DMatrix<f64>>,
    q: Vec<Quadratic>,
    scratch: Scratch,
    fut_fu: DMatrix<f64>,
    fut_fx: DMatrix<f64>,
    a: DVector<f64>,
    b: DMatrix<f64>,
    /// Whether `b` is still zero in this step's sweep (no task above has taken a step).
    b_zero: bool,
    z: DMatrix<f64>,
    z_next: DMatrix<f64>,
    quu_z: DMatrix<f64>,
    h_proj: DMatrix<f64>,
    basis: DMatrix<f64>,
    range: RangeWorkspace,
    p: DMatrix<f64>,
    quu_reg: DMatrix<f64>,
    qux_reg: DMatrix<f64>,
    quu_reg_p: DMatrix<f64>,
    hr: DMatrix<f64>,
    grad: DVector<f64>,
    gx: DMatrix<f64>,
    rhs: DMatrix<f64>,
    /// Transposed right-hand sides of the solve with `hr` ([`cholesky_solve_wide`]).
    solve_work: DMatrix<f64>,
    d: DVector<f64>,
    tmp_u: DVector<f64>,
    lambda_eff: Vec<f64>,
    quu_scale: Vec<f64>,
    /// `Some(r)`: the task's `V_xx = L L^T` is kept as its factor `L` (nx x r, in `vxx`).
    factor_rank: Vec<Option<usize>>,
    /// Per task `M = fx^T L` and `G = fu^T L` of the current step (factored tasks only).
    factor_m: Vec<DMatrix<f64>>,
    factor_g: Vec<DMatrix<f64>>,
    factor_ga: DVector<f64>,
    stats: Vec<TaskStats>,
    /// Control bounds (section 2.6): which controls are clamped at this step, the sweep's
    /// state before the current task (`a`, `B`, `Z`), that task's clamps, and scratch of
    /// [`Self::clamp`].
    clamped: Vec<bool>,
    a_start: DVector<f64>,
    zv: DVector<f64>,
    hv: DVector<f64>,
    b_start: DMatrix<f64>,
    z_start: DMatrix<f64>,
    /// The current task's clamps at this step, `(control, bound)` (capacity nu).
    clamps: Vec<(usize, f64)>,
    /// `Settings::gradient_in_range` of the current pass, and per task the largest gradient
    /// norm in the free directions at the steps processed so far.
    gradient_in_range: bool,
    grad_scale: Vec<f64>,
    /// The first one-sided task ([`crate::tasks::Task::one_sided`], joint limits), if a task
    /// is below it, and per step `0..N` then at `x_N` the direction its tasks below push each
    /// state coordinate ([`Self::record_push`]).
    push_task: Option<usize>,
    push: Vec<DVector<f64>>,
    #[cfg(test)]
    pub(crate) fault: Fault,
}

#[allow(private_interfaces)] // see backward::sealed
impl sealed::Pass for Hierarchical {
    const LAGRANGIAN: bool = true;

    fn for_problem<D: DiscreteDynamics>(problem: &Problem<D>) -> Result<Self> {
        let (tasks, nx) = (problem.num_tasks(), problem.dynamics().nx());
        let mut pass = Hierarchical::new(tasks, nx, problem.dynamics().nu());
        pass.push_task = problem.tasks.iter().position(|t| t.one_sided()).filter(|&t| t + 1 < tasks);
        if pass.push_task.is_some() {
            pass.push = vec![DVector::zeros(nx); problem.horizon + 1];
        }
        Ok(pass)
    }

    fn run(
        &mut self,
        lin: &Linearization,
        reg: &[TaskPass],
        settings: &Settings,
        policy: &mut Policy,
    ) -> Result<BackwardOutcome> {
        Hierarchical::run(self, lin, reg, settings, policy)
    }

    fn stats(&self) -> &[TaskStats] {
        &self.stats
    }

    fn pushes(&self) -> Option<(usize, &[DVector<f64>])> {
        self.push_task.map(|t| (t, &self.push[..]))
    }
}

impl Hierarchical {
    fn new(tasks: usize, nx: usize, nu: usize) -> Self {
        Hierarchical {
            nx,
            nu,
            vx: vec![DVector::zeros(nx); tasks],
            vxx: vec![DMatrix::zeros(nx, nx); tasks],
            q: vec![Quadratic::zeros(nx, nu); tasks],
            scratch: Scratch::new(nx, nu),
            fut_fu: DMatrix::zeros(nu, nu),
            fut_fx: DMatrix::zeros(nu, nx),
            a: DVector::zeros(nu),
            b: DMatrix::zeros(nu, nx),
            b_zero: true,
            z: DMatrix::zeros(nu, nu),
            z_next: DMatrix::zeros(nu, nu),
            quu_z: DMatrix::zeros(nu, nu),
            h_proj: DMatrix::zeros(nu, nu),
            basis: DMatrix::zeros(nu, nu),
            range: RangeWorkspace::new(nu),
            p: DMatrix::zeros(nu, nu),
            quu_reg: DMatrix::zeros(nu, nu),
            qux_reg: DMatrix::zeros(nu, nx),
            quu_reg_p: DMatrix::zeros(nu, nu),
            hr: DMatrix::zeros(nu, nu),
            grad: DVector::zeros(nu),
            gx: DMatrix::zeros(nu, nx),
            rhs: DMatrix::zeros(nu, nx + 1),
            solve_work: DMatrix::zeros(nx + 1, nu),
            d: DVector::zeros(nu),
            tmp_u: DVector::zeros(nu),
            lambda_eff: vec![0.0; tasks],
            quu_scale: vec![0.0; tasks],
            factor_rank: vec![None; tasks],
            factor_m: vec![DMatrix::zeros(nx, nx); tasks],
            factor_g: vec![DMatrix::zeros(nu, nx); tasks],
            factor_ga: DVector::zeros(nx),
            stats: vec![TaskStats::default(); tasks],
            clamped: vec![false; nu],
            a_start: DVector::zeros(nu),
            zv: DVector::zeros(nu),
            hv: DVector::zeros(nu),
            b_start: DMatrix::zeros(nu, nx),
            z_start: DMatrix::zeros(nu, nu),
            clamps: Vec::with_capacity(4 * nu),
            gradient_in_range: false,
            grad_scale: vec![0.0; tasks],
            push_task: None,
            push: Vec::new(),
            #[cfg(test)]
            fault: Fault::None,
        }
    }

    /// Runs the pass over the whole horizon, writing the policy; `reg[k]` is the
    /// regularisation of task `k`.
    fn run(
        &mut self,
        lin: &Linearization,
        reg: &[TaskPass],
        settings: &Settings,
        policy: &mut Policy,
    ) -> Result<BackwardOutcome> {
        let tasks = self.vx.len();
        self.gradient_in_range = settings.gradient_in_range;
        self.grad_scale.fill(0.0);
        for k in 0..tasks {
            self.vx[k].copy_from(&lin.final_[k].x);
            self.stats[k] = TaskStats::default();
            self.quu_scale[k] = 0.0;
            // A task with only a final cost keeps the rank of its final Hessian (3 for a reach)
            // all along the horizon: store V_xx = L L^T by its factor, far cheaper to propagate.
            let lxx = &lin.final_[k].xx;
            self.factor_rank[k] = None;
            if lin.running[k].is_none() {
                if let Some(rank) =
                    psd_factor(lxx, FACTOR_TOL * lxx.trace().max(0.0), &mut self.factor_m[k], &mut self.vxx[k])
                {
                    if 2 * rank <= self.nx {
                        self.factor_rank[k] = Some(rank);
                        continue;
                    }
                }
            }
            self.vxx[k].copy_from(lxx);
            // The constraints' own curvature at x_N in the lowest task's Lagrangian (6.8).
            if let Some(lag) = lin.lagrangian.as_ref().filter(|l| l.active && k + 1 == tasks) {
                lag.add_final_curvature(&mut self.vxx[k]);
            }
        }
        let horizon = lin.fx.len();
        self.record_push(horizon, reg);
        for i in (0..horizon).rev() {
            if let Some(task) = self.step(lin, i, reg, settings, policy) {
                return Ok(BackwardOutcome::NotPositive { task, step: i });
            }
            self.record_push(i, reg);
        }
        Ok(BackwardOutcome::Solved)
    }

    /// For the one-sided task `t` (if any), the direction its tasks below push the state at
    /// step `i` (`N`: `x_N`), from their value functions there (`self.vx`, at step `i` once it
    /// is processed): per coordinate `j`, +1 if every task below that is still to be solved
    /// (pull 1: one within its tolerance pushes nothing) has `V_x[j] <= 0` and one `< 0`
    /// (lowering its cost-to-go moves `x_j` up), -1 for the mirror case, 0 when they disagree
    /// or none cares. A bound's multiplier has the sign of `V_x` there, so that is where the
    /// hold is active, and where it is not the tasks below may take the coordinate inwards
    /// (`docs/hddp-derivation.md` 2.7). Allocates nothing.
    fn record_push(&mut self, i: usize, reg: &[TaskPass]) {
        let Some(t) = self.push_task else { return };
        let tasks = self.vx.len();
        for j in 0..self.nx {
            let (mut up, mut down) = (false, false);
            for k in (t + 1)..tasks {
                if reg[k].pull >= 1.0 {
                    let v = self.vx[k][j];
                    up |= v < 0.0;
                    down |= v > 0.0;
                }
            }
            self.push[i][j] = match (up, down) {
                (true, false) => 1.0,
                (false, true) => -1.0,
                _ => 0.0,
            };
        }
    }

    /// Step `i` of the pass; `Some(k)` if the curvature of task `k` was not positive on its range.
    fn step(
        &mut self,
        lin: &Linearization,
        i: usize,
        reg: &[TaskPass],
        settings: &Settings,
        policy: &mut Policy,
    ) -> Option<usize> {
        let (nu, rank_tol) = (self.nu, settings.rank_tol);
        let (fx, fu) = (&lin.fx[i], &lin.fu[i]);
        let tasks = self.vx.len();
        // Eq. (7): the quadratic model of every task, from its value function at i + 1.
        self.scratch.load(fx, fu, lin.euler_dt);
        for k in 0..tasks {
            match self.factor_rank[k] {
                Some(r) => {
                    self.factored_q_terms(k, r);
                    let trace = self.vxx[k].columns(0, r).norm_squared();
                    self.lambda_eff[k] = reg[k].lambda * trace / self.nx as f64;
                }
                None => {
                    let running = lin.running[k].as_ref().map(|r| &r[i]);
                    q_terms(&mut self.q[k], &self.vx[k], &self.vxx[k], fx, fu, running, &mut self.scratch);
                    // The lowest task's Lagrangian curvature (derivation 6.8).
                    if let Some(lag) = lin.lagrangian.as_ref().filter(|l| l.active && k + 1 == tasks) {
                        lag.add_curvature(i, &mut self.q[k]);
                    }
                    self.lambda_eff[k] = reg[k].lambda * levenberg_scale(&self.vxx[k]);
                }
            }
        }
        for k in 0..tasks {
            self.quu_scale[k] = self.quu_scale[k].max(self.q[k].uu.trace());
        }
        if self.lambda_eff.iter().any(|&l| l > 0.0) {
            self.scratch.levenberg_products(fx, fu, &mut self.fut_fu, &mut self.fut_fx);
        }

        // The sweep over the hierarchy, highest priority first.
        self.a.fill(0.0);
        self.b.fill(0.0);
        self.b_zero = true;
        self.z.fill_with_identity();
        let mut free = nu;
        self.clamped.fill(false);
        let du_box = lin.du_box.as_ref().map(|(lo, hi)| (&lo[i], &hi[i]));
        for k in 0..tasks {
            policy.feedforward[k][i].fill(0.0);
            if free > 0 {
                let rank = match du_box {
                    // A task within its tolerance (pull < 1) holds, and claims no bound: its
                    // step is round-off-sized, and a clamp would take the control from the
                    // tasks below (the rollout clamps whatever such a step leaves outside).
                    Some((lo, hi)) if reg[k].pull >= 1.0 => {
                        self.bounded_task_step(k, &mut free, reg[k], settings, lo, hi)
                    }
                    _ => self.task_step(k, free, self.lambda_eff[k], reg[k], rank_tol),
                };
                let Some(rank) = rank else {
                    return Some(k);
                };
                self.stats[k].max_rank = self.stats[k].max_rank.max(rank);
                policy.feedforward[k][i].copy_from(&self.d);
                if self.projects() {
                    free -= rank;
                }
            }
        }
        policy.gains[i].copy_from(&self.b);
        policy.gains[i].neg_mut();

        // Value functions of every task under the policy of the whole hierarchy.
        #[cfg(test)]
        if self.fault == Fault::NoFeedbackInValue {
            self.b.fill(0.0); // the gains are stored already: only the value functions see it
        }
        self.b.transpose_to(self.scratch.bt_mut());
        for k in 0..tasks {
            let (a, b) = (&self.a, &self.b);
            match self.factor_rank[k] {
                Some(r) => factored_value_update(
                    &self.q[k],
                    a,
                    &mut self.vx[k],
                    &mut self.vxx[k],
                    r,
                    &mut self.scratch,
                    &self.factor_m[k],
                    &self.factor_g[k],
                    &mut self.factor_ga,
                ),
                None => value_update(&self.q[k], a, b, &mut self.vx[k], &mut self.vxx[k], &mut self.scratch),
            }
        }
        None
    }

    /// Eq. (7) for a task without running cost whose `V_xx = L L^T`: with `M = fx^T L` and
    /// `G = fu^T L`, `Q_uu = G G^T` and `Q_ux = G M^T` (`Q_xx = M M^T` is never formed).
    fn factored_q_terms(&mut self, k: usize, r: usize) {
        let l = self.vxx[k].columns(0, r);
        let (fxt, fut) = (&self.scratch.fxt, &self.scratch.fut);
        let mut m = self.factor_m[k].columns_mut(0, r);
        matmul(1.0, fxt, &l, 0.0, &mut m);
        let mut g = self.factor_g[k].columns_mut(0, r);
        matmul(1.0, fut, &l, 0.0, &mut g);
        let q = &mut self.q[k];
        q.x.gemv(1.0, fxt, &self.vx[k], 0.0);
        q.u.gemv(1.0, fut, &self.vx[k], 0.0);
        let (g, m) = (self.factor_g[k].columns(0, r), self.factor_m[k].columns(0, r));
        outer_products(&g, &g, &mut q.uu);
        outer_products(&g, &m, &mut q.ux);
    }

    /// Whether lower tasks are restricted to the null space of the higher ones (always, except
    /// under an injected fault in tests).
    fn projects(&self) -> bool {
        #[cfg(test)]
        if self.fault == Fault::NoProjection {
            return false;
        }
        true
    }

    /// [`Self::task_step`] within the box `lo <= a <= hi` of this step's control variation
    /// (section 2.6), an active-set loop: while the hierarchy's step so far takes a control
    /// out of its box, the one furthest out is clamped at the bound it crossed, by the
    /// directions still free (`a` moves there, its feedback row is cancelled, and `Z` loses
    /// that direction for this task and every task below), and the task's step is computed
    /// again; once none is out, with `Settings::release_clamps`, a control this task clamped is
    /// released if, without its clamp, the task's step would keep it inside its box (the
    /// release rule of projected Newton).
    /// Writes the task's whole step, clamps included, into `d`; decrements `free` by the clamps.
    fn bounded_task_step(
        &mut self,
        k: usize,
        free: &mut usize,
        pass: TaskPass,
        settings: &Settings,
        lo: &DVector<f64>,
        hi: &DVector<f64>,
    ) -> Option<usize> {
        let rank_tol = settings.rank_tol;
        let stats = self.stats[k];
        self.a_start.copy_from(&self.a);
        self.b_start.copy_from(&self.b);
        let (b_zero_start, free_start) = (self.b_zero, *free);
        self.z_start.columns_mut(0, free_start).copy_from(&self.z.columns(0, free_start));
        self.clamps.clear();
        // Bounds the work at one time step; each try is one step of the task.
        let mut budget = 4 * self.nu;
        let mut rank = self.task_step(k, free_start, self.lambda_eff[k], pass, rank_tol)?;
        loop {
            if let Some((j, bound)) = worst_violation(&self.a, lo, hi, &self.clamped) {
                if budget > 0 {
                    budget -= 1;
                    self.clamps.push((j, bound));
                    rank = self.clamped_step(k, free, pass, rank_tol, None, (b_zero_start, free_start), stats)?;
                    continue;
                }
            }
            if self.clamps.is_empty() {
                return Some(rank); // the unbounded step, bit for bit
            }
            if !settings.release_clamps {
                break; // the sweep holds this task's step with every clamp applied
            }
            // Release: the first clamp without which the step keeps that control inside.
            let mut released = false;
            for c in 0..self.clamps.len() {
                if budget == 0 {
                    break;
                }
                budget -= 1;
                let (j, bound) = self.clamps[c];
                self.clamped_step(k, free, pass, rank_tol, Some(c), (b_zero_start, free_start), stats)?;
                let tol = 1e-12 * (hi[j] - lo[j]).max(1.0);
                let inside = if bound == hi[j] { self.a[j] < hi[j] - tol } else { self.a[j] > lo[j] + tol };
                if inside && worst_violation(&self.a, lo, hi, &self.clamped).is_none() {
                    self.clamps.remove(c);
                    released = true;
                    break;
                }
            }
            rank = self.clamped_step(k, free, pass, rank_tol, None, (b_zero_start, free_start), stats)?;
            if !released {
                break;
            }
        }
        // The whole step, and its prediction, from where the tasks above left `a`.
        self.d.copy_from(&self.a);
        self.d -= &self.a_start;
        let q = &self.q[k];
        self.tmp_u.copy_from(&q.u);
        self.tmp_u.gemv(1.0, &q.uu, &self.a_start, 1.0);
        self.stats[k].dv_linear = stats.dv_linear + self.tmp_u.dot(&self.d);
        self.tmp_u.gemv(1.0, &q.uu, &self.d, 0.0);
        self.stats[k].dv_quadratic = stats.dv_quadratic + self.d.dot(&self.tmp_u);
        Some(rank)
    }

    /// Task `k`'s step from where the tasks above left the sweep (`a_start`, `b_start`,
    /// `z_start`, `start = (b_zero, free)`), with this task's clamps applied first, all of them
    /// or all but the one at index `skip`.
    #[allow(clippy::too_many_arguments)]
    fn clamped_step(
        &mut self,
        k: usize,
        free: &mut usize,
        pass: TaskPass,
        rank_tol: f64,
        skip: Option<usize>,
        start: (bool, usize),
        stats: TaskStats,
    ) -> Option<usize> {
        let (b_zero_start, free_start) = start;
        self.a.copy_from(&self.a_start);
        self.b.copy_from(&self.b_start);
        self.b_zero = b_zero_start;
        *free = free_start;
        self.z.columns_mut(0, free_start).copy_from(&self.z_start.columns(0, free_start));
        self.stats[k] = TaskStats { max_rank: self.stats[k].max_rank, ..stats };
        for c in 0..self.clamps.len() {
            self.clamped[self.clamps[c].0] = false;
        }
        for c in 0..self.clamps.len() {
            if Some(c) == skip {
                continue;
            }
            let (j, bound) = self.clamps[c];
            self.clamped[j] = true;
            if self.clamp(j, bound, *free) {
                *free -= 1;
            }
        }
        if *free > 0 {
            self.task_step(k, *free, self.lambda_eff[k], pass, rank_tol)
        } else {
            self.d.fill(0.0);
            Some(0)
        }
    }

    /// Moves control `j` of `a` to `target` and cancels its feedback, along the free
    /// directions `Z` (the smallest such move), and removes that direction from `Z`; `false`
    /// (nothing changed) if no free direction moves control `j`.
    fn clamp(&mut self, j: usize, target: f64, free: usize) -> bool {
        let nx = self.nx;
        let z = self.z.columns(0, free);
        let n2 = z.row(j).norm_squared();
        if !(n2 > 1e-24) {
            return false;
        }
        // a += Z z^T (target - a_j) / |z|^2 and B -= Z z^T B_j / |z|^2, z = row j of Z.
        for c in 0..free {
            self.hv[c] = z[(j, c)];
        }
        self.zv.gemv(1.0, &z, &self.hv.rows(0, free), 0.0);
        let shift = (target - self.a[j]) / n2;
        self.a.axpy(shift, &self.zv, 1.0);
        for c in 0..nx {
            let bj = self.b[(j, c)];
            if bj != 0.0 {
                self.b.column_mut(c).axpy(-bj / n2, &self.zv, 1.0);
            }
        }
        self.a[j] = target;
        self.b.row_mut(j).fill(0.0);
        // The free directions orthogonal to z: the columns after the first of Z H, H the
        // reflection that puts Z's direction along z first.
        let mut v = self.hv.rows_mut(0, free); // still row j of Z
        reflect_onto_first(&mut self.z.columns_mut(0, free), &mut v, n2.sqrt(), &mut self.zv);
        for c in 1..free {
            self.z.swap_columns(c - 1, c);
        }
        true
    }

    /// Task `k`'s step within the `free` directions left by the tasks above; updates `a`, `B`,
    /// `Z`, writes the task's feed-forward term into `d` and returns the rank it used, or
    /// `None` if the task's curvature is not positive on its range (a non-convex model).
    /// `lambda` is the task's effective Levenberg parameter; `pass` its damping and pull.
    fn task_step(&mut self, k: usize, free: usize, lambda: f64, pass: TaskPass, rank_tol: f64) -> Option<usize> {
        let mu = pass.mu;
        let (nx, nu) = (self.nx, self.nu);
        let q = &self.q[k];
        self.d.fill(0.0);
        // Projected undamped curvature Z^T Quu Z: its range is what task k can use.
        let z = self.z.columns(0, free);
        let mut quu_z = self.quu_z.columns_mut(0, free);
        matmul(1.0, &q.uu, &z, 0.0, &mut quu_z);
        let mut h = self.h_proj.view_mut((0, 0), (free, free));
        gemm_tr(1.0, &z, &quu_z, 0.0, &mut h);
        // Relative to the largest curvature the task showed at this or any later step (see
        // `step`): where later steps can fully correct a task, its value function cancels to
        // round-off, and a threshold relative to that round-off would read noise as rank.
        let threshold = rank_tol * self.quu_scale[k];
        let rank = if threshold > 0.0 {
            range_basis(&self.h_proj, free, threshold, &mut self.range, &mut self.basis)
        } else {
            0
        };
        // With `gradient_in_range`, an unsatisfied task's gradient outside its curvature's
        // range is kept from the tasks below too (derivation 4.1).
        let outside = self.gradient_in_range && pass.pull >= 1.0 && self.gradient_direction(k, free, rank);
        let kept = rank + usize::from(outside);
        if rank == 0 {
            self.pass_down(free, kept);
            return Some(kept);
        }
        // Directions used by task k (P); those left below become the new Z at the end.
        let z = self.z.columns(0, free);
        matmul(1.0, &z, &self.basis.view((0, 0), (free, rank)), 0.0, &mut self.p.columns_mut(0, rank));
        // Regularised model: Quu + lambda fu^T fu, Qux + lambda fu^T fx (Levenberg on x_{i+1}).
        let q = &self.q[k];
        self.quu_reg.copy_from(&q.uu);
        self.qux_reg.copy_from(&q.ux);
        if lambda > 0.0 {
            self.quu_reg.zip_apply(&self.fut_fu, |a, b| *a += lambda * b);
            self.qux_reg.zip_apply(&self.fut_fx, |a, b| *a += lambda * b);
        }
        let p = self.p.columns(0, rank);
        let mut quu_reg_p = self.quu_reg_p.columns_mut(0, rank);
        matmul(1.0, &self.quu_reg, &p, 0.0, &mut quu_reg_p);
        let mut hr = self.hr.view_mut((0, 0), (rank, rank));
        gemm_tr(1.0, &p, &quu_reg_p, 0.0, &mut hr);
        if mu > 0.0 {
            let scale = (0..rank).map(|j| hr[(j, j)]).sum::<f64>() / rank as f64;
            for j in 0..rank {
                hr[(j, j)] += mu * scale;
            }
        }
        // Gradient at the higher tasks' step (the task's own part with its pull), and the
        // feedback coupling, in P coordinates.
        self.grad.copy_from(&q.u);
        self.grad *= pass.pull;
        self.grad.gemv(1.0, &self.quu_reg, &self.a, 1.0);
        self.gx.copy_from(&self.qux_reg);
        // With B = 0 the product adds only zeros to Q_ux (never -0): skip it, same bits.
        if !self.b_zero {
            matmul(1.0, &self.quu_reg, &self.b, 1.0, &mut self.gx);
        }
        gemm_tr(1.0, &p, &self.grad, 0.0, &mut self.rhs.column_mut(0).rows_mut(0, rank));
        gemm_tr(1.0, &p, &self.gx, 0.0, &mut self.rhs.view_mut((0, 1), (rank, nx)));
        if !cholesky_in_place(&mut self.hr, rank) {
            return None;
        }
        cholesky_solve_wide(&self.hr, rank, &mut self.rhs, nx + 1, &mut self.solve_work);
        // d = -P y (eq. 8, feed-forward), B -= P Y (feedback), a += d.
        self.d.gemv(-1.0, &p, &self.rhs.view((0, 0), (rank, 1)).column(0), 0.0);
        matmul(-1.0, &p, &self.rhs.view((0, 1), (rank, nx)), 1.0, &mut self.b);
        self.b_zero = false;
        // Predicted change of task k along its own step (undamped model).
        self.tmp_u.copy_from(&q.u);
        self.tmp_u.gemv(1.0, &q.uu, &self.a, 1.0);
        self.stats[k].dv_linear += self.tmp_u.dot(&self.d);
        self.tmp_u.gemv(1.0, &q.uu, &self.d, 0.0);
        self.stats[k].dv_quadratic += self.d.dot(&self.tmp_u);
        self.a += &self.d;
        self.pass_down(free, kept);
        debug_assert!(nu >= free);
        Some(kept)
    }

    /// `Z <- Z W_0`, `W_0` the columns of `basis` after the first `kept` (of `free`): the
    /// directions a task leaves to the tasks below (unless a test fault keeps them all).
    fn pass_down(&mut self, free: usize, kept: usize) {
        if kept == 0 || kept >= free || !self.projects() {
            return;
        }
        let left = free - kept;
        let z = self.z.columns(0, free);
        matmul(1.0, &z, &self.basis.view((0, kept), (free, left)), 0.0, &mut self.z_next.columns_mut(0, left));
        let (z, z_next) = (&mut self.z, &mut self.z_next);
        z.columns_mut(0, left).copy_from(&z_next.columns(0, left));
    }

    /// Whether task `k`'s gradient at the higher tasks' step, `Z^T (Q_u + Q_uu a)`, has a part
    /// outside its curvature's range (the first `rank` columns of `basis`) above
    /// `GRADIENT_RANGE_TOL` of the task's gradient scale; if so, that part's direction becomes column `rank` of
    /// `basis` (a Householder reflection of the null columns, which stay orthonormal and span
    /// the rest), for the tasks below to leave alone. Derivation 4.1.
    fn gradient_direction(&mut self, k: usize, free: usize, rank: usize) -> bool {
        let q = &self.q[k];
        self.grad.copy_from(&q.u);
        self.grad.gemv(1.0, &q.uu, &self.a, 1.0);
        let z = self.z.columns(0, free);
        let mut gz = self.hv.rows_mut(0, free);
        gz.gemv_tr(1.0, &z, &self.grad, 0.0);
        let total = gz.norm();
        // Relative to the largest gradient the task showed at this or a later step (as the rank
        // threshold, `step`): where later steps correct the task, its gradient is round-off.
        self.grad_scale[k] = self.grad_scale[k].max(total);
        if rank >= free {
            return false;
        }
        let m = free - rank;
        let null = self.basis.view((0, rank), (free, m));
        let mut c = self.zv.rows_mut(0, m);
        c.gemv_tr(1.0, &null, &gz, 0.0);
        let outside = c.norm();
        if !(outside > GRADIENT_RANGE_TOL * self.grad_scale[k]) {
            return false;
        }
        let mut null = self.basis.view_mut((0, rank), (free, m));
        reflect_onto_first(&mut null, &mut c, outside, &mut self.tmp_u.rows_mut(0, free));
        true
    }
}

/// The control furthest out of its box `lo <= a <= hi` (beyond round-off), among those not
/// clamped yet, and the bound it crossed.
fn worst_violation(a: &DVector<f64>, lo: &DVector<f64>, hi: &DVector<f64>, clamped: &[bool]) -> Option<(usize, f64)> {
    let mut worst = None;
    let mut excess = 0.0;
    for j in (0..a.len()).filter(|&j| !clamped[j]) {
        let tol = 1e-12 * (hi[j] - lo[j]).max(1.0);
        let (e, bound) = if a[j] > hi[j] + tol {
            (a[j] - hi[j], hi[j])
        } else if a[j] < lo[j] - tol {
            (lo[j] - a[j], lo[j])
        } else {
            continue;
        };
        if e > excess {
            excess = e;
            worst = Some((j, bound));
        }
    }
    worst
}

/// A task's gradient outside its curvature's range counts when above this fraction of the
/// largest gradient the task showed at this or a later step (below it: round-off).
const GRADIENT_RANGE_TOL: f64 = 1e-6;

/// Relative threshold of the factorisation of a final Hessian: what remains is round-off.
const FACTOR_TOL: f64 = 1e-13;

/// `h ~ L L^T` by pivoted Cholesky (remaining pivots below `threshold` dropped); writes `L`
/// into the first columns of `l` (`work` is scratch of `h`'s size) and returns its rank, or
/// `None` for a zero matrix or one too large for the fixed permutation buffer.
fn psd_factor(h: &DMatrix<f64>, threshold: f64, work: &mut DMatrix<f64>, l: &mut DMatrix<f64>) -> Option<usize> {
    let n = h.nrows();
    work.copy_from(h);
    let mut perm: [usize; 64] = [0; 64];
    if n > perm.len() || !(threshold > 0.0) {
        return None;
    }
    for (i, p) in perm.iter_mut().enumerate().take(n) {
        *p = i;
    }
    l.fill(0.0);
    let mut rank = 0;
    while rank < n {
        let p =
            (rank..n).max_by(|&a, &b| work[(perm[a], perm[a])].total_cmp(&work[(perm[b], perm[b])])).unwrap_or(rank);
        let d = work[(perm[p], perm[p])];
        if !(d > threshold) {
            break;
        }
        perm.swap(rank, p);
        let pr = perm[rank];
        let s = d.sqrt();
        for j in rank..n {
            l[(perm[j], rank)] = work[(perm[j], pr)] / s;
        }
        for a in rank + 1..n {
            for b in rank + 1..n {
                let (ia, ib) = (perm[a], perm[b]);
                work[(ia, ib)] -= l[(ia, rank)] * l[(ib, rank)];
            }
        }
        rank += 1;
    }
    Some(rank)
}

/// The value update of a factored task: `L <- (fx + fu B)^T L = M + B^T G`, and `V_x` by the
/// general formula written with the factors (`Q_ux^T a = M G^T a`, `Q_uu a = G G^T a`).
#[allow(clippy::too_many_arguments)]
fn factored_value_update(
    q: &Quadratic,
    a: &DVector<f64>,
    vx: &mut DVector<f64>,
    l: &mut DMatrix<f64>,
    r: usize,
    sc: &mut Scratch,
    m: &DMatrix<f64>,
    g: &DMatrix<f64>,
    ga: &mut DVector<f64>,
) {
    let (m, g) = (m.columns(0, r), g.columns(0, r));
    let mut ga = ga.rows_mut(0, r);
    gemm_tr(1.0, &g, a, 0.0, &mut ga);
    vx.copy_from(&q.x);
    vx.gemv(1.0, &m, &ga, 1.0);
    sc.tmp_u.copy_from(&q.u);
    sc.tmp_u.gemv(1.0, &g, &ga, 1.0);
    vx.gemv(1.0, &sc.bt, &sc.tmp_u, 1.0);
    let mut l = l.columns_mut(0, r);
    l.copy_from(&m);
    matmul(1.0, &sc.bt, &g, 1.0, &mut l);
}
