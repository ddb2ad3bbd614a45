"""The generator: committed generated/ is reproducible byte for byte, runs are atomic, and bad
requests are clear errors."""

from __future__ import annotations

import json

import pytest

from hddp_codegen import generate as gen
from hddp_codegen.io import replace_dir_atomic
from hddp_codegen.robots import ROOT, RobotError


@pytest.mark.parametrize("name", sorted(gen.GENERATED))
def test_regeneration_reproduces_the_committed_files(name, tmp_path):
    target = gen.generate(gen.GENERATED[name], tmp_path)
    committed = ROOT / "generated" / name
    fresh = {p.name: p.read_text() for p in target.iterdir()}
    assert sorted(fresh) == sorted(p.name for p in committed.iterdir())
    for fname, text in fresh.items():
        assert text == (committed / fname).read_text(), f"generated/{name}/{fname} differs from a fresh run"


def test_manifest_describes_the_sources():
    manifest = json.loads((ROOT / "generated" / "coman" / "manifest.json").read_text())
    assert manifest["nv"] == 11 and manifest["nx"] == 22 and manifest["dt"] == 0.005
    assert [f["name"] for f in manifest["frames"]] == ["l_wrist", "r_wrist", "torso"]
    symbols = {f["symbol"]: f for f in manifest["functions"]}
    deriv = symbols["coman_step_derivatives"]
    assert [(o["name"], o["rows"], o["cols"]) for o in deriv["outputs"]] == [("x_next", 22, 1), ("fx", 22, 22), ("fu", 22, 11)]
    for f in manifest["functions"]:
        assert f"int {f['symbol']}(const casadi_real** arg" in (ROOT / "generated" / "coman" / f["file"]).read_text()
    assert manifest["versions"]["casadi"] == "3.8.2" and manifest["versions"]["pinocchio"] == "4.1.0"


def _spec(**changes):
    base = dict(name="t", urdf="models/panda.urdf", frames=("panda_hand_tcp",), dt=0.01)
    base.update(changes)
    return gen.RobotSpec(**base)


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"frames": ("panda_hand_tpc",)}, "no frame named 'panda_hand_tpc'.*panda_hand_tcp"),
        ({"keep": ("elbow",)}, "unknown joint 'elbow'"),
        ({"dt": 0.0}, "time step must be finite and > 0"),
        ({"dt": float("nan")}, "time step must be finite and > 0"),
        ({"name": "my-robot"}, "must be a C identifier"),
        ({"frames": ()}, "at least one task frame"),
        ({"urdf": "models/nothing.urdf"}, "URDF not found"),
        ({"frames": ("panda_hand", "panda-hand")}, "map to the same C name"),
        ({"armature": (0.1, 0.2)}, "--armature has 2 values; give one for every joint or 9"),
        ({"armature": (-0.1,)}, "armature must be finite and >= 0"),
        ({"armature": (float("inf"),)}, "armature must be finite and >= 0"),
    ],
)
def test_bad_requests_are_clear_errors(changes, message):
    with pytest.raises(RobotError, match=message):
        gen.generate_files(_spec(**changes))


def test_an_interrupted_run_leaves_the_old_folder_intact(tmp_path, monkeypatch):
    target = tmp_path / "robot"
    replace_dir_atomic(target, {"a.c": "old", "manifest.json": "{}"})

    class Interrupted(Exception):
        pass

    real_write = type(target).write_text
    calls = []

    def failing_write(self, text, *args, **kwargs):
        calls.append(self.name)
        if len(calls) == 2:
            raise Interrupted
        return real_write(self, text, *args, **kwargs)

    monkeypatch.setattr(type(target), "write_text", failing_write)
    with pytest.raises(Interrupted):
        replace_dir_atomic(target, {"a.c": "new", "b.c": "new", "manifest.json": "{}"})
    monkeypatch.undo()
    assert {p.name: p.read_text() for p in target.iterdir()} == {"a.c": "old", "manifest.json": "{}"}
    assert [p.name for p in tmp_path.iterdir()] == ["robot"], "no staging folder left behind"
