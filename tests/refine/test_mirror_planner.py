"""A checkpoint planner asked on its view and on the view's mirror image (``mirror:INNER``)."""

import numpy as np
import pytest
import torch

from dearllava.errors import ConfigError
from dearllava.eval.planners import make_planner, planner_fingerprint, unwrapped_spec
from dearllava.geometry.spline import spline_trajectory
from dearllava.planning import Plan
from dearllava.refine.mirror import MirroredPlanner, MirrorPlanConfig

SHIPPED = "src/dearllava/assets/checkpoints/planning"


class _LeaningPlanner:
    """A batch planner that heads for the goal but leans ``lean_m`` to the left of its view, plus, where
    the left half of the image is nearer than the right, ``bend_m`` more to the left."""

    batch_planning = True
    name = "leaning"

    def __init__(self, lean_m=0.2, bend_m=0.0):
        self.lean_m, self.bend_m, self.calls = lean_m, bend_m, []

    def plan(self, depth, goal, **kwargs):
        d, g = np.asarray(depth, np.float32), np.asarray(goal, np.float32).reshape(-1, 3)
        self.calls.append(d.shape[0])
        w = d.shape[2]
        left_nearer = (d[:, :, : w // 2].mean(axis=(1, 2)) < d[:, :, w // 2:].mean(axis=(1, 2))).astype(np.float32)
        s = np.linspace(0.2, 1.0, 5, dtype=np.float32)[None, :, None]
        kp = s * g[:, None, :]
        kp[..., 1] += self.lean_m + self.bend_m * left_nearer[:, None]
        traj = spline_trajectory(torch.from_numpy(kp.astype(np.float64)), 0.1).float().numpy()
        return Plan(kp, traj, np.full(len(g), 0.2 + 0.4 * left_nearer, np.float32))


def _views():
    d = np.full((2, 18, 32), 6.0, np.float32)
    d[1, :, :10] = 2.0  # the second view has an obstacle on its left
    return d, np.array([[5.0, 1.0, 0.0], [5.0, -1.0, 0.0]])


def test_the_mirror_cancels_a_lean_and_keeps_the_first_plan_where_the_two_disagree():
    depth, goals = _views()
    inner = _LeaningPlanner(lean_m=0.2)
    plan = MirroredPlanner(inner).plan(depth, goals)
    assert inner.calls == [4]  # the views and their mirrors in one batch
    s = np.linspace(0.2, 1.0, 5)[:, None]
    assert np.allclose(plan.keypoints, s[None] * goals[:, None, :], atol=1e-5)  # the lean is gone
    # the mean of the trajectories is the spline of the mean keypoints
    again = spline_trajectory(torch.from_numpy(plan.keypoints.astype(np.float64)), 0.1).numpy()
    assert np.allclose(plan.trajectory, again, atol=1e-5)
    # the obstacle is on the left in the view, on the right in its mirror: 1.5 m apart, so no mean
    bent = MirroredPlanner(_LeaningPlanner(lean_m=0.0, bend_m=1.5), MirrorPlanConfig(agree_m=0.5))
    plan = bent.plan(depth, goals)
    assert list(bent.last_agreed) == [True, False]
    assert np.allclose(plan.keypoints[1, :, 1], s[:, 0] * goals[1, 1] + 1.5, atol=1e-5)  # the first plan
    assert plan.fear[1] == pytest.approx(0.6) and plan.fear[0] == pytest.approx(0.2)
    never = MirroredPlanner(_LeaningPlanner(lean_m=0.2), MirrorPlanConfig(agree_m=0.0)).plan(depth, goals)
    assert np.allclose(never.keypoints[..., 1], s[None, :, 0] * goals[:, None, 1] + 0.2, atol=1e-5)


class _OneBadMirror(_LeaningPlanner):
    """As :class:`_LeaningPlanner`, but the plan of the last view it is given (a mirror image) is NaN."""

    def plan(self, depth, goal, **kwargs):
        out = super().plan(depth, goal, **kwargs)
        out.keypoints[-1] = np.nan
        return out


def test_an_invalid_mirrored_plan_stops_the_mean_of_its_row_only():
    depth, goals = _views()
    planner = MirroredPlanner(_OneBadMirror(lean_m=0.2))
    plan = planner.plan(depth, goals)
    assert list(planner.last_agreed) == [True, False]
    s = np.linspace(0.2, 1.0, 5)[:, None]
    assert np.allclose(plan.keypoints[0], s * goals[0], atol=1e-5)  # averaged: the lean is gone
    assert np.allclose(plan.keypoints[1, :, 1], s[:, 0] * goals[1, 1] + 0.2, atol=1e-5)  # its first plan
    assert plan.is_finite


def test_the_shipped_planner_mirrored_plans_one_view_like_its_batch():
    planner = make_planner(f"mirror:vlm:{SHIPPED}")
    assert isinstance(planner, MirroredPlanner) and planner.config.agree_m == 1.0
    depth = np.full((2, 180, 320), 6.0, np.float32)  # open space ahead: the two plans agree
    goals = np.array([[4.0, 1.0, 0.0], [6.0, -2.0, 0.0]])
    both = planner.plan(depth, goals)
    agreed = planner.last_agreed.copy()
    assert agreed.any()
    one = planner.plan(depth[1], goals[1])
    assert both.keypoints.shape == (2, 5, 3) and one.keypoints.shape == (1, 5, 3)
    assert np.allclose(one.keypoints[0], both.keypoints[1], atol=1e-4)
    plain = make_planner(f"vlm:{SHIPPED}").plan(depth, goals)
    assert not np.allclose(both.keypoints[agreed], plain.keypoints[agreed], atol=1e-4)  # averaged
    assert np.allclose(both.keypoints[~agreed], plain.keypoints[~agreed], atol=1e-5)
    assert planner_fingerprint(f"refine:mirror:vlm:{SHIPPED}") == planner_fingerprint(f"vlm:{SHIPPED}")


def test_mirror_specs_and_bad_options():
    assert unwrapped_spec("refine[iterations=5]:mirror[agree_m=0.3]:vlm:a:b") == "vlm:a:b"
    with pytest.raises(ConfigError, match="not a learned planner"):
        make_planner("mirror:oracle")
    with pytest.raises(ConfigError, match="unknown option 'lean'"):
        make_planner(f"mirror[lean=1]:vlm:{SHIPPED}")
    with pytest.raises(ConfigError, match="agree_m"):
        make_planner(f"mirror[agree_m=-1]:vlm:{SHIPPED}")
    with pytest.raises(ConfigError, match="expected mirror:INNER"):
        make_planner("mirror[agree_m=1]")
