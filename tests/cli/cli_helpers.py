"""Run ``dearllava`` as users do: the installed console script (:func:`entry_point`, a subprocess) or
``dearllava.cli.main.main([...])`` in this process (:func:`cli`); both give a :class:`Run`."""

from __future__ import annotations

import io
import os
import shutil
import subprocess
import sys
from contextlib import redirect_stderr, redirect_stdout
from dataclasses import dataclass
from pathlib import Path

WORLD = "maze:2"  # small, quick to collect and evaluate in
SCENARIO = "maze-2"  # its scenario name in `eval --world maze:2`


@dataclass
class Run:
    rc: int
    out: str
    err: str

    def check(self, rc: int = 0) -> Run:
        """Assert the exit code (the output tails in the message); returns self."""
        assert self.rc == rc, (f"exit code {self.rc}, expected {rc}\nstdout:\n{self.out[-3000:]}\n"
                               f"stderr:\n{self.err[-3000:]}")
        return self


def cli(*args) -> Run:
    """``dearllava ARGS`` in this process: ``main([...])`` with stdout / stderr captured."""
    from dearllava.cli.main import main

    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        try:
            rc = main([str(a) for a in args])
        except SystemExit as exc:  # argparse: usage errors (2), --help (0)
            rc = exc.code if isinstance(exc.code, int) else 1
    return Run(int(rc), out.getvalue(), err.getvalue())


def entry_point_path() -> Path:
    """The installed console script (``.venv/bin/dearllava``)."""
    here = Path(sys.executable).parent / ("dearllava.exe" if os.name == "nt" else "dearllava")
    found = here if here.is_file() else (Path(p) if (p := shutil.which("dearllava")) else None)
    assert found is not None, "the `dearllava` console script is not installed (pip install -e .)"
    return found


def entry_point(*args, cwd: Path | None = None, timeout: float = 120.0) -> Run:
    """``dearllava ARGS`` as a user types it: the console script in a subprocess (one CPU thread)."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    p = subprocess.run([str(entry_point_path()), *map(str, args)], check=False, capture_output=True, text=True,
                       env=env, cwd=cwd, timeout=timeout)
    return Run(p.returncode, p.stdout, p.stderr)
