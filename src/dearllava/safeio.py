"""Careful file access shared by the packages: paths contained in a folder, output folders checked
before work starts, safetensors files read with one-line errors, content digests of folders.

Every failure is a :class:`~dearllava.errors.DearLlavaError` subclass whose message is one line
naming the file, so the CLI reports it as such (never a traceback).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from dearllava.errors import CheckpointError, ConfigError, DearLlavaError, echo


def unreadable(path: str | os.PathLike, what: str, exc: BaseException | None = None) -> str:
    """The one wording for a file that is missing or cannot be read: ``"PATH: cannot read WHAT (why)"``."""
    if exc is None or isinstance(exc, FileNotFoundError):
        why = "not found"
    elif isinstance(exc, PermissionError):
        why = "permission denied"
    elif isinstance(exc, IsADirectoryError):
        why = "is a folder"
    elif isinstance(exc, OSError) and exc.strerror:
        why = exc.strerror.lower()
    else:
        why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    text = str(path)
    if len(text) > 200:  # e.g. "file name too long": do not echo the whole name
        text = f"{text[:120]}... ({len(text)} characters)"
        why = why if len(why) <= 200 else why[:120] + "..."
    return f"{text}: cannot read {what} ({why})"


def contained_path(root: str | os.PathLike, name, what: str = "file", where: str | None = None,
                   error: type[DearLlavaError] = DearLlavaError) -> Path:
    """``root / name`` resolved (symlinks followed), refused unless it lies inside ``root``.

    ``name`` must be a relative path string; absolute paths, ``..`` escapes and symlinks pointing
    out of ``root`` raise ``error`` (the message names ``where``, default ``root``). Whether the file
    exists is not checked here (the reader reports that, see :func:`unreadable`).
    """
    where = where or str(root)
    if not isinstance(name, str) or not name.strip():
        raise error(f"{where}: {what} path must be a non-empty string, got {echo(name)}")
    if "\x00" in name:
        raise error(f"{where}: {what} path {echo(name)} contains a NUL byte")
    if Path(name).is_absolute() or os.path.isabs(name):
        raise error(f"{where}: {what} path {echo(name)} must be relative to {root} (absolute paths are refused)")
    base = Path(root).resolve()
    try:
        target = (base / name).resolve()
    except (OSError, RuntimeError) as exc:  # symlink loop
        raise error(f"{where}: {what} path {echo(name)} cannot be resolved ({exc})") from None
    if not target.is_relative_to(base):
        raise error(f"{where}: {what} path {echo(name)} points outside {root}; only files inside it are read")
    return target


def prepare_output_dir(path: str | os.PathLike, option: str = "--out") -> Path:
    """Create output folder ``path`` (with parents) and check that it is a writable folder, before any
    work starts; :class:`ConfigError` with one line otherwise (a file in the way, no permission)."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ConfigError(f"{option} {path}: exists and is not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise ConfigError(f"{option} {path}: a parent of it is a file, not a folder") from None
    except NotADirectoryError:
        raise ConfigError(f"{option} {path}: a parent of it is a file, not a folder") from None
    except OSError as exc:
        raise ConfigError(f"{option} {path}: cannot create the folder ({exc.strerror or exc})") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise ConfigError(f"{option} {path}: folder is not writable")
    return path


def _safetensors_errors() -> tuple[type[BaseException], ...]:
    try:
        from safetensors import SafetensorError
    except ImportError:  # pragma: no cover - older safetensors
        return ()
    return (SafetensorError,)


def check_safetensors(path: str | os.PathLike, what: str = "safetensors file") -> Path:
    """Open ``path``'s header (cheap: the data is memory-mapped, not read) so that a missing, truncated
    or corrupt file raises :class:`CheckpointError` naming it, before a library reads it with a raw
    traceback. Returns ``path``."""
    from safetensors import safe_open

    path = Path(path)
    try:
        with safe_open(str(path), framework="pt") as f:
            f.keys()
    except OSError as exc:
        raise CheckpointError(unreadable(path, what, exc)) from None
    except _safetensors_errors() as exc:
        raise CheckpointError(f"{path}: corrupt or truncated {what} ({str(exc).splitlines()[0]})") from None
    return path


def load_safetensors(path: str | os.PathLike, device: str = "cpu", what: str = "safetensors file") -> dict:
    """``safetensors.torch.load_file`` with one-line :class:`CheckpointError` for missing, unreadable,
    truncated or corrupt files."""
    from safetensors.torch import load_file

    path = check_safetensors(path, what)
    try:
        return load_file(str(path), device=device)
    except OSError as exc:
        raise CheckpointError(unreadable(path, what, exc)) from None
    except _safetensors_errors() as exc:
        raise CheckpointError(f"{path}: corrupt or truncated {what} ({str(exc).splitlines()[0]})") from None


def folder_digest(path: str | os.PathLike) -> str:
    """SHA-256 over every regular file under ``path`` (relative names and contents, sorted): changes
    whenever any weight or config file is replaced. Raises :class:`CheckpointError` if unreadable."""
    root = Path(path)
    h = hashlib.sha256()
    try:
        files = sorted(p for p in root.rglob("*") if p.is_file()) if root.is_dir() else [root]
        for p in files:
            rel = p.relative_to(root).as_posix() if root.is_dir() else p.name
            h.update(rel.encode("utf-8") + b"\0")
            with open(p, "rb") as f:
                for chunk in iter(lambda: f.read(1 << 20), b""):
                    h.update(chunk)
            h.update(b"\0")
    except OSError as exc:
        raise CheckpointError(unreadable(getattr(exc, "filename", None) or root, "checkpoint file", exc)) from None
    return h.hexdigest()

