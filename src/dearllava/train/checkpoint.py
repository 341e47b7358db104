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
    """Call ``write(tmp_dir)`` then move ``tmp_dir`` to ``final`` (replacing an existing folder).

    Temp folders of ``final`` left by an interrupted earlier swap (``.NAME.tmp-*``: killed while
    writing) are removed first; they never hold the only copy (that is ``final`` or ``final.old``).
    """
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temps(final)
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


def remove_stale_temps(final: str | os.PathLike) -> list[Path]:
    """Delete the ``.NAME.tmp-*`` folders an interrupted :func:`atomic_write_dir` left next to
    ``final``; returns what was removed."""
    final = Path(final)
    removed = []
    if not final.parent.is_dir():
        return removed
    for stale in final.parent.glob(f".{final.name}.tmp-*"):
        if stale.is_dir() and not stale.is_symlink():
            shutil.rmtree(stale, ignore_errors=True)
            removed.append(stale)
    return removed


def _legacy_numpy_globals() -> list:
    """What ``np.random.get_state()`` pickles to (an ndarray of uint32): the only non-plain objects in
    trainer states written before the plain format. Allowed by name for ``weights_only`` loading; no
    callable beyond numpy's array reconstruction is reachable from them."""
    import numpy as np

    try:
        from numpy._core import multiarray
    except ImportError:  # numpy < 2
        from numpy.core import multiarray
    reconstruct = multiarray._reconstruct
    return [reconstruct, (reconstruct, "numpy.core.multiarray._reconstruct"),
            (reconstruct, "numpy._core.multiarray._reconstruct"), np.ndarray, np.dtype, type(np.dtype(np.uint32))]


def save_trainer_state(state: dict, path: str | os.PathLike) -> None:
    """Write a trainer state of plain values (numbers, strings, lists, tuples, dicts, None) and
    tensors only, so that :func:`load_trainer_state` can read it with ``weights_only=True``."""
    import torch

    torch.save(state, path)


def load_trainer_state(path: str | os.PathLike) -> dict:
    """Read ``trainer_state.pt`` without running code from it.

    ``torch.load(weights_only=True)``: only tensors and plain values are built; anything else in the
    pickle (a ``__reduce__`` payload, a class) is refused before it runs. States written before the
    plain format hold numpy's RNG state (an ndarray): those few numpy globals are allowed by name.

    Raises:
        CheckpointError: one line naming the file (missing, unreadable, truncated, or not a plain state).
    """
    import pickle

    import torch

    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: trainer state missing, cannot resume")
    try:
        with torch.serialization.safe_globals(_legacy_numpy_globals()):
            state = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        reason = next((ln.strip().rstrip(".") for ln in str(exc).splitlines()
                       if "unsupported" in ln.lower() or "blocked" in ln.lower()), None)
        raise CheckpointError(
            f"{path}: refused: not a plain trainer state, it would run code or build objects when loaded"
            + (f" ({reason})" if reason else "")
        ) from None
    except OSError as exc:
        from dearllava.safeio import unreadable

        raise CheckpointError(unreadable(path, "trainer state", exc)) from None
    except Exception as exc:  # noqa: BLE001 - truncated zip, bad magic, ... (RuntimeError, EOFError, ValueError)
        first = str(exc).strip().splitlines()[0].split(". ")[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(f"{path}: corrupt or truncated trainer state ({first})") from None
    if not isinstance(state, dict) or not isinstance(state.get("optimizer"), dict) \
            or not isinstance(state.get("scheduler"), dict):
        raise CheckpointError(f"{path}: not a trainer state (expected a dict with 'optimizer' and 'scheduler')")
    return state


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
