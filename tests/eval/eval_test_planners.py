"""Planners for tests (importable by spawned worker processes)."""

import numpy as np

from dearllava.planning import Plan


class NaNPlanner:
    name = "nan"
    needs_observations = False

    def plan(self, depth, goal, **kwargs):
        k = np.full((1, 5, 3), np.nan)
        return Plan(k, np.full((1, 10, 3), np.nan), np.zeros(1))


class RaisingPlanner:
    name = "raising"
    needs_observations = False

    def plan(self, depth, goal, **kwargs):
        raise RuntimeError("model exploded")


class FearfulPlanner:
    name = "fearful"
    needs_observations = False

    def plan(self, depth, goal, **kwargs):
        g = np.asarray(goal, float)
        traj = np.linspace(np.zeros(3), g, 10)[None]
        return Plan(traj[:, 1::2], traj, np.array([0.9]))


class InterruptAfter:
    """Oracle that raises KeyboardInterrupt at the start of its n-th episode (simulates Ctrl-C)."""

    name = "oracle"
    needs_observations = False

    def __init__(self, n):
        from dearllava.eval.planners import OraclePlanner

        self.inner = OraclePlanner()
        self.n = n
        self.episodes = 0

    def reset(self):
        self.episodes += 1
        if self.episodes > self.n:
            raise KeyboardInterrupt
        self.inner.reset()

    def plan(self, depth, goal, **kwargs):
        return self.inner.plan(depth, goal, **kwargs)


class DyingPlanner:
    """Kills its process on the first plan (a worker crash: segfault, OOM kill)."""

    name = "dying"
    needs_observations = False

    def plan(self, depth, goal, **kwargs):
        import os

        os._exit(3)
