"""Atomic checkpoint folders: write everything into a temp folder, then swap it in by rename.

A reader always finds a complete checkpoint: while ``out/last`` is replaced, the previous one
is briefly ``out/last.old`` (and :func:`find_checkpoint` falls back to it after a crash there).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

from dearllava.errors import CheckpointError

TRAINER_STATE_FILE = "trainer_state.pt"
DATA_CONFIG_FILE = "data_config.json"
LOSS_CONFIG_FILE = "loss_config.json"
"""The run's :class:`~dearllava.losses.ImperativeLossConfig` (``asdict``), next to the weights."""
"""The training set's :class:`~dearllava.data.dataset.DatasetConfig` (``to_dict()``), next to the weights."""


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


def read_data_config(path: str | os.PathLike) -> dict | None:
    """The dataset config saved in checkpoint folder ``path`` (``data_config.json``), or None when
    the folder (or its ``.old`` twin) has none (runs from before the file existed)."""
    ckpt = find_checkpoint(path)
    if ckpt is None or not (ckpt / DATA_CONFIG_FILE).is_file():
        return None
    f = ckpt / DATA_CONFIG_FILE
    try:
        data = json.loads(f.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise CheckpointError(f"{f}: unreadable ({exc})") from None
    if not isinstance(data, dict):
        raise CheckpointError(f"{f}: expected a JSON object")
    return data


def read_loss_config(path: str | os.PathLike) -> dict | None:
    """The loss weights saved in checkpoint folder ``path`` (``loss_config.json``), or None when
    there is none (runs from before the file existed trained with the paper's weights)."""
    ckpt = find_checkpoint(path)
    if ckpt is None or not (ckpt / LOSS_CONFIG_FILE).is_file():
        return None
    try:
        with open(ckpt / LOSS_CONFIG_FILE, encoding="utf-8") as f:
            data = json.load(f)
    except (OSError, ValueError) as exc:
        raise CheckpointError(f"{ckpt / LOSS_CONFIG_FILE}: unreadable loss config ({exc})") from None
    if not isinstance(data, dict):
        raise CheckpointError(f"{ckpt / LOSS_CONFIG_FILE}: expected a JSON object")
    return data
