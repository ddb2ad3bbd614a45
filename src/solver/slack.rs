//! Tolerance slack (`Settings::use_slack`, `docs/hddp-derivation.md` section 6.4): a task within
//! its tolerance leaves the tasks below the slack the cascade (3) gives them. Its final target
//! moves from zero residual onto its tolerance, in the direction where the next task gains
//! most to first order; the tasks below then see the higher task's constraint where the
//! cascade puts it (the lexicographic optimum with tolerances), instead of a quarter of the
//! tolerance deep inside it.
//!
//! For a satisfied final least-squares task `j` (`phi_N = |r_j|^2`) and the next final
//! least-squares task `k` below it, the multipliers of `k`'s stationarity on the constraints
//! above it (`r_i = 0`, `i < k`, Jacobians stacked in `A`) solve `A A^T mu = -A g_k` (`g_k` the
//! final gradient of task `k`). Moving the target of `r_j` to `rho` changes task `k`'s optimum
//! by `-mu_j^T rho` (envelope theorem), so the best target on the tolerance is
//! `rho_j = sqrt(LEVEL tol_abs) mu_j / |mu_j|`, and task `j`'s final gradient becomes
//! `2 J_j^T (r_j - rho_j)` (its Gauss-Newton Hessian unchanged).

use super::linalg::{ridged_solve, transpose_into};
use crate::error::Result;
use crate::tasks::{is_final_square, Quadratic, Task};
use nalgebra::{DMatrix, DVector};

/// Fraction of the tolerance a shifted task aims at: the margin absorbs the second-order drift
/// of the lower tasks' steps, which the line search would otherwise reject against the bound.
pub(crate) const LEVEL: f64 = 0.99;

/// Buffers of the target shifts of one problem, and which tasks shift in this linearization.
pub(crate) struct Slack {
    /// The final least-squares tasks, in priority order.
    squares: Vec<usize>,
    residuals: Vec<DVector<f64>>,
    jacobians: Vec<DMatrix<f64>>,
    /// `A^T`, nx x m.
    at: DMatrix<f64>,
    gram: DMatrix<f64>,
    rhs: DMatrix<f64>,
    shifted: DVector<f64>,
    /// Per task: whether its target shifts (set by the solver before each linearization).
    pub(crate) shift: Vec<bool>,
    /// The tolerance the targets shift onto (`Settings::tol_abs`).
    tol: f64,
}

impl Slack {
    pub(crate) fn new(tasks: &[Box<dyn Task>], nx: usize, tol: f64) -> Self {
        let squares: Vec<usize> = (0..tasks.len()).filter(|&k| is_final_square(tasks[k].as_ref())).collect();
        let m: usize = squares.iter().map(|&k| tasks[k].final_residual_len()).sum();
        let longest = squares.iter().map(|&k| tasks[k].final_residual_len()).max().unwrap_or(0);
        Slack {
            residuals: tasks.iter().map(|t| DVector::zeros(t.final_residual_len())).collect(),
            jacobians: tasks.iter().map(|t| DMatrix::zeros(t.final_residual_len(), nx)).collect(),
            squares,
            at: DMatrix::zeros(nx, m),
            gram: DMatrix::zeros(m, m),
            rhs: DMatrix::zeros(m, 1),
            shifted: DVector::zeros(longest),
            shift: vec![false; tasks.len()],
            tol,
        }
    }

    /// The next final least-squares task below `j`, if any.
    pub(crate) fn next_below(&self, j: usize) -> Option<usize> {
        self.squares.iter().copied().find(|&k| k > j)
    }

    /// Whether `j` is a final least-squares task (one that can shift).
    pub(crate) fn is_square(&self, j: usize) -> bool {
        self.squares.contains(&j)
    }

    /// Moves the final gradient of every shifting task of `final_` to its target on the
    /// tolerance (see the module docs), at the final state `x_n`.
    pub(crate) fn apply(&mut self, tasks: &mut [Box<dyn Task>], x_n: &[f64], final_: &mut [Quadratic]) -> Result<()> {
        if !self.shift.iter().any(|&s| s) {
            return Ok(());
        }
        for &k in &self.squares {
            tasks[k].final_residual(x_n, &mut self.residuals[k], &mut self.jacobians[k])?;
        }
        for p in 0..self.squares.len() {
            let j = self.squares[p];
            let Some(&k) = self.squares.get(p + 1).filter(|_| self.shift[j]) else {
                continue;
            };
            // A: every least-squares task above k; mu = -(A A^T + ridge)^-1 A g_k.
            let (mut m, mut at_j) = (0, 0);
            for &i in &self.squares[..=p] {
                if i == j {
                    at_j = m;
                }
                m = transpose_into(&self.jacobians[i], &mut self.at, m);
            }
            let at = self.at.columns(0, m);
            self.gram.view_mut((0, 0), (m, m)).gemm_tr(1.0, &at, &at, 0.0);
            self.rhs.view_mut((0, 0), (m, 1)).column_mut(0).gemv_tr(-1.0, &at, &final_[k].x, 0.0);
            if !ridged_solve(&mut self.gram, m, &mut self.rhs) {
                continue;
            }
            let l = self.residuals[j].len();
            let mu = self.rhs.view((at_j, 0), (l, 1));
            let norm = mu.norm();
            if !(norm > 0.0 && norm.is_finite()) {
                continue;
            }
            // g_j = 2 J_j^T (r_j - rho_j), rho_j = sqrt(LEVEL tol) mu_j / |mu_j|.
            let radius = (LEVEL * self.tol).sqrt() / norm;
            let mut shifted = self.shifted.rows_mut(0, l);
            shifted.copy_from(&self.residuals[j]);
            shifted.axpy(-radius, &mu.column(0), 1.0);
            final_[j].x.gemv_tr(2.0, &self.jacobians[j], &shifted, 0.0);
        }
        Ok(())
    }
}
