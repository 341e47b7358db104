"""CLI options built by :func:`dearllava.cli.options.add_option` take their defaults from the library.

For every such option in the whole ``dearllava`` parser: parsing no options gives the dataclass
field's (or function parameter's) default, and ``--help`` shows that default.
"""

from __future__ import annotations

import argparse

import pytest

from dearllava.cli.main import build_parser
from dearllava.cli.options import SOURCE_ATTR, UNSET_ATTR, add_option, format_default, source_default


def _parsers(parser: argparse.ArgumentParser, prefix: tuple[str, ...] = ()):
    """``(command path, parser)`` for ``parser`` and every sub-command parser below it."""
    yield prefix, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _parsers(sub, prefix + (name,))


def _required_argv(parser: argparse.ArgumentParser) -> list[str]:
    argv = []
    for action in parser._actions:
        if action.required and action.option_strings:
            n = action.nargs if isinstance(action.nargs, int) else 1
            argv += [action.option_strings[0]] + ["x"] * n
    for group in parser._mutually_exclusive_groups:  # e.g. eval's --scenario | --world
        if group.required:
            argv += [group._group_actions[0].option_strings[0], "x"]
    return argv


def _built():
    """``(command path, parser, action, expected default)`` of every option add_option built."""
    out = []
    for path, parser in _parsers(build_parser()):
        for action in parser._actions:
            tag = getattr(action, SOURCE_ATTR, None)
            if tag is not None:
                source, name, to_flag = tag
                default = source_default(source, name)
                out.append((path, parser, action, to_flag(default) if to_flag else default))
    return out


BUILT = _built()


def test_the_config_options_are_built_from_the_library():
    flags = {(" ".join(path), action.option_strings[0]): getattr(action, SOURCE_ATTR)[:2]
             for path, _, action, _ in BUILT}
    from dearllava.models.vlm.tiny import TinyBackboneConfig
    from dearllava.models.vlm.vision_pretrain import VisionPretrainConfig
    from dearllava.train.config import TrainConfig

    # The flag -> TrainConfig field mapping of cli/train.py run().
    train = {"--epochs": "epochs", "--batch-size": "batch_size", "--lr": "lr", "--weight-decay": "weight_decay",
             "--lr-schedule": "lr_schedule", "--patience": "patience", "--min-lr": "min_lr",
             "--max-steps": "max_steps_per_epoch", "--max-val-steps": "max_val_steps",
             "--grad-accum": "grad_accum_steps", "--num-workers": "num_workers",
             "--mixed-precision": "mixed_precision", "--seed": "seed", "--cpu": "cpu", "--resume": "resume"}
    for flag, field in train.items():
        assert flags[("train", flag)] == (TrainConfig, field)
    assert flags[("model build-tiny", "--seed")] == (TinyBackboneConfig, "seed")
    for flag, field in {"--minutes": "max_seconds", "--max-steps": "max_steps", "--seed": "seed"}.items():
        assert flags[("model pretrain-tiny", flag)] == (VisionPretrainConfig, field)


@pytest.mark.parametrize("path, parser, action, expected", BUILT,
                         ids=[f"{' '.join(p)} {a.option_strings[0]}" for p, _, a, _ in BUILT])
def test_no_option_gives_the_library_default_and_help_shows_it(path, parser, action, expected):
    args = parser.parse_args(_required_argv(parser))
    if getattr(action, UNSET_ATTR):  # left out parses to None; the command fills in the library default
        assert getattr(args, action.dest) is None
        if isinstance(expected, (tuple, list)):  # nargs=len, typed elements (--grid ROWS COLS)
            assert action.nargs == len(expected) and action.type is type(expected[0])
        elif isinstance(expected, bool):  # a switch (store_true, or --x/--no-x)
            assert action.type is None and (action.nargs == 0 or isinstance(action, argparse.BooleanOptionalAction))
        elif expected is not None:  # (a None default: the type comes from the annotation)
            assert action.type is type(expected)
    else:
        assert getattr(args, action.dest) == expected
        assert type(getattr(args, action.dest)) is type(expected)
    if expected is not None and expected is not False:
        text = format_default(expected)
        assert f"({text})" in action.help
        assert f"({text})" in " ".join(parser.format_help().split())


def test_minutes_round_trip_to_the_library_seconds():
    from dearllava.models.vlm.vision_pretrain import VisionPretrainConfig
    from dearllava.train.vision_pretrain import pretrain_tiny_backbone

    args = build_parser().parse_args(["model", "pretrain-tiny", "--out", "o"])
    assert args.minutes * 60.0 == VisionPretrainConfig().max_seconds
    assert (args.size[1], args.size[0]) == source_default(pretrain_tiny_backbone, "image_hw")


@pytest.mark.parametrize("value, text", [(1e-4, "1e-4"), (1e-3, "1e-3"), (1e-6, "1e-6"), (2e-3, "2e-3"),
                                         (0.1, "0.1"), (0.5, "0.5"), (6.0, "6"), (10.0, "10"), (360.0, "360"),
                                         (50, "50"), ("plateau", "plateau"), ((320, 180), "320 180")])
def test_format_default(value, text):
    assert format_default(value) == text


def test_add_option_types_and_placeholder():
    from dataclasses import dataclass

    @dataclass
    class C:
        a: int | None = None
        b: float = 0.25
        flag: bool = False

    p = argparse.ArgumentParser()
    add_option(p, C, "a", "--a", "cap")
    add_option(p, C, "b", "--b", "weight {default}, tunable")
    add_option(p, C, "flag", "--flag", "switch")
    assert p.parse_args(["--a", "3", "--b", "1", "--flag"]) == argparse.Namespace(a=3, b=1.0, flag=True)
    assert p.parse_args([]) == argparse.Namespace(a=None, b=0.25, flag=False)
    assert "weight 0.25, tunable" in p.format_help()
