"""Pinhole camera model in the optical frame (x right, y down, z forward; metres, pixels).

Pixel convention: integer pixel coordinates ``(u, v)`` are pixel centres (OpenCV), u along the
width, v along the height. Depth is z-depth in metres (distance along the optical axis), 0 = no
return. Back-projection: ``g = D(u, v) * K^-1 [u, v, 1]^T``.

iPlanner stores intrinsics in ``depth_intrinsic.txt`` as one line of 12 values (3x4 P, row major),
sometimes 16 (4x4) or 9 (3x3 K), comma- or space-separated, optionally inside ``[...]``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dearllava.errors import ConfigError, DataFormatError, echo


def parse_intrinsic_values(values, source: str = "intrinsics") -> np.ndarray:
    """9, 12 (3x4 P) or 16 (4x4) numbers, row major -> 3x3 K (float64). ``source`` names errors."""
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    if v.size == 9:
        K = v.reshape(3, 3)
    elif v.size == 12:
        K = v.reshape(3, 4)[:, :3]
    elif v.size == 16:
        K = v.reshape(4, 4)[:3, :3]
    else:
        raise DataFormatError(f"{source}: expected 9, 12 or 16 intrinsic values, got {v.size}")
    if not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0 or abs(K[2, 2] - 1.0) > 1e-6:
        raise DataFormatError(
            f"{source}: not a valid pinhole matrix (need fx, fy > 0 and K[2,2] = 1): {v.tolist()}"
        )
    return K


@dataclass(frozen=True)
class PinholeCamera:
    """Pinhole intrinsics: image ``width`` x ``height`` pixels, focal lengths and principal point (pixels)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0 or self.fx <= 0 or self.fy <= 0:
            raise ConfigError(f"invalid camera: {self}")

    @property
    def K(self) -> np.ndarray:
        """3x3 intrinsic matrix (float64)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def K_inv(self) -> np.ndarray:
        """Inverse of :attr:`K` (closed form)."""
        return np.array(
            [
                [1.0 / self.fx, 0.0, -self.cx / self.fx],
                [0.0, 1.0 / self.fy, -self.cy / self.fy],
                [0.0, 0.0, 1.0],
            ]
        )

    @classmethod
    def from_K(cls, K, width: int, height: int) -> PinholeCamera:
        K = np.asarray(K, dtype=np.float64)
        return cls(int(width), int(height), float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]))

    @classmethod
    def from_iplanner_values(
        cls, values, width: int | None = None, height: int | None = None, source: str = "intrinsics"
    ) -> PinholeCamera:
        """Camera from 9/12/16 iPlanner intrinsic values.

        The file does not store the image size: pass ``width``/``height`` when known (e.g. from the
        depth PNGs). Otherwise they are guessed as ``2 * round(cx)``, ``2 * round(cy)``
        (640x360 for iPlanner's simulator camera with c = (320.5, 180.5)).
        """
        K = parse_intrinsic_values(values, source)
        w = int(width) if width is not None else int(2 * round(K[0, 2]))
        h = int(height) if height is not None else int(2 * round(K[1, 2]))
        return cls.from_K(K, w, h)

    @classmethod
    def from_iplanner_file(cls, path, width: int | None = None, height: int | None = None) -> PinholeCamera:
        """Read iPlanner's ``depth_intrinsic.txt`` (first non-empty line). Errors name the file and line."""
        path = Path(path)
        if not path.is_file():
            raise DataFormatError(f"{path}: intrinsics file not found")
        for lineno, line in enumerate(path.read_text().splitlines(), start=1):
            text = line.strip().strip("[]() ")
            if not text:
                continue
            try:
                values = [float(x) for x in re.split(r"[,\s]+", text) if x]
            except ValueError:
                raise DataFormatError(f"{path}:{lineno}: cannot parse intrinsics: {echo(line.strip())}") from None
            return cls.from_iplanner_values(values, width, height, source=f"{path}:{lineno}")
        raise DataFormatError(f"{path}: intrinsics file is empty")

    def to_iplanner_values(self) -> list[float]:
        """The 12-value row-major 3x4 P matrix ``[K | 0]`` iPlanner writes."""
        return [self.fx, 0.0, self.cx, 0.0, 0.0, self.fy, self.cy, 0.0, 0.0, 0.0, 1.0, 0.0]

    def resized(self, width: int, height: int) -> PinholeCamera:
        """The same camera for an image resized to ``width`` x ``height`` (pixel-centre aware)."""
        sx, sy = width / self.width, height / self.height
        return PinholeCamera(
            int(width),
            int(height),
            self.fx * sx,
            self.fy * sy,
            (self.cx + 0.5) * sx - 0.5,
            (self.cy + 0.5) * sy - 0.5,
        )

    def pixel_rays(self) -> np.ndarray:
        """``[H, W, 3]`` float32 optical-frame ray directions with z = 1 for every pixel centre."""
        u = (np.arange(self.width, dtype=np.float64) - self.cx) / self.fx
        v = (np.arange(self.height, dtype=np.float64) - self.cy) / self.fy
        rays = np.empty((self.height, self.width, 3), dtype=np.float32)
        rays[..., 0] = u[None, :]
        rays[..., 1] = v[:, None]
        rays[..., 2] = 1.0
        return rays

    def backproject(self, depth) -> np.ndarray:
        """Depth image ``[H, W]`` (z-depth, metres) -> ``[H, W, 3]`` optical-frame points (0 depth -> origin)."""
        depth = np.asarray(depth, dtype=np.float32)
        if depth.shape != (self.height, self.width):
            raise ConfigError(
                f"backproject: depth shape {depth.shape} != camera ({self.height}, {self.width})"
            )
        return depth[..., None] * self.pixel_rays()

    def backproject_pixels(self, u, v, depth) -> np.ndarray:
        """Pixels ``u, v`` ``[N]`` with z-depth ``[N]`` (metres) -> optical-frame points ``[N, 3]``."""
        u, v, d = (np.asarray(a, dtype=np.float64).reshape(-1) for a in (u, v, depth))
        return np.stack([(u - self.cx) / self.fx * d, (v - self.cy) / self.fy * d, d], axis=-1)

    def project(self, points_cam) -> tuple[np.ndarray, np.ndarray]:
        """Optical-frame points ``[N, 3]`` -> ``(uv [N, 2] pixels, z [N] metres)``.

        Points with ``z <= 1e-9`` (behind or on the camera plane) get ``uv = NaN``; check ``z > 0``.
        """
        p = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
        z = p[:, 2]
        valid = z > 1e-9
        zs = np.where(valid, z, 1.0)
        uv = np.stack([self.fx * p[:, 0] / zs + self.cx, self.fy * p[:, 1] / zs + self.cy], axis=-1)
        uv[~valid] = np.nan
        return uv, z


#: iPlanner's simulated depth camera (640x360, f = 205.47 px, c = (320.5, 180.5)).
IPLANNER_SIM_CAMERA = PinholeCamera(640, 360, 205.47, 205.47, 320.5, 180.5)
