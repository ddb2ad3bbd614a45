"""Checks of hddp_codegen.symbolic, and of the recommended step Jacobians, against Pinocchio."""

from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from hddp_codegen.derivatives import euler_jacobians, rnea_hessian
from hddp_codegen.formulations import step_function
from hddp_codegen.robots import COMAN, catalog_source, load_reduced
from hddp_codegen.symbolic import SymbolicModel, UnknownFrameError, UnsupportedJointError

# example-robot-data 6 ships data only, in the cmeel prefix that also holds pinocchio.
PANDA_URDF = (
    Path(pin.__file__).resolve().parents[4]
    / "share/example-robot-data/robots/panda_description/urdf/panda.urdf"
)
N_POINTS = 25
DT = 0.005

INERTIAL = """<inertial><origin xyz="{xyz}" rpy="{rpy}"/><mass value="{m}"/>
  <inertia ixx="0.02" ixy="0.001" ixz="-0.002" iyy="0.03" iyz="0.003" izz="0.025"/></inertial>"""

# A branching tree with every supported joint kind: continuous (aligned and
# not), revolute (aligned and not), prismatic (aligned and not), plus a
# fixed tool frame.
SYNTHETIC_URDF = f"""<robot name="synthetic">
  <link name="base"/>
  <link name="l1">{INERTIAL.format(xyz="0.1 0.02 -0.03", rpy="0.1 0.2 0.3", m=1.5)}</link>
  <link name="l2">{INERTIAL.format(xyz="0 0.2 0.05", rpy="0 0.3 0", m=0.8)}</link>
  <link name="l3">{INERTIAL.format(xyz="0.05 0 0.1", rpy="0.4 0 -0.2", m=0.6)}</link>
  <link name="l4">{INERTIAL.format(xyz="0 -0.05 0.02", rpy="0 0 0", m=0.4)}</link>
  <link name="l5">{INERTIAL.format(xyz="0.02 0.03 0", rpy="0.3 0.1 0", m=0.3)}</link>
  <link name="l6">{INERTIAL.format(xyz="0.01 0 -0.04", rpy="0 0 0.5", m=0.2)}</link>
  <link name="tool"/>
  <joint name="continuous_z" type="continuous"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.3" rpy="0.2 -0.1 0.4"/><axis xyz="0 0 1"/></joint>
  <joint name="continuous_tilted" type="continuous"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.3 0 0" rpy="0 0 0"/><axis xyz="1 2 3"/></joint>
  <joint name="revolute_tilted" type="revolute"><parent link="l2"/><child link="l3"/>
    <origin xyz="0 0.25 0.1" rpy="0.5 0 0.1"/><axis xyz="0.3 -0.5 0.8"/>
    <limit lower="-2" upper="1.5" effort="10" velocity="5"/></joint>
  <joint name="prismatic_tilted" type="prismatic"><parent link="l3"/><child link="l4"/>
    <origin xyz="0.1 0 0.2" rpy="0 0.2 0"/><axis xyz="0.6 0.8 0.1"/>
    <limit lower="-0.2" upper="0.3" effort="10" velocity="1"/></joint>
  <joint name="revolute_x" type="revolute"><parent link="l1"/><child link="l5"/>
    <origin xyz="0 -0.2 0.1" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-1" upper="1" effort="10" velocity="5"/></joint>
  <joint name="prismatic_y" type="prismatic"><parent link="l5"/><child link="l6"/>
    <origin xyz="0 0 0.15" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-0.1" upper="0.1" effort="10" velocity="1"/></joint>
  <joint name="tool_joint" type="fixed"><parent link="l4"/><child link="tool"/>
    <origin xyz="0.05 0.02 0.1" rpy="0.3 0.2 0.1"/></joint>
</robot>
"""


def load_coman():
    if not COMAN.source_available():
        pytest.skip(f"the CoMan reference {COMAN.source} is not beside this checkout")
    return load_reduced(catalog_source(COMAN), COMAN.keep)


def load_panda():
    return pin.buildModelFromUrdf(str(PANDA_URDF))


def load_synthetic(tmp_path):
    path = tmp_path / "synthetic.urdf"
    path.write_text(SYNTHETIC_URDF)
    model = pin.buildModelFromUrdf(str(path))
    model.armature = np.linspace(0.01, 0.06, model.nv)
    return model


ROBOTS = {
    "coman": (load_coman, ["l_wrist", "r_wrist", "torso"]),
    "panda": (load_panda, ["panda_hand_tcp", "panda_hand", "panda_leftfinger"]),
    "synthetic": (load_synthetic, ["tool", "l6", "l2", "base"]),
}


class Robot:
    """A Pinocchio model, its symbolic twin, CasADi functions of it and random points."""

    def __init__(self, model, frames):
        self.model, self.frames = model, frames
        self.data = model.createData()
        self.sym = SymbolicModel(model)
        nv = model.nv
        q, v, a = (ca.SX.sym(name, nv) for name in "qva")
        ddq = self.sym.aba(q, v, a)
        self.dynamics = ca.Function(
            "dynamics",
            [q, v, a],
            [ddq, self.sym.rnea(q, v, a), self.sym.gravity(q), self.sym.crba(q)]
            + [ca.jacobian(ddq, x) for x in (q, v, a)]
            + [self.sym.step(q, v, a, DT)]
            + list(self.sym.rnea_derivatives(q, v, a)),
        )
        self.step_jacobians = step_function(self.sym, DT)
        y = ca.SX.sym("y", nv)
        self.rnea_hessian = ca.Function("rnea_hessian", [q, v, a, y], list(rnea_hessian(self.sym, q, v, a, y)))
        outs = []
        for name in frames:
            R, p = self.sym.frame_placement(q, name)
            outs += [R, p, self.sym.frame_position(q, name), self.sym.frame_jacobian(q, name)]
        self.kinematics = ca.Function("kinematics", [q], outs)
        rng = np.random.default_rng(0)
        # (q, v, z): z serves as the torque of ABA and as the acceleration of RNEA.
        self.points = [
            (self.random_q(rng), rng.uniform(-2, 2, nv), rng.uniform(-5, 5, nv)) for _ in range(N_POINTS)
        ]

    def random_q(self, rng):
        """One coordinate per joint: uniform within limits, or in [-pi, pi] if continuous."""
        lower, upper = self.model.lowerPositionLimit, self.model.upperPositionLimit
        return np.array(
            [
                rng.uniform(-np.pi, np.pi) if j.continuous else rng.uniform(lower[jm.idx_q], upper[jm.idx_q])
                for j, jm in zip(self.sym.joints, self.model.joints[1:])
            ]
        )

    def pin_q(self, q):
        """Pinocchio configuration of our q: continuous joints as (cos, sin)."""
        parts = [[np.cos(x), np.sin(x)] if j.continuous else [x] for j, x in zip(self.sym.joints, q)]
        return np.concatenate(parts)


@pytest.fixture(scope="module", params=list(ROBOTS))
def robot(request, tmp_path_factory):
    load, frames = ROBOTS[request.param]
    args = (tmp_path_factory.mktemp("urdf"),) if request.param == "synthetic" else ()
    return Robot(load(*args), frames)


def assert_close(actual, expected):
    expected = np.asarray(expected, dtype=float)
    actual = np.asarray(actual, dtype=float).reshape(expected.shape)
    error = np.max(np.abs(actual - expected))
    assert error <= 1e-10 * max(1.0, np.max(np.abs(expected))), f"max abs error {error:.3e}"


def symmetric(upper):
    return np.triu(upper) + np.triu(upper, 1).T


def test_dynamics(robot):
    m, d = robot.model, robot.data
    for q, v, tau in robot.points:
        qp = robot.pin_q(q)
        outputs = robot.dynamics(q, v, tau)
        ddq, rnea, grav, mass, ddq_dq, ddq_dv, ddq_dtau, x_next, dtau_dq, dtau_dv, dtau_da = outputs
        assert_close(ddq, pin.aba(m, d, qp, v, tau))
        assert_close(rnea, pin.rnea(m, d, qp, v, tau))
        assert_close(grav, pin.computeGeneralizedGravity(m, d, qp))
        assert_close(mass, symmetric(pin.crba(m, d, qp)))
        ref_dq, ref_dv, ref_minv = pin.computeABADerivatives(m, d, qp, v, tau)
        assert_close(ddq_dq, ref_dq)
        assert_close(ddq_dv, ref_dv)
        assert_close(ddq_dtau, symmetric(ref_minv))
        v_next = v + DT * pin.aba(m, d, qp, v, tau)
        x_next = np.asarray(x_next).ravel()
        assert_close(x_next, np.concatenate([q + DT * v_next, v_next]))
        assert_close(robot.pin_q(x_next[: m.nv]), pin.integrate(m, qp, DT * v_next))
        ref_dq, ref_dv, ref_da = pin.computeRNEADerivatives(m, d, qp, v, tau)
        assert_close(dtau_dq, ref_dq)
        assert_close(dtau_dv, ref_dv)
        assert_close(dtau_da, symmetric(ref_da))


def test_step_jacobians(robot):
    """The recommended formulation of (x_next, fx, fu) against computeABADerivatives."""
    m, d = robot.model, robot.data
    for q, v, tau in robot.points:
        qp = robot.pin_q(q)
        # computeABADerivatives returns views into `d`: copy before calling Pinocchio again.
        da_dq, da_dv, Minv = (np.array(r) for r in pin.computeABADerivatives(m, d, qp, v, tau))
        expected = euler_jacobians(pin.aba(m, d, qp, v, tau), da_dq, da_dv, symmetric(Minv), q, v, DT)
        for actual, ref in zip(robot.step_jacobians(np.concatenate([q, v]), tau), expected):
            assert_close(actual, ref)


def test_rnea_hessian(robot):
    """RNEA's second derivatives weighted by y (the step curvature's) against central
    differences of Pinocchio's analytic computeRNEADerivatives."""
    m, d = robot.model, robot.data
    rng = np.random.default_rng(1)
    nv, h = m.nv, 1e-6

    def weighted(q, v, a, y):  # y^T [dtau/dq, dtau/dv] and M y
        dq, dv, da = (np.array(r) for r in pin.computeRNEADerivatives(m, d, robot.pin_q(q), v, a))
        return np.concatenate([y @ dq, y @ dv]), symmetric(da) @ y

    for q, v, a in robot.points[:8]:
        y = rng.normal(size=nv)
        K, K_aq = (np.array(r) for r in robot.rnea_hessian(q, v, a, y))
        expected, expected_aq = np.zeros((2 * nv, 2 * nv)), np.zeros((nv, nv))
        for j in range(2 * nv):
            step = np.zeros(2 * nv)
            step[j] = h
            (gp, mp), (gm, mm) = (weighted(q + s[:nv], v + s[nv:], a, y) for s in (step, -step))
            expected[:, j] = (gp - gm) / (2 * h)
            if j < nv:
                expected_aq[:, j] = (mp - mm) / (2 * h)
        scale = max(1.0, np.max(np.abs(expected)))
        assert np.max(np.abs(K - expected)) <= 1e-6 * scale
        assert np.max(np.abs(K_aq - expected_aq)) <= 1e-6 * max(1.0, np.max(np.abs(expected_aq)))
        assert np.max(np.abs(K - K.T)) <= 1e-12 * scale


def test_kinematics(robot):
    m, d = robot.model, robot.data
    for q, _, _ in robot.points:
        qp = robot.pin_q(q)
        pin.framesForwardKinematics(m, d, qp)
        outs = iter(robot.kinematics(q))
        for name in robot.frames:
            fid = m.getFrameId(name)
            R, p, position, J = (next(outs) for _ in range(4))
            assert_close(R, d.oMf[fid].rotation)
            assert_close(p, d.oMf[fid].translation)
            assert_close(position, d.oMf[fid].translation)
            assert_close(J, pin.computeFrameJacobian(m, d, qp, fid, pin.LOCAL_WORLD_ALIGNED))


def test_synthetic_covers_every_joint_family(tmp_path):
    kinds = [j.shortname() for j in load_synthetic(tmp_path).joints[1:]]
    assert kinds == [
        "JointModelRUBZ",
        "JointModelRevoluteUnboundedUnaligned",
        "JointModelRevoluteUnaligned",
        "JointModelPrismaticUnaligned",
        "JointModelRX",
        "JointModelPY",
    ]


@pytest.mark.parametrize("joint_type", ["floating", "planar"])
def test_unsupported_joint(tmp_path, joint_type):
    path = tmp_path / "bad.urdf"
    path.write_text(
        f"""<robot name="bad"><link name="base"/>
        <link name="body">{INERTIAL.format(xyz="0 0 0", rpy="0 0 0", m=1)}</link>
        <joint name="bad_joint" type="{joint_type}"><parent link="base"/><child link="body"/></joint>
        </robot>"""
    )
    with pytest.raises(UnsupportedJointError, match="bad_joint.*JointModel.*supported kinds"):
        SymbolicModel(pin.buildModelFromUrdf(str(path)))


def test_unknown_frame_lists_close_names():
    sym = SymbolicModel(load_panda())
    with pytest.raises(UnknownFrameError, match="panda_hand_tcp") as info:
        sym.frame_position(ca.SX.sym("q", sym.nv), "panda_hand_tpc")
    assert isinstance(info.value, KeyError)
