"""Depth images with per-pixel geometric labels, for pretraining a vision tower on depth.

The tiny backbone's tower was pretrained on RGB semantics; the depth planner feeds it depth images
it has never seen, so its patch features say little about where the floor ends and an obstacle
begins. These labels come from the depth image itself and the camera's geometry (no annotation,
no simulator): every pixel is back-projected with the folder's intrinsics and ``T_base_camera`` into
the robot base frame (metres, z up, z = 0 on the floor under the robot, iPlanner's layout) and gets

* ``surface``: 0 no return (0, non-finite or beyond ``max_depth``), 1 floor (point below
  ``floor_height_m``), 2 obstacle;
* ``depth_bin``: 0 no return, else ``1 + floor(depth / bin_m)`` (z-depth, capped at the last bin).

Only the images of each folder's *training* split are used (the split the trainer reads, same
``val_fraction`` and ``seed``), so validation frames stay unseen.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dearllava.data.dataset import load_or_make_split
from dearllava.data.iplanner_format import read_env_folder
from dearllava.data.processor import clean_depth
from dearllava.errors import ConfigError, DataFormatError

#: ``surface`` label vocabulary.
SURFACE_CLASSES: tuple[str, ...] = ("none", "floor", "obstacle")


def depth_label_maps(depth_m: np.ndarray, camera, T_base_camera: np.ndarray, max_depth: float = 10.0,
                     floor_height_m: float = 0.1, bin_m: float = 1.25) -> dict[str, np.ndarray]:
    """``surface`` and ``depth_bin`` label maps (uint8 ``[H, W]``, see the module doc) of one z-depth
    image ``[H, W]`` (metres) seen by ``camera`` (:class:`~dearllava.geometry.camera.PinholeCamera`)
    mounted at ``T_base_camera`` (camera optical frame -> base frame)."""
    d = clean_depth(depth_m, max_depth)
    if d.shape != (camera.height, camera.width):
        raise DataFormatError(f"depth {d.shape} does not match the camera's {camera.height}x{camera.width}")
    valid = d > 0
    pts = camera.backproject(d).reshape(-1, 3) @ T_base_camera[:3, :3].T + T_base_camera[:3, 3]
    height = pts[:, 2].reshape(d.shape)
    surface = np.where(valid, np.where(height < floor_height_m, 1, 2), 0).astype(np.uint8)
    n_bins = depth_bin_count(max_depth, bin_m)
    bins = np.minimum((d / bin_m).astype(np.int64), n_bins - 1) + 1
    return {"surface": surface, "depth_bin": np.where(valid, bins, 0).astype(np.uint8)}


def depth_bin_count(max_depth: float, bin_m: float) -> int:
    """Number of depth bins (without the ``no return`` label 0) covering ``(0, max_depth]``."""
    if not (bin_m > 0) or not (max_depth > 0):
        raise ConfigError(f"depth bins need positive max_depth and bin_m, got {max_depth}, {bin_m}")
    return max(1, math.ceil(max_depth / bin_m - 1e-9))


@dataclass
class DepthView:
    """One depth image ``[H, W]`` (metres, 0 = no return) and its ``label_maps`` (name -> uint8 ``[H, W]``)."""

    depth: np.ndarray
    label_maps: dict[str, np.ndarray]


@dataclass
class DepthViewSet:
    """The training-split depth images of iPlanner folders with :func:`depth_label_maps` labels.

    Attributes:
        env_dirs: iPlanner environment folders (all images the same size).
        every: take every N-th training image (1). max_depth: metres; deeper returns are no return
            (10.0, the planner's). floor_height_m: points below this are floor (0.1).
        bin_m: depth-bin width in metres (1.25). val_fraction / seed: the trainer's split (0.1, 0).
        image_hw: ``(H, W)`` of the images (read from the folders).
    """

    env_dirs: Sequence[str | os.PathLike]
    every: int = 1
    max_depth: float = 10.0
    floor_height_m: float = 0.1
    bin_m: float = 1.25
    val_fraction: float = 0.1
    seed: int = 0
    image_hw: tuple[int, int] = field(init=False)
    _items: list[tuple[object, int]] = field(default_factory=list, init=False, repr=False)

    def __post_init__(self) -> None:
        if not self.env_dirs:
            raise ConfigError("DepthViewSet needs at least one environment folder")
        if self.every < 1:
            raise ConfigError(f"DepthViewSet.every must be >= 1, got {self.every}")
        depth_bin_count(self.max_depth, self.bin_m)
        sizes = set()
        for path in self.env_dirs:
            env = read_env_folder(Path(path))
            train, _ = load_or_make_split(env, self.val_fraction, self.seed, persist=False)
            self._items += [(env, i) for i in sorted(train)[:: self.every]]
            sizes.add(env.image_size)
        if len(sizes) != 1:
            raise DataFormatError(f"depth pretraining needs one image size, the folders have {sorted(sizes)}")
        self.image_hw = sizes.pop()

    @property
    def label_classes(self) -> dict[str, int]:
        """Label name -> vocabulary size."""
        return {"surface": len(SURFACE_CLASSES), "depth_bin": 1 + depth_bin_count(self.max_depth, self.bin_m)}

    def __len__(self) -> int:
        return len(self._items)

    def __iter__(self) -> Iterator[DepthView]:
        for env, i in self._items:
            d = clean_depth(env.load_depth(i), self.max_depth)
            yield DepthView(d, depth_label_maps(d, env.camera, env.T_base_camera, self.max_depth,
                                                self.floor_height_m, self.bin_m))

    def describe(self) -> dict:
        """Folders, image count and label settings (for the pretraining record)."""
        return {"env_dirs": [str(p) for p in self.env_dirs], "images": len(self), "every": self.every,
                "floor_height_m": self.floor_height_m, "bin_m": self.bin_m, "image_hw": list(self.image_hw)}
