"""The installed ``dearllava`` console script, run as a subprocess as a user types it, and the
start-up rules of ``cli/main.py`` (a listed subcommand module that does not exist fails loudly)."""

from __future__ import annotations

import json
from importlib.metadata import entry_points

import pytest
from cli_helpers import cli, entry_point


def test_console_script_is_the_cli_main():
    (ep,) = [e for e in entry_points(group="console_scripts") if e.name == "dearllava"]
    assert ep.value == "dearllava.cli.main:main"


def _commands() -> list[str]:
    import argparse

    from dearllava.cli.main import build_parser

    (sub,) = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    return list(sub.choices)


def test_help_lists_every_subcommand():
    names = _commands()
    assert {"collect", "data", "train", "eval", "navigate", "demo", "grounding", "results", "model", "world",
            "loss-gap", "robot"} <= set(names)
    run = entry_point("--help").check()
    assert run.out.startswith("usage: dearllava")
    for name in names:
        assert f"    {name} " in run.out, name
    assert cli().rc == 1  # no command: the help, exit 1


def test_world_list():
    run = cli("world", "list").check()
    assert {"indoor", "forest", "office", "campus", "warehouse", "maze"} <= set(run.out.split())


def test_robot_config_writes_a_loadable_yaml(tmp_path):
    from dearllava.robot.config import RobotRunConfig

    out = tmp_path / "robot.yaml"
    run = entry_point("robot", "config", "--out", out).check()
    assert str(out) in run.out + run.err
    cfg = RobotRunConfig.from_yaml(out)
    assert cfg.topics is not None
    assert "zenoh:" in out.read_text()
    printed = cli("robot", "config").check()  # without --out: printed
    assert printed.out.strip() == out.read_text().strip()


def test_data_info_json_through_the_entry_point(env_dir):
    run = entry_point("data", "info", env_dir, "--json").check()
    info = json.loads(run.out)
    assert info["images"] == 6 and info["pairs"]["total"] == 30


def test_errors_are_one_line_and_exit_2(tmp_path):
    bad = cli("nosuchcommand")
    assert bad.rc == 2 and "invalid choice: 'nosuchcommand'" in bad.err
    missing = cli("data", "info", tmp_path / "nowhere")
    assert missing.rc == 2
    (line,) = missing.err.strip().splitlines()
    assert line.startswith("dearllava data: error: ") and "nowhere" in line


def test_a_misspelt_subcommand_module_fails_loudly(monkeypatch):
    from dearllava.cli import main as cli_main

    monkeypatch.setattr(cli_main, "SUBCOMMAND_MODULES", [*cli_main.SUBCOMMAND_MODULES, "dearllava.cli.wrold"])
    with pytest.raises(ImportError, match=r"'dearllava\.cli\.wrold' .*does not exist"):
        cli_main.build_parser()
    monkeypatch.setattr(cli_main, "SUBCOMMAND_MODULES", ["dearllava.cli.world", "dearllava.errors"])
    with pytest.raises(ImportError, match=r"'dearllava\.errors' has no register"):
        cli_main.build_parser()


def test_a_subcommand_module_failing_inside_still_raises(monkeypatch, tmp_path):
    """A module that exists but imports something missing is not mistaken for a misspelt entry."""
    import sys

    from dearllava.cli import main as cli_main

    (tmp_path / "dearllava_cli_broken_probe.py").write_text("import dearllava_no_such_dependency\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(cli_main, "SUBCOMMAND_MODULES", ["dearllava_cli_broken_probe"])
    with pytest.raises(ModuleNotFoundError, match="dearllava_no_such_dependency"):
        cli_main.build_parser()
    sys.modules.pop("dearllava_cli_broken_probe", None)
