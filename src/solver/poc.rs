//! Dense prioritized optimal control (POC, Del Prete et al. 2014), the method HDDP improves on:
//! every iteration condenses the linearised horizon into one quadratic model per task in the
//! stacked control variation `dU` (`mN` unknowns, states eliminated through the dynamics) and
//! solves the cascade of least-squares problems with null-space projections over the whole
//! horizon at once. Cost `O((mN)^3)` per iteration against HDDP's `O(N K m^3)` (section III.C).
//! It shares the outer loop of HDDP; its policy is open loop (no feedback gains). Unlike
//! HDDP's, its iterations allocate: its large dense products go through nalgebra's `gemm`
//! (matrixmultiply, which allocates packing buffers per call but is cache-blocked), which is
//! what matrices of `(mN)^2` entries need, and costs nothing next to their `O((mN)^3)` work.

use super::backward::{sealed, BackwardOutcome, TaskPass, TaskStats};
use super::linalg::{cholesky_in_place, cholesky_solve, range_basis, RangeWorkspace};
use super::linearize::Linearization;
use super::settings::Settings;
use super::trajectory::Policy;
use crate::dynamics::DiscreteDynamics;
use crate::error::Result;
use crate::problem::Problem;
use nalgebra::{DMatrix, DVector};

/// Largest memory the dense matrices may take, GiB.
pub const MAX_MEMORY_GIB: f64 = 8.0;

/// Dense POC's "backward pass": the horizon condensed into one model per task in the stacked
/// controls, and the dense lexicographic cascade on it; the pass a [`super::DensePoc`] runs.
pub struct DenseCascade {
    nu: usize,
    horizon: usize,
    /// `S_i = d x_i / d U` for i = 0..=N.
    sensitivity: Vec<DMatrix<f64>>,
    hessians: Vec<DMatrix<f64>>,
    gradients: Vec<DVector<f64>>,
    a: DVector<f64>,
    z: DMatrix<f64>,
    z_next: DMatrix<f64>,
    hz: DMatrix<f64>,
    h_proj: DMatrix<f64>,
    basis: DMatrix<f64>,
    range: RangeWorkspace,
    p: DMatrix<f64>,
    hp: DMatrix<f64>,
    hr: DMatrix<f64>,
    rhs: DMatrix<f64>,
    grad: DVector<f64>,
    d: DVector<f64>,
    tmp: DVector<f64>,
    lxx_s: DMatrix<f64>,
    stats: Vec<TaskStats>,
}

impl DenseCascade {
    fn new(tasks: usize, nx: usize, nu: usize, horizon: usize) -> Self {
        let m = nu * horizon;
        DenseCascade {
            nu,
            horizon,
            sensitivity: vec![DMatrix::zeros(nx, m); horizon + 1],
            hessians: vec![DMatrix::zeros(m, m); tasks],
            gradients: vec![DVector::zeros(m); tasks],
            a: DVector::zeros(m),
            z: DMatrix::zeros(m, m),
            z_next: DMatrix::zeros(m, m),
            hz: DMatrix::zeros(m, m),
            h_proj: DMatrix::zeros(m, m),
            basis: DMatrix::zeros(m, m),
            range: RangeWorkspace::new(m),
            p: DMatrix::zeros(m, m),
            hp: DMatrix::zeros(m, m),
            hr: DMatrix::zeros(m, m),
            rhs: DMatrix::zeros(m, 1),
            grad: DVector::zeros(m),
            d: DVector::zeros(m),
            tmp: DVector::zeros(m),
            lxx_s: DMatrix::zeros(nx, m),
            stats: vec![TaskStats::default(); tasks],
        }
    }

    /// `S_{i+1} = fx_i S_i + fu_i E_i`, and every task's gradient and Hessian in `dU`.
    fn condense(&mut self, lin: &Linearization) {
        let (nu, n) = (self.nu, self.horizon);
        self.sensitivity[0].fill(0.0);
        for i in 0..n {
            let (head, tail) = self.sensitivity.split_at_mut(i + 1);
            let next = &mut tail[0];
            // Only the columns of u_0..u_{i-1} are non-zero in S_i.
            next.fill(0.0);
            next.columns_mut(0, i * nu).gemm(1.0, &lin.fx[i], &head[i].columns(0, i * nu), 0.0);
            next.columns_mut(i * nu, nu).copy_from(&lin.fu[i]);
        }
        for k in 0..self.hessians.len() {
            let (h, g) = (&mut self.hessians[k], &mut self.gradients[k]);
            h.fill(0.0);
            g.fill(0.0);
            let s_n = &self.sensitivity[n];
            let fin = &lin.final_[k];
            g.gemv_tr(1.0, s_n, &fin.x, 1.0);
            self.lxx_s.gemm(1.0, &fin.xx, s_n, 0.0);
            h.gemm_tr(1.0, s_n, &self.lxx_s, 1.0);
            if let Some(running) = &lin.running[k] {
                for (i, l) in running.iter().enumerate() {
                    let cols = i * nu; // columns of S_i that can be non-zero
                    let s_i = self.sensitivity[i].columns(0, cols);
                    g.rows_mut(0, cols).gemv_tr(1.0, &s_i, &l.x, 1.0);
                    g.rows_mut(i * nu, nu).axpy(1.0, &l.u, 1.0);
                    if cols > 0 && l.xx.iter().any(|v| *v != 0.0) {
                        let mut lxx_s = self.lxx_s.columns_mut(0, cols);
                        lxx_s.gemm(1.0, &l.xx, &s_i, 0.0);
                        h.view_mut((0, 0), (cols, cols)).gemm_tr(1.0, &s_i, &self.lxx_s.columns(0, cols), 1.0);
                    }
                    if cols > 0 && l.ux.iter().any(|v| *v != 0.0) {
                        // E_i^T lux S_i and its transpose.
                        let mut block = h.view_mut((i * nu, 0), (nu, cols));
                        block.gemm(1.0, &l.ux, &s_i, 1.0);
                        let mut block_t = h.view_mut((0, i * nu), (cols, nu));
                        block_t.gemm_tr(1.0, &s_i, &l.ux.transpose(), 1.0); // rare: state-control coupled costs
                    }
                    let mut luu = h.view_mut((i * nu, i * nu), (nu, nu));
                    luu += &l.uu;
                }
            }
        }
    }
}

#[allow(private_interfaces)] // see backward::sealed
impl sealed::Pass for DenseCascade {
    /// Fails if the dense matrices would need more than [`MAX_MEMORY_GIB`].
    fn for_problem<D: DiscreteDynamics>(problem: &Problem<D>) -> Result<Self> {
        if problem.control_bounds().is_some() {
            return Err(crate::Error::invalid(
                "control bounds",
                "dense POC does not take control bounds; solve a bounded problem with HDDP (solver = \"hddp\"; with one task it is iLQR with a box-constrained step)",
            ));
        }
        let (nu, horizon, tasks) = (problem.dynamics().nu(), problem.horizon(), problem.num_tasks());
        let gib = memory_gib(nu, horizon, tasks);
        if gib > MAX_MEMORY_GIB {
            return Err(crate::Error::invalid(
                "dense POC problem",
                format!("{nu} controls over N = {horizon} need about {gib:.0} GiB (limit {MAX_MEMORY_GIB} GiB); shorten the horizon or use HDDP"),
            ));
        }
        Ok(DenseCascade::new(tasks, problem.dynamics().nx(), nu, horizon))
    }

    fn run(
        &mut self,
        lin: &Linearization,
        reg: &[TaskPass],
        settings: &Settings,
        policy: &mut Policy,
    ) -> Result<BackwardOutcome> {
        self.condense(lin);
        let (nu, n) = (self.nu, self.horizon);
        let m = nu * n;
        self.a.fill(0.0);
        self.z.fill_with_identity();
        let mut free = m;
        for k in 0..self.hessians.len() {
            self.stats[k] = TaskStats::default();
            self.d.fill(0.0);
            let h = &self.hessians[k];
            let threshold = settings.rank_tol * h.trace().max(0.0);
            let rank = if free > 0 && threshold > 0.0 {
                let z = self.z.columns(0, free);
                self.hz.columns_mut(0, free).gemm(1.0, h, &z, 0.0);
                self.h_proj.view_mut((0, 0), (free, free)).gemm_tr(1.0, &z, &self.hz.columns(0, free), 0.0);
                range_basis(&self.h_proj, free, threshold, &mut self.range, &mut self.basis)
            } else {
                0
            };
            if rank > 0 {
                let z = self.z.columns(0, free);
                self.p.columns_mut(0, rank).gemm(1.0, &z, &self.basis.view((0, 0), (free, rank)), 0.0);
                if rank < free {
                    self.z_next.columns_mut(0, free - rank).gemm(
                        1.0,
                        &z,
                        &self.basis.view((0, rank), (free, free - rank)),
                        0.0,
                    );
                }
                let p = self.p.columns(0, rank);
                self.hp.columns_mut(0, rank).gemm(1.0, h, &p, 0.0);
                let mut hr = self.hr.view_mut((0, 0), (rank, rank));
                hr.gemm_tr(1.0, &p, &self.hp.columns(0, rank), 0.0);
                // Levenberg on dU and damping, both relative to the task's curvature.
                let scale = (0..rank).map(|j| hr[(j, j)]).sum::<f64>() / rank as f64;
                let shift = (reg[k].lambda + reg[k].mu) * scale;
                for j in 0..rank {
                    hr[(j, j)] += shift;
                }
                self.grad.copy_from(&self.gradients[k]);
                self.grad *= reg[k].pull;
                self.grad.gemv(1.0, h, &self.a, 1.0);
                self.rhs.view_mut((0, 0), (rank, 1)).column_mut(0).gemv_tr(1.0, &p, &self.grad, 0.0);
                if !cholesky_in_place(&mut self.hr, rank) {
                    return Ok(BackwardOutcome::NotPositive { task: k, step: 0 });
                }
                cholesky_solve(&self.hr, rank, &mut self.rhs, 1);
                self.d.gemv(-1.0, &p, &self.rhs.view((0, 0), (rank, 1)).column(0), 0.0);
                // Predicted change along d (undamped model): linear (g + H a)^T d, quadratic d^T H d.
                self.stats[k].dv_linear = self.grad.dot(&self.d);
                self.tmp.gemv(1.0, h, &self.d, 0.0);
                self.stats[k].dv_quadratic = self.d.dot(&self.tmp);
                self.stats[k].max_rank = rank;
                self.a += &self.d;
                if rank < free {
                    let (z, z_next) = (&mut self.z, &mut self.z_next);
                    z.columns_mut(0, free - rank).copy_from(&z_next.columns(0, free - rank));
                }
                free -= rank;
            }
            for i in 0..n {
                policy.feedforward[k][i].copy_from(&self.d.rows(i * nu, nu));
            }
        }
        for g in &mut policy.gains {
            g.fill(0.0);
        }
        Ok(BackwardOutcome::Solved)
    }

    fn stats(&self) -> &[TaskStats] {
        &self.stats
    }
}

/// Memory of the dense matrices of a problem with `nu` controls, horizon `horizon` and `tasks`
/// tasks, GiB: one `(nu N)^2` matrix per task and eight more (the cascade's workspaces).
pub fn memory_gib(nu: usize, horizon: usize, tasks: usize) -> f64 {
    let m = (nu * horizon) as f64;
    8.0 * m * m * (tasks + 8) as f64 / f64::from(1u32 << 30)
}
