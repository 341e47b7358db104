"""The ``val`` model-selection suite and the closed-loop selector (:mod:`dearllava.eval.selection`)."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from dearllava.errors import ConfigError
from dearllava.eval.selection import ClosedLoopSelector, SelectionConfig
from dearllava.eval.suites import EVAL_SEED_MIN, PAPER_WORLDS, SELECTION_SEEDS, get_suite, suite_names
from dearllava.geometry.spline import spline_trajectory
from dearllava.models.outputs import PlannerOutput


class TowardsGoal(nn.Module):
    """A tiny real planner: keypoints evenly towards the goal (capped at 3 m), dropout on them in train mode."""

    def __init__(self):
        super().__init__()
        self.gain = nn.Parameter(torch.ones(()))
        self.drop = nn.Dropout(0.5)

    def forward(self, batch):
        goal = batch["goal"]
        dist = goal[:, :2].norm(dim=1, keepdim=True).clamp(min=1e-6)
        reach = goal * (dist.clamp(max=3.0) / dist)
        frac = torch.arange(1, 6, dtype=goal.dtype)[None, :, None] / 5
        kp = self.drop(frac * reach[:, None, :] * self.gain)
        assert batch["depth"].shape[-2:] == (45, 80)  # rendered at image scale 0.125
        return PlannerOutput(kp, spline_trajectory(kp), torch.zeros(goal.shape[0]))


@pytest.fixture(scope="module")
def val_scenarios():
    return get_suite("val")


def test_val_suite_is_fixed_and_disjoint_from_training_and_evaluation(val_scenarios):
    assert "val" in suite_names()
    assert [s.name for s in val_scenarios] == ["val-indoor-950", "val-indoor-951", "val-forest-950", "val-forest-951"]
    assert sum(len(s.episodes) for s in val_scenarios) == 24
    seeds = {int(s.world.split(":")[1]) for s in val_scenarios}
    assert seeds <= set(SELECTION_SEEDS) and max(SELECTION_SEEDS) < EVAL_SEED_MIN
    assert not {s.world for s in val_scenarios} & {f"{f}:{k}" for f, k in PAPER_WORLDS}
    assert all(not s.pedestrians for s in val_scenarios)
    again = get_suite("val")
    assert [[e.to_json() for e in s.episodes] for s in again] == [[e.to_json() for e in s.episodes] for s in val_scenarios]


def test_the_large_val_suite_has_96_fixed_episodes_on_unseen_worlds():
    large = get_suite("val-large")
    assert len(large) == 8 and sum(len(s.episodes) for s in large) == 96
    seeds = {int(s.world.split(":")[1]) for s in large}
    assert seeds == {950, 951, 952, 953} and seeds <= set(SELECTION_SEEDS)
    assert {s.world.split(":")[0] for s in large} == {"indoor", "forest"} and all(not s.pedestrians for s in large)
    assert len({(s.world, tuple(e.to_json()["goal"])) for s in large for e in s.episodes}) == 96  # no repeats
    again = get_suite("val-large")
    assert [[e.to_json() for e in s.episodes] for s in again] == [[e.to_json() for e in s.episodes] for s in large]


def test_the_check_suite_has_192_episodes_on_worlds_the_selection_suites_do_not_use():
    check = get_suite("val-check")
    assert len(check) == 8 and sum(len(s.episodes) for s in check) == 192
    seeds = {int(s.world.split(":")[1]) for s in check}
    assert seeds == {954, 955, 956, 957} and seeds <= set(SELECTION_SEEDS)
    used = {s.world for name in ("val", "val-large", "paper") for s in get_suite(name)}
    assert not used & {s.world for s in check}
    assert {s.world.split(":")[0] for s in check} == {"indoor", "forest"} and all(not s.pedestrians for s in check)
    assert len({(s.world, tuple(e.to_json()["goal"])) for s in check for e in s.episodes}) == 192


def test_the_paper_check_suite_draws_the_paper_protocol_on_eight_other_evaluation_worlds():
    check, paper = get_suite("paper-check"), get_suite("paper")
    assert len(check) == 8 and sum(len(s.episodes) for s in check) == 336
    assert {s.world for s in check} == {f"{f}:{i}" for f in ("indoor", "forest") for i in (1002, 1003, 1004, 1005)}
    used = {s.world for name in ("val", "val-large", "val-check", "paper") for s in get_suite(name)}
    assert not used & {s.world for s in check} and all(not s.pedestrians for s in check)
    assert all(s.meta["sampling"] == {**paper[0].meta["sampling"], "seed": int(s.world.split(":")[1])} for s in check)
    assert len({(s.world, tuple(e.to_json()["goal"])) for s in check for e in s.episodes}) == 336


def test_selector_runs_the_same_episodes_as_eval(val_scenarios, tmp_path):
    """``selector.run`` == ``dearllava eval --scenario val`` for the same planner and options."""
    from dearllava.eval.planners import StraightPlanner
    from dearllava.eval.runner import EvalOptions, evaluate

    sel = ClosedLoopSelector(SelectionConfig(episodes=1, image_scale=0.5), scenarios=val_scenarios)
    mine = sel.run(StraightPlanner())
    run = evaluate(val_scenarios, StraightPlanner(), tmp_path / "ev",
                   EvalOptions(robot="point", limit=1, episode=sel.config.episode))
    theirs = [rec for recs in run.records.values() for rec in recs]
    assert [r["key"] for r in mine] == [r["key"] for r in theirs]
    for a, b in zip(mine, theirs):
        assert (a["reason"], a["spl"], a["driven_m"]) == (b["reason"], b["spl"], b["driven_m"])


def test_selector_scores_a_module_planner_quickly(val_scenarios):
    import time

    model = TowardsGoal().train()
    model.drop.eval()  # a mixed-mode model: each module's flag must come back as it was
    sel = ClosedLoopSelector(SelectionConfig(episodes=1, image_scale=0.125), scenarios=val_scenarios)
    sel.prepare()
    tic = time.perf_counter()
    out = sel(model)
    assert time.perf_counter() - tic < 30
    assert model.training and not model.drop.training
    assert model.gain.grad is None
    assert set(out) == {"score", *sel.metric_names}
    assert out["episodes"] == 4 and 0.0 <= out["score"] <= 1.0 and out["score"] == out["spl"]
    assert 0.0 <= out["success_rate"] <= 1.0 and out["planner_error_rate"] == 0.0
    assert sel(model)["score"] == out["score"]  # deterministic (dropout off while driving)
    d = sel.describe()
    assert d["criterion"] == "closed_loop_spl" and d["episodes"] == 4 and d["suite"] == "val"


def test_selection_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="neither a suite"):
        ClosedLoopSelector(SelectionConfig(suite=str(tmp_path / "missing.json")))
    with pytest.raises(ConfigError, match="episodes"):
        SelectionConfig(episodes=0)
    with pytest.raises(ConfigError, match="image_scale"):
        SelectionConfig(image_scale=0.0)
