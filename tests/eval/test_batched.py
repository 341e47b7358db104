"""Batched closed-loop evaluation: N episodes in lock step give the sequential loop's results, episode by episode."""

import numpy as np
import pytest

from dearllava.errors import ConfigError
from dearllava.eval.batched import plan_requests, run_batched
from dearllava.eval.episode import EpisodeConfig, ObservationSource, run_episode
from dearllava.eval.planners import OraclePlanner
from dearllava.eval.runner import EvalOptions, evaluate
from dearllava.eval.stepper import EpisodeStepper
from dearllava.planning import Plan
from dearllava.sim.robot import PointRobotConfig

CONFIG = EpisodeConfig(image_scale=0.25, max_plans=40)


class DepthSteerPlanner:
    """Reads the depth image (numpy, row by row: bitwise the same whatever the batch): heads for the
    goal, swerves towards the more open side when the centre is blocked, fear from the nearest return."""

    name = "depth-steer"
    batch_planning = True

    def __init__(self, raise_if=None):
        self.raise_if = raise_if  # goal distance (m) -> raise?
        self.batches: list[int] = []

    def plan(self, depth, goal, **kwargs):
        depth = np.asarray(depth, np.float32)
        goal = np.asarray(goal, np.float32)
        if depth.ndim == 2:
            depth, goal = depth[None], goal[None]
        self.batches.append(len(depth))
        rows = [self._row(d, g) for d, g in zip(depth, goal)]
        return Plan(np.stack([r[0] for r in rows]), np.stack([r[1] for r in rows]), np.array([r[2] for r in rows]))

    def _row(self, d, g):
        dist = float(np.hypot(g[0], g[1]))
        if self.raise_if is not None and self.raise_if(dist):
            raise RuntimeError(f"goal {dist:.3f} m away")
        h, w = d.shape
        band = d[h // 4: h // 2 + 1]  # rows at and above the horizon: obstacles, not the floor
        clear = np.where(band > 0, band, 10.0).min(axis=0)  # [W] nearest return per column
        angle = np.arctan((w / 2 - 0.5 - np.arange(w)) / (0.321 * w))  # left positive (iPlanner camera's fx / W)
        blocked = clear < 2.5
        for i in np.flatnonzero(clear < 2.5):  # widen each near return by the robot's half width + margin
            blocked |= np.abs(angle - angle[i]) < np.arctan(0.55 / max(clear[i], 0.3))
        heading = float(np.arctan2(g[1], g[0]))
        free = np.flatnonzero(~blocked)
        if abs(heading) > angle[0] or not len(free):  # goal behind, or nothing free: turn on the spot
            heading, length = (float(np.clip(heading, -1.5, 1.5)) if len(free) else 1.5), 0.05
        else:
            near = np.abs(angle - heading) < np.arctan(0.55 / max(min(dist, 2.5), 0.3))
            if not blocked[near].any() or clear[near].min() > dist:
                length = min(dist, 2.5)
            else:
                heading, length = float(angle[free[np.argmin(np.abs(angle[free] - heading))]]), 1.0
        s = np.linspace(0.0, length, 12)
        traj = np.stack([s * np.cos(heading), s * np.sin(heading), np.zeros_like(s)], axis=1)
        fear = float(np.clip(1.0 - clear.min() / 0.4, 0.0, 1.0))
        return traj[2::2], traj, fear


def _steppers(env, episodes, planner, config=CONFIG):
    obs = ObservationSource(env, config)
    return [(i, (lambda e=e, i=i: EpisodeStepper(env, e.start, e.goal, planner, PointRobotConfig(), config,
                                                  observations=obs, seed=i)))
            for i, e in enumerate(episodes)]


def _sequential(env, episodes, planner, config=CONFIG):
    obs = ObservationSource(env, config)
    return [run_episode(env, e.start, e.goal, planner, PointRobotConfig(), config, observations=obs, seed=i)
            for i, e in enumerate(episodes)]


def assert_same_episode(a, b, atol=0.0):
    assert (a.reason, a.message, a.num_plans) == (b.reason, b.message, b.num_plans)
    assert a.driven_path.shape == b.driven_path.shape
    np.testing.assert_allclose(a.driven_path, b.driven_path, rtol=0, atol=atol)
    assert len(a.plans) == len(b.plans)
    for pa, pb in zip(a.plans, b.plans):
        np.testing.assert_allclose(pa, pb, rtol=0, atol=atol)
    assert a.fear_max == pytest.approx(b.fear_max, abs=max(atol, 1e-12))
    assert a.spl == pytest.approx(b.spl, abs=1e-12) and a.time_s == b.time_s
    assert np.array_equal(a.goal_world, b.goal_world)


@pytest.mark.parametrize("batch", [2, 3, 8])
def test_lock_step_equals_sequential_episode_by_episode(small_scenario, batch):
    env, episodes = small_scenario.env, small_scenario.episodes
    seq = _sequential(env, episodes, DepthSteerPlanner())
    planner = DepthSteerPlanner()
    got = {k: r for k, r, _ in run_batched(_steppers(env, episodes, planner), planner, batch)}
    assert sorted(got) == list(range(len(episodes)))
    for i, ref in enumerate(seq):
        assert_same_episode(got[i], ref)
    assert max(planner.batches) == min(batch, len(episodes))  # really planned together
    assert sum(planner.batches) == sum(r.num_plans for r in seq)  # one row per plan, nothing planned twice
    assert len({r.reason for r in seq}) >= 2  # episodes end differently (collision, plan budget)


def test_failing_batch_is_replanned_one_by_one_with_each_episodes_own_error(small_scenario):
    env, episodes = small_scenario.env, small_scenario.episodes
    def raise_if(dist):  # episode 2 at its first plan, episode 0 on its way
        return dist > 10.0 or 7.0 < dist < 7.5

    seq = _sequential(env, episodes, DepthSteerPlanner(raise_if))
    errors = [r.num_plans for r in seq if r.reason == "planner_error"]
    assert 1 in errors and max(errors) > 1 and len(errors) < len(seq)
    planner = DepthSteerPlanner(raise_if)
    got = {k: r for k, r, _ in run_batched(_steppers(env, episodes, planner), planner, 4)}
    for i, ref in enumerate(seq):
        assert_same_episode(got[i], ref)
        if ref.reason == "planner_error":
            assert "RuntimeError: goal" in got[i].message


def test_wrong_row_count_falls_back_to_single_calls(small_scenario, caplog):
    class OneRow(DepthSteerPlanner):
        def plan(self, depth, goal, **kwargs):
            plan = super().plan(depth, goal, **kwargs)
            return plan[0]  # a broken batched planner: one row whatever the batch

    env, episodes = small_scenario.env, small_scenario.episodes[:2]
    seq = _sequential(env, episodes, DepthSteerPlanner())
    planner = OneRow()
    got = {k: r for k, r, _ in run_batched(_steppers(env, episodes, planner), planner, 2)}
    for i, ref in enumerate(seq):
        assert_same_episode(got[i], ref)
    assert "planning one by one" in caplog.text


def test_planner_without_batching_runs_one_episode_at_a_time(small_scenario):
    env, episodes = small_scenario.env, small_scenario.episodes
    config = EpisodeConfig()
    seq = _sequential(env, episodes, OraclePlanner(), config)
    planner = OraclePlanner()  # per-episode state (reset, cached field): may not be interleaved
    got = {k: r for k, r, _ in run_batched(_steppers(env, episodes, planner, config), planner, 4)}
    for i, ref in enumerate(seq):
        assert_same_episode(got[i], ref)


class RegoalPlanner(DepthSteerPlanner):
    """Moves the episode's goal once, 2 s into the episode (as the agent's re-grounding does), then
    steers by depth to the moved goal. ``batch_planning`` is kept: a goal-moving planner is still
    planned one request at a time."""

    name = "regoal"
    moves_goal = True

    def reset(self):
        self.moved = False

    def update_goal(self, goal_world, depth, state=None, **kwargs):
        if self.moved or state.time_s < 2.0:
            return goal_world
        self.moved = True
        return np.asarray(goal_world) + np.array([-1.0, 1.5, 0.0])


def test_goal_moving_planner_same_in_both_loops(small_scenario):
    """The re-plan step is shared: a planner that moves the goal moves it in the lock-step loop as in
    the sequential one, and both follow (and stop at) the moved goal."""
    from dearllava.eval.batched import supports_batch

    env, episodes = small_scenario.env, small_scenario.episodes
    seq = _sequential(env, episodes, RegoalPlanner())
    moved = [not np.array_equal(r.goal_world, e.goal) for r, e in zip(seq, episodes)]
    assert sum(moved) >= 2 and len({r.reason for r in seq}) >= 2
    for r, e, m in zip(seq, episodes, moved):  # where it moved, exactly as planned
        assert not m or np.array_equal(r.goal_world, np.asarray(e.goal) + [-1.0, 1.5, 0.0])
    planner = RegoalPlanner()
    assert not supports_batch(planner)
    for batch in (1, 3):
        got = {k: r for k, r, _ in run_batched(_steppers(env, episodes, planner), planner, batch)}
        for i, ref in enumerate(seq):
            assert_same_episode(got[i], ref)
    assert set(planner.batches) == {1}


def test_plan_requests_keeps_order_and_latency_share(small_scenario):
    env, episodes = small_scenario.env, small_scenario.episodes
    planner = DepthSteerPlanner()
    reqs = [s().request() for _, s in _steppers(env, episodes, planner)]
    out = plan_requests(planner, reqs)
    assert planner.batches == [len(reqs)]
    singles = [planner.plan(r.depth, r.goal) for r in reqs]
    for answer, req, single in zip(out, reqs, singles):
        assert answer.error is None and answer.latency_s >= 0
        assert np.array_equal(answer.goal_world, req.goal_world)  # a batched planner never moves the goal
        np.testing.assert_array_equal(answer.plan.trajectory, single.trajectory)


def test_batch_size_must_be_positive():
    with pytest.raises(ConfigError, match="batch size"):
        list(run_batched([], DepthSteerPlanner(), 0))


def test_runner_batch_episodes_writes_the_sequential_records(tmp_path, small_scenario):
    keys = ("key", "reason", "message", "spl", "driven_m", "num_plans", "time_s", "final_pose", "driven_path",
            "plans", "fear_max")
    opts = {"episode": CONFIG}
    one = evaluate([small_scenario], DepthSteerPlanner(), tmp_path / "b1", EvalOptions(**opts))
    four = evaluate([small_scenario], DepthSteerPlanner(), tmp_path / "b4", EvalOptions(batch_episodes=4, **opts))
    assert [{k: r[k] for k in keys} for r in four.records["small"]] == \
           [{k: r[k] for k in keys} for r in one.records["small"]]
    assert (tmp_path / "b4" / "run.json").read_text() == (tmp_path / "b1" / "run.json").read_text()  # resumable


def test_runner_refuses_a_batch_of_zero(tmp_path, small_scenario):
    with pytest.raises(ConfigError, match="batch_episodes"):
        evaluate([small_scenario], "oracle", tmp_path / "y", EvalOptions(batch_episodes=0))


def test_batched_workers_write_the_sequential_records(tmp_path, small_scenario, monkeypatch):
    """--batch-episodes with --workers: each worker runs its chunks of episodes batched (the shipped tiny
    VLM planner, real worker processes); every episode equals the sequential run's."""
    from dearllava.agent.checkpoints import DEFAULT_CHECKPOINT_ROOT
    from dearllava.eval import runner

    monkeypatch.setattr(runner, "CHUNK_BATCHES", 1)  # chunks of one batch (2 episodes): both workers get some

    keys = ("key", "reason", "spl", "driven_m", "num_plans", "final_pose", "driven_path", "fear_max")
    spec = f"vlm:{DEFAULT_CHECKPOINT_ROOT / 'planning'}"
    opts = {"episode": EpisodeConfig(image_scale=0.25, max_plans=10)}
    one = evaluate([small_scenario], spec, tmp_path / "w1", EvalOptions(**opts))
    both = evaluate([small_scenario], spec, tmp_path / "w2b2", EvalOptions(workers=2, batch_episodes=2, **opts))
    assert len(one.records["small"]) >= 3  # at least two chunks
    assert [{k: r[k] for k in keys} for r in both.records["small"]] == \
           [{k: r[k] for k in keys} for r in one.records["small"]]


def _driving_plannernet():
    """A random-weight PlannerNet whose output layer is biased to keypoints 0.5..2.5 m ahead (and low fear),
    so that it drives, with the depth image and the goal still moving its keypoints."""
    import torch

    from dearllava.models.inference import ModulePlanner
    from dearllava.models.plannernet import PlannerNet, PlannerNetConfig

    torch.manual_seed(0)
    net = PlannerNet(PlannerNetConfig(image_size=(144, 256)))
    with torch.no_grad():
        ahead = torch.stack([torch.linspace(0.5, 2.5, 5), torch.zeros(5), torch.zeros(5)], dim=1)
        net.decoder.fc3.bias.copy_(ahead.reshape(-1))
        net.decoder.fc3.weight.mul_(20.0)
        net.decoder.frc2.bias.fill_(-3.0)
    return ModulePlanner(net, "iplanner")


def test_torch_planners_batched_closed_loop_identical(small_scenario):
    """PlannerNet (random weights) and the shipped tiny VLM planner, real modules: batched lock step
    (under the CPU batch-invariant mode) drives the same paths as the sequential loop, bit for bit."""
    from dearllava.agent.checkpoints import DEFAULT_CHECKPOINT_ROOT
    from dearllava.models.registry import load_planner

    env, episodes = small_scenario.env, small_scenario.episodes
    config = EpisodeConfig(image_scale=0.25, max_plans=10)
    for planner in (_driving_plannernet(), load_planner(f"vlm:{DEFAULT_CHECKPOINT_ROOT / 'planning'}")):
        seq = _sequential(env, episodes, planner, config)
        assert max(r.driven_m for r in seq) > 1.0, [r.reason for r in seq]  # they drive
        got = {k: r for k, r, _ in run_batched(_steppers(env, episodes, planner, config), planner, 3)}
        for i, ref in enumerate(seq):
            assert_same_episode(got[i], ref)


def test_cli_batch_episodes(tmp_path, capsys):
    from eval_world_data import small_world

    from dearllava.cli.main import main
    from dearllava.sim.worldio import export_world

    folder = tmp_path / "small_world"
    export_world(small_world(), folder)
    common = ["eval", "--planner", "oracle", "--world", str(folder), "--episodes", "2", "--min-distance", "3",
              "--max-distance", "8"]
    assert main(common + ["--batch-episodes", "2", "--out", str(tmp_path / "b")]) == 0  # oracle: one at a time
    assert "| **all** | 2 |" in capsys.readouterr().out
    assert main(common + ["--batch-episodes", "0", "--out", str(tmp_path / "z")]) == 2
    assert "--batch-episodes must be >= 1" in capsys.readouterr().err
    assert main(common + ["--batch-episodes", "2", "--workers", "2", "--out", str(tmp_path / "w")]) == 0
    assert "| **all** | 2 |" in capsys.readouterr().out
