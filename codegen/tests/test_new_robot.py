"""End to end for a URDF the project has never seen: in a copy of the project, generate
``synth`` from ``tests/fixtures/synthetic.urdf`` with the codegen command line (with armature),
rebuild, and ``hddp check-derivatives --robot synth`` passes for every generated function (the
generated code against the native model with the same armature, and finite differences)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time

import pytest

from hddp_codegen.robots import ROOT

FRAMES = ("tool", "side_arm")
#: Armature of every joint (kg m^2): large enough to change the dynamics of the small synthetic links.
ARMATURE = 0.02


def _project_files() -> list[str]:
    """Tracked files and untracked ones git does not ignore (work in progress included)."""
    out = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=ROOT, check=True, capture_output=True)
    return [p for p in out.stdout.decode().split("\0") if p and (ROOT / p).is_file()]


def _step(what: str, start: float) -> None:
    print(f"[{time.monotonic() - start:6.1f} s] {what}", flush=True)


@pytest.mark.skipif(shutil.which("cargo") is None, reason="cargo is not on PATH")
def test_a_new_urdf_is_generated_built_and_checked(tmp_path):
    start = time.monotonic()
    copy = tmp_path / "hddp"
    for rel in _project_files():
        if rel.startswith("generated/synth/"):
            continue
        (copy / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / rel, copy / rel)  # fresh times: cargo must not reuse another copy's build script
    assert not (copy / "generated" / "synth").exists()
    _step(f"copied the project to {copy}", start)

    env = dict(os.environ, PYTHONPATH=str(copy / "codegen"))
    cmd = [sys.executable, "-m", "hddp_codegen", "generate", "--urdf", "tests/fixtures/synthetic.urdf", "--name", "synth",
           "--frames", *FRAMES, "--dt", "0.01", "--armature", str(ARMATURE)]
    gen = subprocess.run(cmd, cwd=copy, env=env, capture_output=True, text=True)
    assert gen.returncode == 0, gen.stdout + gen.stderr
    manifest = json.loads((copy / "generated" / "synth" / "manifest.json").read_text())
    assert manifest["armature"] == [ARMATURE] * manifest["nv"], manifest.get("armature")
    assert f"--armature {ARMATURE!r}" in manifest["made_by"], manifest["made_by"]
    assert "check-derivatives --robot synth" in gen.stdout, gen.stdout  # the next step, for this robot
    _step("generated generated/synth", start)

    # Dependencies come from the main target dir. Cargo hashes a path package by its path
    # relative to the workspace root, so the copy's hddp would share (and keep invalidating)
    # the main crate's lib, bin and build-script artifacts; a harmless profile setting of the
    # copy's hddp alone gives it hashes of its own. (target/debug/hddp is still overwritten:
    # the main crate's next cargo build puts its own back.)
    # HDDP_PORTABLE_ONLY: the copy's C compiled once, without its AVX2 twin (tests/generated_avx2.rs
    # checks that one on the committed robots).
    env = dict(os.environ, CARGO_TARGET_DIR=str(ROOT / "target"), HDDP_PORTABLE_ONLY="1")
    separate = "profile.dev.package.hddp.codegen-units=255"
    run = subprocess.run(["cargo", "run", "-q", "--locked", "--config", separate, "--", "check-derivatives", "--robot", "synth"],
                         cwd=copy, env=env, capture_output=True, text=True)
    _step("built the copy and ran check-derivatives", start)
    print(run.stdout)
    assert run.returncode == 0, run.stdout + run.stderr
    rows = {line.split()[0]: line.split()[-1] for line in run.stdout.splitlines()[2:] if line.strip()}
    expected = ["synth_step.x_next", "synth_step_derivatives.x_next", "synth_step_derivatives.fx", "synth_step_derivatives.fu",
                "synth_rnea_hessian.h,h_aq", "synth_gravity.g"]
    for frame in FRAMES:
        expected += [f"synth_{frame}_position.h", f"synth_{frame}_jacobian.h", f"synth_{frame}_jacobian.J"]
    assert sorted(rows) == sorted(expected), run.stdout
    assert all(result == "PASS" for result in rows.values()), run.stdout
    listing = subprocess.run(["cargo", "run", "-q", "--locked", "--config", separate, "--", "robots"],
                             cwd=copy, env=env, capture_output=True, text=True)
    assert listing.returncode == 0, listing.stderr
    synth = listing.stdout[listing.stdout.index("synth:"):]
    assert f"armature: {', '.join([str(ARMATURE)] * manifest['nv'])}" in synth, listing.stdout
