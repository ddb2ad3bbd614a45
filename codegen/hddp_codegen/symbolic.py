"""Symbolic rigid-body dynamics over CasADi SX, driven by a ``pinocchio.Model``.

Conventions (Pinocchio's throughout):

* A spatial motion is the 6-vector ``(v, w)``: linear part first, then angular.
  A spatial force is ``(f, n)``: force first, then torque.
* A placement ``aMb`` is the pair ``(R, p)`` that maps coordinates in frame b
  to coordinates in frame a: ``x_a = R x_b + p``.
* A spatial inertia is its 6x6 matrix ``I`` (so inertia times motion is
  ``I @ m``, a force).
* Joint frames move with their child body; ``oMi`` places joint i in the world
  and ``liMi`` places it in its parent joint's frame.
* ``q, v, a, tau`` are column vectors of length ``nv``, one coordinate per
  joint in Pinocchio's ``idx_v`` order. A continuous joint takes one angle
  here, where Pinocchio stores ``(cos, sin)``; hence ``nq == nv`` always.
* SI units; gravity is ``model.gravity``, entered as the base acceleration
  ``-g`` as Pinocchio does; joint armature is added to the joint inertia.

Only fixed-base models whose joints are all 1-DoF revolute, continuous or
prismatic (aligned or not) are supported; anything else raises
:class:`UnsupportedJointError`.
"""

import difflib
from dataclasses import dataclass

import casadi as ca
import numpy as np
import pinocchio as pin

REVOLUTE_KINDS = ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned")
CONTINUOUS_KINDS = (
    "JointModelRUBX",
    "JointModelRUBY",
    "JointModelRUBZ",
    "JointModelRevoluteUnboundedUnaligned",
)
PRISMATIC_KINDS = ("JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned")
SUPPORTED_KINDS = REVOLUTE_KINDS + CONTINUOUS_KINDS + PRISMATIC_KINDS


class UnsupportedJointError(ValueError):
    """A joint of the model is not a 1-DoF revolute, continuous or prismatic joint."""


class UnknownFrameError(KeyError):
    """No frame of the model has the requested name."""

    def __str__(self):
        return str(self.args[0])


# --- Spatial algebra -------------------------------------------------------


def compose(aMb, bMc):
    """Placement ``aMc = aMb * bMc``."""
    R_ab, p_ab = aMb
    R_bc, p_bc = bMc
    return ca.mtimes(R_ab, R_bc), p_ab + ca.mtimes(R_ab, p_bc)


def act_motion(aMb, m):
    """Motion ``m`` given in frame b, expressed in frame a."""
    R, p = aMb
    w = ca.mtimes(R, m[3:])
    return ca.vertcat(ca.mtimes(R, m[:3]) + ca.cross(p, w), w)


def act_inv_motion(aMb, m):
    """Motion ``m`` given in frame a, expressed in frame b (inverse action)."""
    R, p = aMb
    w = m[3:]
    return ca.vertcat(ca.mtimes(R.T, m[:3] - ca.cross(p, w)), ca.mtimes(R.T, w))


def act_force(aMb, f):
    """Force ``f`` given in frame b, expressed in frame a."""
    R, p = aMb
    force = ca.mtimes(R, f[:3])
    return ca.vertcat(force, ca.mtimes(R, f[3:]) + ca.cross(p, force))


def act_inertia(aMb, I):
    """Spatial inertia ``I`` (6x6) given in frame b, expressed in frame a.

    Equals ``Xf I Xf^T`` with ``Xf`` the force action matrix of ``aMb``,
    written blockwise; only the upper triangle is computed.
    """
    R, p = aMb
    P = ca.skew(p)
    A = ca.mtimes([R, I[:3, :3], R.T])
    B = ca.mtimes([R, I[:3, 3:], R.T])
    C = ca.mtimes([R, I[3:, 3:], R.T])
    B_new = B - ca.mtimes(A, P)
    C_new = C + ca.mtimes(P, B_new) - ca.mtimes(B.T, P)
    return symmetric_from_upper(ca.blockcat([[A, B_new], [B_new.T, C_new]]))


def rigid_inertia(mass, com, inertia_com):
    """6x6 spatial inertia of a body from its mass, centre of mass and inertia about it."""
    C = ca.skew(com)
    return ca.blockcat(
        [
            [mass * ca.DM.eye(3), -mass * C],
            [mass * C, symmetric_from_upper(inertia_com - mass * ca.mtimes(C, C))],
        ]
    )


def motion_cross(m1, m2):
    """Motion cross product ``m1 x m2``."""
    v1, w1, v2, w2 = m1[:3], m1[3:], m2[:3], m2[3:]
    return ca.vertcat(ca.cross(w1, v2) + ca.cross(v1, w2), ca.cross(w1, w2))


def force_cross(m, f):
    """Dual cross product ``m x* f`` of a motion and a force."""
    v, w, force, torque = m[:3], m[3:], f[:3], f[3:]
    return ca.vertcat(ca.cross(w, force), ca.cross(w, torque) + ca.cross(v, force))


def symmetric_from_upper(X):
    """Symmetric matrix whose entries all come from the upper triangle of ``X``."""
    return ca.triu(X) + ca.triu(X, False).T


# --- Model -----------------------------------------------------------------


@dataclass(frozen=True)
class _Joint:
    """Numeric data of one 1-DoF joint, read once from the Pinocchio model."""

    name: str
    parent: int  # index into SymbolicModel.joints; -1 for the world
    placement: tuple  # (R, p) of the joint frame in the parent joint frame at q = 0
    S: ca.DM  # motion subspace (6x1) in the joint frame
    kind: str  # Pinocchio's shortname
    mass: float  # of the child body
    com: ca.DM  # centre of mass of the child body in the joint frame
    inertia_com: ca.DM  # rotational inertia about the centre of mass, joint axes
    armature: float

    @property
    def inertia(self):
        """6x6 spatial inertia of the child body in the joint frame."""
        return rigid_inertia(self.mass, self.com, self.inertia_com)

    @property
    def prismatic(self):
        """True for a translation along the axis, false for a rotation about it."""
        return self.kind in PRISMATIC_KINDS

    @property
    def continuous(self):
        """True where Pinocchio stores the angle as (cos, sin)."""
        return self.kind in CONTINUOUS_KINDS


class SymbolicModel:
    """Symbolic kinematics and dynamics of a fixed-base ``pinocchio.Model``.

    See the module docstring for conventions. ``joints[k]`` is the joint of
    velocity index ``k``.
    """

    def __init__(self, model: pin.Model):
        q_neutral = pin.neutral(model)
        joints = []
        for i in range(1, model.njoints):
            jm = model.joints[i]
            kind = jm.shortname()
            if kind not in SUPPORTED_KINDS:
                raise UnsupportedJointError(
                    f"joint '{model.names[i]}' is a {kind}; supported kinds: {', '.join(SUPPORTED_KINDS)}"
                )
            # The motion subspace is the one uniform way to read the axis of
            # every kind (RevoluteUnboundedUnaligned exposes no `axis`).
            jd = jm.createData()
            jm.calc(jd, q_neutral)
            M, body = model.jointPlacements[i], model.inertias[i]
            joints.append(
                _Joint(
                    name=model.names[i],
                    parent=model.parents[i] - 1,
                    placement=(ca.DM(M.rotation), ca.DM(M.translation)),
                    S=ca.DM(np.asarray(jd.S).reshape(6, 1)),
                    kind=kind,
                    mass=body.mass,
                    com=ca.DM(body.lever),
                    inertia_com=ca.DM(body.inertia),
                    armature=float(model.armature[jm.idx_v]),
                )
            )
        self.joints = tuple(joints)
        self.nv = len(joints)
        self.gravity_acceleration = ca.vertcat(-ca.DM(model.gravity.linear), ca.DM.zeros(3))
        self._frames = {}  # name -> (parent joint index, placement); the first frame of a name wins
        for f in model.frames:
            placement = (ca.DM(f.placement.rotation), ca.DM(f.placement.translation))
            self._frames.setdefault(f.name, (f.parentJoint - 1, placement))

    # --- Kinematics ---

    def joint_motion(self, k, qk):
        """Placement of joint ``k``'s frame after moving its coordinate by ``qk``."""
        S = self.joints[k].S
        if self.joints[k].prismatic:
            return ca.DM.eye(3), S[:3] * qk
        axis = S[3:]
        aaT = ca.mtimes(axis, axis.T)
        R = aaT + ca.cos(qk) * (ca.DM.eye(3) - aaT) + ca.sin(qk) * ca.skew(axis)
        return R, ca.DM.zeros(3)

    def local_placements(self, q):
        """``liMi`` of every joint: its placement in the parent joint frame."""
        return [compose(j.placement, self.joint_motion(k, q[k])) for k, j in enumerate(self.joints)]

    def joint_placements(self, q):
        """``oMi`` of every joint: its placement in the world."""
        oM = []
        for j, liMi in zip(self.joints, self.local_placements(q)):
            oM.append(liMi if j.parent < 0 else compose(oM[j.parent], liMi))
        return oM

    def _frame(self, name):
        """(parent joint index, placement in that joint frame) of a frame."""
        try:
            return self._frames[name]
        except KeyError:
            close = difflib.get_close_matches(name, self._frames, n=5)
            raise UnknownFrameError(f"no frame named '{name}'; close names: {close}") from None

    def frame_placement(self, q, frame_name):
        """``oMf = (R, p)``: the frame's placement in the world."""
        k, jMf = self._frame(frame_name)
        return jMf if k < 0 else compose(self.joint_placements(q)[k], jMf)

    def frame_position(self, q, frame_name):
        """Position of the frame's origin in the world (3-vector)."""
        return self.frame_placement(q, frame_name)[1]

    def support(self, k):
        """Indices of joint ``k`` and its ancestors, root first."""
        chain = []
        while k >= 0:
            chain.append(k)
            k = self.joints[k].parent
        return chain[::-1]

    def frame_jacobian(self, q, frame_name):
        """Frame Jacobian (6 x nv) in Pinocchio's LOCAL_WORLD_ALIGNED convention.

        Rows: linear velocity of the frame origin, then angular velocity, both
        in world axes.
        """
        k, jMf = self._frame(frame_name)
        J = ca.SX(6, self.nv)
        if k < 0:
            return J
        oM = self.joint_placements(q)
        at_frame = (ca.DM.eye(3), compose(oM[k], jMf)[1])
        for i in self.support(k):
            J[:, i] = act_inv_motion(at_frame, act_motion(oM[i], self.joints[i].S))
        return J

    # --- Dynamics ---

    def _velocities(self, X, v):
        """Spatial velocity of every body in its joint frame, given the ``liMi`` ``X``."""
        vel = []
        for k, j in enumerate(self.joints):
            vel.append(j.S * v[k] + (0 if j.parent < 0 else act_inv_motion(X[k], vel[j.parent])))
        return vel

    def _parent_acceleration(self, X, acc, k):
        """Acceleration of joint ``k``'s parent expressed in joint ``k``'s frame."""
        parent = self.joints[k].parent
        return act_inv_motion(X[k], self.gravity_acceleration if parent < 0 else acc[parent])

    def rnea(self, q, v, a):
        """Joint torques of inverse dynamics (recursive Newton-Euler)."""
        X = self.local_placements(q)
        vel = self._velocities(X, v)
        acc, force = [], []
        for k, j in enumerate(self.joints):
            acc.append(self._parent_acceleration(X, acc, k) + j.S * a[k] + motion_cross(vel[k], j.S * v[k]))
            force.append(ca.mtimes(j.inertia, acc[k]) + force_cross(vel[k], ca.mtimes(j.inertia, vel[k])))
        tau = [None] * self.nv
        for k in reversed(range(self.nv)):
            j = self.joints[k]
            tau[k] = ca.mtimes(j.S.T, force[k]) + j.armature * a[k]
            if j.parent >= 0:
                force[j.parent] = force[j.parent] + act_force(X[k], force[k])
        return ca.vertcat(*tau)

    def rnea_derivatives(self, q, v, a):
        """``(dtau/dq, dtau/dv, M)`` of RNEA, analytically, in the world frame.

        The algorithm of Carpentier and Mansard (RSS 2018), as in Pinocchio's
        ``computeRNEADerivatives``; ``M = dtau/da`` is the mass matrix. With
        ``J_k`` the world motion subspace of joint k and ``psi_k = v_parent x J_k``,
        a body k below joint j obeys ``dv_k/dq_j = J_j x v_k + psi_j`` and
        ``da_k/dq_j = J_j x a_k + dAdq_j + psi_j x v_k``.
        """
        oM = self.joint_placements(q)
        zero = ca.DM.zeros(6)
        psi_sym = ca.SX.sym("psi", 6)
        J, psi, vel, acc, dAdq = [], [], [], [], []
        Y, B, F = [], [], []  # per body, then summed over subtrees in place
        for k, j in enumerate(self.joints):
            v_par = zero if j.parent < 0 else vel[j.parent]
            a_par = self.gravity_acceleration if j.parent < 0 else acc[j.parent]
            J.append(act_motion(oM[k], j.S))
            psi.append(motion_cross(v_par, J[k]))
            vel.append(v_par + J[k] * v[k])
            acc.append(a_par + J[k] * a[k] + psi[k] * v[k])
            dAdq.append(motion_cross(a_par, J[k]) + motion_cross(v_par, psi[k]))
            R, p = oM[k]
            Y.append(rigid_inertia(j.mass, ca.mtimes(R, j.com) + p, ca.mtimes([R, j.inertia_com, R.T])))
            h = ca.mtimes(Y[k], vel[k])
            F.append(ca.mtimes(Y[k], acc[k]) + force_cross(vel[k], h))
            # B psi: change of F when v changes by psi and a by psi x v (a linear
            # map of psi, whose matrix casadi.jacobian extracts).
            dF = ca.mtimes(Y[k], motion_cross(psi_sym, vel[k])) + force_cross(psi_sym, h)
            B.append(ca.jacobian(dF + force_cross(vel[k], ca.mtimes(Y[k], psi_sym)), psi_sym))
        for k in reversed(range(self.nv)):
            parent = self.joints[k].parent
            if parent >= 0:
                Y[parent], B[parent], F[parent] = Y[parent] + Y[k], B[parent] + B[k], F[parent] + F[k]
        dtau_dq, dtau_dv, M = (ca.SX(self.nv, self.nv) for _ in range(3))
        for i in range(self.nv):
            YJ, BJ = ca.mtimes(Y[i], J[i]), ca.mtimes(B[i].T, J[i])
            dFdq = ca.mtimes(Y[i], dAdq[i]) + ca.mtimes(B[i], psi[i]) + force_cross(J[i], F[i])
            dFdv = 2 * ca.mtimes(Y[i], psi[i]) + ca.mtimes(B[i], J[i])
            for j in self.support(i):  # j is i or an ancestor of i
                dtau_dq[i, j] = ca.dot(YJ, dAdq[j]) + ca.dot(BJ, psi[j])
                dtau_dv[i, j] = 2 * ca.dot(YJ, psi[j]) + ca.dot(BJ, J[j])
                M[i, j] = M[j, i] = ca.dot(YJ, J[j])
                if j != i:
                    dtau_dq[j, i] = ca.dot(J[j], dFdq)
                    dtau_dv[j, i] = ca.dot(J[j], dFdv)
            M[i, i] += self.joints[i].armature
        return dtau_dq, dtau_dv, M

    def gravity(self, q):
        """Generalized gravity torques, ``rnea(q, 0, 0)``."""
        zero = ca.DM.zeros(self.nv)
        return self.rnea(q, zero, zero)

    def crba(self, q):
        """Joint-space mass matrix (full, symmetric), composite-rigid-body algorithm."""
        X = self.local_placements(q)
        Ic = [j.inertia for j in self.joints]
        M = ca.SX(self.nv, self.nv)
        for k in reversed(range(self.nv)):
            j = self.joints[k]
            F = ca.mtimes(Ic[k], j.S)
            M[k, k] = ca.mtimes(j.S.T, F) + j.armature
            i = k
            while self.joints[i].parent >= 0:
                F = act_force(X[i], F)
                i = self.joints[i].parent
                M[i, k] = M[k, i] = ca.mtimes(self.joints[i].S.T, F)
            if j.parent >= 0:
                Ic[j.parent] = Ic[j.parent] + act_inertia(X[k], Ic[k])
        return M

    def aba(self, q, v, tau):
        """Joint accelerations of forward dynamics (articulated-body algorithm, local frames)."""
        X = self.local_placements(q)
        vel = self._velocities(X, v)
        bias = [motion_cross(vel[k], j.S * v[k]) for k, j in enumerate(self.joints)]
        IA = [j.inertia for j in self.joints]
        pA = [force_cross(vel[k], ca.mtimes(j.inertia, vel[k])) for k, j in enumerate(self.joints)]
        U, Dinv, u = [None] * self.nv, [None] * self.nv, [None] * self.nv
        for k in reversed(range(self.nv)):
            j = self.joints[k]
            U[k] = ca.mtimes(IA[k], j.S)
            Dinv[k] = 1 / (ca.mtimes(j.S.T, U[k]) + j.armature)
            u[k] = tau[k] - ca.mtimes(j.S.T, pA[k])
            if j.parent >= 0:
                Ia = IA[k] - symmetric_from_upper(ca.mtimes(U[k] * Dinv[k], U[k].T))
                pa = pA[k] + ca.mtimes(Ia, bias[k]) + U[k] * (Dinv[k] * u[k])
                IA[j.parent] = IA[j.parent] + act_inertia(X[k], Ia)
                pA[j.parent] = pA[j.parent] + act_force(X[k], pa)
        acc, qdd = [], []
        for k, j in enumerate(self.joints):
            a_k = self._parent_acceleration(X, acc, k) + bias[k]
            qdd.append(Dinv[k] * (u[k] - ca.mtimes(U[k].T, a_k)))
            acc.append(a_k + j.S * qdd[k])
        return ca.vertcat(*qdd)

    def step(self, q, v, u, dt):
        """Semi-implicit Euler step ``x' = (q + dt v', v')`` with ``v' = v + dt aba(q, v, u)``."""
        v_next = v + dt * self.aba(q, v, u)
        return ca.vertcat(q + dt * v_next, v_next)
