"""The derived models under models/: reproducible byte for byte, and dynamically identical to
Pinocchio's own reduction of the reference URDF; the writer's output reads back unchanged."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import requires_shared

from hddp_codegen.__main__ import derived_model_text
from hddp_codegen.robots import CATALOG, ROOT, RobotError, catalog_source, load_reduced, random_state
from hddp_codegen.urdf_writer import write_urdf


def _derive(name: str) -> str:
    model = CATALOG[name]
    return derived_model_text(model, catalog_source(model), f"scripts/codegen derive-model {name}")


@requires_shared
def test_coman_is_reproducible_byte_for_byte():
    assert _derive("coman") == (ROOT / "models" / "coman.urdf").read_text()


def test_panda_is_reproducible_byte_for_byte():
    assert _derive("panda") == (ROOT / "models" / "panda.urdf").read_text()


def _assert_same_dynamics(reference: pin.Model, derived: pin.Model, frames: list[str]):
    assert list(reference.names) == list(derived.names)
    rng = np.random.default_rng(7)
    dr, dd = reference.createData(), derived.createData()
    for _ in range(10):
        q, v, tau = random_state(reference, rng)
        for f in (pin.aba, pin.rnea):
            a, b = f(reference, dr, q, v, tau), f(derived, dd, q, v, tau)
            assert np.abs(a - b).max() <= 1e-12 * max(1.0, np.abs(a).max())
        pin.framesForwardKinematics(reference, dr, q)
        pin.framesForwardKinematics(derived, dd, q)
        for name in frames:
            a = dr.oMf[reference.getFrameId(name)].homogeneous
            b = dd.oMf[derived.getFrameId(name)].homogeneous
            assert np.abs(a - b).max() <= 1e-12


@requires_shared
def test_coman_model_equals_pinocchio_reduction_of_the_reference():
    model = CATALOG["coman"]
    reference = load_reduced(catalog_source(model), model.keep, model.lock)
    derived = pin.buildModelFromUrdf(str(model.output))
    assert derived.nv == 11
    every_link = [f.name for f in reference.frames if f.type == pin.FrameType.BODY]
    _assert_same_dynamics(reference, derived, every_link)
    # The facts of the reference model's README.
    data = derived.createData()
    g = pin.computeGeneralizedGravity(derived, data, np.zeros(11))
    np.testing.assert_allclose(g[:2], [-0.025, 2.94], atol=5e-3)
    pin.framesForwardKinematics(derived, data, np.zeros(11))
    np.testing.assert_allclose(data.oMf[derived.getFrameId("l_wrist")].translation, [0.0053, 0.1558, -0.0757], atol=1e-4)


def test_panda_model_equals_the_example_robot_data_model():
    model = CATALOG["panda"]
    reference = load_reduced(catalog_source(model))
    derived = pin.buildModelFromUrdf(str(model.output))
    _assert_same_dynamics(reference, derived, ["panda_hand_tcp", "panda_leftfinger", "panda_link8"])


def test_unknown_joint_is_a_clear_error():
    with pytest.raises(RobotError, match="unknown joint 'elbow'.*panda_joint1"):
        load_reduced(catalog_source(CATALOG["panda"]), keep=["elbow"])


def test_writer_rejects_joints_it_cannot_represent():
    free = pin.Model()
    free.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "ball")
    free.addFrame(pin.Frame("root", 0, 0, pin.SE3.Identity(), pin.FrameType.BODY))
    free.addFrame(pin.Frame("ball_link", 1, 0, pin.SE3.Identity(), pin.FrameType.BODY))
    with pytest.raises(RobotError, match="not supported: supported kinds are revolute, continuous, prismatic"):
        write_urdf(free, "ball", [])


def test_writer_output_is_well_formed_xml_without_infinite_values():
    import xml.etree.ElementTree as ET

    model = load_reduced(catalog_source(CATALOG["panda"]))
    model.effortLimit[:] = np.inf
    text = write_urdf(model, "panda", ["Command: scripts/codegen derive-model --urdf x.urdf --name p --out p.urdf"])
    ET.fromstring(text.encode())  # raises on '--' inside a comment
    assert "inf" not in text
    assert "--urdf" not in text and "- -urdf" in text
