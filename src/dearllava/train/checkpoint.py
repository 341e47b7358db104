"""Atomic checkpoint folders: write everything into a temp folder, then swap it in by rename.

A reader always finds a complete checkpoint: while ``out/last`` is replaced, the previous one
is briefly ``out/last.old`` (and :func:`find_checkpoint` falls back to it after a crash there).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

TRAINER_STATE_FILE = "trainer_state.pt"


def atomic_write_dir(final: str | os.PathLike, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp_dir)`` then move ``tmp_dir`` to ``final`` (replacing an existing folder)."""
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.tmp-", dir=final.parent))
    try:
        write(tmp)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = final.with_name(final.name + ".old")
    if old.exists():
        shutil.rmtree(old)
    if final.exists():
        os.replace(final, old)
    os.replace(tmp, final)
    shutil.rmtree(old, ignore_errors=True)
    return final


def find_checkpoint(path: str | os.PathLike) -> Path | None:
    """``path`` if it is a complete folder, else ``path.old`` left by an interrupted swap, else None."""
    path = Path(path)
    for cand in (path, path.with_name(path.name + ".old")):
        if (cand / "config.json").is_file():
            return cand
    return None
