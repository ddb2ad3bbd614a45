"""Atomic file output: nothing is left half-written when a run fails."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path


def write_atomic(path: Path, text: str) -> None:
    """Writes ``text`` to ``path`` through a temporary file in the same folder and a rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w", newline="\n") as f:
            f.write(text)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def replace_dir_atomic(target: Path, files: dict[str, str]) -> None:
    """Replaces folder ``target`` by one holding exactly ``files`` (name -> text).

    The new folder is written beside the old one and swapped in by renames, so an interrupted
    run leaves either the old folder or the new one, never a mix."""
    target.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.new.", dir=target.parent))
    staging.chmod(0o755)
    old = target.with_name(f".{target.name}.old")
    if old.exists():
        shutil.rmtree(old)
    moved = False
    try:
        for name, text in files.items():
            (staging / name).write_text(text, newline="\n")
        if target.exists():
            os.replace(target, old)
            moved = True
        os.replace(staging, target)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        if moved and not target.exists():
            os.replace(old, target)  # the swap failed halfway: put the old folder back
        raise
    if moved:
        shutil.rmtree(old)
