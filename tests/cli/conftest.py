"""The CLI as users call it: ``dearllava COMMAND ...`` through the console entry point.

* ``cli_helpers.entry_point`` runs the installed ``dearllava`` script (the ``[project.scripts]`` entry
  next to this interpreter) as a subprocess; ``cli_helpers.cli`` calls ``dearllava.cli.main.main([...])``
  in this process (the same code path without the interpreter start-up); both return a ``Run``
  ``(rc, out, err)``.
* Session fixtures chain the commands the way ``docs/REPRODUCE.md`` does, into one runs folder laid
  out as ``dearllava results`` expects: ``collect`` -> ``RUNS/data/maze_2``; ``train`` ->
  ``RUNS/train/{iplanner,vlm}``; ``eval`` -> ``RUNS/eval/paper/iplanner``; ``grounding collect``.
  Each fixture returns the command's :class:`Run` so that its own test checks the exit code and output.

Budgets are tiny (6 frames, one step, one episode, ``--limit``): the whole folder runs in about a
minute on one CPU thread.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from cli_helpers import SCENARIO, WORLD, Run, cli


@pytest.fixture(scope="session")
def runs(tmp_path_factory) -> Path:
    """A runs folder (``dearllava results`` layout) the chained fixtures write into."""
    return tmp_path_factory.mktemp("cli") / "runs"


@pytest.fixture(scope="session")
def collected(runs) -> tuple[Run, Path]:
    env = runs / "data" / "maze_2"
    run = cli("collect", "--world", WORLD, "--frames", "6", "--image-scale", "0.4", "--out", env, "--no-progress")
    return run, env


@pytest.fixture(scope="session")
def env_dir(collected) -> Path:
    collected[0].check()
    return collected[1]


def _train(runs: Path, env: Path, planner: str, *extra) -> tuple[Run, Path]:
    out = runs / "train" / planner
    run = cli("train", "--planner", planner, "--data", env, "--out", out, "--epochs", "1", "--max-steps", "1",
              "--max-val-steps", "1", "--no-progress", *extra)
    return run, out


@pytest.fixture(scope="session")
def trained_iplanner(runs, env_dir) -> tuple[Run, Path]:
    return _train(runs, env_dir, "iplanner", "--batch-size", "4")


@pytest.fixture(scope="session")
def trained_vlm(runs, env_dir) -> tuple[Run, Path]:
    return _train(runs, env_dir, "vlm", "--batch-size", "2")


@pytest.fixture(scope="session")
def iplanner_checkpoint(trained_iplanner) -> Path:
    trained_iplanner[0].check()
    return trained_iplanner[1] / "last"


@pytest.fixture(scope="session")
def evaluated(runs, iplanner_checkpoint) -> tuple[Run, Path]:
    out = runs / "eval" / "paper" / "iplanner"
    run = cli("eval", "--planner", f"iplanner:{iplanner_checkpoint}", "--world", WORLD, "--episodes", "1",
              "--min-distance", "2", "--max-distance", "4", "--image-scale", "0.4", "--out", out,
              "--gif", f"{SCENARIO}/0")
    return run, out


@pytest.fixture(scope="session")
def grounding_samples(tmp_path_factory) -> tuple[Run, Path]:
    out = tmp_path_factory.mktemp("grounding") / "samples"
    run = cli("grounding", "collect", "--worlds", "office:1", "--val-worlds", "office:900", "--views", "3",
              "--size", "160", "90", "--out", out)
    return run, out
