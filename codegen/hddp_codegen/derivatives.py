"""Symbolic formulation of the discrete-step Jacobians emitted as C.

Chosen by measurement (``python -m hddp_codegen.formulations``, figures in the README): the
analytic RNEA derivatives of Carpentier and Mansard (RSS 2018) at ``a = ABA(q, v, u)`` give
``dtau/dq``, ``dtau/dv`` and ``M`` in one pass; Featherstone's tree-sparse ``L^T D L``
factorisation of ``M`` then gives ``da/dq = -M^-1 dtau/dq``, ``da/dv = -M^-1 dtau/dv`` and
``da/du = M^-1``, and the semi-implicit Euler step is assembled in closed form. With CasADi's
common-subexpression elimination this is about half the time of Pinocchio's
``computeABADerivatives`` on CoMan, and twice as fast as ``casadi.jacobian`` of ABA.
"""

import casadi as ca

from .symbolic import symmetric_from_upper

FORMULATION = (
    "analytic RNEA derivatives at a = ABA(q, v, u), M^-1 by tree-sparse L^T D L, "
    "closed-form semi-implicit Euler Jacobians; CasADi cse"
)



def ltdl(M, parents):
    """Featherstone's sparse ``M = L^T D L`` factorization (no fill-in on a tree).

    Returns ``H`` as a list of rows of scalars: ``H[k][k]`` is ``D``'s entry
    and ``H[k][i]``, for ``i`` an ancestor of ``k``, is ``L``'s.
    """
    n = len(parents)
    H = [[M[k, i] for i in range(n)] for k in range(n)]
    for k in reversed(range(n)):
        inv_d = 1 / H[k][k]
        i = parents[k]
        while i >= 0:
            a = H[k][i] * inv_d
            j = i
            while j >= 0:
                H[i][j] = H[i][j] - a * H[k][j]
                j = parents[j]
            H[k][i] = a
            i = parents[i]
    return H


def ltdl_solve(H, parents, B):
    """``M^-1 B`` column by column, from the factor ``H`` of :func:`ltdl`."""
    n = len(parents)
    inv_d = [1 / H[k][k] for k in range(n)]
    columns = []
    for c in range(B.shape[1]):
        b = [B[k, c] for k in range(n)]
        for k in reversed(range(n)):  # L^T y = b
            i = parents[k]
            while i >= 0:
                b[i] = b[i] - H[k][i] * b[k]
                i = parents[i]
        b = [b[k] * inv_d[k] for k in range(n)]  # D z = y
        for k in range(n):  # L x = z
            i = parents[k]
            while i >= 0:
                b[k] = b[k] - H[k][i] * b[i]
                i = parents[i]
        columns.append(ca.vertcat(*b))
    return ca.horzcat(*columns)


def euler_jacobians(a, da_dq, da_dv, Minv, q, v, dt):
    """``(x_next, fx, fu)`` of the semi-implicit Euler step from the acceleration partials.

    Works on symbolic and on numeric (DM / numpy) arguments alike.
    """
    n = q.shape[0]
    eye = ca.DM.eye(n)
    v_next = v + dt * a
    dv_dx = ca.horzcat(dt * da_dq, eye + dt * da_dv)
    fx = ca.vertcat(ca.horzcat(eye, ca.DM(n, n)) + dt * dv_dx, dv_dx)
    fu = ca.vertcat(dt**2 * Minv, dt * Minv)
    return ca.vertcat(q + dt * v_next, v_next), fx, fu


def acceleration_derivatives(sym, q, v, u, rnea_partials=None):
    """``(a, da/dq, da/dv, M^-1)`` at ``a = ABA(q, v, u)``, from the RNEA partials at ``a``.

    ``rnea_partials(sym, q, v, a) -> (dtau/dq, dtau/dv, M)`` defaults to the analytic
    ``sym.rnea_derivatives``; the formulation benchmark swaps in alternatives."""
    n = sym.nv
    a = sym.aba(q, v, u)
    dtau_dq, dtau_dv, M = (rnea_partials or type(sym).rnea_derivatives)(sym, q, v, a)
    parents = [j.parent for j in sym.joints]
    da = ltdl_solve(ltdl(M, parents), parents, ca.horzcat(-dtau_dq, -dtau_dv, ca.DM.eye(n)))
    return a, da[:, :n], da[:, n : 2 * n], symmetric_from_upper(da[:, 2 * n :])


def step_derivatives(sym, q, v, u, dt, rnea_partials=None):
    """``(x_next, fx, fu)`` of the semi-implicit Euler step of ``sym`` (a SymbolicModel)."""
    a, da_dq, da_dv, Minv = acceleration_derivatives(sym, q, v, u, rnea_partials)
    return euler_jacobians(a, da_dq, da_dv, Minv, q, v, dt)


def rnea_hessian(sym, q, v, a, y):
    """``(K, K_aq)``: the second derivatives of ``y . ID(q, v, a)`` (RNEA) at fixed ``y``,
    ``K`` over ``(q, v)`` (``2 nv x 2 nv``) and ``K_aq = d2 / da dq`` (``nv x nv``, rows ``a``);
    the others are zero (ID is linear in ``a``, and ``M`` depends on ``q`` alone).

    They give the curvature of the semi-implicit Euler step along a costate ``w`` of ``x'``
    (what DDP's and Newton's models need beyond Gauss-Newton): only ``a = ABA(q, v, u)`` is
    nonlinear in ``f``, ``w . f = w_q . q + c . (v + dt a)`` with ``c = dt w_q + w_v``, and
    ``a`` is defined by ``ID(q, v, a) = u``; differentiated twice along ``p = (q, v, a)``,
    ``dp/dz = D = [I 0 0; 0 I 0; da/dq da/dv M^-1]`` (``z = (x, u)``), that gives
    ``M d2a = -D^T (d2 ID / dp2) D``, so ``d2 (w . f) / dz2 = -dt D^T K_p D`` with ``y = M^-1 c``.
    The Rust side assembles it from the step's Jacobians (``D`` is in ``fx`` and ``fu``);
    RNEA's second derivatives are about half the instructions of ABA's."""
    s = ca.dot(y, sym.rnea(q, v, a))
    K = ca.hessian(s, ca.vertcat(q, v))[0]
    K_aq = ca.jacobian(ca.gradient(s, a), q)
    return K, K_aq
