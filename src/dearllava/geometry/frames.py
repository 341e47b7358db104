"""Rigid transforms between the project's frames (see docs/INTERFACES.md).

Frames: ``world`` (= odom, z up), ``base`` (x forward, y left, z up, origin on the floor under the
robot centre) and the ``camera`` optical frame (x right, y down, z forward). All distances are
metres, angles radians. A pose ``T_a_b`` is a 4x4 matrix with ``p_a = T_a_b @ p_b``.

Two 7-value layouts exist in iPlanner's files and both are supported:

* odometry ``[x, y, z, qx, qy, qz, qw]`` (``pose7``), i.e. ``T_world_base``;
* camera extrinsic ``[qx, qy, qz, qw, tx, ty, tz]`` (``extrinsic7``), i.e. ``T_base_camera``.

Quaternions are Hamilton, scalar last (scipy's convention). The numpy functions use
:class:`scipy.spatial.transform.Rotation`; the torch versions are written out by hand because
torch has no quaternion API and the loss needs gradients through them. torch is imported by those
functions only, so the numpy half (the agent's goal projection, the robot's frames) stays light.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial.transform import Rotation

from dearllava.errors import ConfigError

if TYPE_CHECKING:
    import torch

#: Rotation taking optical-frame coordinates (x right, y down, z forward) to base-aligned axes
#: (x forward, y left, z up): ``p_base_axes = R_BASEALIGNED_FROM_OPTICAL @ p_optical``.
R_BASEALIGNED_FROM_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]], dtype=np.float64)


def _as_vec(values, n: int, what: str) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64)
    if arr.shape[-1:] != (n,):
        raise ConfigError(f"{what}: expected {n} values in the last axis, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ConfigError(f"{what}: values must be finite, got {arr.tolist()}")
    return arr


def _quat_to_matrix_np(quat_xyzw: np.ndarray, what: str) -> np.ndarray:
    norms = np.linalg.norm(quat_xyzw, axis=-1)
    if np.any(norms < 1e-9):
        raise ConfigError(f"{what}: quaternion has zero norm")
    return Rotation.from_quat(quat_xyzw.reshape(-1, 4)).as_matrix().reshape(quat_xyzw.shape[:-1] + (3, 3))


def _compose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.zeros(R.shape[:-2] + (4, 4), dtype=np.float64)
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def pose7_to_matrix(pose7) -> np.ndarray:
    """``[x, y, z, qx, qy, qz, qw]`` (metres, unit quaternion) -> 4x4 ``T_world_base``.

    Accepts ``[7]`` or ``[..., 7]``; the quaternion is normalised. Returns float64 ``[..., 4, 4]``.
    """
    p = _as_vec(pose7, 7, "pose7")
    return _compose(_quat_to_matrix_np(p[..., 3:7], "pose7"), p[..., 0:3])


def matrix_to_pose7(T) -> np.ndarray:
    """4x4 (or ``[..., 4, 4]``) rigid transform -> ``[x, y, z, qx, qy, qz, qw]`` with ``qw >= 0``."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape[-2:] != (4, 4):
        raise ConfigError(f"matrix_to_pose7: expected [...,4,4], got {T.shape}")
    q = Rotation.from_matrix(T[..., :3, :3].reshape(-1, 3, 3)).as_quat().reshape(T.shape[:-2] + (4,))
    q = np.where(q[..., 3:4] < 0, -q, q)
    return np.concatenate([T[..., :3, 3], q], axis=-1)


def extrinsic7_to_matrix(ext7) -> np.ndarray:
    """iPlanner camera extrinsic ``[qx, qy, qz, qw, tx, ty, tz]`` -> 4x4 ``T_base_camera``."""
    e = _as_vec(ext7, 7, "extrinsic7")
    return _compose(_quat_to_matrix_np(e[..., 0:4], "extrinsic7"), e[..., 4:7])


def matrix_to_extrinsic7(T) -> np.ndarray:
    """4x4 ``T_base_camera`` -> iPlanner extrinsic ``[qx, qy, qz, qw, tx, ty, tz]`` (``qw >= 0``)."""
    p = matrix_to_pose7(T)
    return np.concatenate([p[..., 3:7], p[..., 0:3]], axis=-1)


def se2_to_matrix(x: float, y: float, yaw: float) -> np.ndarray:
    """Planar pose (metres, radians about +z) -> 4x4 transform with z = 0."""
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[0, 0], T[0, 1], T[1, 0], T[1, 1] = c, -s, s, c
    T[0, 3], T[1, 3] = x, y
    return T


def matrix_to_se2(T) -> tuple[float, float, float]:
    """4x4 transform -> ``(x, y, yaw)``: translation x, y (metres) and heading of the x axis (radians)."""
    T = np.asarray(T, dtype=np.float64)
    return float(T[0, 3]), float(T[1, 3]), float(np.arctan2(T[1, 0], T[0, 0]))


def invert_transform(T) -> np.ndarray:
    """Inverse of a rigid transform ``[..., 4, 4]`` (uses R^T, exact for rotations)."""
    T = np.asarray(T, dtype=np.float64)
    R = T[..., :3, :3]
    Rt = np.swapaxes(R, -1, -2)
    t = -(Rt @ T[..., :3, 3:4])[..., 0]
    return _compose(Rt, t)


def transform_points(T, points) -> np.ndarray:
    """Apply ``T_a_b`` ``[4, 4]`` to points ``[..., 3]`` in frame b; returns points in frame a."""
    T = np.asarray(T, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    if p.shape[-1] != 3:
        raise ConfigError(f"transform_points: points must have 3 coordinates, got shape {p.shape}")
    return p @ T[:3, :3].T + T[:3, 3]


def camera_mount(height_m: float, tilt_rad: float, x_m: float = 0.0) -> np.ndarray:
    """``T_base_camera`` of a forward-looking camera at ``(x_m, 0, height_m)`` in the base frame.

    ``tilt_rad > 0`` pitches the optical axis downwards (rotation about base +y).
    """
    c, s = np.cos(tilt_rad), np.sin(tilt_rad)
    R_pitch = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return _compose(R_pitch @ R_BASEALIGNED_FROM_OPTICAL, np.array([x_m, 0.0, height_m]))


# ----------------------------------------------------------------------------- torch (batched)


def quat_to_matrix_torch(quat_xyzw: torch.Tensor) -> torch.Tensor:
    """``[..., 4]`` quaternions (x, y, z, w; normalised here, zero-norm guarded) -> ``[..., 3, 3]``."""
    import torch
    q = quat_xyzw / quat_xyzw.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    x, y, z, w = q.unbind(-1)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    rows = [
        1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy),
        2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx),
        2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy),
    ]  # fmt: skip
    return torch.stack(rows, dim=-1).reshape(q.shape[:-1] + (3, 3))


def pose7_to_matrix_torch(pose7: torch.Tensor) -> torch.Tensor:
    """Batched ``[B, 7]`` odometry ``[x, y, z, qx, qy, qz, qw]`` -> ``[B, 4, 4]`` (differentiable)."""
    if pose7.shape[-1] != 7:
        raise ConfigError(f"pose7_to_matrix_torch: expected [...,7], got {tuple(pose7.shape)}")
    import torch

    R = quat_to_matrix_torch(pose7[..., 3:7])
    top = torch.cat([R, pose7[..., 0:3, None]], dim=-1)
    bottom = torch.zeros(pose7.shape[:-1] + (1, 4), dtype=pose7.dtype, device=pose7.device)
    bottom[..., 0, 3] = 1.0
    return torch.cat([top, bottom], dim=-2)


def transform_points_torch(T: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Apply ``T_a_b`` ``[B, 4, 4]`` to points ``[B, N, 3]`` in frame b -> ``[B, N, 3]`` in frame a."""
    if T.shape[-2:] != (4, 4) or points.shape[-1] != 3 or T.shape[0] != points.shape[0]:
        raise ConfigError(
            f"transform_points_torch: need T [B,4,4] and points [B,N,3], got {tuple(T.shape)}, {tuple(points.shape)}"
        )
    return points @ T[:, :3, :3].transpose(1, 2) + T[:, None, :3, 3]
