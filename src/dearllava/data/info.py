"""Summaries of iPlanner environment folders (what ``dearllava data info`` prints)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from dearllava.data.dataset import DatasetConfig, PlannerDataset
from dearllava.data.goals import format_goal_statistics, goal_statistics
from dearllava.data.iplanner_format import DEPTH_DIR, read_env_folder
from dearllava.errors import DataFormatError


def env_folders_under(path: str | os.PathLike) -> list[Path]:
    """``[path]`` if it is an env folder (has ``depth/``), else its sub-folders that are, sorted."""
    path = Path(path)
    if not path.is_dir():
        raise DataFormatError(f"{path}: no such folder")
    if (path / DEPTH_DIR).is_dir():
        return [path]
    found = sorted(p for p in path.iterdir() if (p / DEPTH_DIR).is_dir())
    if not found:
        raise DataFormatError(f"{path}: not an iPlanner env folder (no depth/) and holds none")
    return found


def folder_info(path: str | os.PathLike, **dataset_options) -> dict:
    """Images, pairs per split, image size, intrinsics (pixels), extrinsics, cost-map geometry and
    goal statistics (:func:`dearllava.data.goals.goal_statistics` of all pairs, train and val, for
    the config's ``goal_source``; base frame, planar metres).

    The split is computed without writing a split file (the same seeded split training would draw,
    or the persisted one if present). ``goal_source`` freespace/mixed needs the folder's cost map.
    """
    cfg = DatasetConfig(persist_split=False, **dataset_options)
    sets = {s: PlannerDataset(path, s, cfg, require_maps=False) for s in ("train", "val")}
    env = sets["train"].envs[0]
    cam = env.camera
    info = {
        "path": str(env.path),
        "images": env.num_frames,
        "rgb": env.rgb_paths is not None,
        "pairs": {"total": len(sets["train"]) + len(sets["val"]), "train": len(sets["train"]), "val": len(sets["val"])},
        "images_per_split": {"train": sets["train"].num_images, "val": sets["val"].num_images},
        "goals_per_image": len(cfg.aheads),
        "image_size": {"height": cam.height, "width": cam.width},
        "intrinsics": {"fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy},
        "T_base_camera": [[float(v) for v in row] for row in env.T_base_camera],
        "goals": {
            "source": cfg.goal_source,
            **goal_statistics(np.concatenate([sets["train"].goals, sets["val"].goals])),
        },
        "map": None,
    }
    if env.map_name is not None:
        cm = env.load_costmap()
        x0, x1, y0, y1 = cm.extent
        info["map"] = {
            "name": env.map_name,
            "shape": list(cm.shape),
            "resolution": cm.resolution,
            "origin": list(cm.origin),
            "extent": {"x": [x0, x1], "y": [y0, y1]},
            "has_esdf": cm.esdf is not None,
            "has_ground": cm.ground is not None,
        }
    return info


def check_frames(path: str | os.PathLike) -> dict:
    """Read every depth (and RGB) frame of one env folder and list the bad ones.

    Each depth frame must be a single-channel 16-bit PNG of the first frame's size (the size the
    intrinsics belong to), each RGB frame readable and the first RGB frame's size
    (:meth:`~dearllava.data.iplanner_format.EnvFolder.load_depth` / ``load_rgb``). Returns
    ``{"frames": N, "bad": [{"file": path, "error": one line}, ...]}``; folder-level problems
    (odometry, intrinsics, the first frame itself) raise :class:`DataFormatError` as when loading.
    """
    env = read_env_folder(path)
    bad = []
    for i in range(env.num_frames):
        loaders = [(env.depth_paths[i], env.load_depth)]
        if env.rgb_paths is not None:
            loaders.append((env.rgb_paths[i], env.load_rgb))
        for file, load in loaders:
            try:
                load(i)
            except DataFormatError as exc:
                bad.append({"file": str(file), "error": str(exc)})
    return {"frames": env.num_frames, "bad": bad}


def format_check(check: dict) -> str:
    """Human-readable form of :func:`check_frames` (one line per bad frame)."""
    bad = check["bad"]
    if not bad:
        return f"check       all {check['frames']} frames read"
    lines = [f"check       {len(bad)} bad image(s) in {check['frames']} frames:"]
    lines += [f"  {b['error']}" for b in bad]
    return "\n".join(lines)


def format_info(info: dict) -> str:
    """Human-readable form of :func:`folder_info`."""
    p, im, k = info["pairs"], info["image_size"], info["intrinsics"]
    lines = [
        f"folder      {info['path']}",
        (
            f"images      {info['images']} ({'depth + rgb' if info['rgb'] else 'depth only'}); "
            f"train {info['images_per_split']['train']}, val {info['images_per_split']['val']}"
        ),
        f"pairs       {p['total']} ({info['goals_per_image']} goals per image): train {p['train']}, val {p['val']}",
        f"image size  {im['width']} x {im['height']} (W x H)",
        f"intrinsics  fx {k['fx']:.3f}, fy {k['fy']:.3f}, cx {k['cx']:.3f}, cy {k['cy']:.3f} (pixels)",
    ]
    if "goals" in info:
        lines.append(f"goals       {info['goals']['source']}: {format_goal_statistics(info['goals'])}")
    m = info["map"]
    if m is None:
        lines.append("map         none (maps/params/<name>_param.txt missing)")
    else:
        ex = m["extent"]
        lines.append(
            f"map         {m['name']}: {m['shape'][0]} x {m['shape'][1]} cells (x, y), {m['resolution']} m/cell, "
            f"origin ({m['origin'][0]:.3f}, {m['origin'][1]:.3f}) m, x {ex['x'][0]:.2f}..{ex['x'][1]:.2f}, "
            f"y {ex['y'][0]:.2f}..{ex['y'][1]:.2f} m"
        )
    if info.get("check") is not None:
        lines.append(format_check(info["check"]))
    return "\n".join(lines)
