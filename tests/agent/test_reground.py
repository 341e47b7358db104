"""Re-grounding on the way: the near-target trigger, the jump-rejection gate, the episode following the
kept goal, and the CLI options. Real renders and real closed-loop runs; the grounding answers come from
the rendered image itself (the box of the red pixels: the target wears red) or are fixed box texts."""

import math

import numpy as np
import pytest

from dearllava.agent.agent import Agent, AgentConfig, GroundedPlanner, RegroundConfig
from dearllava.agent.indicators import true_box
from dearllava.errors import ConfigError
from dearllava.eval.episode import EpisodeConfig, run_episode
from dearllava.eval.evalworld import EvalWorld
from dearllava.eval.planners import StraightPlanner
from dearllava.geometry.camera import IPLANNER_SIM_CAMERA
from dearllava.geometry.frames import camera_mount, se2_to_matrix
from dearllava.models.grounding.adapter import add_grounding_adapter
from dearllava.models.grounding.answer import Box, format_answer, parse_answer
from dearllava.models.grounding.projection import ProjectedGoal, project_box
from dearllava.sim.camera import Renderer
from dearllava.sim.robot import PointRobotConfig, RobotState
from dearllava.sim.world import WorldBuilder

MOUNT = camera_mount(EpisodeConfig().camera_height, EpisodeConfig().camera_tilt)


class RedPixelsGrounder:
    """Answers the box of the image's red pixels (the target wears red), or "not found"."""

    def ground(self, rgb, query):
        rgb = np.asarray(rgb).astype(int)
        red = (rgb[..., 0] > 2 * rgb[..., 1] + 20) & (rgb[..., 0] > 60)
        if red.sum() < 4:
            return parse_answer("not found")
        rows, cols = np.flatnonzero(red.any(axis=1)), np.flatnonzero(red.any(axis=0))
        h, w = red.shape
        return parse_answer(format_answer(Box.from_pixels(cols[0], rows[0], cols[-1] + 1, rows[-1] + 1, w, h)))


class FixedGrounder:
    def __init__(self, text: str):
        self.text = text

    def ground(self, rgb, query):
        return parse_answer(self.text)


def corridor_world():
    """A red standing person 7 m straight ahead of the start (0, 0, 0), a brown box 3 m to the side of it."""
    b = WorldBuilder("corridor", bounds=((-1, -5), (12, 5)))
    for p0, p1 in (((-1, -5), (12, -5)), ((-1, 5), (12, 5)), ((-1, -5), (-1, 5)), ((12, -5), (12, 5))):
        b.add_wall(p0, p1)
    person = b.add_person((7.0, 0.0), yaw=np.pi, pose="standing", color="red", description="a standing person")
    box = b.add_box("box", (6.5, 3.0), (0.6, 0.6, 0.6), color="brown", description="a brown box")
    return b.build(), person, box


@pytest.fixture
def agent(tiny_backbone):
    from dearllava.models.vlm.backbone import LoraSpec

    tiny_backbone.add_lora("planning", LoraSpec())
    add_grounding_adapter(tiny_backbone)
    tiny_backbone.model.eval()
    return Agent(tiny_backbone, StraightPlanner())


def _view(world, x, cam=IPLANNER_SIM_CAMERA):
    pose = se2_to_matrix(x, 0.0, 0.0)
    return pose, Renderer(world, cam, MOUNT).render(pose, 0.0)


def test_uncertainty_is_the_box_half_width_and_depth_spread_in_metres():
    world, person, _ = corridor_world()
    widths = []
    for x in (0.0, 4.0):  # 7 m and 3 m from the person
        pose, frame = _view(world, x)
        box = true_box(frame.instance, person.id)
        g = project_box(box, frame.depth, IPLANNER_SIM_CAMERA, pose, MOUNT)
        x1, _, x2, _ = box.to_pixels(IPLANNER_SIM_CAMERA.width, IPLANNER_SIM_CAMERA.height)
        assert g.half_width_m == pytest.approx(0.5 * (x2 - x1) * g.depth_m / IPLANNER_SIM_CAMERA.fx)
        assert 0.0 <= g.depth_spread_m < 0.5  # the person's own visible surface
        assert g.uncertainty_m == pytest.approx(math.hypot(g.half_width_m, 0.5 * g.depth_spread_m))
        widths.append(g.half_width_m)
    # a physical size: the same person's box half-width in metres is about the same from 7 m and 3 m
    assert widths[0] == pytest.approx(widths[1], abs=0.1) and 0.1 < widths[1] < 0.6


def test_gate_radius_is_the_uncertainty_clipped():
    def goal(hw, spread):
        return ProjectedGoal(np.zeros(3), np.zeros(3), (0.0, 0.0), 3.0, 10, "depth_mode", 0.5, hw, spread)

    cfg = RegroundConfig()
    assert (cfg.gate_min_m, cfg.gate_max_m, cfg.gate_scale) == (0.5, 2.0, 1.0)
    assert cfg.gate_radius(goal(0.1, 0.1)) == 0.5  # a tight box still allows the target's own size
    assert cfg.gate_radius(goal(0.8, 0.6)) == pytest.approx(math.hypot(0.8, 0.3))
    assert cfg.gate_radius(goal(3.0, 1.0)) == 2.0  # a huge box never licenses a jump across the room
    assert RegroundConfig(gate_scale=2.0).gate_radius(goal(0.4, 0.0)) == pytest.approx(0.8)
    assert cfg.gate_radius(goal(None, None)) == 0.5


def test_jump_rejection_keeps_the_goal_against_another_object(agent):
    world, person, box = corridor_world()
    pose, frame = _view(world, 3.0)  # 4 m from the person
    kept = person.position_at(0.0) + np.array([0.2, 0.1, 0.0])
    gp = GroundedPlanner(agent, "red person", IPLANNER_SIM_CAMERA, MOUNT, reground=RegroundConfig())

    def reground(grounder, goal):
        agent.grounder = grounder
        g = agent.ground(frame.rgb, frame.depth, IPLANNER_SIM_CAMERA, pose, MOUNT, "red person")
        return g, gp.consider(g, goal)  # the decision, and the goal to keep

    g, kept = reground(RedPixelsGrounder(), kept)  # the person again, from nearer: a small jump, taken
    assert g.decision == "accepted" and g.jump_m <= g.gate_radius_m
    assert np.allclose(kept, g.goal.goal_world)
    assert np.linalg.norm(g.goal.target_point[:2] - person.position_at(0.0)[:2]) < 0.5
    # the goal to drive to stands 0.3 m in front of that point, towards the robot
    assert np.linalg.norm(kept - g.goal.target_point) == pytest.approx(0.3)
    assert np.linalg.norm(kept[:2] - pose[:2, 3]) == pytest.approx(np.linalg.norm(g.goal.target_point[:2] - pose[:2, 3]) - 0.3)
    before = kept.copy()
    g, kept = reground(FixedGrounder(format_answer(true_box(frame.instance, box.id))), kept)  # the box: rejected
    assert g.decision == "rejected_jump" and g.jump_m > 2.5 and g.gate_radius_m <= 2.0
    assert np.array_equal(kept, before)
    g, kept = reground(FixedGrounder("not found"), kept)
    assert g.decision == "kept" and np.array_equal(kept, before)
    # without the gate (the older behaviour) the jump is taken
    gp.reground = RegroundConfig(gate=False)
    g, kept = reground(FixedGrounder(format_answer(true_box(frame.instance, box.id))), kept)
    assert g.decision == "accepted" and g.gate_radius_m is None
    assert np.linalg.norm(g.goal.target_point[:2] - box.position_at(0.0)[:2]) < 0.6


def test_near_target_trigger_fires_once_per_threshold_crossed(agent):
    gp = GroundedPlanner(agent, "q", None, MOUNT, reground=RegroundConfig())
    assert gp.reground.near_m == (4.0, 2.5)

    def step(remaining):
        got = gp.reground_trigger(remaining)
        if got is not None:  # what update_goal() does after a re-grounding
            gp._ground_remaining_m = remaining
        return got

    assert [step(d) for d in (7.0, 5.0, 4.1, 3.9, 3.0, 2.6, 2.4, 2.0, 1.0)] == \
        [None, None, None, "near<4", None, None, "near<2.5", None, None]
    gp.reset()  # a start already inside 4 m: only the 2.5 m threshold is left
    assert [step(d) for d in (3.5, 3.0, 2.4)] == [None, None, "near<2.5"]
    gp.reset()  # a jump from 3 m to 1.2 m: below min_remaining_m, no re-grounding that close
    assert [step(d) for d in (3.0, 1.2)] == [None, None]
    gp.reset()  # both thresholds crossed at once: one re-grounding, named after the nearer one
    assert [step(d) for d in (5.0, 2.4, 2.0)] == [None, "near<2.5", None]
    off = GroundedPlanner(agent, "q", None, MOUNT, reground=RegroundConfig.off())
    assert not off.reground.enabled
    every = GroundedPlanner(agent, "q", None, MOUNT, reground_every_m=2.0, reground=RegroundConfig.off())
    every._since_ground_m = 2.1
    assert every.reground_trigger(8.0) == "every"


def test_near_target_trigger_waits_until_the_goal_is_in_view(agent):
    cam = IPLANNER_SIM_CAMERA
    goal = np.array([3.0, 0.0, 0.0])
    gp = GroundedPlanner(agent, "q", cam, MOUNT, reground=RegroundConfig())
    gp._ground_remaining_m = 6.0
    ahead, behind, side = RobotState(0.0, 0.0, 0.0), RobotState(0.0, 0.0, math.pi), RobotState(0.0, 0.0, 1.2)
    assert gp.goal_in_view(goal, ahead, cam) and not gp.goal_in_view(goal, behind, cam)
    assert not gp.goal_in_view(goal, side, cam)
    assert gp.reground_trigger(3.0, goal, behind, cam) is None
    assert gp.reground_trigger(3.0, goal, ahead, cam) == "near<4"


def test_closed_loop_regrounds_near_the_target_and_follows_the_kept_goal(agent):
    world, _, _ = corridor_world()
    env = EvalWorld(world)
    agent.grounder = RedPixelsGrounder()
    res = agent.run(env, (0.0, 0.0, 0.0), "person in red", PointRobotConfig(), EpisodeConfig())
    assert res.status == "success"
    re = res.groundings[1:]
    assert [g.trigger for g in re] == ["near<4", "near<2.5"]
    assert all(g.decision == "accepted" and g.jump_m <= g.gate_radius_m for g in re)
    assert 3.5 < re[0].remaining_m < 4.0 and 2.0 < re[1].remaining_m < 2.5
    # the episode stopped at the goal the agent kept (the last re-grounding's), not the first one
    fx, fy, _ = res.episode.final_pose
    assert np.allclose(res.goal_world, re[-1].goal.goal_world)
    assert math.hypot(fx - res.goal_world[0], fy - res.goal_world[1]) <= EpisodeConfig().success_radius
    assert res.to_dict()["groundings"][1]["trigger"] == "near<4"
    # re-grounding off: one grounding only
    agent.config = AgentConfig(reground=RegroundConfig.off())
    res = agent.run(env, (0.0, 0.0, 0.0), "person in red", PointRobotConfig(), EpisodeConfig())
    assert res.status == "success" and len(res.groundings) == 1


def test_grounded_planner_same_in_the_sequential_and_lock_step_loops(agent):
    """The agent's re-plan step (re-ground, keep the goal, plan to it) is the loop's shared step:
    run_episode and run_batched drive the same path, re-ground at the same points and end at the same goal."""
    from dearllava.eval.batched import run_batched
    from dearllava.eval.episode import ObservationSource
    from dearllava.eval.stepper import EpisodeStepper

    world, person, _ = corridor_world()
    env = EvalWorld(world)
    agent.grounder = RedPixelsGrounder()
    config = EpisodeConfig()
    obs = ObservationSource(env, config)
    first = person.position_at(0.0) + np.array([0.3, -0.2, 0.0])  # a first goal a little off the person
    runs = []
    for lock_step in (False, True):
        planner = GroundedPlanner(agent, "person in red", obs.camera, obs.renderer.T_base_camera,
                                  reground=RegroundConfig())
        args = (env, (0.0, 0.0, 0.0), first, planner, PointRobotConfig(), config)
        if lock_step:
            (_, ep, _), = run_batched([(0, lambda a=args: EpisodeStepper(*a, shortest_m=7.0, observations=obs))],
                                      planner, 4)
        else:
            ep = run_episode(*args, shortest_m=7.0, observations=obs)
        runs.append((ep, [(g.trigger, g.decision, g.goal.goal_world.tolist()) for g in planner.regroundings]))
    (a, ga), (b, gb) = runs
    assert a.reason == b.reason == "success" and ga == gb and [t for t, _, _ in ga] == ["near<4", "near<2.5"]
    assert np.array_equal(a.driven_path, b.driven_path) and a.num_plans == b.num_plans
    assert np.array_equal(a.goal_world, b.goal_world) and np.array_equal(a.goal_world, ga[-1][2])
    assert not np.array_equal(a.goal_world, first)


class MovingGoalPlanner(StraightPlanner):
    """The straight-line planner; at its second re-plan it moves the loop's goal (as re-grounding does)."""

    moves_goal = True

    def __init__(self, moved):
        super().__init__()
        self.moved, self.calls, self.given = np.asarray(moved, float), 0, []

    def update_goal(self, goal_world, depth, state=None, **kwargs):
        self.calls += 1
        self.given.append(np.asarray(goal_world).copy())
        return self.moved if self.calls == 2 else goal_world

    def plan(self, depth, goal, state=None, **kwargs):
        # the loop re-expressed the goal update_goal returned; state says the same goal
        np.testing.assert_allclose(goal, state.pose.to_base(state.goal_world[None])[0], atol=1e-6)
        return super().plan(depth, goal, **kwargs)


def test_episode_follows_a_planner_that_moves_its_goal():
    world, _, _ = corridor_world()
    env = EvalWorld(world)
    planner = MovingGoalPlanner([3.0, 2.0, 0.0])
    ep = run_episode(env, (0.0, 0.0, 0.0), [4.0, 0.0, 0.0], planner, PointRobotConfig(), EpisodeConfig(),
                     shortest_m=4.0)
    fx, fy, _ = ep.final_pose
    assert ep.reason == "success" and math.hypot(fx - 3.0, fy - 2.0) <= 0.8 < math.hypot(fx - 4.0, fy)
    assert np.array_equal(ep.goal_world, [3.0, 2.0, 0.0])
    # the loop carries the moved goal: every later call is given it back
    assert np.array_equal(planner.given[1], [4.0, 0.0, 0.0])
    assert all(np.array_equal(g, [3.0, 2.0, 0.0]) for g in planner.given[2:]) and len(planner.given) > 3


def test_config_validation_and_agent_shorthand():
    assert RegroundConfig(near_m=(2.5, 4.0)).near_m == (4.0, 2.5)
    for bad in ({"near_m": (0.0,)}, {"every_m": -1.0}, {"view_margin": 0.6}, {"gate_min_m": 3.0}):
        with pytest.raises(ConfigError):
            RegroundConfig(**bad)
    cfg = AgentConfig(reground_every_m=2.0)
    assert cfg.reground.every_m == 2.0 and cfg.reground.near_m == (4.0, 2.5) and cfg.reground.gate
    assert RegroundConfig.periodic(2.0) == RegroundConfig(near_m=(), every_m=2.0, gate=False)


@pytest.mark.parametrize("argv, expected", [
    ([], RegroundConfig()),
    (["--reground-every", "2"], RegroundConfig(near_m=(), every_m=2.0, gate=False)),
    (["--reground-every", "2", "--reground-near", "4"], RegroundConfig(near_m=(4.0,), every_m=2.0)),
    (["--reground-near", "5", "3", "--no-reground-gate"], RegroundConfig(near_m=(5.0, 3.0), gate=False)),
    (["--reground-near"], RegroundConfig(near_m=())),
    (["--no-reground"], RegroundConfig.off()),
])
def test_cli_reground_options(argv, expected):
    import argparse

    from dearllava.cli.navigate import register, reground_config

    parser = argparse.ArgumentParser()
    register(parser.add_subparsers(dest="cmd"))
    args = parser.parse_args(["navigate", "--out", "x", *argv])
    assert reground_config(args) == expected
