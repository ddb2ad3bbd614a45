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


def step_derivatives(sym, q, v, u, dt, rnea_partials=None):
    """``(x_next, fx, fu)`` of the semi-implicit Euler step of ``sym`` (a SymbolicModel).

    ``rnea_partials(sym, q, v, a) -> (dtau/dq, dtau/dv, M)`` defaults to the analytic
    ``sym.rnea_derivatives``; the formulation benchmark swaps in alternatives."""
    n = sym.nv
    a = sym.aba(q, v, u)
    dtau_dq, dtau_dv, M = (rnea_partials or type(sym).rnea_derivatives)(sym, q, v, a)
    parents = [j.parent for j in sym.joints]
    da = ltdl_solve(ltdl(M, parents), parents, ca.horzcat(-dtau_dq, -dtau_dv, ca.DM.eye(n)))
    Minv = symmetric_from_upper(da[:, 2 * n :])
    return euler_jacobians(a, da[:, :n], da[:, n : 2 * n], Minv, q, v, dt)
