"""``navigate`` / ``demo`` check ``--start`` as ``eval`` checks a scenario's starts, and cap echoed text.

Each bad value ends the command with exit code 2 and one line on stderr, before any model is loaded.
"""

from __future__ import annotations

import pytest

from dearllava.cli.demo import DEMO_QUERY, DEMO_WORLD
from dearllava.cli.main import main

INSIDE_BUILDING = "17.0,34.5,0.0"  # the demo world campus:1000's building 2 covers x 3.7..33.4, y 32.1..37.1


def _one_line_error(capsys, command: str) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith(f"dearllava {command}: error: ")
    return err


@pytest.mark.parametrize(
    "start, message",
    [
        ("nan,22.0,0.0", "--start [x, y, yaw] must hold 3 finite numbers, got [nan, 22.0, 0.0]"),
        ("20.0,inf,0.0", "--start [x, y, yaw] must hold 3 finite numbers, got [20.0, inf, 0.0]"),
        ("520.0,22.0,0.0", "--start [520.0, 22.0, 0.0] is outside the world (x "),
        (INSIDE_BUILDING, "--start [17.0, 34.5, 0.0] puts the hunter robot's footprint into an obstacle"),
    ],
)
def test_navigate_rejects_a_bad_start(tmp_path, capsys, start, message):
    rc = main(["navigate", "--world", DEMO_WORLD, "--query", DEMO_QUERY, f"--start={start}", "--out", str(tmp_path)])
    assert rc == 2
    assert message in _one_line_error(capsys, "navigate")
    assert not (tmp_path / "trace.json").exists()


@pytest.mark.parametrize("start", ["nan,22.0,0.0", INSIDE_BUILDING])
def test_demo_rejects_a_bad_start(tmp_path, capsys, start):
    rc = main(["demo", f"--start={start}", "--out", str(tmp_path)])
    assert rc == 2
    err = _one_line_error(capsys, "demo")
    assert "--start" in err and ("finite" in err or "footprint into an obstacle" in err)


def test_a_10kb_query_is_not_echoed_whole(tmp_path, capsys):
    query = "person " * 1500  # 10.5 KB; names no entity, so no start can be chosen
    rc = main(["navigate", "--world", DEMO_WORLD, "--query", query, "--out", str(tmp_path)])
    assert rc == 2
    err = _one_line_error(capsys, "navigate")
    assert "a start pose is needed" in err and f"({len(query.strip())} characters)" in err
    assert len(err) < 400


def test_a_long_world_spec_is_not_echoed_whole(tmp_path, capsys):
    rc = main(["navigate", "--world", "x" * 10000, "--query", "person", "--out", str(tmp_path)])
    assert rc == 2
    err = _one_line_error(capsys, "navigate")
    assert "(10000 characters)" in err and len(err) < 300
