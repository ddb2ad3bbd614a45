//! Small dense kernels of the backward passes, in place on preallocated buffers (nalgebra's
//! decompositions allocate their results, which the hot loop must not).
//!
//! The null-space projector and pseudoinverse of a positive-semidefinite curvature `H` are
//! those of its SVD; they do not depend on the basis chosen for the range of `H`, so we obtain
//! the basis with a rank-revealing *pivoted Cholesky* factorisation followed by a Householder
//! QR (LAPACK's `dpstrf` route): `O(m^2 r)` for rank `r` instead of the SVD's `O(m^3)`.

use nalgebra::{DMatrix, DVector, Dim, Matrix, Storage, StorageMut, U1};

/// `C = alpha A B + beta C` on column-major storage (unit row stride). The same product as
/// nalgebra's `gemm`, which for matrices larger than 5x5 hands it to `matrixmultiply`, whose
/// packing buffers are allocated on every call; for the solver's small matrices these loops
/// are faster. On CPUs with AVX2 the same loops run compiled for it, with the same result bit
/// for bit: the solver's iterates do not depend on the machine.
pub(crate) fn matmul<R1: Dim, C1: Dim, R2: Dim, C2: Dim, R3: Dim, C3: Dim, SA, SB, SC>(
    alpha: f64,
    a: &Matrix<f64, R1, C1, SA>,
    b: &Matrix<f64, R2, C2, SB>,
    beta: f64,
    c: &mut Matrix<f64, R3, C3, SC>,
) where
    SA: Storage<f64, R1, C1, RStride = U1>,
    SB: Storage<f64, R2, C2>,
    SC: StorageMut<f64, R3, C3, RStride = U1>,
    nalgebra::base::constraint::ShapeConstraint: nalgebra::base::constraint::SameNumberOfRows<R3, R1>
        + nalgebra::base::constraint::AreMultipliable<R1, C1, R2, U1>
        + nalgebra::base::constraint::DimEq<C1, R2>,
{
    assert_eq!((a.nrows(), b.ncols()), c.shape(), "matmul: shapes of C and A B differ");
    assert_eq!(a.ncols(), b.nrows(), "matmul: inner dimensions differ");
    let (inner, cols) = (a.ncols(), c.ncols());
    let scale = |cj: &mut [f64]| {
        if beta == 0.0 {
            cj.fill(0.0);
        } else if beta != 1.0 {
            cj.iter_mut().for_each(|v| *v *= beta);
        }
    };
    let mut x: [&[f64]; INNER_CHUNK] = [&[]; INNER_CHUNK];
    let mut j = 0;
    while j < cols {
        let two = j + 1 < cols;
        scale(c.column_mut(j).as_mut_slice());
        if two {
            scale(c.column_mut(j + 1).as_mut_slice());
        }
        let mut f = [[0.0; 2]; INNER_CHUNK];
        let mut k0 = 0;
        while k0 < inner {
            // The columns of A and their factors, gathered per chunk of the inner dimension
            // (a multiple of four: the chunks keep the per-four grouping of the rounding).
            let n = INNER_CHUNK.min(inner - k0);
            for k in 0..n {
                x[k] = a.column(k0 + k).data.into_slice();
                f[k] = [alpha * b[(k0 + k, j)], if two { alpha * b[(k0 + k, j + 1)] } else { 0.0 }];
            }
            if two {
                let (mut c0, mut c1) = c.columns_range_pair_mut(j, j + 1);
                let (c0, c1) = (c0.as_mut_slice(), c1.as_mut_slice());
                accumulate::<2>([c0, c1], &x[..n], &f[..n]);
            } else {
                let mut cj = c.column_mut(j);
                let cj = cj.as_mut_slice();
                let f1: [[f64; 1]; INNER_CHUNK] = std::array::from_fn(|k| [f[k][0]]);
                accumulate::<1>([cj], &x[..n], &f1[..n]);
            }
            k0 += n;
        }
        j += if two { 2 } else { 1 };
    }
}

/// Columns of A gathered per [`matmul`] chunk: a multiple of four.
const INNER_CHUNK: usize = 32;

/// `c[q] += sum_k f[k][q] x[k]` for `J` columns `c[q]`, each entry per four `k` as
/// `c + (((f0 x0 + f1 x1) + f2 x2) + f3 x3)`, then the last one to three `k` one at a time
/// (so with at most three `k`, the rounding of that many separate axpys): the kernel of
/// [`matmul`] and [`outer_products`]. On CPUs with AVX2 it runs compiled for it: four entries
/// per instruction instead of SSE2's two, the same multiplications and additions in the same
/// order (no fused multiply-adds), so the same result bit for bit.
fn accumulate<const J: usize>(c: [&mut [f64]; J], x: &[&[f64]], f: &[[f64; J]]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2.
        return unsafe { accumulate_avx2(c, x, f) };
    }
    column_blocks(c, x, f)
}

/// [`accumulate`] compiled for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn accumulate_avx2<const J: usize>(c: [&mut [f64]; J], x: &[&[f64]], f: &[[f64; J]]) {
    column_blocks(c, x, f)
}

/// The portable [`accumulate`]: blocks of eight rows (then four, two, one), each accumulated
/// in registers over all `k`.
#[inline(always)]
fn column_blocks<const J: usize>(mut c: [&mut [f64]; J], x: &[&[f64]], f: &[[f64; J]]) {
    let rows = c[0].len();
    let mut i = 0;
    while i + 8 <= rows {
        column_block::<8, J>(&mut c, i, x, f);
        i += 8;
    }
    if i + 4 <= rows {
        column_block::<4, J>(&mut c, i, x, f);
        i += 4;
    }
    if i + 2 <= rows {
        column_block::<2, J>(&mut c, i, x, f);
        i += 2;
    }
    if i < rows {
        column_block::<1, J>(&mut c, i, x, f);
    }
}

/// Rows `i..i + W` of [`column_blocks`].
#[inline(always)]
fn column_block<const W: usize, const J: usize>(c: &mut [&mut [f64]; J], i: usize, x: &[&[f64]], f: &[[f64; J]]) {
    let mut acc: [[f64; W]; J] = std::array::from_fn(|q| c[q][i..i + W].try_into().unwrap());
    let rows = |k: usize| -> &[f64; W] { x[k][i..i + W].try_into().unwrap() };
    let inner = x.len().min(f.len());
    let mut k = 0;
    while k + 3 < inner {
        let (x0, x1, x2, x3) = (rows(k), rows(k + 1), rows(k + 2), rows(k + 3));
        for q in 0..J {
            let (f0, f1, f2, f3) = (f[k][q], f[k + 1][q], f[k + 2][q], f[k + 3][q]);
            for l in 0..W {
                acc[q][l] += f0 * x0[l] + f1 * x1[l] + f2 * x2[l] + f3 * x3[l];
            }
        }
        k += 4;
    }
    while k < inner {
        let x0 = rows(k);
        for q in 0..J {
            for l in 0..W {
                acc[q][l] += f[k][q] * x0[l];
            }
        }
        k += 1;
    }
    for q in 0..J {
        c[q][i..i + W].copy_from_slice(&acc[q]);
    }
}

/// `C = A B^T = sum_k a_k b_k^T` (`a_k`, `b_k` the columns of A and B), the rank-one terms
/// added one after the other from zero: the rounding of `C = 0` followed by one nalgebra
/// `ger` per column pair, without `ger`'s strided, per-column-view loop.
pub(crate) fn outer_products<R1: Dim, C1: Dim, R2: Dim, C2: Dim, R3: Dim, C3: Dim, SA, SB, SC>(
    a: &Matrix<f64, R1, C1, SA>,
    b: &Matrix<f64, R2, C2, SB>,
    c: &mut Matrix<f64, R3, C3, SC>,
) where
    SA: Storage<f64, R1, C1, RStride = U1>,
    SB: Storage<f64, R2, C2>,
    SC: StorageMut<f64, R3, C3, RStride = U1>,
{
    assert_eq!((a.nrows(), b.nrows()), c.shape(), "outer_products: shapes of C and A B^T differ");
    assert_eq!(a.ncols(), b.ncols(), "outer_products: A and B have different numbers of columns");
    let terms = a.ncols();
    for j in 0..c.ncols() {
        let mut cj = c.column_mut(j);
        let cj = cj.as_mut_slice();
        cj.fill(0.0);
        // Three terms per pass over the column: fewer than four, so one at a time (the
        // arrays' entries past `n` repeat the last term and are not read).
        let mut k = 0;
        while k < terms {
            let n = 3.min(terms - k);
            let x: [&[f64]; 3] = std::array::from_fn(|l| a.column((k + l).min(terms - 1)).data.into_slice());
            let f: [[f64; 1]; 3] = std::array::from_fn(|l| [b[(j, (k + l).min(terms - 1))]]);
            accumulate::<1>([&mut *cj], &x[..n], &f[..n]);
            k += n;
        }
    }
}

/// `C = alpha A^T B + beta C` (`C` is never read if `beta` is zero): nalgebra's `gemm_tr` (and,
/// for one column, `gemv_tr`) bit for bit, each entry `alpha (a_i . b_j) [+ beta c_ij]` with
/// the dot product summed as nalgebra's [`dot`](nalgebra::Matrix::dot) sums it (see
/// [`dot_nalgebra`]), but over contiguous columns and two columns of A per pass over `b_j`.
pub(crate) fn gemm_tr<R1: Dim, C1: Dim, R2: Dim, C2: Dim, R3: Dim, C3: Dim, SA, SB, SC>(
    alpha: f64,
    a: &Matrix<f64, R1, C1, SA>,
    b: &Matrix<f64, R2, C2, SB>,
    beta: f64,
    c: &mut Matrix<f64, R3, C3, SC>,
) where
    SA: Storage<f64, R1, C1, RStride = U1>,
    SB: Storage<f64, R2, C2, RStride = U1>,
    SC: StorageMut<f64, R3, C3, RStride = U1>,
{
    assert_eq!((a.ncols(), b.ncols()), c.shape(), "gemm_tr: shapes of C and A^T B differ");
    assert_eq!(a.nrows(), b.nrows(), "gemm_tr: inner dimensions differ");
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2.
        return unsafe { gemm_tr_avx2(alpha, a, b, beta, c) };
    }
    gemm_tr_body(alpha, a, b, beta, c)
}

/// [`gemm_tr`] compiled for AVX2, bit for bit its result (as [`matmul_avx2`]).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn gemm_tr_avx2<R1: Dim, C1: Dim, R2: Dim, C2: Dim, R3: Dim, C3: Dim, SA, SB, SC>(
    alpha: f64,
    a: &Matrix<f64, R1, C1, SA>,
    b: &Matrix<f64, R2, C2, SB>,
    beta: f64,
    c: &mut Matrix<f64, R3, C3, SC>,
) where
    SA: Storage<f64, R1, C1, RStride = U1>,
    SB: Storage<f64, R2, C2, RStride = U1>,
    SC: StorageMut<f64, R3, C3, RStride = U1>,
{
    gemm_tr_body(alpha, a, b, beta, c)
}

#[inline(always)]
fn gemm_tr_body<R1: Dim, C1: Dim, R2: Dim, C2: Dim, R3: Dim, C3: Dim, SA, SB, SC>(
    alpha: f64,
    a: &Matrix<f64, R1, C1, SA>,
    b: &Matrix<f64, R2, C2, SB>,
    beta: f64,
    c: &mut Matrix<f64, R3, C3, SC>,
) where
    SA: Storage<f64, R1, C1, RStride = U1>,
    SB: Storage<f64, R2, C2, RStride = U1>,
    SC: StorageMut<f64, R3, C3, RStride = U1>,
{
    let col = |k: usize| a.column(k).data.into_slice();
    let entry = |d: f64, c: f64| if beta == 0.0 { alpha * d } else { alpha * d + beta * c };
    for j in 0..c.ncols() {
        let bj = b.column(j).data.into_slice();
        let mut cj = c.column_mut(j);
        let cj = cj.as_mut_slice();
        let mut i = 0;
        while i + 1 < cj.len() {
            let (d0, d1) = dot2_nalgebra(col(i), col(i + 1), bj);
            cj[i] = entry(d0, cj[i]);
            cj[i + 1] = entry(d1, cj[i + 1]);
            i += 2;
        }
        if i < cj.len() {
            cj[i] = entry(dot_nalgebra(col(i), bj), cj[i]);
        }
    }
}

/// `a . b` summed as nalgebra's `dot` sums a dynamically sized column: eight partial sums
/// over the blocks of eight entries, folded into `res = 0` as `acc0 + acc4`, `acc1 + acc5`,
/// `acc2 + acc6`, `acc3 + acc7`, then the last `n % 8` products added one at a time.
#[inline(always)]
fn dot_nalgebra(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len();
    let b = &b[..n];
    let mut acc = [0.0f64; 8];
    for (ca, cb) in a.chunks_exact(8).zip(b.chunks_exact(8)) {
        for l in 0..8 {
            acc[l] += ca[l] * cb[l];
        }
    }
    let mut res = 0.0;
    res += acc[0] + acc[4];
    res += acc[1] + acc[5];
    res += acc[2] + acc[6];
    res += acc[3] + acc[7];
    let tail = n - n % 8;
    for (x, y) in a[tail..].iter().zip(&b[tail..]) {
        res += x * y;
    }
    res
}

/// `(a0 . b, a1 . b)`, each summed as [`dot_nalgebra`], in one pass over `b`.
#[inline(always)]
fn dot2_nalgebra(a0: &[f64], a1: &[f64], b: &[f64]) -> (f64, f64) {
    let n = b.len();
    let (a0, a1) = (&a0[..n], &a1[..n]);
    let mut acc0 = [0.0f64; 8];
    let mut acc1 = [0.0f64; 8];
    for ((c0, c1), cb) in a0.chunks_exact(8).zip(a1.chunks_exact(8)).zip(b.chunks_exact(8)) {
        // Column by column (not interleaved), so that each column's partial sums share vectors.
        for l in 0..8 {
            acc0[l] += c0[l] * cb[l];
        }
        for l in 0..8 {
            acc1[l] += c1[l] * cb[l];
        }
    }
    let fold = |acc: [f64; 8]| {
        let mut res = 0.0;
        res += acc[0] + acc[4];
        res += acc[1] + acc[5];
        res += acc[2] + acc[6];
        res += acc[3] + acc[7];
        res
    };
    let (mut r0, mut r1) = (fold(acc0), fold(acc1));
    let tail = n - n % 8;
    for ((x0, x1), y) in a0[tail..].iter().zip(&a1[tail..]).zip(&b[tail..]) {
        r0 += x0 * y;
        r1 += x1 * y;
    }
    (r0, r1)
}

/// Scratch for [`range_basis`] on matrices up to `m x m`.
#[derive(Clone, Debug)]
pub(crate) struct RangeWorkspace {
    work: DMatrix<f64>,
    factor: DMatrix<f64>,
    perm: Vec<usize>,
    tau: DVector<f64>,
}

impl RangeWorkspace {
    pub(crate) fn new(m: usize) -> Self {
        RangeWorkspace {
            work: DMatrix::zeros(m, m),
            factor: DMatrix::zeros(m, m),
            perm: vec![0; m],
            tau: DVector::zeros(m),
        }
    }
}

/// `m <- m H` in place, `H = I - 2 v v^T / |v|^2` the Householder reflection with
/// `v = c / |c| + sign(c_0) e_0`, which maps `c / |c|` to `-sign(c_0) e_0`: afterwards the first
/// column of `m` lies along (the old) `m c`, and if the columns of `m` were orthonormal, the
/// others are an orthonormal basis of the rest of their span. `c` (`norm` = `|c| > 0`) becomes
/// `v`; `w` (one entry per row of `m`) is scratch. Used to split one direction off a basis
/// (a clamped control, a gradient outside a task's range).
pub(crate) fn reflect_onto_first<R: Dim, C: Dim, S1, S2, S3>(
    m: &mut Matrix<f64, R, C, S1>,
    c: &mut Matrix<f64, C, U1, S2>,
    norm: f64,
    w: &mut Matrix<f64, R, U1, S3>,
) where
    S1: StorageMut<f64, R, C>,
    S2: StorageMut<f64, C, U1>,
    S3: StorageMut<f64, R, U1>,
{
    *c /= norm;
    let sign = if c[0] >= 0.0 { 1.0 } else { -1.0 };
    c[0] += sign;
    let v2 = c.norm_squared();
    w.gemv(1.0, m, c, 0.0);
    m.ger(-2.0 / v2, w, c, 1.0);
}

/// Orthonormal basis of the range and null space of the symmetric positive-semidefinite
/// `h[..n, ..n]`: writes an orthogonal `basis[..n, ..n]` whose first `r` columns span the
/// range, the others the null space, and returns `r`. Directions of curvature at or below
/// `threshold` count as null.
pub(crate) fn range_basis(
    h: &DMatrix<f64>,
    n: usize,
    threshold: f64,
    ws: &mut RangeWorkspace,
    basis: &mut DMatrix<f64>,
) -> usize {
    let w = &mut ws.work;
    let m = w.nrows();
    for c in 0..n {
        w.column_mut(c).as_mut_slice()[..n].copy_from_slice(&h.column(c).as_slice()[..n]);
        ws.perm[c] = c;
    }
    // Pivoted Cholesky, outer-product form, on the lower triangle.
    let mut rank = n;
    for j in 0..n {
        let p = (j..n).max_by(|&a, &b| w[(a, a)].total_cmp(&w[(b, b)])).unwrap_or(j);
        if !(w[(p, p)] > threshold) {
            rank = j;
            break;
        }
        if p != j {
            symmetric_swap(w, n, j, p);
            ws.perm.swap(j, p);
        }
        let data = w.as_mut_slice();
        let (left, right) = data.split_at_mut((j + 1) * m);
        let wj = &mut left[j * m..j * m + n];
        let d = wj[j].sqrt();
        wj[j] = d;
        for v in &mut wj[j + 1..] {
            *v /= d;
        }
        let wj = &*wj;
        for (k, wk) in (j + 1..n).zip(right.chunks_exact_mut(m)) {
            let wkj = wj[k];
            for (v, x) in wk[k..n].iter_mut().zip(&wj[k..n]) {
                *v -= x * wkj;
            }
        }
    }
    // The factor's columns (rows unpermuted) span the range: orthonormalise them.
    let f = &mut ws.factor;
    for c in 0..rank {
        for i in 0..n {
            f[(ws.perm[i], c)] = if i >= c { w[(i, c)] } else { 0.0 };
        }
    }
    householder_qr(f, n, rank, &mut ws.tau);
    form_q(f, n, rank, &ws.tau, basis);
    rank
}

fn symmetric_swap(w: &mut DMatrix<f64>, n: usize, a: usize, b: usize) {
    // Only the lower triangle is meaningful: swap rows and columns a < b of a symmetric matrix.
    let (a, b) = (a.min(b), a.max(b));
    let get = |w: &DMatrix<f64>, i: usize, j: usize| if i >= j { w[(i, j)] } else { w[(j, i)] };
    for k in 0..n {
        if k == a || k == b {
            continue;
        }
        let (x, y) = (get(w, a, k), get(w, b, k));
        let set = |w: &mut DMatrix<f64>, i: usize, j: usize, v: f64| if i >= j { w[(i, j)] = v } else { w[(j, i)] = v };
        set(w, a, k, y);
        set(w, b, k, x);
    }
    let t = w[(a, a)];
    w[(a, a)] = w[(b, b)];
    w[(b, b)] = t;
}

/// Householder QR of `a[..n, ..r]` in place (reflectors below the diagonal, `tau` their scales).
fn householder_qr(a: &mut DMatrix<f64>, n: usize, r: usize, tau: &mut DVector<f64>) {
    let m = a.nrows();
    for j in 0..r {
        let (left, right) = a.as_mut_slice().split_at_mut((j + 1) * m);
        let aj = &mut left[j * m..j * m + n];
        let norm = aj[j..].iter().map(|x| x * x).sum::<f64>().sqrt();
        if norm == 0.0 {
            tau[j] = 0.0;
            continue;
        }
        let alpha = if aj[j] > 0.0 { -norm } else { norm };
        let v0 = aj[j] - alpha;
        // v = (1, a[j+1..n, j] / v0), tau = (alpha - a_jj) / alpha ... LAPACK dlarfg convention.
        for v in &mut aj[j + 1..] {
            *v /= v0;
        }
        tau[j] = -v0 / alpha;
        aj[j] = alpha;
        let (tj, v) = (tau[j], &aj[j + 1..]);
        for ac in right.chunks_exact_mut(m).take(r - j - 1) {
            let ac = &mut ac[j..n];
            let (head, tail) = ac.split_at_mut(1);
            let dot = v.iter().zip(&*tail).fold(head[0], |dot, (x, y)| dot + x * y);
            let s = tj * dot;
            head[0] -= s;
            for (y, x) in tail.iter_mut().zip(v) {
                *y -= s * x;
            }
        }
    }
}

/// `Q = H_0 H_1 ... H_{r-1}` (n x n) from the reflectors of [`householder_qr`].
fn form_q(a: &DMatrix<f64>, n: usize, r: usize, tau: &DVector<f64>, q: &mut DMatrix<f64>) {
    let m = q.nrows();
    for (c, qc) in q.as_mut_slice().chunks_exact_mut(m).take(n).enumerate() {
        qc[..n].fill(0.0);
        qc[c] = 1.0;
    }
    for j in (0..r).rev() {
        if tau[j] == 0.0 {
            continue;
        }
        let (tj, v) = (tau[j], &a.as_slice()[j * a.nrows() + j + 1..j * a.nrows() + n]);
        for qc in q.as_mut_slice().chunks_exact_mut(m).take(n) {
            let (head, tail) = qc[j..n].split_at_mut(1);
            let dot = v.iter().zip(&*tail).fold(head[0], |dot, (x, y)| dot + x * y);
            let s = tj * dot;
            head[0] -= s;
            for (y, x) in tail.iter_mut().zip(v) {
                *y -= s * x;
            }
        }
    }
}

/// Writes `jac^T` into the columns of `at` from `offset` on (a stack of Jacobians' transposes,
/// for normal equations) and returns the next free column.
pub(crate) fn transpose_into(jac: &DMatrix<f64>, at: &mut DMatrix<f64>, offset: usize) -> usize {
    for r in 0..jac.nrows() {
        for c in 0..jac.ncols() {
            at[(c, offset + r)] = jac[(r, c)];
        }
    }
    offset + jac.nrows()
}

/// Relative ridge of [`ridged_solve`]: `RIDGE tr(G)` on the diagonal of a Gram matrix `G`,
/// so that a rank-deficient stack of Jacobians still factorises.
pub(crate) const RIDGE: f64 = 1e-12;

/// Solves the normal equations `(G + RIDGE tr(G) I) x = b` in place: `gram[..m, ..m]` (a Gram
/// matrix, overwritten by its factor) and `b[..m, 0]` (overwritten by `x`). False, `b`
/// untouched, if the factorisation fails (a non-finite entry) or `G` is zero (the Jacobians
/// vanish, as a joint-limits hinge's inside its bounds: nothing to solve for, where a ridge
/// of `RIDGE` times the smallest double would have turned any right-hand side into infinities).
pub(crate) fn ridged_solve(gram: &mut DMatrix<f64>, m: usize, b: &mut DMatrix<f64>) -> bool {
    let trace = (0..m).map(|d| gram[(d, d)]).sum::<f64>();
    if trace == 0.0 {
        return false;
    }
    let ridge = RIDGE * trace.max(f64::MIN_POSITIVE);
    for d in 0..m {
        gram[(d, d)] += ridge;
    }
    if !cholesky_in_place(gram, m) {
        return false;
    }
    cholesky_solve(gram, m, b, 1);
    true
}

/// Cholesky factorisation of the symmetric positive-definite `a[..n, ..n]` in place (lower
/// triangle); `false` if it is not positive definite.
pub(crate) fn cholesky_in_place(a: &mut DMatrix<f64>, n: usize) -> bool {
    for j in 0..n {
        let mut d = a[(j, j)];
        for k in 0..j {
            d -= a[(j, k)] * a[(j, k)];
        }
        if !(d > 0.0) || !d.is_finite() {
            return false;
        }
        let d = d.sqrt();
        a[(j, j)] = d;
        for i in j + 1..n {
            let mut s = a[(i, j)];
            for k in 0..j {
                s -= a[(i, k)] * a[(j, k)];
            }
            a[(i, j)] = s / d;
        }
    }
    true
}

/// Solves `L L^T x = b` for every column of `b[..n, ..cols]` in place, `L` from [`cholesky_in_place`].
///
/// The forward substitution runs by columns of `L` (contiguous, and every `b_i` still sees the
/// terms `l_ik x_k` subtracted in increasing `k`, as the row form subtracts them); the backward
/// one by rows of `L^T`, that is columns of `L` again, in increasing `k`.
pub(crate) fn cholesky_solve(l: &DMatrix<f64>, n: usize, b: &mut DMatrix<f64>, cols: usize) {
    for c in 0..cols {
        let mut bc = b.column_mut(c);
        let x = &mut bc.as_mut_slice()[..n];
        for k in 0..n {
            let lk = l.column(k);
            let lk = &lk.as_slice()[..n];
            x[k] /= lk[k];
            let (head, tail) = x.split_at_mut(k + 1);
            let xk = head[k];
            for (xi, lik) in tail.iter_mut().zip(&lk[k + 1..]) {
                *xi -= lik * xk;
            }
        }
        for i in (0..n).rev() {
            let li = l.column(i);
            let li = &li.as_slice()[..n];
            let s = li[i + 1..].iter().zip(&x[i + 1..]).fold(x[i], |s, (lki, xk)| s - lki * xk);
            x[i] = s / li[i];
        }
    }
}

/// [`cholesky_solve`] for many right-hand sides at once, bit for bit the same: `b[..n, ..cols]`
/// is transposed into `work` (at least `cols x n`), so that each substitution step updates one
/// contiguous column over every right-hand side (independent operations the CPU overlaps and
/// vectorises, where one column at a time is a chain of dependent ones), then copied back.
pub(crate) fn cholesky_solve_wide(
    l: &DMatrix<f64>,
    n: usize,
    b: &mut DMatrix<f64>,
    cols: usize,
    work: &mut DMatrix<f64>,
) {
    assert!(work.nrows() >= cols && work.ncols() >= n, "cholesky_solve_wide: work is smaller than cols x n");
    let rows = work.nrows();
    for c in 0..cols {
        for (i, v) in b.column(c).iter().take(n).enumerate() {
            work[(c, i)] = *v;
        }
    }
    let y = work.as_mut_slice();
    let col = |k: usize| k * rows..k * rows + cols;
    // Forward: x_k /= l_kk, then x_i -= l_ik x_k for i > k (each x_i sees the k in increasing order).
    for k in 0..n {
        let lk = l.column(k);
        let lk = &lk.as_slice()[..n];
        let (head, tail) = y.split_at_mut((k + 1) * rows);
        let yk = &mut head[col(k)];
        yk.iter_mut().for_each(|v| *v /= lk[k]);
        for i in k + 1..n {
            let off = (i - k - 1) * rows;
            let yi = &mut tail[off..off + cols];
            let lik = lk[i];
            yi.iter_mut().zip(yk.iter()).for_each(|(v, xk)| *v -= lik * xk);
        }
    }
    // Backward: x_i = (x_i - sum_{k > i} l_ki x_k) / l_ii, the sum subtracted in increasing k.
    for i in (0..n).rev() {
        let li = l.column(i);
        let li = &li.as_slice()[..n];
        let (head, tail) = y.split_at_mut((i + 1) * rows);
        let yi = &mut head[col(i)];
        for k in i + 1..n {
            let off = (k - i - 1) * rows;
            let yk = &tail[off..off + cols];
            let lki = li[k];
            yi.iter_mut().zip(yk).for_each(|(v, xk)| *v -= lki * xk);
        }
        yi.iter_mut().for_each(|v| *v /= li[i]);
    }
    for c in 0..cols {
        for (i, v) in b.column_mut(c).iter_mut().take(n).enumerate() {
            *v = work[(c, i)];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn psd_of_rank(n: usize, r: usize, seed: u64) -> DMatrix<f64> {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let g = DMatrix::from_fn(n, r, |_, _| rng.random_range(-0.5..0.5));
        &g * g.transpose()
    }

    #[test]
    fn range_basis_spans_the_range_and_null_space() {
        for (n, r) in [(6, 0), (6, 2), (11, 3), (11, 11), (5, 5)] {
            let h = psd_of_rank(n, r, 3 + n as u64 * 7 + r as u64);
            let mut ws = RangeWorkspace::new(n);
            let mut q = DMatrix::zeros(n, n);
            let rank = range_basis(&h, n, 1e-12 * h.trace().max(1e-300), &mut ws, &mut q);
            assert_eq!(rank, r, "n {n} r {r}");
            // Orthogonal, and H vanishes on the null columns while the range columns reproduce H.
            assert!((q.transpose() * &q - DMatrix::identity(n, n)).amax() < 1e-13);
            let null = q.columns(rank, n - rank);
            assert!((&h * null).amax() < 1e-13 * h.amax().max(1.0));
            let range = q.columns(0, rank);
            let projected = range * (range.transpose() * &h * range) * range.transpose();
            assert!((projected - &h).amax() < 1e-13 * h.amax().max(1.0));
        }
    }

    #[test]
    fn rank_survives_tiny_scale() {
        // The same rank-3 matrix scaled by 1e-12 (a dt^4-scaled curvature) keeps its rank under
        // a relative threshold.
        let h = psd_of_rank(11, 3, 9) * 1e-12;
        let mut ws = RangeWorkspace::new(11);
        let mut q = DMatrix::zeros(11, 11);
        assert_eq!(range_basis(&h, 11, 1e-9 * h.trace(), &mut ws, &mut q), 3);
    }

    #[test]
    fn matmul_equals_nalgebra_product() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        for (m, k, n) in [(22, 22, 22), (11, 22, 7), (3, 5, 1), (22, 1, 3), (6, 0, 4)] {
            let mut rand_m = |r, c| DMatrix::from_fn(r, c, |_, _| rng.random_range(-1.0..1.0));
            let (a, b, c0) = (rand_m(m, k), rand_m(k, n), rand_m(m, n));
            for (alpha, beta) in [(1.0, 0.0), (-0.5, 1.0), (2.0, 0.25)] {
                let mut c = c0.clone();
                matmul(alpha, &a, &b, beta, &mut c);
                let expected = &a * &b * alpha + &c0 * beta;
                assert!((c - expected).amax() < 1e-13, "{m}x{k}x{n}, alpha {alpha}, beta {beta}");
            }
        }
        // Views: a block of a larger matrix as A, the first columns of another as C.
        let big = DMatrix::from_fn(9, 9, |i, j| (i * 9 + j) as f64 * 0.01);
        let b = DMatrix::from_fn(4, 3, |i, j| (i + 2 * j) as f64);
        let mut out = DMatrix::zeros(5, 6);
        matmul(1.0, &big.view((2, 3), (5, 4)), &b, 0.0, &mut out.columns_mut(0, 3));
        assert!((out.columns(0, 3) - big.view((2, 3), (5, 4)) * &b).amax() < 1e-13);
        assert!(out.columns(3, 3).iter().all(|v| *v == 0.0));
    }

    /// The product's rounding, entry by entry, as the kernels must reproduce it bit for bit
    /// (the solver's iterates depend on it): per four columns of A,
    /// `c + (((s0 a0 + s1 a1) + s2 a2) + s3 a3)`, then the remaining columns one at a time.
    #[test]
    fn matmul_keeps_its_rounding() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        for (m, k, n) in [
            (22, 22, 22),
            (11, 22, 7),
            (3, 5, 1),
            (22, 1, 3),
            (11, 11, 22),
            (5, 7, 2),
            (6, 0, 4),
            (9, 70, 5),
            (17, 33, 3),
        ] {
            let mut rand_m = |r, c| DMatrix::from_fn(r, c, |_, _| rng.random_range(-1.0..1.0));
            let (a, b, c0) = (rand_m(m, k), rand_m(k, n), rand_m(m, n));
            for (alpha, beta) in [(1.0, 0.0), (-0.5, 1.0), (2.0, 0.25)] {
                let mut c = c0.clone();
                matmul(alpha, &a, &b, beta, &mut c);
                let expected = DMatrix::from_fn(m, n, |i, j| {
                    let mut v = if beta == 0.0 {
                        0.0
                    } else if beta == 1.0 {
                        c0[(i, j)]
                    } else {
                        c0[(i, j)] * beta
                    };
                    let t = |l: usize| alpha * b[(l, j)] * a[(i, l)];
                    let mut l = 0;
                    while l + 3 < k {
                        v += t(l) + t(l + 1) + t(l + 2) + t(l + 3);
                        l += 4;
                    }
                    for l in l..k {
                        v += t(l);
                    }
                    v
                });
                assert_eq!(c, expected, "{m}x{k}x{n}, alpha {alpha}, beta {beta}");
            }
        }
    }

    /// On a CPU with AVX2 the kernels run their AVX2 builds: these give the portable builds'
    /// results bit for bit, so the solver's iterates do not depend on the machine. (On other
    /// CPUs both sides are the portable build.)
    #[test]
    fn the_avx2_kernels_give_the_portable_results_bit_for_bit() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(23);
        for (m, k, n) in [(22, 22, 22), (22, 22, 11), (11, 22, 22), (9, 70, 5), (1, 3, 1), (5, 0, 2)] {
            let mut rand_m = |r, c| DMatrix::from_fn(r, c, |_, _| rng.random_range(-1.0..1.0));
            let (a, b, ct) = (rand_m(k, m), rand_m(k, n), rand_m(m, n));
            for (alpha, beta) in [(1.0, 0.0), (-0.5, 1.0), (2.0, 0.25)] {
                let (mut dispatched, mut portable) = (ct.clone(), ct.clone());
                gemm_tr(alpha, &a, &b, beta, &mut dispatched);
                gemm_tr_body(alpha, &a, &b, beta, &mut portable);
                assert_eq!(dispatched, portable, "gemm_tr {m}x{k}x{n}");
            }
            let rows: Vec<Vec<f64>> = (0..k).map(|l| a.row(l).iter().copied().collect()).collect();
            let x: Vec<&[f64]> = rows.iter().map(Vec::as_slice).collect();
            let f1: Vec<[f64; 1]> = (0..k).map(|l| [b[(l, 0)]]).collect();
            let f2: Vec<[f64; 2]> = (0..k).map(|l| [b[(l, 0)], b[(l, n - 1)]]).collect();
            let (mut c0, mut c1) = (ct.column(0).clone_owned(), ct.column(n - 1).clone_owned());
            let (mut p0, mut p1) = (c0.clone(), c1.clone());
            accumulate::<1>([c0.as_mut_slice()], &x, &f1);
            column_blocks::<1>([p0.as_mut_slice()], &x, &f1);
            assert_eq!(c0, p0, "accumulate, one column, {m} rows, {k} terms");
            accumulate::<2>([c0.as_mut_slice(), c1.as_mut_slice()], &x, &f2);
            column_blocks::<2>([p0.as_mut_slice(), p1.as_mut_slice()], &x, &f2);
            assert_eq!((c0, c1), (p0, p1), "accumulate, two columns, {m} rows, {k} terms");
        }
    }

    /// `gemm_tr` gives nalgebra's `gemm_tr` and `gemv_tr` bit for bit (their `dot` sums eight
    /// partial sums, then the tail), on views and for every residue of the length mod 8.
    #[test]
    fn gemm_tr_keeps_nalgebras_rounding() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(17);
        for (m, k, n) in [(11, 11, 11), (11, 5, 22), (22, 22, 3), (3, 1, 2), (7, 8, 1), (16, 9, 4), (0, 3, 2)] {
            for k in [k, k + 1, k + 2, k + 3, k + 4, k + 5, k + 6, k + 7] {
                let mut rand_m = |r, c| DMatrix::from_fn(r, c, |_, _| rng.random_range(-1.0..1.0));
                let (a, b, c0) = (rand_m(m + 2, k + 1), rand_m(m + 2, n), rand_m(k + 1, n));
                let (a, b) = (a.view((1, 1), (m, k)), b.rows(1, m));
                for (alpha, beta) in [(1.0, 0.0), (-0.5, 1.0), (2.0, 0.25)] {
                    let mut c = c0.rows(0, k).into_owned();
                    gemm_tr(alpha, &a, &b, beta, &mut c);
                    let mut expected = c0.rows(0, k).into_owned();
                    expected.gemm_tr(alpha, &a, &b, beta);
                    assert_eq!(c, expected, "{m}x{k}x{n}, alpha {alpha}, beta {beta}");
                    let mut v = c0.column(0).rows(0, k).into_owned();
                    gemm_tr(alpha, &a, &b.column(0), beta, &mut v);
                    let mut expected = c0.column(0).rows(0, k).into_owned();
                    expected.gemv_tr(alpha, &a, &b.column(0), beta);
                    assert_eq!(v, expected, "{m}x{k}, vector, alpha {alpha}, beta {beta}");
                }
            }
        }
    }

    /// `range_basis` over column slices gives the element-indexed loops it replaced bit for bit.
    #[test]
    fn range_basis_keeps_its_rounding() {
        fn reference(
            h: &DMatrix<f64>,
            n: usize,
            threshold: f64,
            ws: &mut RangeWorkspace,
            q: &mut DMatrix<f64>,
        ) -> usize {
            let w = &mut ws.work;
            for c in 0..n {
                for r in 0..n {
                    w[(r, c)] = h[(r, c)];
                }
                ws.perm[c] = c;
            }
            let mut rank = n;
            for j in 0..n {
                let p = (j..n).max_by(|&a, &b| w[(a, a)].total_cmp(&w[(b, b)])).unwrap_or(j);
                if !(w[(p, p)] > threshold) {
                    rank = j;
                    break;
                }
                if p != j {
                    symmetric_swap(w, n, j, p);
                    ws.perm.swap(j, p);
                }
                let d = w[(j, j)].sqrt();
                w[(j, j)] = d;
                for i in j + 1..n {
                    w[(i, j)] /= d;
                }
                for k in j + 1..n {
                    let wkj = w[(k, j)];
                    for i in k..n {
                        w[(i, k)] -= w[(i, j)] * wkj;
                    }
                }
            }
            let (a, tau) = (&mut ws.factor, &mut ws.tau);
            for c in 0..rank {
                for i in 0..n {
                    a[(ws.perm[i], c)] = if i >= c { w[(i, c)] } else { 0.0 };
                }
            }
            for j in 0..rank {
                let norm = (j..n).map(|i| a[(i, j)] * a[(i, j)]).sum::<f64>().sqrt();
                if norm == 0.0 {
                    tau[j] = 0.0;
                    continue;
                }
                let alpha = if a[(j, j)] > 0.0 { -norm } else { norm };
                let v0 = a[(j, j)] - alpha;
                for i in j + 1..n {
                    a[(i, j)] /= v0;
                }
                tau[j] = -v0 / alpha;
                a[(j, j)] = alpha;
                for c in j + 1..rank {
                    let mut dot = a[(j, c)];
                    for i in j + 1..n {
                        dot += a[(i, j)] * a[(i, c)];
                    }
                    let s = tau[j] * dot;
                    a[(j, c)] -= s;
                    for i in j + 1..n {
                        a[(i, c)] -= s * a[(i, j)];
                    }
                }
            }
            for c in 0..n {
                for i in 0..n {
                    q[(i, c)] = if i == c { 1.0 } else { 0.0 };
                }
            }
            for j in (0..rank).rev() {
                if tau[j] == 0.0 {
                    continue;
                }
                for c in 0..n {
                    let mut dot = q[(j, c)];
                    for i in j + 1..n {
                        dot += a[(i, j)] * q[(i, c)];
                    }
                    let s = tau[j] * dot;
                    q[(j, c)] -= s;
                    for i in j + 1..n {
                        q[(i, c)] -= s * a[(i, j)];
                    }
                }
            }
            rank
        }
        for (m, n, r) in [(11, 11, 3), (11, 7, 7), (11, 11, 11), (13, 5, 2), (6, 6, 0)] {
            let mut h = DMatrix::zeros(m, m);
            h.view_mut((0, 0), (n, n)).copy_from(&psd_of_rank(n, r, 21 + m as u64 + n as u64 * 3 + r as u64));
            let threshold = 1e-12 * h.trace().max(1e-300);
            let (mut ws, mut ws_ref) = (RangeWorkspace::new(m), RangeWorkspace::new(m));
            let (mut q, mut q_ref) = (DMatrix::from_element(m, m, 7.0), DMatrix::from_element(m, m, 7.0));
            let rank = range_basis(&h, n, threshold, &mut ws, &mut q);
            assert_eq!(rank, reference(&h, n, threshold, &mut ws_ref, &mut q_ref), "{m} {n} {r}");
            assert_eq!(q, q_ref, "{m} {n} {r}");
        }
    }

    /// `outer_products` gives `C = 0` then one `ger` per column pair, bit for bit.
    #[test]
    fn outer_products_equal_gers() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(13);
        for (m, n, r) in [(11, 11, 3), (11, 22, 3), (22, 22, 11), (5, 3, 1), (4, 6, 2), (3, 3, 0)] {
            let mut rand_m = |r, c| DMatrix::from_fn(r, c, |_, _| rng.random_range(-1.0..1.0));
            let (a, b) = (rand_m(m, r), rand_m(n, r));
            let mut c = rand_m(m, n);
            outer_products(&a, &b, &mut c);
            let mut expected = DMatrix::zeros(m, n);
            for k in 0..r {
                expected.ger(1.0, &a.column(k), &b.column(k), 1.0);
            }
            assert_eq!(c, expected, "{m}x{n}, {r} terms");
        }
    }

    /// The column-oriented substitutions give the row-oriented ones bit for bit.
    #[test]
    fn cholesky_solve_keeps_its_rounding() {
        let n = 7;
        let a = psd_of_rank(n, n, 4) + DMatrix::identity(n, n) * 0.1;
        let mut l = a.clone();
        assert!(cholesky_in_place(&mut l, n));
        let b = DMatrix::from_fn(n, 3, |i, j| (i as f64 - 2.5 * j as f64).sin());
        let mut x = b.clone();
        cholesky_solve(&l, n, &mut x, 3);
        let mut expected = b.clone();
        for c in 0..3 {
            for i in 0..n {
                let mut s = expected[(i, c)];
                for k in 0..i {
                    s -= l[(i, k)] * expected[(k, c)];
                }
                expected[(i, c)] = s / l[(i, i)];
            }
            for i in (0..n).rev() {
                let mut s = expected[(i, c)];
                for k in i + 1..n {
                    s -= l[(k, i)] * expected[(k, c)];
                }
                expected[(i, c)] = s / l[(i, i)];
            }
        }
        assert_eq!(x, expected);
    }

    /// Many right-hand sides at once give the column-by-column solve bit for bit.
    #[test]
    fn cholesky_solve_wide_keeps_its_rounding() {
        for (n, cols) in [(1, 1), (5, 2), (11, 23), (7, 9)] {
            let a = psd_of_rank(n, n, 9) + DMatrix::identity(n, n) * 0.1;
            let mut l = a.clone();
            assert!(cholesky_in_place(&mut l, n));
            // Larger buffers than needed, as the passes keep them, with stale entries.
            let b = DMatrix::from_fn(n + 2, cols + 1, |i, j| (1.3 * i as f64 - 2.5 * j as f64).sin());
            let (mut x, mut expected) = (b.clone(), b.clone());
            let mut work = DMatrix::from_element(cols + 3, n + 1, 7.0);
            cholesky_solve_wide(&l, n, &mut x, cols, &mut work);
            cholesky_solve(&l, n, &mut expected, cols);
            assert_eq!(x, expected, "n {n}, cols {cols}");
        }
    }

    #[test]
    fn cholesky_solves() {
        let a = psd_of_rank(5, 5, 1) + DMatrix::identity(5, 5) * 0.1;
        let mut l = a.clone();
        assert!(cholesky_in_place(&mut l, 5));
        let b = DMatrix::from_fn(5, 2, |i, j| (i + 2 * j) as f64);
        let mut x = b.clone();
        cholesky_solve(&l, 5, &mut x, 2);
        assert!((&a * &x - &b).amax() < 1e-10);
        let mut not_pd = -a;
        assert!(!cholesky_in_place(&mut not_pd, 5));
    }
}
