"""A tiny synthetic iPlanner environment folder (for tests, benchmarks and smoke runs).

The scene is a flat floor (z = 0) closed by a wall at ``x = wall_x``, with one square pillar; the
robot drives along a gentle arc towards the wall. Depth is ray-cast analytically against the floor
and the wall (the pillar is only in the cost map, which is enough for a loss to act on), so the
folder is cheap to make and fully deterministic.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from dearllava.data.iplanner_format import IPLANNER_MAP_NAME, EnvFolderWriter


def synthetic_odometry(num_frames: int, step_m: float = 0.5, yaw_rate: float = 0.15) -> np.ndarray:
    """``[N, 7]`` T_world_base poses on an arc: frame k at yaw ``k * yaw_rate`` (rad), ``step_m`` apart."""
    from dearllava.geometry.frames import matrix_to_pose7, se2_to_matrix

    x = y = 0.0
    out = []
    for k in range(num_frames):
        yaw = k * yaw_rate
        out.append(np.asarray(matrix_to_pose7(se2_to_matrix(x, y, yaw)), dtype=np.float64))
        x += step_m * np.cos(yaw)
        y += step_m * np.sin(yaw)
    return np.stack(out)


def write_synthetic_env(
    path: str | os.PathLike,
    num_frames: int = 8,
    image_size: tuple[int, int] = (144, 256),
    wall_x: float = 8.0,
    camera_height: float = 0.5,
    with_rgb: bool = False,
    resolution: float = 0.1,
) -> Path:
    """Write a complete iPlanner env folder (depth, odometry, intrinsics, extrinsics, cost map).

    Args:
        path: folder to create.
        num_frames: frames on the arc (see :func:`synthetic_odometry`).
        image_size: ``(H, W)`` of the depth images (pixels); the camera is iPlanner's simulated one
            rescaled to that size.
        wall_x: world x (metres) of the wall that closes the scene.
        camera_height: metres above the floor; the camera looks straight ahead (no tilt).
        with_rgb: also write ``camera/<i>.png`` (colour coded by depth).
        resolution: cost-map cell size (metres).
    Returns the folder path.
    """
    from dearllava.costmap.build import CostMapConfig, costmap_from_occupancy
    from dearllava.geometry.camera import IPLANNER_SIM_CAMERA
    from dearllava.geometry.frames import camera_mount, pose7_to_matrix

    h, w = image_size
    camera = IPLANNER_SIM_CAMERA.resized(w, h)
    T_base_camera = np.asarray(camera_mount(camera_height, 0.0), dtype=np.float64)
    odom = synthetic_odometry(num_frames)
    rays = np.asarray(camera.pixel_rays(), dtype=np.float64).reshape(-1, 3)  # optical, z = 1
    writer = EnvFolderWriter(path, IPLANNER_MAP_NAME, camera, T_base_camera)
    for o in odom:
        T_world_cam = np.asarray(pose7_to_matrix(o)) @ T_base_camera
        c = T_world_cam[:3, 3]
        d = rays @ T_world_cam[:3, :3].T  # world directions; the optical z component is 1
        with np.errstate(divide="ignore", invalid="ignore"):
            t_floor = np.where(d[:, 2] < -1e-9, -c[2] / d[:, 2], np.inf)
            t_wall = np.where(d[:, 0] > 1e-9, (wall_x - c[0]) / d[:, 0], np.inf)
        depth = np.minimum(t_floor, t_wall).reshape(h, w).astype(np.float32)
        depth[~np.isfinite(depth)] = 0.0
        rgb = None
        if with_rgb:
            v = np.clip(depth / 10.0, 0, 1)
            rgb = (np.stack([v, 1 - v, 0.5 * np.ones_like(v)], axis=-1) * 255).astype(np.uint8)
        writer.add_frame(depth, o, rgb=rgb)

    # Cost map: the wall plus a 0.6 m pillar at (4, 1.5), on a grid covering the arc.
    origin = np.array([-2.0, -4.0])
    nx, ny = round((wall_x + 3.0) / resolution), round(10.0 / resolution)
    occ = np.zeros((nx, ny), dtype=bool)
    cx = (np.arange(nx) + 0.5) * resolution + origin[0]
    cy = (np.arange(ny) + 0.5) * resolution + origin[1]
    X, Y = np.meshgrid(cx, cy, indexing="ij")
    occ |= X >= wall_x
    occ |= (np.abs(X - 4.0) <= 0.3) & (np.abs(Y - 1.5) <= 0.3)
    costmap = costmap_from_occupancy(occ, origin, resolution, CostMapConfig())
    return writer.finish(costmap)
