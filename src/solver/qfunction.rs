//! The Q-function algebra shared by the backward passes: the quadratic model (7) of a task at
//! one step from its value function at the next, and the value update (9)-(10) under an affine
//! policy `du = a + B dx`. The second-order dynamics terms of (7) are dropped, as in iLQR.
//! Derivation: `docs/hddp-derivation.md`, sections 1 and 3.
//!
//! With semi-implicit Euler dynamics ([`DiscreteDynamics::semi_implicit_euler_dt`]) the
//! Jacobians are `fx = P + c L` and `fu = c F`, where `L = dv'/dx` and `F = dv'/du` are the
//! rows of the next velocity, `c = [dt I; I]` and `P = [[I, 0], [0, 0]]` (`x = (q, v)`,
//! `q' = q + dt v'`). The products of (7) then run over the `n = nx / 2` rows of `v'`: with
//! `Vc = V c` and `W = c^T V c`, `Q_xx = P^T V P + P^T Vc L + (P^T Vc L)^T + L^T W L`,
//! `Q_ux = F^T (W L + [Vc_q^T, 0])` and `Q_uu = F^T W F` (`Vc_q`: the first `n` rows of `Vc`),
//! 16k instead of 35k multiply-adds per task and step on CoMan (derivation section 3.1).
//!
//! [`DiscreteDynamics::semi_implicit_euler_dt`]: crate::dynamics::DiscreteDynamics::semi_implicit_euler_dt

use super::linalg::matmul;
use crate::tasks::Quadratic;
use nalgebra::{DMatrix, DVector};

/// Scratch of [`q_terms`] and [`value_update`]: transposes formed once per step (so that every
/// product runs over contiguous columns) and temporaries.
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
    /// This step's `dt` when its Jacobians have the semi-implicit Euler structure (set by
    /// [`Scratch::load`]), and that structure's buffers: `L^T` (nx x n), `F^T` (nu x n),
    /// `c^T vx` (n), `Vc` (nx x n), `W` (n x n), `W L` (n x nx), `Vc_q L` (n x nx), `W F`
    /// (n x nu).
    euler: Option<f64>,
    lt: DMatrix<f64>,
    ft: DMatrix<f64>,
    cv: DVector<f64>,
    vc: DMatrix<f64>,
    w: DMatrix<f64>,
    wl: DMatrix<f64>,
    vcl: DMatrix<f64>,
    wf: DMatrix<f64>,
}

impl Scratch {
    pub(crate) fn new(nx: usize, nu: usize) -> Self {
        let n = nx / 2;
        Scratch {
            fxt: DMatrix::zeros(nx, nx),
            fut: DMatrix::zeros(nu, nx),
            bt: DMatrix::zeros(nx, nu),
            vxx_fx: DMatrix::zeros(nx, nx),
            vxx_fu: DMatrix::zeros(nx, nu),
            tmp_u: DVector::zeros(nu),
            quu_b: DMatrix::zeros(nu, nx),
            tmp_xx: DMatrix::zeros(nx, nx),
            euler: None,
            lt: DMatrix::zeros(nx, n),
            ft: DMatrix::zeros(nu, n),
            cv: DVector::zeros(n),
            vc: DMatrix::zeros(nx, n),
            w: DMatrix::zeros(n, n),
            wl: DMatrix::zeros(n, nx),
            vcl: DMatrix::zeros(n, nx),
            wf: DMatrix::zeros(n, nu),
        }
    }

    /// Where to write `B^T` before [`value_update`].
    pub(crate) fn bt_mut(&mut self) -> &mut DMatrix<f64> {
        &mut self.bt
    }

    /// Loads the transposes of this step's `fx` and `fu`; with `euler = Some(dt)` (Jacobians of
    /// the semi-implicit Euler structure, the state dimension even) the products of this step
    /// use that structure.
    pub(crate) fn load(&mut self, fx: &DMatrix<f64>, fu: &DMatrix<f64>, euler: Option<f64>) {
        fx.transpose_to(&mut self.fxt);
        fu.transpose_to(&mut self.fut);
        self.euler = euler;
        if euler.is_some() {
            let n = self.lt.ncols();
            fx.rows(n, n).transpose_to(&mut self.lt);
            fu.rows(n, n).transpose_to(&mut self.ft);
        }
    }

    /// `fu^T fu` and `fu^T fx`, the Levenberg terms of a step's model (`lambda` on `x_{i+1}`).
    pub(crate) fn levenberg_products(
        &self,
        fx: &DMatrix<f64>,
        fu: &DMatrix<f64>,
        fut_fu: &mut DMatrix<f64>,
        fut_fx: &mut DMatrix<f64>,
    ) {
        let Some(dt) = self.euler else {
            matmul(1.0, &self.fut, fu, 0.0, fut_fu);
            matmul(1.0, &self.fut, fx, 0.0, fut_fx);
            return;
        };
        // c^T c = (1 + dt^2) I and c^T P = [dt I, 0].
        let n = self.lt.ncols();
        let s = 1.0 + dt * dt;
        matmul(s, &self.ft, &fu.rows(n, n), 0.0, fut_fu);
        matmul(s, &self.ft, &fx.rows(n, n), 0.0, fut_fx);
        let mut head = fut_fx.columns_mut(0, n);
        head.zip_apply(&self.ft, |a, b| *a += dt * b);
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
    if let Some(dt) = sc.euler {
        euler_q_terms(q, vx, vxx, fx, fu, dt, sc);
    } else {
        dense_q_terms(q, vx, vxx, fx, fu, sc);
    }
    if let Some(l) = running {
        q.x += &l.x;
        q.u += &l.u;
        q.xx += &l.xx;
        q.uu += &l.uu;
        q.ux += &l.ux;
    }
}

/// [`q_terms`] from the dense Jacobians.
fn dense_q_terms(
    q: &mut Quadratic,
    vx: &DVector<f64>,
    vxx: &DMatrix<f64>,
    fx: &DMatrix<f64>,
    fu: &DMatrix<f64>,
    sc: &mut Scratch,
) {
    matmul(1.0, vxx, fx, 0.0, &mut sc.vxx_fx);
    matmul(1.0, vxx, fu, 0.0, &mut sc.vxx_fu);
    q.x.gemv(1.0, &sc.fxt, vx, 0.0);
    q.u.gemv(1.0, &sc.fut, vx, 0.0);
    matmul(1.0, &sc.fxt, &sc.vxx_fx, 0.0, &mut q.xx);
    matmul(1.0, &sc.fut, &sc.vxx_fu, 0.0, &mut q.uu);
    matmul(1.0, &sc.fut, &sc.vxx_fx, 0.0, &mut q.ux);
}

/// [`q_terms`] from the semi-implicit Euler blocks `L`, `F` of `fx`, `fu` (module docs): the
/// rows of `q'` are never read. With `R = W L + [Vc_q^T, 0]`, `Q_xx = L^T R` plus `Vc_q L` on
/// the first `n` rows and `V_qq` on the first block, and `Q_ux = F^T R`.
fn euler_q_terms(
    q: &mut Quadratic,
    vx: &DVector<f64>,
    vxx: &DMatrix<f64>,
    fx: &DMatrix<f64>,
    fu: &DMatrix<f64>,
    dt: f64,
    sc: &mut Scratch,
) {
    let n = sc.w.nrows();
    let (l, f) = (fx.rows(n, n), fu.rows(n, n));
    // c^T vx, Vc = V c and W = c^T Vc, column by column.
    let (vq, vv) = vx.as_slice().split_at(n);
    for ((c, &a), &b) in sc.cv.iter_mut().zip(vq).zip(vv) {
        *c = dt * a + b;
    }
    for c in 0..n {
        let (vq_c, vv_c) = (vxx.column(c), vxx.column(n + c));
        let vc_c = sc.vc.column_mut(c).data.into_slice_mut();
        for ((out, &a), &b) in vc_c.iter_mut().zip(vq_c.as_slice()).zip(vv_c.as_slice()) {
            *out = dt * a + b;
        }
        let (top, bottom) = vc_c.split_at(n);
        for ((out, &a), &b) in sc.w.column_mut(c).iter_mut().zip(top.iter()).zip(bottom.iter()) {
            *out = dt * a + b;
        }
    }
    // Q_x = P^T vx + L^T c^T vx, Q_u = F^T c^T vx.
    q.x.gemv(1.0, &sc.lt, &sc.cv, 0.0);
    for (out, &a) in q.x.iter_mut().zip(vq) {
        *out += a;
    }
    q.u.gemv(1.0, &sc.ft, &sc.cv, 0.0);
    // R = W L + [Vc_q^T, 0] (in `wl`), then Q_xx, Q_ux.
    matmul(1.0, &sc.w, &l, 0.0, &mut sc.wl);
    for c in 0..n {
        for r in 0..n {
            sc.wl[(r, c)] += sc.vc[(c, r)];
        }
    }
    matmul(1.0, &sc.lt, &sc.wl, 0.0, &mut q.xx);
    matmul(1.0, &sc.ft, &sc.wl, 0.0, &mut q.ux);
    matmul(1.0, &sc.vc.rows(0, n), &l, 0.0, &mut sc.vcl);
    for c in 0..2 * n {
        let head = &mut q.xx.column_mut(c).data.into_slice_mut()[..n];
        for (out, &a) in head.iter_mut().zip(sc.vcl.column(c).as_slice()) {
            *out += a;
        }
        if c < n {
            for (out, &a) in head.iter_mut().zip(&vxx.column(c).as_slice()[..n]) {
                *out += a;
            }
        }
    }
    // Q_uu = F^T W F.
    matmul(1.0, &sc.w, &f, 0.0, &mut sc.wf);
    matmul(1.0, &sc.ft, &sc.wf, 0.0, &mut q.uu);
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

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    /// Jacobians of the semi-implicit Euler structure (random `L`, `F`), a random symmetric
    /// `V_xx` and gradient.
    fn euler_case(n: usize, nu: usize, dt: f64, seed: u64) -> (DMatrix<f64>, DMatrix<f64>, DVector<f64>, DMatrix<f64>) {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let mut rnd = move || rng.random_range(-0.5..0.5);
        let l = DMatrix::from_fn(n, 2 * n, |_, _| rnd());
        let f = DMatrix::from_fn(n, nu, |_, _| rnd());
        let mut fx = DMatrix::zeros(2 * n, 2 * n);
        let mut fu = DMatrix::zeros(2 * n, nu);
        // fx = [[I, 0], [0, 0]] + [dt I; I] L, fu = [dt I; I] F.
        fx.rows_mut(n, n).copy_from(&l);
        fx.rows_mut(0, n).copy_from(&(&l * dt));
        for j in 0..n {
            fx[(j, j)] += 1.0;
        }
        fu.rows_mut(n, n).copy_from(&f);
        fu.rows_mut(0, n).copy_from(&(&f * dt));
        let a = DMatrix::from_fn(2 * n, 2 * n, |_, _| rnd());
        let vxx = &a * a.transpose();
        let vx = DVector::from_fn(2 * n, |_, _| rnd());
        (fx, fu, vx, vxx)
    }

    #[test]
    fn euler_q_terms_equal_the_dense_products() {
        for (n, nu, dt, seed) in [(11, 11, 5e-3, 1), (3, 2, 0.1, 2), (4, 6, 1.0, 3)] {
            let (fx, fu, vx, vxx) = euler_case(n, nu, dt, seed);
            let (mut dense, mut euler) = (Quadratic::zeros(2 * n, nu), Quadratic::zeros(2 * n, nu));
            let mut sc = Scratch::new(2 * n, nu);
            sc.load(&fx, &fu, None);
            q_terms(&mut dense, &vx, &vxx, &fx, &fu, None, &mut sc);
            let (mut dense_uu, mut dense_ux) = (DMatrix::zeros(nu, nu), DMatrix::zeros(nu, 2 * n));
            sc.levenberg_products(&fx, &fu, &mut dense_uu, &mut dense_ux);
            sc.load(&fx, &fu, Some(dt));
            q_terms(&mut euler, &vx, &vxx, &fx, &fu, None, &mut sc);
            let (mut euler_uu, mut euler_ux) = (DMatrix::zeros(nu, nu), DMatrix::zeros(nu, 2 * n));
            sc.levenberg_products(&fx, &fu, &mut euler_uu, &mut euler_ux);
            // Against fx^T V fx etc. by nalgebra, and against the dense kernels.
            assert_relative_eq!(dense.xx, fx.transpose() * &vxx * &fx, epsilon = 1e-12);
            for (a, b) in [(&euler.xx, &dense.xx), (&euler.uu, &dense.uu), (&euler.ux, &dense.ux)] {
                assert_relative_eq!(a, b, epsilon = 1e-12);
            }
            assert_relative_eq!(euler.x, dense.x, epsilon = 1e-12);
            assert_relative_eq!(euler.u, dense.u, epsilon = 1e-12);
            assert_relative_eq!(euler_uu, fu.transpose() * &fu, epsilon = 1e-12);
            assert_relative_eq!(euler_ux, fu.transpose() * &fx, epsilon = 1e-12);
            assert_relative_eq!(dense_ux, euler_ux, epsilon = 1e-12);
        }
    }

    #[test]
    fn the_euler_path_reads_only_the_velocity_rows() {
        // Scrambled position rows change nothing: the structure is taken from the declaration.
        let (n, nu, dt) = (5, 4, 0.01);
        let (fx, fu, vx, vxx) = euler_case(n, nu, dt, 7);
        let (mut fx2, mut fu2) = (fx.clone(), fu.clone());
        fx2.rows_mut(0, n).fill(f64::NAN);
        fu2.rows_mut(0, n).fill(f64::NAN);
        let (mut a, mut b) = (Quadratic::zeros(2 * n, nu), Quadratic::zeros(2 * n, nu));
        let mut sc = Scratch::new(2 * n, nu);
        sc.load(&fx, &fu, Some(dt));
        q_terms(&mut a, &vx, &vxx, &fx, &fu, None, &mut sc);
        sc.load(&fx2, &fu2, Some(dt));
        q_terms(&mut b, &vx, &vxx, &fx2, &fu2, None, &mut sc);
        assert_eq!((a.xx, a.uu, a.ux, a.x, a.u), (b.xx, b.uu, b.ux, b.x, b.u));
    }
}
