"""``dearllava`` builds only the chosen command's parser (cli/main.py): the others are listed by their
``COMMAND`` and ``HELP``, so ``dearllava --help`` and light commands start without torch, while every
help text and exit code stays what the complete parser (:func:`build_parser`) gives."""

from __future__ import annotations

import argparse
import importlib
import json
import os
import subprocess
import sys

import pytest
from cli_helpers import cli

from dearllava.cli import main as cli_main

# `python -m dearllava.cli.main ARGS` (the __main__ path, as accelerate launch runs it), then one JSON
# line on stderr: the exit code and whether torch was imported.
_PROBE = """
import json, runpy, sys
sys.argv = ["dearllava", *sys.argv[1:]]
code = 0
try:
    runpy.run_module("dearllava.cli.main", run_name="__main__", alter_sys=True)
except SystemExit as exc:
    code = exc.code if isinstance(exc.code, int) else 1
print(json.dumps({"rc": code, "torch": "torch" in sys.modules}), file=sys.stderr)
"""


def _run_module(*args: str) -> tuple[int, str, bool]:
    """``(rc, stdout, torch imported)`` of ``python -m dearllava.cli.main ARGS`` in a fresh interpreter."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "COLUMNS": "100"}
    p = subprocess.run([sys.executable, "-c", _PROBE, *args], capture_output=True, text=True, env=env,
                       timeout=300, check=False)
    assert p.stderr.strip(), p.stdout
    status = json.loads(p.stderr.strip().splitlines()[-1])
    return status["rc"], p.stdout, status["torch"]


def _subparsers(parser: argparse.ArgumentParser) -> argparse._SubParsersAction:
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return sub


def _commands() -> list[str]:
    return [importlib.import_module(m).COMMAND for m in cli_main.SUBCOMMAND_MODULES]


@pytest.mark.parametrize("args", [("--help",), ("results", "--help"), ("-v", "world", "list")])
def test_light_starts_do_not_import_torch(args):
    rc, out, torch_imported = _run_module(*args)
    assert rc == 0, out
    assert not torch_imported, f"`dearllava {' '.join(args)}` imported torch"
    if args == ("--help",):
        assert out.startswith("usage: dearllava")
        for name in _commands():
            assert f"    {name} " in out, name


# Every command's help (and the sub-actions whose options come from config dataclasses): the defaults
# shown are read from light config modules (no torch), so help is instant even for train and model.
_SUB_ACTIONS = (("model", "info"), ("model", "build-tiny"), ("model", "pretrain-tiny"), ("data", "from-bag"),
                ("grounding", "eval"))


@pytest.mark.parametrize("args", [(c, "--help") for c in _commands()] + [(*a, "--help") for a in _SUB_ACTIONS])
def test_every_help_is_torch_free(args):
    rc, out, torch_imported = _run_module(*args)
    assert rc == 0, out
    assert out.startswith(f"usage: dearllava {' '.join(args[:-1])}"), out[:200]
    assert not torch_imported, f"`dearllava {' '.join(args)}` imported torch"


def test_light_config_modules_stay_importable_without_torch():
    """The config modules the CLI reads defaults from, imported alone in a fresh interpreter."""
    mods = ["dearllava.losses.imperative_config", "dearllava.data.config", "dearllava.agent.reground",
            "dearllava.models.vlm.tiny_config", "dearllava.models.vlm.vision_pretrain_config",
            "dearllava.costmap.grid", "dearllava.geometry.frames", "dearllava.models.grounding.projection",
            "dearllava.models.grounding.prompt_order"]
    code = f"import importlib, sys\nfor m in {mods!r}: importlib.import_module(m)\nprint('torch' in sys.modules)"
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert p.stdout.strip() == "False"


def test_lazy_packages_still_export_their_names():
    from dearllava import costmap, geometry, losses
    from dearllava.data.dataset import DatasetConfig
    from dearllava.data.processor import ProcessorConfig
    from dearllava.losses.imperative import ImperativeLossConfig

    for pkg in (costmap, geometry, losses):
        for name in pkg.__all__:
            assert getattr(pkg, name) is not None, (pkg.__name__, name)
        assert set(pkg.__all__) <= set(dir(pkg))
        with pytest.raises(AttributeError, match="no attribute 'nope'"):
            pkg.nope  # noqa: B018
    assert losses.ImperativeLossConfig is ImperativeLossConfig
    assert DatasetConfig().processor_config == ProcessorConfig()


def test_no_command_prints_the_help_and_exits_1_without_torch():
    rc, out, torch_imported = _run_module()
    assert rc == 1 and out.startswith("usage: dearllava") and not torch_imported


def test_train_help_shows_trains_options():
    rc, out, _ = _run_module("train", "--help")
    assert rc == 0
    for flag in ("--planner", "--loss-alpha", "--goal-source", "--backbone", "--val-data", "--num-keypoints"):
        assert flag in out, flag
    assert cli("train", "--help").check().out.startswith("usage: dearllava train")


def test_stub_helps_are_the_full_parsers_helps():
    """A stub (name + HELP) lists the command as its full registration does, in the same order."""
    full, stubs = cli_main.build_parser(), cli_main._build(lambda command: False)
    full_sub, stub_sub = _subparsers(full), _subparsers(stubs)
    assert list(full_sub.choices) == list(stub_sub.choices) == _commands()
    assert [(a.dest, a.help) for a in full_sub._choices_actions] == \
        [(a.dest, a.help) for a in stub_sub._choices_actions]
    for module in map(importlib.import_module, cli_main.SUBCOMMAND_MODULES):
        (action,) = [a for a in full_sub._choices_actions if a.dest == module.COMMAND]
        assert action.help == module.HELP
    assert stubs.format_help() == full.format_help()


@pytest.mark.parametrize("command", _commands())
def test_each_commands_help_is_the_complete_parsers(command, monkeypatch):
    """``dearllava CMD --help`` (only CMD built) prints what the complete parser prints for CMD."""
    monkeypatch.setenv("COLUMNS", "100")
    expected = _subparsers(cli_main.build_parser()).choices[command].format_help()
    run = cli(command, "--help").check()
    assert run.out == expected


@pytest.mark.parametrize(("argv", "command"), [
    ([], None), (["--help"], None), (["-v"], None), (["results", "--help"], "results"),
    (["-v", "train", "--data", "x"], "train"), (["--verbose", "-h", "eval"], "eval"),
    (["--", "world", "list"], "world"), (["nosuchcommand"], "nosuchcommand"),
])
def test_chosen_command(argv, command):
    assert cli_main.chosen_command(argv) == command


def test_an_unknown_command_still_lists_every_choice():
    bad = cli("nosuchcommand")
    assert bad.rc == 2
    assert "invalid choice: 'nosuchcommand' (choose from " + ", ".join(f"'{c}'" for c in _commands()) in bad.err


def test_a_misspelt_module_fails_every_start(monkeypatch):
    """Not only build_parser: a start that chooses another (light) command fails too."""
    monkeypatch.setattr(cli_main, "SUBCOMMAND_MODULES", [*cli_main.SUBCOMMAND_MODULES, "dearllava.cli.wrold"])
    for argv in (["results", "--help"], ["--help"], []):
        with pytest.raises(ImportError, match=r"'dearllava\.cli\.wrold' .*does not exist"):
            cli_main.main(argv)


def test_a_module_without_command_or_help_fails_loudly(monkeypatch, tmp_path):
    (tmp_path / "dearllava_cli_nohelp_probe.py").write_text('COMMAND = "probe"\ndef register(sub):\n    pass\n')
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(cli_main, "SUBCOMMAND_MODULES", ["dearllava.cli.results", "dearllava_cli_nohelp_probe"])
    try:
        with pytest.raises(ImportError, match=r"'dearllava_cli_nohelp_probe' has no HELP"):
            cli_main.main(["results", "--help"])
    finally:
        sys.modules.pop("dearllava_cli_nohelp_probe", None)
