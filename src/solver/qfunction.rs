//! The Q-function algebra shared by the backward passes: the quadratic model (7) of a task at
//! one step from its value function at the next, and the value update (9)-(10) under an affine
//! policy `du = a + B dx`. The second-order dynamics terms of (7) are dropped, as in iLQR.
//! Derivation: `docs/hddp-derivation.md`, sections 1 and 3.

use super::linalg::matmul;
use crate::tasks::Quadratic;
use nalgebra::{DMatrix, DVector};

/// Scratch of [`q_terms`] and [`value_update`]: transposes formed once per step (so that every
/// product runs through nalgebra's blocked `gemm`, not column-wise `gemm_tr`) and temporaries.
#[derive(Clone, Debug)]
pub(crate) struct Scratch {
    pub(crate) fxt: DMatrix<f64>,
    pub(crate) fut: DMatrix<f64>,
    pub(crate) bt: DMatrix<f64>,
    vxx_fx: DMatrix<f64>,
    vxx_fu: DMatrix<f64>,
    pub(crate) tmp_u: DVector<f64>,
    quu_b: DMatrix<f64>,
    tmp_xx: DMatrix<f64>,
}

impl Scratch {
    pub(crate) fn new(nx: usize, nu: usize) -> Self {
        Scratch {
            fxt: DMatrix::zeros(nx, nx),
            fut: DMatrix::zeros(nu, nx),
            bt: DMatrix::zeros(nx, nu),
            vxx_fx: DMatrix::zeros(nx, nx),
            vxx_fu: DMatrix::zeros(nx, nu),
            tmp_u: DVector::zeros(nu),
            quu_b: DMatrix::zeros(nu, nx),
            tmp_xx: DMatrix::zeros(nx, nx),
        }
    }

    /// `fu^T` of this step.
    pub(crate) fn fut_view(&self) -> &DMatrix<f64> {
        &self.fut
    }

    /// Where to write `B^T` before [`value_update`].
    pub(crate) fn bt_mut(&mut self) -> &mut DMatrix<f64> {
        &mut self.bt
    }

    /// Loads the transposes of this step's `fx` and `fu`.
    pub(crate) fn load(&mut self, fx: &DMatrix<f64>, fu: &DMatrix<f64>) {
        fx.transpose_to(&mut self.fxt);
        fu.transpose_to(&mut self.fut);
    }
}

/// The quadratic model (7) of a task at one step, from its value function `(vx, vxx)` at the
/// next step and its running cost model (second-order dynamics terms neglected, as iLQR).
/// `sc` must hold this step's transposes ([`Scratch::load`]).
pub(crate) fn q_terms(
    q: &mut Quadratic,
    vx: &DVector<f64>,
    vxx: &DMatrix<f64>,
    fx: &DMatrix<f64>,
    fu: &DMatrix<f64>,
    running: Option<&Quadratic>,
    sc: &mut Scratch,
) {
    matmul(1.0, vxx, fx, 0.0, &mut sc.vxx_fx);
    matmul(1.0, vxx, fu, 0.0, &mut sc.vxx_fu);
    q.x.gemv(1.0, &sc.fxt, vx, 0.0);
    q.u.gemv(1.0, &sc.fut, vx, 0.0);
    matmul(1.0, &sc.fxt, &sc.vxx_fx, 0.0, &mut q.xx);
    matmul(1.0, &sc.fut, &sc.vxx_fu, 0.0, &mut q.uu);
    matmul(1.0, &sc.fut, &sc.vxx_fx, 0.0, &mut q.ux);
    if let Some(l) = running {
        q.x += &l.x;
        q.u += &l.u;
        q.xx += &l.xx;
        q.uu += &l.uu;
        q.ux += &l.ux;
    }
}

/// The scale `s = tr(V_xx) / n` that makes the Levenberg parameter dimensionless.
pub(crate) fn levenberg_scale(vxx: &DMatrix<f64>) -> f64 {
    vxx.trace().max(0.0) / vxx.nrows() as f64
}

/// `V_x`, `V_xx` of one task for the policy `du = a + B dx` (eqs. 9-10, with the Q of eq. 12).
/// `sc.bt` must hold `B^T`.
pub(crate) fn value_update(
    q: &Quadratic,
    a: &DVector<f64>,
    b: &DMatrix<f64>,
    vx: &mut DVector<f64>,
    vxx: &mut DMatrix<f64>,
    sc: &mut Scratch,
) {
    // V_x = Q_x + Q_ux^T a + B^T (Q_u + Q_uu a)
    vx.copy_from(&q.x);
    vx.gemv_tr(1.0, &q.ux, a, 1.0);
    sc.tmp_u.copy_from(&q.u);
    sc.tmp_u.gemv(1.0, &q.uu, a, 1.0);
    vx.gemv(1.0, &sc.bt, &sc.tmp_u, 1.0);
    // V_xx = Q_xx + B^T Q_uu B + T + T^T with T = B^T Q_ux, symmetrised against round-off.
    vxx.copy_from(&q.xx);
    matmul(1.0, &q.uu, b, 0.0, &mut sc.quu_b);
    matmul(1.0, &sc.bt, &sc.quu_b, 1.0, vxx);
    matmul(1.0, &sc.bt, &q.ux, 0.0, &mut sc.tmp_xx);
    // On the column-major slices: (r, c) is r + c n.
    let n = vxx.nrows();
    let (v, t) = (vxx.as_mut_slice(), sc.tmp_xx.as_slice());
    for c in 0..n {
        for r in c..n {
            let (rc, cr) = (r + c * n, c + r * n);
            let m = 0.5 * (v[rc] + v[cr]) + t[rc] + t[cr];
            v[rc] = m;
            v[cr] = m;
        }
    }
}
