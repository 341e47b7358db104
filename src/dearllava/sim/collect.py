"""Training-data collection: drive random collision-free routes and write an iPlanner env folder.

Frames and units: poses ``T_world_base`` (world z up, metres); the camera is mounted by
``camera_mount(camera_height_m, camera_tilt_rad)``; images are rendered with the (optionally scaled)
iPlanner simulated camera; the folder layout is :class:`dearllava.data.iplanner_format.EnvFolderWriter`'s.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh
from tqdm import tqdm

from dearllava.costmap import CostMapConfig
from dearllava.data.iplanner_format import EnvFolderWriter, map_name_for_world
from dearllava.errors import ConfigError
from dearllava.geometry.camera import IPLANNER_SIM_CAMERA
from dearllava.geometry.frames import camera_mount, matrix_to_pose7, se2_to_matrix
from dearllava.sim.camera import Renderer, StereoNoise
from dearllava.sim.freespace import clearance_map
from dearllava.sim.routes import RoutePlanner, smooth_and_resample
from dearllava.sim.world import World

log = logging.getLogger(__name__)


@dataclass
class CollectConfig:
    """Data-collection settings (metres, radians, seconds).

    Attributes:
        frames: number of frames to write.
        seed: seeds route sampling, yaw noise and depth noise.
        image_scale: camera resolution factor (0.25 -> 160 x 90 with scaled intrinsics).
        frame_spacing_m: distance driven between frames (iPlanner's data: every few tenths of a metre).
        yaw_noise_rad: std of the camera heading's deviation from the route direction.
        clearance_m: route clearance from static obstacles (Hunter SE half-diagonal ~0.6 m).
        min_route_m: minimum straight-line distance between a route's start and goal.
        speed_mps: robot speed; simulated time advances frame_spacing_m / speed_mps per frame, so
            walking people move between frames.
        camera_height_m, camera_tilt_rad: camera mount on the robot base.
        noise: add stereo depth noise (:class:`StereoNoise` defaults).
        rgb: also write RGB images.
        cloud_points: points sampled on the static meshes for ``maps/cloud`` (0 disables).
        costmap: cost-map settings for ``maps/``.
    """

    frames: int = 500
    seed: int = 0
    image_scale: float = 1.0
    frame_spacing_m: float = 0.4
    yaw_noise_rad: float = 0.25
    clearance_m: float = 0.6
    min_route_m: float = 4.0
    speed_mps: float = 1.0
    camera_height_m: float = 0.5
    camera_tilt_rad: float = 0.0
    noise: bool = False
    rgb: bool = True
    cloud_points: int = 50000
    costmap: CostMapConfig = field(default_factory=CostMapConfig)

    def __post_init__(self) -> None:
        if self.frames < 1 or not 0.0 < self.image_scale <= 4.0 or self.frame_spacing_m <= 0:
            raise ConfigError(f"bad CollectConfig: frames={self.frames}, image_scale={self.image_scale}, "
                              f"frame_spacing_m={self.frame_spacing_m}")


def route_poses(world: World, config: CollectConfig, rng: np.random.Generator):
    """Yield ``(x, y, yaw)`` robot poses every ``frame_spacing_m`` along random routes (endless)."""
    planner = RoutePlanner(world, clearance=config.clearance_m)
    dist = clearance_map(planner.grid)
    min_clear = 0.75 * config.clearance_m
    current = planner.sample_cell(rng)
    while True:
        for _ in range(50):
            goal = planner.sample_cell(rng)
            if np.linalg.norm(planner.cell_xy(goal) - planner.cell_xy(current)) >= config.min_route_m:
                break
        pts = smooth_and_resample(planner.path(current, goal), config.frame_spacing_m)
        current = goal
        if len(pts) < 2:
            continue
        heading = np.arctan2(np.gradient(pts[:, 1]), np.gradient(pts[:, 0]))
        ij = planner.grid.world_to_index(pts)
        ok = dist[ij[:, 0], ij[:, 1]] >= min_clear  # smoothing must not cut corners into obstacles
        for (x, y), h, good in zip(pts, heading, ok):
            if good:
                yield float(x), float(y), float(h + rng.normal(0.0, config.yaw_noise_rad))


def sample_cloud(world: World, n: int, seed: int) -> np.ndarray:
    """``[n, 3]`` world points on the static meshes (floor included), area-weighted."""
    meshes = [e.mesh for e in world.static_entities]
    if n <= 0 or not meshes:
        return np.zeros((0, 3))
    mesh = trimesh.util.concatenate(meshes)
    # Keep the floor sample inside the bounds (the slab overhangs them by a margin).
    pts, _ = trimesh.sample.sample_surface(mesh, n, seed=seed)
    lo, hi = world.bounds[0] - 0.5, world.bounds[1] + 0.5
    keep = ((pts[:, :2] >= lo) & (pts[:, :2] <= hi)).all(axis=1)
    return pts[keep]


def collect(world: World, out_dir, config: CollectConfig | None = None, progress: bool = True) -> dict:
    """Render ``config.frames`` frames along random routes in ``world``; write an iPlanner env folder.

    Returns a summary dict: ``path``, ``frames``, ``seconds``, ``fps`` (frames per second incl. writing),
    ``route_m`` (distance driven).
    """
    config = config or CollectConfig()
    rng = np.random.default_rng(config.seed)
    cam = IPLANNER_SIM_CAMERA
    if config.image_scale != 1.0:
        cam = cam.resized(max(round(cam.width * config.image_scale), 1),
                          max(round(cam.height * config.image_scale), 1))
    T_bc = camera_mount(config.camera_height_m, config.camera_tilt_rad)
    noise = StereoNoise(seed=config.seed) if config.noise else None
    renderer = Renderer(world, cam, T_bc, noise=noise)
    writer = EnvFolderWriter(out_dir, map_name_for_world(world.name), cam, T_bc)
    poses = route_poses(world, config, rng)
    t0 = time.perf_counter()
    driven, last = 0.0, None
    dt = config.frame_spacing_m / config.speed_mps
    for i in tqdm(range(config.frames), desc=f"collect {world.name}", unit="frame", disable=not progress):
        x, y, yaw = next(poses)
        T = se2_to_matrix(x, y, yaw)
        frame = renderer.render(T, time_s=i * dt, rgb=config.rgb, labels=False)
        writer.add_frame(frame.depth, matrix_to_pose7(T), rgb=frame.rgb)
        if last is not None:
            driven += float(np.hypot(x - last[0], y - last[1]))
        last = (x, y)
    costmap = world.costmap(config.costmap)
    cloud = sample_cloud(world, config.cloud_points, config.seed)
    path = writer.finish(costmap, cloud=cloud if len(cloud) else None)
    secs = time.perf_counter() - t0
    summary = {"path": str(Path(path)), "frames": config.frames, "seconds": secs,
               "fps": config.frames / secs, "route_m": driven, "world": world.name}
    log.info("collected %d frames in %.1f s (%.2f frames/s)", config.frames, secs, summary["fps"])
    return summary
