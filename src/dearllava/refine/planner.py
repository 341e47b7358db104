""":class:`DepthRefinedPlanner`: a planner's keypoints re-optimised on the cost map of its depth image.

Why: the learned planners are trained on the imperative loss but do not reach its optimum (their
loss on unseen frames is about twice the per-sample optimum, ``docs/vlm-planner.md``), and many of
their collisions are plans that cross an obstacle already visible in the depth image. The same loss
can be minimised at run time on what the camera sees: each call

1. asks the wrapped planner for its plan (keypoints, base frame, metres; fear mu);
2. builds one local cost map per depth image in the base frame
   (:func:`~dearllava.costmap.depth.costmap_from_depth`: obstacles in the training maps' height band,
   unseen space free);
3. for the plans that meet an obstacle of that map (``trigger``), minimises the trajectory part of
   the imperative loss on it with :func:`~dearllava.losses.optimum.optimise_keypoints`, from the
   planner's keypoints (and, when the solver is so set, the straight line to the goal and
   ``solver.lateral_offsets`` detours); the lowest loss wins;
4. reports as fear (``fear``): the planner's own mu (``"net"``), the refined trajectory's fear label
   on the local map (``"local"``: 1 when it still meets an obstacle within ``fear_ahead_dist``), or
   the smaller of the two (``"min"``).

Frames and units: depth z-depth metres ``[H, W]`` or ``[B, H, W]``; goals and plans in the robot base
frame at planning time (x forward, y left, z up; the base frame on the floor); the camera mounting
``T_base_camera = camera_mount(camera_height_m, camera_tilt_rad)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from dearllava.costmap.depth import DepthCostMapConfig, costmap_from_depth
from dearllava.errors import ConfigError, echo
from dearllava.geometry.camera import IPLANNER_SIM_CAMERA, PinholeCamera
from dearllava.geometry.frames import camera_mount
from dearllava.losses.imperative_config import ImperativeLossConfig
from dearllava.planning import Plan
from dearllava.refine.inputs import depth_goal_batch

if TYPE_CHECKING:  # torch-based; imported when a solver is first made
    from dearllava.losses.optimum import LossOptConfig

FEAR_MODES = ("net", "local", "min")
TRIGGERS = ("always", "obstacle")


def _training_loss() -> ImperativeLossConfig:
    # The shipped planning adapter's training loss (its loss_config.json): the paper's weights with
    # gamma 0.5, chosen in session 3 because the paper's gamma 2 makes the optimum cut through walls.
    return ImperativeLossConfig(gamma=0.5)


def _refine_solver():
    from dearllava.losses.optimum import LossOptConfig

    # 60 Adam steps from the planner's own keypoints only (no straight line, no detours): chosen on
    # the val-large suite (docs/vlm-planner.md, "Refining plans on the depth image").
    return LossOptConfig(iterations=60, lateral_offsets=(), straight_start=False)


@dataclass
class RefineConfig:
    """Settings of :class:`DepthRefinedPlanner` (see the module doc).

    Attributes:
        depth_map: the local cost map (:class:`~dearllava.costmap.depth.DepthCostMapConfig`).
        loss: the loss minimised (default: the paper's weights with gamma 0.5, the shipped planning
            adapter's training loss).
        solver: the optimiser (:class:`~dearllava.losses.optimum.LossOptConfig`; default 60
            iterations from the planner's keypoints alone: ``straight_start=False``, no lateral detours).
        camera_height_m, camera_tilt_rad: the camera mounting on the base when the caller passes none
            (0.5 m, level: the simulator's and the training data's).
        fear: ``"net"``, ``"local"`` or ``"min"`` (module doc; default ``"min"``).
        trigger: ``"always"`` (every plan is re-optimised) or ``"obstacle"`` (default: only plans
            whose trajectory reaches the loss's collision threshold somewhere on the local map; the
            others are returned exactly as the wrapped planner made them).
        fit_footprint: inflate the local map by at least the robot's own circumscribed radius when the
            caller passes its ``footprint`` (default True: the Hunter SE's 0.60 m against the training
            maps' 0.4 m; the point robot's 0.3 m keeps 0.4 m).

    The defaults are the variant chosen on the 96-episode ``val-large`` suite and checked on
    ``val-check`` (``docs/vlm-planner.md``, "Refining plans on the depth image").
    """

    depth_map: DepthCostMapConfig = field(default_factory=DepthCostMapConfig)
    loss: ImperativeLossConfig = field(default_factory=_training_loss)
    solver: LossOptConfig = field(default_factory=_refine_solver)
    camera_height_m: float = 0.5
    camera_tilt_rad: float = 0.0
    fear: str = "min"
    trigger: str = "obstacle"
    fit_footprint: bool = True

    def __post_init__(self) -> None:
        if self.trigger not in TRIGGERS:
            raise ConfigError(f"refine: trigger must be one of {', '.join(TRIGGERS)}, got {echo(self.trigger)}")
        if self.fear not in FEAR_MODES:
            raise ConfigError(f"refine: fear must be one of {', '.join(FEAR_MODES)}, got {echo(self.fear)}")
        if not (np.isfinite(self.camera_height_m) and np.isfinite(self.camera_tilt_rad)):
            raise ConfigError("refine: the camera mounting must be finite")

    @property
    def T_base_camera(self) -> np.ndarray:
        return camera_mount(self.camera_height_m, self.camera_tilt_rad)


class DepthRefinedPlanner:
    """``plan(depth, goal, camera=None, **kw) -> Plan``: ``inner``'s plan refined on the depth image's
    local cost map (module doc).

    ``camera``: the :class:`~dearllava.geometry.camera.PinholeCamera` of ``depth`` (the evaluator and
    the robot runtime pass it); without one, iPlanner's simulator camera resized to the image is
    assumed (the camera of the training data), and a camera whose size differs from the image's is
    resized to it. Batches whenever ``inner`` does (each row has its own map and is optimised
    independently). ``last_maps``: the local maps of the last call, for inspection only (no call reads
    them).
    """

    needs_observations = True

    def __init__(self, inner, config: RefineConfig | None = None, name: str | None = None) -> None:
        self.inner = inner
        self.config = config or RefineConfig()
        self.name = name or f"refine:{getattr(inner, 'name', type(inner).__name__)}"
        self.batch_planning = bool(getattr(inner, "batch_planning", False))
        self.device = getattr(inner, "device", "cpu")
        self.last_maps = []

    def reset(self) -> None:
        """Start of an episode: resets the wrapped planner (this wrapper keeps no state between calls)."""
        if hasattr(self.inner, "reset"):
            self.inner.reset()

    def _camera(self, camera, height: int, width: int) -> PinholeCamera:
        cam = camera if camera is not None else IPLANNER_SIM_CAMERA
        if not isinstance(cam, PinholeCamera):
            raise ConfigError(f"refine: camera must be a PinholeCamera, got {type(cam).__name__}")
        return cam if (cam.width, cam.height) == (width, height) else cam.resized(width, height)

    def plan(self, depth, goal, camera=None, T_base_camera=None, footprint=None, **kwargs) -> Plan:
        """Refined plan for ``depth [H, W]`` / ``[B, H, W]`` (metres) and ``goal [3]`` / ``[B, 3]``
        (base frame, metres). ``T_base_camera``: the camera's 4x4 mounting on the base, when the caller
        knows it (the evaluator and the robot runtime pass theirs; default: the config's
        ``camera_height_m`` / ``camera_tilt_rad``). ``footprint``: the robot's footprint (an object with
        ``circumscribed_radius``, metres; read with ``fit_footprint``). Other keywords go on to the
        wrapped planner."""
        import torch

        from dearllava.costmap.lookup import CostMapBank
        from dearllava.losses.optimum import optimise_keypoints

        d, g = depth_goal_batch(depth, goal, "refine")
        b = d.shape[0]
        base = self.inner.plan(depth, goal, camera=camera, **kwargs)
        if b > 1 and base.keypoints.shape[0] == 1 and not self.batch_planning:
            # A planner that plans one goal at a time (the straight line) answers a batch with one
            # plan: ask it row by row, so that every row is refined on its own map.
            # Their trajectories may differ in length (the straight line's is sampled every 0.1 m):
            # the batch then carries the spline through each row's keypoints, as the solver does.
            from dearllava.geometry.spline import spline_trajectory

            rows = [self.inner.plan(d[i], g[i], camera=camera, **kwargs) for i in range(b)]
            kp = np.concatenate([r.keypoints for r in rows])
            lengths = {r.trajectory.shape[1] for r in rows}
            traj = (np.concatenate([r.trajectory for r in rows]) if len(lengths) == 1
                    else spline_trajectory(torch.from_numpy(kp.astype(np.float64)), self.config.solver.step).numpy())
            base = Plan(kp, traj, np.concatenate([r.fear for r in rows]))
        if not base.is_finite:
            return base  # the evaluator ends the episode as an invalid plan, as without refinement
        if g.shape[0] != b or base.keypoints.shape[0] != b:
            raise ConfigError(f"refine: {b} depth images, {g.shape[0]} goals, {base.keypoints.shape[0]} plans")
        cam = self._camera(camera, d.shape[1], d.shape[2])
        cfg = self.config
        T_bc = cfg.T_base_camera if T_base_camera is None else np.asarray(T_base_camera, dtype=np.float64)
        map_config = cfg.depth_map
        if cfg.fit_footprint and footprint is not None:
            radius = max(map_config.costmap.robot_radius, float(footprint.circumscribed_radius))
            map_config = replace(map_config, costmap=replace(map_config.costmap, robot_radius=radius))
        maps = [costmap_from_depth(d[i], cam, T_bc, map_config) for i in range(b)]
        self.last_maps = maps
        bank = CostMapBank(maps)
        keypoints = np.asarray(base.keypoints, np.float64).copy()
        trajectory = np.asarray(base.trajectory, np.float64).copy()
        net_fear = np.asarray(base.fear, dtype=np.float64).reshape(-1)
        local = np.zeros(b)  # fear label on the local map; 0 for a plan that meets nothing there
        rows = np.arange(b)
        if cfg.trigger == "obstacle":  # only the plans that reach the collision threshold somewhere
            costs = bank.cost(torch.from_numpy(trajectory), torch.arange(b), mode=cfg.loss.cost_mode)  # map = base frame
            rows = np.flatnonzero((costs.max(dim=1).values >= cfg.loss.obstacle_threshold).numpy())
        if len(rows):
            solver = replace(cfg.solver, num_keypoints=int(keypoints.shape[1]))
            identity = torch.tensor([[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]], dtype=torch.float64).repeat(len(rows), 1)
            result = optimise_keypoints(torch.from_numpy(g[rows]), identity, bank, torch.from_numpy(rows), cfg.loss,
                                        solver, extra_starts=torch.from_numpy(keypoints[rows]))
            refined = result.trajectory.double().numpy()
            if refined.shape[1] != trajectory.shape[1]:
                # A planner whose trajectory is not the solver's spline of its keypoints (the straight
                # planner's is sampled every 0.1 m): one batch needs one length, so every row is the
                # spline through its keypoints.
                from dearllava.geometry.spline import spline_trajectory

                trajectory = spline_trajectory(torch.from_numpy(keypoints), solver.step).numpy()
            keypoints[rows] = result.keypoints.double().numpy()
            trajectory[rows] = refined
            local[rows] = result.fear.double().numpy()
        fear = {"net": net_fear, "local": local, "min": np.minimum(net_fear, local)}[cfg.fear]
        return Plan(keypoints, trajectory, fear)
