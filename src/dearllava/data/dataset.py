"""Image-goal pairs from iPlanner environment folders, for every trainable planner.

Pairs are counted exactly as iPlanner's ``PlannerData``: for every frame ``i`` of a folder with
``N`` frames and every ``ahead`` in ``range(1, max_episode + 1, goal_step)`` (defaults 25 and 5:
ahead = 1, 6, 11, 16, 21, so 5 goals per image), the goal is the translation of
``inverse(T_world_base_i) @ T_world_base_min(i + ahead, N - 1)``, i.e. a later pose of the recorded
path expressed in frame ``i``'s robot base frame (x forward, y left, z up, metres).

Unlike iPlanner, the 90/10 train/val split is drawn **by image** (all goals of an image fall on the
same side, so validation never sees a training image), seeded, and persisted as
``split_seed<seed>.json`` inside each environment folder; it is reused when it still matches the
folder (same number of images and the same validation fraction).

Several folders can form one dataset; each item carries ``map_index`` (the folder's position in
``env_dirs``) so the loss looks up that folder's cost map in :meth:`PlannerDataset.bank`.

Goal sources (``DatasetConfig.goal_source``):

* ``"odometry"`` (default): the iPlanner goals above, unchanged.
* ``"freespace"``: every goal slot of every image gets a goal drawn from the free space of the
  folder's cost map around the frame (:func:`dearllava.data.goals.freespace_goals`: up to
  ``goal_max_distance`` metres, all bearings by default, in the robot's connected free component),
  so the network also sees far goals, goals to the side and behind, as in use.
* ``"mixed"``: each (image, slot) pair independently takes its free-space goal with probability
  ``freespace_fraction``, else its odometry goal.

The number of goals per image stays ``len(aheads)``, so pair counting (``len``) and the item order
are the same for every source. Free-space goals are drawn once, at construction, for every frame
of a folder (train and val alike) from a generator seeded by ``(goal_seed or seed, folder name)``:
the same config gives the same goals, and validation goals never change between epochs. A slot
whose frame has no free cell in range (e.g. a pose outside the map) keeps its odometry goal (logged).
"""

from __future__ import annotations

import json
import logging
import math
import os
import tempfile
import time
import zlib
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from torch.utils.data import Dataset

from dearllava.data.config import DatasetConfig  # re-exported: defined without torch, for the CLI
from dearllava.data.goals import freespace_goals, goal_statistics
from dearllava.data.iplanner_format import EnvFolder, read_env_folder
from dearllava.data.processor import (  # clean_depth, resize_image: re-exported for older imports
    Processor,
    clean_depth,  # noqa: F401
    resize_image,  # noqa: F401
)
from dearllava.errors import ConfigError, DataFormatError

if TYPE_CHECKING:
    from dearllava.costmap import CostMap

log = logging.getLogger(__name__)



def goals_for_folder(odom: np.ndarray, aheads: Sequence[int], segment_starts: Sequence[int] = ()) -> np.ndarray:
    """Goals of every (frame, ahead) pair: ``[N, len(aheads), 3]`` metres in frame i's base frame.

    ``odom`` is ``[N, 7]`` T_world_base ``[x, y, z, qx, qy, qz, qw]``; the goal of ``(i, ahead)`` is
    the translation of ``inverse(T_i) @ T_min(i + ahead, end(i))``, where ``end(i)`` is the last frame
    of i's drive: ``N - 1``, or the frame before the next of ``segment_starts`` (a folder's
    ``segments.txt``, :class:`~dearllava.data.iplanner_format.EnvFolder`), so a goal never lies on
    another drive.
    """
    from dearllava.geometry.frames import invert_transform, pose7_to_matrix

    n = len(odom)
    T = np.stack([np.asarray(pose7_to_matrix(o), dtype=np.float64) for o in odom])  # [N,4,4]
    T_inv = np.stack([np.asarray(invert_transform(t), dtype=np.float64) for t in T])
    out = np.zeros((n, len(aheads), 3), dtype=np.float64)
    bounds = np.asarray([*sorted(segment_starts), n], dtype=np.int64)
    last = bounds[np.searchsorted(bounds, np.arange(n), side="right")] - 1  # last frame of each frame's drive
    for a, ahead in enumerate(aheads):
        j = np.minimum(np.arange(n) + ahead, last)
        rel = T_inv @ T[j]
        out[:, a] = rel[:, :3, 3]
    return out


def split_images(num_images: int, val_fraction: float, seed: int) -> tuple[list[int], list[int]]:
    """Seeded split of image indices into (train, val); val has ``round(val_fraction * N)`` images,
    at least 1 and at most N - 1 when ``val_fraction > 0`` and N >= 2."""
    n_val = round(val_fraction * num_images)
    if val_fraction > 0 and num_images >= 2:
        n_val = min(max(n_val, 1), num_images - 1)
    else:
        n_val = 0
    perm = np.random.default_rng(seed).permutation(num_images)
    val = sorted(int(i) for i in perm[:n_val])
    train = sorted(int(i) for i in perm[n_val:])
    return train, val


def split_file(env_dir: str | os.PathLike, seed: int) -> Path:
    return Path(env_dir) / f"split_seed{seed}.json"


def load_or_make_split(env: EnvFolder, val_fraction: float, seed: int, persist: bool = True) -> tuple[list[int], list[int]]:
    """The folder's persisted split if it matches (image count, fraction, seed), else a new one.

    A new split is written atomically (temp file + rename), so concurrent training processes that
    draw the same seeded split cannot leave a half-written file.
    """
    path = split_file(env.path, seed)
    n = env.num_frames
    if path.is_file():
        try:
            with open(path, encoding="utf-8") as f:
                data = json.load(f)
            train, val = [int(i) for i in data["train"]], [int(i) for i in data["val"]]
            consistent = (
                data.get("num_images") == n
                and abs(float(data.get("val_fraction", -1)) - val_fraction) < 1e-12
                and sorted(train + val) == list(range(n))
            )
        except (ValueError, KeyError, TypeError) as exc:
            raise DataFormatError(f"{path}: unreadable split file ({exc}); delete it to draw a new split") from None
        if consistent:
            return train, val
        why = (f"made for {data.get('num_images')} images with val_fraction {data.get('val_fraction')}; the folder has "
               f"{n} images and this run asks for val_fraction {val_fraction}")
        if data.get("num_images") == n and sorted(train + val) != list(range(n)):
            why = "its indices do not cover the folder's images"
        if persist:
            log.warning("%s: %s, so a new split is drawn and saved there", path, why)
        else:  # a run that does not persist (the loss gap: every image) keeps the file as it is
            log.info("%s: %s, so this run uses a split drawn in memory (the file is kept)", path, why)
    train, val = split_images(n, val_fraction, seed)
    if persist:
        payload = {"seed": seed, "val_fraction": val_fraction, "num_images": n, "train": train, "val": val}
        try:
            fd, tmp = tempfile.mkstemp(prefix=".split", suffix=".json", dir=env.path)
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                json.dump(payload, f)
            os.replace(tmp, path)
        except OSError as exc:  # read-only data: keep the (deterministic) split in memory
            log.warning("cannot write %s (%s); using the split in memory", path, exc)
    return train, val


class PlannerDataset(Dataset):
    """Image-goal pairs of one or more iPlanner environment folders.

    Args:
        env_dirs: environment folders (one path or a list). Folder k's items get ``map_index = k``.
        split: ``"train"``, ``"val"`` or ``"all"``.
        config: :class:`DatasetConfig`.
        require_maps: every folder must have a cost map (True for training).

    Items (dicts of tensors), images made by :attr:`processor` (:mod:`dearllava.data.processor`):
        ``depth [1, H, W]`` float32 metres (0 = no return), when modality is depth/both;
        ``rgb [3, H, W]`` float32 in 0..1, when modality is rgb/both;
        ``goal [3]`` float32 metres in frame i's base frame; ``odom [7]`` float32 T_world_base of frame i;
        ``map_index`` int64; ``frame_index`` int64 (frame i within its folder).
    """

    def __init__(
        self,
        env_dirs: str | os.PathLike | Sequence[str | os.PathLike],
        split: str = "train",
        config: DatasetConfig | None = None,
        require_maps: bool = True,
    ):
        if split not in ("train", "val", "all"):
            raise ConfigError(f"split must be 'train', 'val' or 'all', got {split!r}")
        if isinstance(env_dirs, (str, os.PathLike)):
            env_dirs = [env_dirs]
        if not env_dirs:
            raise ConfigError("no environment folders given")
        self.config = config or DatasetConfig()
        self.split = split
        self.envs: list[EnvFolder] = [read_env_folder(d, require_map=require_maps) for d in env_dirs]
        want_rgb = self.config.modality in ("rgb", "both")
        for env in self.envs:
            if want_rgb and env.rgb_paths is None:
                raise DataFormatError(f"{env.path / 'camera'}: modality {self.config.modality!r} needs RGB images")
        aheads = self.config.aheads
        rows: list[tuple[int, int]] = []  # (map_index, frame)
        goals: list[np.ndarray] = []
        freespace: list[bool] = []
        maps: list[CostMap] = []  # loaded here only for free-space goals (else lazily by .costmaps)
        self.split_indices: list[tuple[list[int], list[int]]] = []
        for k, env in enumerate(self.envs):
            train, val = load_or_make_split(env, self.config.val_fraction, self.config.seed, self.config.persist_split)
            self.split_indices.append((train, val))
            frames = {"train": train, "val": val, "all": list(range(env.num_frames))}[split]
            g = goals_for_folder(env.odom, aheads, env.segment_starts)  # [N, A, 3]
            if self.config.goal_source != "odometry":
                if env.map_name is None:
                    raise DataFormatError(f"{env.path}: goal_source {self.config.goal_source!r} needs the folder's cost map")
                maps.append(env.load_costmap())
                g, src = self._freespace_folder_goals(env, maps[-1], g)
                freespace.extend(src[i, a] for i in frames for a in range(len(aheads)))
            for i in frames:
                for a in range(len(aheads)):
                    rows.append((k, i))
                    goals.append(g[i, a])
        self._rows = np.asarray(rows, dtype=np.int64).reshape(-1, 2)
        self._goals = np.asarray(goals, dtype=np.float32).reshape(-1, 3)
        self._freespace = np.asarray(freespace, dtype=bool) if freespace else np.zeros(len(self._rows), dtype=bool)
        self._costmaps: list[CostMap] | None = maps or None

    def _freespace_folder_goals(
        self, env: EnvFolder, cm: CostMap, odometry_goals: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(goals [N, A, 3], from_freespace [N, A] bool)`` of one folder for goal_source freespace/mixed."""
        cfg = self.config
        t0 = time.perf_counter()
        n, a = odometry_goals.shape[:2]
        seed = cfg.seed if cfg.goal_seed is None else cfg.goal_seed
        tag = zlib.crc32(env.path.name.encode("utf-8"))
        fs, valid = freespace_goals(env.odom, cm, a, np.random.default_rng([seed, tag, 0]), cfg.freespace_sampling)
        use = valid.copy()
        if cfg.goal_source == "mixed":
            use &= np.random.default_rng([seed, tag, 1]).random((n, a)) < cfg.freespace_fraction
        missing = int((~valid).sum())
        if missing:
            log.warning("%s: %d of %d goal slots have no free cell in range; they keep their odometry goal",
                        env.path, missing, valid.size)
        log.debug("%s: free-space goals in %.3f s", env.path, time.perf_counter() - t0)
        return np.where(use[..., None], fs, odometry_goals), use

    # ---------------------------------------------------------------- sizes
    def __len__(self) -> int:
        return len(self._rows)

    @property
    def num_images(self) -> int:
        """Distinct images in this split (over all folders)."""
        return len({(int(k), int(i)) for k, i in self._rows})

    @property
    def image_size(self) -> tuple[int, int]:
        """``(H, W)`` of the items' images."""
        return self.config.image_size or self.envs[0].image_size

    @property
    def goals(self) -> np.ndarray:
        """``[len, 3]`` goals in the base frame of each item's image (metres)."""
        return self._goals

    def poses(self) -> tuple[np.ndarray, np.ndarray]:
        """Without loading images: ``odom [len, 7]`` (``T_world_base`` of each item's frame,
        ``[x, y, z, qx, qy, qz, qw]``) and ``map_index [len]`` (int64), in item order."""
        odom = np.stack([self.envs[int(k)].odom[int(i)] for k, i in self._rows]).astype(np.float32)
        return odom.reshape(-1, 7), self._rows[:, 0].copy()

    @property
    def goal_from_freespace(self) -> np.ndarray:
        """``[len]`` bool: the item's goal was drawn from free space (False: odometry goal)."""
        return self._freespace

    def goal_statistics(self, far_m: float = 8.5) -> dict:
        """:func:`dearllava.data.goals.goal_statistics` of this split's goals, plus ``share_freespace``."""
        stats = goal_statistics(self._goals, far_m)
        stats["share_freespace"] = float(self._freespace.mean()) if len(self._freespace) else math.nan
        return stats

    # ---------------------------------------------------------------- maps
    @property
    def costmaps(self) -> list[CostMap]:
        """Cost map of each folder (index = ``map_index``)."""
        if self._costmaps is None:
            self._costmaps = [env.load_costmap() for env in self.envs]
        return self._costmaps

    def bank(self, device: str | torch.device = "cpu"):
        """:class:`~dearllava.costmap.lookup.CostMapBank` of :attr:`costmaps` on ``device``."""
        from dearllava.costmap.lookup import CostMapBank

        return CostMapBank(self.costmaps, device)

    # ---------------------------------------------------------------- items
    @property
    def processor(self) -> Processor:
        """The :class:`~dearllava.data.processor.Processor` that cleans and resizes the items' images."""
        return Processor(self.config.processor_config)

    def __getitem__(self, idx: int) -> dict[str, torch.Tensor]:
        k, i = (int(v) for v in self._rows[idx])
        env = self.envs[k]
        item: dict[str, torch.Tensor] = {}
        proc = self.processor
        if proc.config.uses_depth:
            item["depth"] = proc.depth(env.load_depth(i), f"{env.path} depth frame {i}").contiguous()
        if proc.config.uses_rgb:
            item["rgb"] = proc.rgb(env.load_rgb(i), f"{env.path} RGB frame {i}").contiguous()
        item["goal"] = torch.from_numpy(self._goals[idx].copy())
        item["odom"] = torch.from_numpy(env.odom[i].astype(np.float32))
        item["map_index"] = torch.tensor(k, dtype=torch.int64)
        item["frame_index"] = torch.tensor(i, dtype=torch.int64)
        return item

    def describe(self) -> dict:
        """Summary used by ``dearllava data info``."""
        return {
            "folders": [str(e.path) for e in self.envs],
            "images": self.num_images,
            "pairs": len(self),
            "image_size": list(self.image_size),
        }
