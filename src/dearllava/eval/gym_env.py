"""Gymnasium environment around the closed-loop simulator, for users who bring their own policies.

* Observation (dict): ``depth`` ``[H, W]`` float32 metres (0 = no return), ``rgb`` ``[H, W, 3]``
  uint8 (if ``rgb=True``), ``goal`` ``[3]`` float32 metres in the current **base** frame.
* Action: ``"trajectory"`` mode: keypoints ``[K, 3]`` (base frame, m); the robot follows the polyline
  origin -> keypoints with pure pursuit for ``replan_distance`` metres (or ``replan_interval_s``),
  like one re-planning period of the evaluator. ``"velocity"`` mode: ``(v, omega)`` (point robot) or
  ``(v, steer)`` (Hunter SE) held for ``control_dt`` seconds.
* Reward: progress along the geodesic distance to the goal (metres gained this step), ``+success_bonus``
  on success, ``-collision_penalty`` on collision.
* ``terminated`` on success or collision; ``truncated`` at the episode's time budget.
"""

from __future__ import annotations

import math
from typing import ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from dearllava.errors import ConfigError
from dearllava.eval.episode import EpisodeConfig
from dearllava.sim.follower import PurePursuit
from dearllava.sim.robot import HunterSEConfig, PointRobotConfig, RobotState, make_robot


class NavigationEnv(gym.Env):
    """Point-goal navigation in one :class:`~dearllava.eval.evalworld.EvalWorld`.

    Args:
        env: the world maps (``EvalWorld``).
        episodes: list of :class:`~dearllava.eval.scenario.EpisodeSpec`; ``reset`` draws one with the
            env's RNG. None: sample a fresh episode (4-15 m) at every reset.
        robot: :class:`PointRobotConfig` (default) or :class:`HunterSEConfig`.
        action_mode: ``"trajectory"`` or ``"velocity"``.
        num_keypoints: K of the trajectory action.
        camera: :class:`dearllava.geometry.camera.PinholeCamera` (default iPlanner's 640x360).
        rgb: include the RGB image in observations.
        config: :class:`EpisodeConfig` (replan distance, success radius, dt, time budget, camera mount).
        control_dt: duration (s) of one velocity action.
    """

    metadata: ClassVar[dict] = {"render_modes": []}

    def __init__(self, env, episodes=None, robot=None, action_mode: str = "trajectory", num_keypoints: int = 5,
                 camera=None, rgb: bool = True, config: EpisodeConfig | None = None, control_dt: float = 0.2,
                 success_bonus: float = 10.0, collision_penalty: float = 10.0) -> None:
        from dearllava.geometry.camera import IPLANNER_SIM_CAMERA
        from dearllava.geometry.frames import camera_mount
        from dearllava.sim.camera import Renderer

        super().__init__()
        if action_mode not in ("trajectory", "velocity"):
            raise ConfigError(f"action_mode must be 'trajectory' or 'velocity', got {action_mode!r}")
        self.world_env = env
        self.episodes = list(episodes) if episodes is not None else None
        self.robot_config = robot or PointRobotConfig()
        self.action_mode = action_mode
        self.config = config or EpisodeConfig()
        self.control_dt = control_dt
        self.success_bonus, self.collision_penalty = success_bonus, collision_penalty
        self.camera = camera or IPLANNER_SIM_CAMERA
        self.use_rgb = rgb
        self.renderer = Renderer(env.world, self.camera,
                                 camera_mount(self.config.camera_height, self.config.camera_tilt))
        h, w = self.camera.height, self.camera.width
        # finite bounds (metres) keep the space checkable; no world is larger than a few hundred metres
        obs = {"depth": spaces.Box(0.0, 1.0e4, (h, w), np.float32),
               "goal": spaces.Box(-1.0e4, 1.0e4, (3,), np.float32)}
        if rgb:
            obs["rgb"] = spaces.Box(0, 255, (h, w, 3), np.uint8)
        self.observation_space = spaces.Dict(obs)
        if action_mode == "trajectory":
            self.action_space = spaces.Box(-10.0, 10.0, (num_keypoints, 3), np.float32)
        elif isinstance(self.robot_config, HunterSEConfig):
            c = self.robot_config
            self.action_space = spaces.Box(np.array([-c.max_reverse_speed, -c.max_steer], np.float32),
                                           np.array([c.max_speed, c.max_steer], np.float32))
        else:
            c = self.robot_config
            self.action_space = spaces.Box(np.array([0.0, -c.max_yaw_rate], np.float32),
                                           np.array([c.max_speed, c.max_yaw_rate], np.float32))
        self._robot = None

    # ------------------------------------------------------------------ helpers
    def _observe(self) -> dict:
        s = self._robot.state
        frame = self.renderer.render(s.matrix(), self._t)
        obs = {"depth": np.ascontiguousarray(frame.depth, dtype=np.float32),
               "goal": s.to_base(self._goal[None])[0].astype(np.float32)}
        if self.use_rgb:
            obs["rgb"] = np.ascontiguousarray(frame.rgb, dtype=np.uint8)
        return obs

    def _info(self) -> dict:
        s = self._robot.state
        return {"pose": (s.x, s.y, s.yaw), "time_s": self._t, "driven_m": self._driven,
                "shortest_m": self._shortest, "geodesic_to_goal_m": self._dist}

    def _geodesic(self, s: RobotState) -> float:
        d = self._field.distance_at((s.x, s.y))
        return d if math.isfinite(d) else self._dist

    # --------------------------------------------------------------------- API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        from dearllava.eval.scenario import sample_episodes

        if self.episodes:
            ep = self.episodes[int(self.np_random.integers(len(self.episodes)))]
        else:
            ep = sample_episodes(self.world_env, 1, int(self.np_random.integers(2**31)))[0]
        self._goal = np.asarray(ep.goal, dtype=np.float64)
        self._field = self.world_env.field(self._goal[:2], self.robot_config.geodesic_radius)
        self._robot = make_robot(self.robot_config, RobotState(*ep.start))
        self._t, self._driven = 0.0, 0.0
        self._shortest = self._dist = self._field.distance_at(ep.start[:2])
        if not math.isfinite(self._shortest):
            from dearllava.errors import UnreachableGoalError

            raise UnreachableGoalError(f"gym env: goal {ep.goal} unreachable from {ep.start}")
        c = self.config
        self._time_limit = c.time_limit_s if c.time_limit_s is not None else c.time_base_s + c.time_per_metre_s * self._shortest
        return self._observe(), self._info()

    def step(self, action):
        if self._robot is None:
            raise ConfigError("call reset() before step()")
        a = np.asarray(action, dtype=np.float64)
        c = self.config
        checker, footprint = self.world_env.checker, self.robot_config.footprint
        follower = None
        if self.action_mode == "trajectory":
            follower = PurePursuit(self.robot_config, c.follower)
            follower.set_trajectory(a.reshape(-1, 3), self._robot.state)
        moved, elapsed = 0.0, 0.0
        collided = success = False
        limit_s = c.replan_interval_s if follower is not None else self.control_dt
        while elapsed < limit_s - 1e-9:
            if follower is not None:
                if moved >= c.replan_distance or follower.finished:
                    break
                cmd = follower.command(self._robot.state, self._goal[:2])
            else:
                cmd = (float(a[0]), float(a[1]))
            prev = self._robot.state
            new = self._robot.step(cmd, c.dt)
            self._t += c.dt
            elapsed += c.dt
            ds = math.hypot(new.x - prev.x, new.y - prev.y)
            moved += ds
            self._driven += ds
            if checker.collides(new, footprint, self._t):
                collided = True
                break
            if math.hypot(new.x - self._goal[0], new.y - self._goal[1]) <= c.success_radius:
                success = True
                break
        d = self._geodesic(self._robot.state)
        reward = float(self._dist - d)
        self._dist = d
        if success:
            reward += self.success_bonus
        if collided:
            reward -= self.collision_penalty
        terminated = success or collided
        truncated = (not terminated) and self._t >= self._time_limit
        info = self._info()
        info["success"], info["collision"] = success, collided
        return self._observe(), reward, terminated, truncated, info
