"""Loss gap: a planner's imperative loss next to the loss's own optimum, on real data folders."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dearllava.cli.main import main
from dearllava.data.dataset import DatasetConfig, PlannerDataset
from dearllava.errors import ConfigError
from dearllava.eval.loss_gap import loss_gap
from dearllava.eval.planners import StraightPlanner
from dearllava.losses.optimum import LossOptConfig
from dearllava.planning import Plan

FAST = LossOptConfig(iterations=15)


class Shifted:
    """A batched planner whose keypoints are the straight line pushed 3 m sideways (a bad planner)."""

    def plan(self, depth, goal, **kw):
        goal = np.asarray(goal, np.float32)
        kp = np.linspace(0.2, 1.0, 5)[None, :, None] * goal[:, None, :]
        kp[:, :, 1] += 3.0
        return Plan(kp, kp, np.zeros(len(goal)))


def test_straight_and_a_bad_planner_are_above_the_optimum(iplanner_env_dir):
    ds = PlannerDataset([iplanner_env_dir], "all", DatasetConfig(val_fraction=0.0, persist_split=False))
    straight = loss_gap(StraightPlanner(), ds, solver=FAST, limit=24)
    assert straight["pairs"] == 24
    assert straight["optimum"]["total"] <= straight["straight"]["total"] + 1e-6
    assert straight["ratio"] >= straight["straight_ratio"] - 1e-6  # mu = 0 may also pay the fear term
    assert straight["straight_ratio"] >= 1.0
    bad = loss_gap(Shifted(), ds, solver=FAST, limit=24)
    assert bad["ratio"] > straight["straight_ratio"]  # a 3 m detour for nothing costs goal/motion
    assert bad["optimum"] == pytest.approx(straight["optimum"])  # same pairs, same optimum


def test_one_plan_for_a_batch_of_many_is_an_error(iplanner_env_dir):
    class Broken:
        def plan(self, depth, goal, **kw):
            return Plan(np.zeros((2, 5, 3)), np.zeros((2, 5, 3)), np.zeros(2))

    ds = PlannerDataset([iplanner_env_dir], "all", DatasetConfig(val_fraction=0.0, persist_split=False))
    with pytest.raises(ConfigError, match="2 plans for 8 inputs"):
        loss_gap(Broken(), ds, solver=FAST, limit=8, batch_size=8)


def test_cli_writes_the_figures(iplanner_env_dir, tmp_path, capsys):
    out = tmp_path / "gap.json"
    assert main(["loss-gap", "--planner", "straight", "--data", str(iplanner_env_dir), "--limit", "8",
                 "--loss-gamma", "0.5", "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["pairs"] == 8 and res["loss_config"]["gamma"] == 0.5
    assert "ratio" in capsys.readouterr().out


def test_the_breakdown_says_where_the_gap_is(iplanner_env_dir, tmp_path):
    ds = PlannerDataset([iplanner_env_dir], "all", DatasetConfig(val_fraction=0.0, persist_split=False))
    res = loss_gap(Shifted(), ds, solver=FAST, limit=24)
    br = res["breakdown"]
    for key in ("by_goal_distance", "by_goal_bearing", "by_folder"):
        groups = [g for g in br[key].values() if g["pairs"]]
        assert sum(g["pairs"] for g in groups) == 24  # every pair in exactly one group
        assert sum(g["gap_share"] for g in groups) == pytest.approx(1.0)
        # the groups' means, weighted by their pairs, give the overall means
        assert sum(g["pairs"] * g["planner"] for g in groups) / 24 == pytest.approx(res["planner"]["total"], rel=1e-5)
    assert list(br["by_folder"]) == [iplanner_env_dir.name]
    tail = br["tail"]
    # the worst pairs hold at least their own share of the gap (1 of 24 pairs, then 2, then 6)
    assert 1 / 24 - 1e-9 <= tail["worst 5%"] <= tail["worst 10%"] <= tail["worst 25%"] <= 1.0 + 1e-9
    assert tail["worst 25%"] >= 6 / 24 - 1e-9


def test_gap_breakdown_groups_by_distance_and_bearing():
    from dearllava.eval.loss_gap import gap_breakdown

    goals = np.array([[1.0, 0.0, 0.0], [2.0, 2.0, 0.0], [-5.0, 0.1, 0.0], [0.0, 6.0, 0.0]])
    br = gap_breakdown(np.array([2.0, 3.0, 9.0, 1.0]), np.array([1.0, 1.0, 1.0, 1.0]), goals, ["a", "a", "b", "b"])
    assert [g["pairs"] for g in br["by_goal_distance"].values()] == [1, 1, 2]  # 1 m, 2.8 m, 5 m and 6 m
    assert br["by_goal_bearing"]["0-30 deg"]["pairs"] == 1  # (2, 2) is at 45 deg, (0, 6) at 90: beside
    assert br["by_goal_bearing"]["30-90 deg"]["pairs"] == 1 and br["by_goal_bearing"]["90-180 deg"]["pairs"] == 2
    assert br["by_goal_bearing"]["90-180 deg"]["gap_share"] == pytest.approx(8 / 11)  # gaps 1, 2, 8, 0
    assert br["by_folder"]["b"]["ratio"] == pytest.approx(5.0)
    assert br["tail"]["worst 25%"] == pytest.approx(8 / 11)  # one pair of four
