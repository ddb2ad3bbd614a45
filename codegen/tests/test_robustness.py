"""The codegen stage under faults: interrupted runs (an exception, Ctrl-C, SIGKILL) leave the old
``generated/<name>/`` intact, output files are written atomically, and the committed generated
code is not older than its manifest, its input or its generator. See ``docs/robustness.md``;
the build-side checks of the same faults are in ``tests/robustness_build.rs``."""

from __future__ import annotations

import ast
import hashlib
import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from hddp_codegen import CODEGEN_VERSION
from hddp_codegen import generate as gen
from hddp_codegen import io as cio
from hddp_codegen.io import replace_dir_atomic, write_atomic
from hddp_codegen.robots import ROOT, RobotError

PACKAGE = Path(cio.__file__).parent


def _tree(folder: Path) -> dict[str, str]:
    return {p.name: p.read_text() for p in sorted(folder.iterdir())}


# --- atomic files -------------------------------------------------------------------------------


def test_write_atomic_replaces_the_whole_file(tmp_path):
    path = tmp_path / "out" / "fixture.json"
    write_atomic(path, "old\n")
    write_atomic(path, "new\n" * 1000)
    assert path.read_text() == "new\n" * 1000
    assert oct(path.stat().st_mode & 0o777) == "0o644"
    assert [p.name for p in path.parent.iterdir()] == ["fixture.json"], "no temporary file left"


@pytest.mark.parametrize("fault", [OSError("disk full"), KeyboardInterrupt()])
def test_an_interrupted_write_atomic_keeps_the_old_file(tmp_path, monkeypatch, fault):
    path = tmp_path / "fixture.json"
    write_atomic(path, "old\n")

    def failing_replace(src, dst):
        raise fault

    monkeypatch.setattr(cio.os, "replace", failing_replace)
    with pytest.raises(type(fault)):
        write_atomic(path, "new\n")
    monkeypatch.undo()
    assert path.read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["fixture.json"], "the temporary file is removed"


def test_every_output_of_the_codegen_goes_through_the_atomic_writers():
    """No module writes a project file directly: only io.py opens files for writing
    (formulations.py writes its benchmark harness into a scratch folder it is given)."""
    offenders = []
    for module in sorted(PACKAGE.glob("*.py")):
        if module.name in ("io.py", "formulations.py"):
            continue
        for node in ast.walk(ast.parse(module.read_text())):
            if not isinstance(node, ast.Call):
                continue
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else ""
            mode = next((a.value for a in node.args[1:2] if isinstance(a, ast.Constant)), None)
            mode = next((k.value.value for k in node.keywords if k.arg == "mode" and isinstance(k.value, ast.Constant)), mode)
            copies = name in ("copy", "copy2", "copyfile", "copytree") and len(node.args) >= 2  # shutil, not ndarray.copy()
            writes = name in ("write_text", "write_bytes") or copies or (name == "open" and mode and any(c in mode for c in "wax+"))
            if writes:
                offenders.append(f"{module.name}:{node.lineno}: {name}")
    assert not offenders, "write through hddp_codegen.io instead: " + ", ".join(offenders)


# --- interrupted runs ---------------------------------------------------------------------------


def test_ctrl_c_while_writing_keeps_the_old_folder(tmp_path, monkeypatch):
    # (test_generate.py covers an exception; Ctrl-C is a BaseException, not an Exception.)
    target = tmp_path / "robot"
    replace_dir_atomic(target, {"a.c": "old", "manifest.json": "{}"})
    real_write = Path.write_text

    def interrupted(self, text, *args, **kwargs):
        if self.name == "b.c":
            raise KeyboardInterrupt
        return real_write(self, text, *args, **kwargs)

    monkeypatch.setattr(Path, "write_text", interrupted)
    with pytest.raises(KeyboardInterrupt):
        replace_dir_atomic(target, {"a.c": "new", "b.c": "new", "manifest.json": "{}"})
    monkeypatch.undo()
    assert _tree(target) == {"a.c": "old", "manifest.json": "{}"}
    assert [p.name for p in tmp_path.iterdir()] == ["robot"]


def test_a_killed_run_keeps_the_old_folder_and_leaves_only_a_hidden_staging_folder(tmp_path):
    """SIGKILL cannot be caught: the staging folder stays, but hidden (build.rs skips hidden
    folders of generated/ with a warning), and the old robot is untouched."""
    target = tmp_path / "robot"
    replace_dir_atomic(target, {"a.c": "old", "manifest.json": "{}"})
    script = textwrap.dedent(
        f"""
        import sys, time
        from pathlib import Path
        sys.path.insert(0, {str(PACKAGE.parent)!r})
        from hddp_codegen.io import replace_dir_atomic
        real = Path.write_text
        def slow(self, text, *a, **k):
            real(self, text, *a, **k)
            print("wrote", self.name, flush=True)
            time.sleep(60)
        Path.write_text = slow
        replace_dir_atomic(Path({str(target)!r}), {{"a.c": "new", "b.c": "new", "manifest.json": "{{}}"}})
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().startswith("wrote"), "the child started writing"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    assert _tree(target) == {"a.c": "old", "manifest.json": "{}"}
    leftovers = [p.name for p in tmp_path.iterdir() if p.name != "robot"]
    assert len(leftovers) == 1 and leftovers[0].startswith(".robot.new."), leftovers


def test_a_failed_generation_leaves_the_committed_folder_untouched(tmp_path):
    """generate() computes every file before touching the folder: a request that fails (here a
    frame the robot does not have) changes nothing on disk."""
    target = tmp_path / "t"
    replace_dir_atomic(target, {"manifest.json": '{"old": true}\n'})
    spec = gen.RobotSpec(name="t", urdf="models/panda.urdf", frames=("no_such_frame",), dt=0.01)
    with pytest.raises(RobotError, match="no_such_frame"):
        gen.generate(spec, tmp_path)
    assert _tree(target) == {"manifest.json": '{"old": true}\n'}
    assert [p.name for p in tmp_path.iterdir()] == ["t"]


def test_an_interrupted_swap_keeps_the_old_folder(tmp_path, monkeypatch):
    target = tmp_path / "robot"
    replace_dir_atomic(target, {"a.c": "old", "manifest.json": "{}"})
    real_replace = os.replace
    calls = []

    def second_rename_interrupted(src, dst):
        calls.append((Path(src).name, Path(dst).name))
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real_replace(src, dst)

    monkeypatch.setattr(cio.os, "replace", second_rename_interrupted)
    with pytest.raises(KeyboardInterrupt):
        replace_dir_atomic(target, {"a.c": "new", "manifest.json": "{}"})
    monkeypatch.undo()
    assert calls[0] == ("robot", ".robot.old"), calls
    assert target.is_dir() and _tree(target) == {"a.c": "old", "manifest.json": "{}"}


def test_a_stale_old_folder_from_an_earlier_run_does_not_block_the_next(tmp_path):
    target = tmp_path / "robot"
    replace_dir_atomic(target, {"a.c": "v1"})
    (tmp_path / ".robot.old").mkdir()
    (tmp_path / ".robot.old" / "junk.c").write_text("stale")
    replace_dir_atomic(target, {"a.c": "v2"})
    assert _tree(target) == {"a.c": "v2"}
    assert [p.name for p in tmp_path.iterdir()] == ["robot"], "the stale folder is cleaned up"


# --- the committed generated code is current ----------------------------------------------------


def _manifests():
    return sorted((ROOT / "generated").glob("*/manifest.json"))


def test_the_build_and_the_codegen_agree_on_the_format():
    build = (ROOT / "build.rs").read_text()
    m = re.search(r'const CODEGEN_FORMAT: &str = "([^"]+)";', build)
    assert m, "build.rs declares CODEGEN_FORMAT"
    assert m.group(1) == CODEGEN_VERSION, f"build.rs reads format {m.group(1)}, the codegen writes {CODEGEN_VERSION}"


@pytest.mark.parametrize("manifest", _manifests(), ids=lambda p: p.parent.name)
def test_committed_generated_code_is_not_older_than_its_manifest_input_or_generator(manifest):
    data = json.loads(manifest.read_text())
    folder = manifest.parent
    regenerate = f"regenerate it with `{data['made_by']}`"
    assert data["format"] == CODEGEN_VERSION, f"{folder.name}: format {data['format']}, codegen at {CODEGEN_VERSION}; {regenerate}"
    assert data["versions"]["hddp_codegen"] == data["format"]
    for entry in data["files"]:
        digest = hashlib.sha256((folder / entry["path"]).read_bytes()).hexdigest()
        assert digest == entry["sha256"], f"{folder.name}/{entry['path']} is not the file of its manifest; {regenerate}"
    listed = {e["path"] for e in data["files"]} | {"manifest.json"}
    assert sorted(listed) == sorted(p.name for p in folder.iterdir()), "every file is listed, nothing else is there"
    source = ROOT / data["input"]["urdf"]
    if source.is_file():
        assert hashlib.sha256(source.read_bytes()).hexdigest() == data["input"]["sha256"], f"{source} changed; {regenerate}"
    for f in data["functions"]:
        text = (folder / f["file"]).read_text()
        assert f"int {f['symbol']}(const casadi_real** arg" in text, f"{f['symbol']} is not defined in {f['file']}"
        assert not re.search(r"^static casadi_real [a-z]\w*\[", text, re.M), f"{f['file']}: static work memory is not thread-safe"
