"""``dearllava train`` planner options: built from the planner configs, light to import.

* ``--planner vlm`` (:mod:`dearllava.cli.vlm_options`): every flag's help shows the
  :class:`VLMPlannerConfig` default, leaving them all out gives ``VLMPlannerConfig()``, and each flag
  given lands in its config field (:func:`dearllava.models.vlm.vlm_config_from_options`).
* ``--planner iplanner`` (``--goal-channels``, ``--num-keypoints``) and the goal options
  (``--goal-source`` ...) parse to None when left out and show the library default.
* Building these groups imports neither torch nor transformers, and ``models/`` never imports
  ``dearllava.cli``.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from pathlib import Path

import pytest

from dearllava.cli.main import build_parser
from dearllava.cli.options import SOURCE_ATTR, format_default, source_default
from dearllava.models.vlm import _OPTION_FIELDS, vlm_config_from_options
from dearllava.models.vlm.config import VLMPlannerConfig
from dearllava.models.vlm.prompt import DEFAULT_PROMPT, PROMPT_TEMPLATES

REQUIRED = ["--data", "d", "--out", "o"]


def _train_parser() -> argparse.ArgumentParser:
    (sub,) = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    return sub.choices["train"]


def _group(parser: argparse.ArgumentParser, title: str):
    (group,) = [g for g in parser._action_groups if g.title == title]
    return group


PARSER = _train_parser()
VLM_ACTIONS = _group(PARSER, "vlm planner")._group_actions
VLM_FLAGS = [a.option_strings[0] for a in VLM_ACTIONS]


def _parse(*argv: str) -> dict:
    return vars(PARSER.parse_args(REQUIRED + list(argv)))


def test_the_vlm_group_is_the_documented_flags():
    assert VLM_FLAGS == ["--backbone", "--pooling", "--goal-encoding", "--lora-targets", "--vision-lora-targets",
                         "--lora-r", "--lora-alpha",
                         "--lora-dropout", "--grid", "--prompt", "--head-keypoints", "--head-goal-skip",
                         "--pool-queries", "--head-hypotheses", "--dtype", "--quantization", "--gradient-checkpointing"]
    for action in VLM_ACTIONS:
        if action.dest == "prompt":  # no single field: it selects VLMPlannerConfig.template
            assert getattr(action, SOURCE_ATTR, None) is None
            continue
        source, name, _ = getattr(action, SOURCE_ATTR)
        assert source is VLMPlannerConfig and _OPTION_FIELDS[action.dest] == name, action.dest


@pytest.mark.parametrize("action", VLM_ACTIONS, ids=VLM_FLAGS)
def test_vlm_help_shows_the_config_default(action):
    help_text = " ".join(action.help.split())
    if action.dest == "prompt":
        assert action.choices == tuple(PROMPT_TEMPLATES)
        assert f"({DEFAULT_PROMPT})" in help_text
        assert PROMPT_TEMPLATES[DEFAULT_PROMPT] == VLMPlannerConfig().template
        return
    source, name, to_flag = getattr(action, SOURCE_ATTR)
    default = source_default(source, name)
    shown = to_flag(default) if to_flag else default
    if default is None:  # --quantization: none by default, nothing shown
        assert name == "quantization" and "(None)" not in help_text
    elif default is False:  # a switch, off by default
        assert action.nargs == 0 or isinstance(action, argparse.BooleanOptionalAction)
    else:
        assert f"({format_default(shown)})" in help_text, (help_text, shown)
        assert f"({format_default(shown)})" in " ".join(PARSER.format_help().split())


def test_vlm_options_left_out_give_the_config_defaults():
    options = _parse()
    for action in VLM_ACTIONS:
        assert options[action.dest] is None, action.dest
    assert vlm_config_from_options(options) == VLMPlannerConfig()
    # Shared with PlannerNet: their library defaults agree, so leaving them out is the VLM default too.
    from dearllava.data.dataset import DatasetConfig
    from dearllava.models.plannernet_config import PlannerNetConfig

    assert PlannerNetConfig().num_keypoints == VLMPlannerConfig().num_keypoints
    assert DatasetConfig().max_depth == VLMPlannerConfig().max_depth


# flag argv -> (config field, value the config holds)
GIVEN = [
    (["--backbone", "some/folder"], "backbone", "some/folder"),
    (["--pooling", "mean"], "pooling", "mean"),
    (["--goal-encoding", "embedding"], "goal_encoding", "embedding"),
    (["--lora-targets", "q,k,v,o"], "lora_targets", ("q", "k", "v", "o")),
    (["--vision-lora-targets", "q,v,fc1"], "vision_lora_targets", ("q", "v", "fc1")),
    (["--lora-r", "8"], "lora_r", 8),
    (["--lora-alpha", "4"], "lora_alpha", 4),
    (["--lora-dropout", "0.2"], "lora_dropout", 0.2),
    (["--grid", "1", "3"], "grid", (1, 3)),
    (["--prompt", "short"], "template", PROMPT_TEMPLATES["short"]),
    (["--prompt", "paper"], "template", PROMPT_TEMPLATES["paper"]),
    (["--head-keypoints", "straight_residual"], "head_keypoints", "straight_residual"),
    (["--head-goal-skip"], "head_goal_skip", True),
    (["--no-head-goal-skip"], "head_goal_skip", False),
    (["--pool-queries", "3"], "pool_queries", 3),
    (["--dtype", "bfloat16"], "dtype", "bfloat16"),
    (["--quantization", "4bit"], "quantization", "4bit"),
    (["--gradient-checkpointing"], "gradient_checkpointing", True),
    # shared options the VLM reads
    (["--modality", "rgb"], "modality", "rgb"),
    (["--modality", "both"], "modality", "depth"),  # loads RGB too, plans from depth
    (["--num-keypoints", "4"], "num_keypoints", 4),
    (["--max-depth", "7.5"], "max_depth", 7.5),
]


@pytest.mark.parametrize("argv, field, value", GIVEN, ids=[" ".join(a) for a, _, _ in GIVEN])
def test_each_vlm_flag_given_lands_in_its_config_field(argv, field, value):
    config = vlm_config_from_options(_parse(*argv))
    assert getattr(config, field) == value
    assert type(getattr(config, field)) is type(value)
    changed = {f for f in VLMPlannerConfig.__dataclass_fields__
               if getattr(config, f) != getattr(VLMPlannerConfig(), f)}
    assert changed <= {field}


def test_vlm_flags_parse_as_before():
    options = _parse("--lora-targets", "q,k,v,o", "--grid", "2", "3", "--lora-r", "8", "--lora-dropout", "0.1",
                     "--pool-queries", "2")
    assert options["lora_targets"] == "q,k,v,o"  # a comma string; the config splits it
    assert options["grid"] == [2, 3]
    assert type(options["lora_r"]) is int and type(options["pool_queries"]) is int
    assert type(options["lora_dropout"]) is float
    for flag in ("--pooling", "--dtype", "--prompt", "--head-keypoints", "--quantization", "--goal-encoding"):
        with pytest.raises(SystemExit):
            PARSER.parse_args([*REQUIRED, flag, "nonsense"])


def test_iplanner_and_goal_options_parse_to_none_and_show_the_library_default():
    from dearllava.data.dataset import DatasetConfig
    from dearllava.data.goals import GOAL_SOURCES
    from dearllava.models.plannernet_config import PlannerNetConfig

    options = _parse()
    flags = {"--goal-channels": (PlannerNetConfig, "goal_channels", "16"),
             "--num-keypoints": (PlannerNetConfig, "num_keypoints", "5"),
             "--goal-source": (DatasetConfig, "goal_source", "odometry"),
             "--freespace-fraction": (DatasetConfig, "freespace_fraction", "0.5"),
             "--goal-min-distance": (DatasetConfig, "goal_min_distance", "0.5"),
             "--goal-max-distance": (DatasetConfig, "goal_max_distance", "12")}
    actions = {a.option_strings[0]: a for a in PARSER._actions if a.option_strings}
    for flag, (source, name, shown) in flags.items():
        action = actions[flag]
        assert getattr(action, SOURCE_ATTR)[:2] == (source, name)
        assert options[action.dest] is None
        assert f"({shown})" in action.help
    assert actions["--goal-source"].choices == GOAL_SOURCES
    given = _parse("--goal-channels", "8", "--num-keypoints", "4", "--goal-source", "mixed", "--freespace-fraction",
                   "0.25", "--goal-min-distance", "1", "--goal-max-distance", "6")
    assert (given["goal_channels"], given["num_keypoints"], given["goal_source"]) == (8, 4, "mixed")
    assert (given["freespace_fraction"], given["goal_min_distance"], given["goal_max_distance"]) == (0.25, 1.0, 6.0)
    assert all(type(given[k]) is float for k in ("freespace_fraction", "goal_min_distance", "goal_max_distance"))


def test_the_planner_option_groups_import_neither_torch_nor_transformers():
    code = (
        "import argparse, sys\n"
        "import dearllava.cli.vlm_options as v\n"
        "from dearllava.cli.train import _add_iplanner_arguments\n"
        "from dearllava.models import vlm\n"
        "p = argparse.ArgumentParser()\n"
        "v.add_train_arguments(p.add_argument_group('vlm'))\n"
        "_add_iplanner_arguments(p.add_argument_group('iplanner'))\n"
        "vlm.vlm_config_from_options(vars(p.parse_args(['--lora-r', '8', '--prompt', 'short'])))\n"
        "heavy = sorted(m for m in ('torch', 'transformers', 'peft') if m in sys.modules)\n"
        "assert not heavy, heavy\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_models_never_import_the_cli():
    import dearllava.models

    root = Path(dearllava.models.__file__).parent
    offenders = [str(p.relative_to(root)) for p in root.rglob("*.py")
                 if re.search(r"^\s*(from|import)\s+dearllava\.cli\b", p.read_text(), re.MULTILINE)]
    assert not offenders
