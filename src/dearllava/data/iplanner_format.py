"""Read and write iPlanner ``TrainingData`` environment folders.

Layout of one environment folder (what iPlanner's ``data_generation.py`` writes and its
``dataloader.py`` / ``training_run.py`` read)::

    <env>/depth/<i>.png              uint16 depth, millimetres, 0 = no return (camera optical frame grid);
                                     single-channel 16-bit, every frame the size of the first one
    <env>/camera/<i>.png             optional RGB (uint8), same index as the depth image
    <env>/odom_ground_truth.txt      one "[x, y, z, qx, qy, qz, qw]" per line: T_world_base of frame i
    <env>/depth_intrinsic.txt        one line: 16 values (4x4, row-major) or 12 values (3x4 P) or 9 (3x3 K)
    <env>/camera_extrinsic.txt       one line: "[qx, qy, qz, qw, tx, ty, tz]" = T_base_camera
    <env>/maps/data/<name>_map.txt   cost map (x index first), see :mod:`dearllava.costmap.io`
    <env>/maps/data/<name>_ground.txt
    <env>/maps/params/<name>_param.txt
    <env>/maps/cloud/<name>_cloud.txt
    <env>/segments.txt               optional (ours): one frame index per line, the first frame of each
                                     drive after the first (see below)

Index convention (as iPlanner): image files are named by an integer; they are sorted
numerically and the k-th image belongs to the k-th odometry line. iPlanner's trainer always loads
the map named ``tsdf1`` (:data:`IPLANNER_MAP_NAME`), so that is the name we write by default; the
reader accepts any single map name found under ``maps/params``.

A folder is one continuous drive unless it has ``segments.txt``: frames written by several separate
drives (:mod:`dearllava.eval.onpolicy`: one closed-loop episode each) list where each later drive
starts, so that a later pose of "the recorded path" (the odometry goals of
:func:`dearllava.data.dataset.goals_for_folder`) never jumps from one drive into the next. iPlanner's
own reader ignores the file.

Lines are written in iPlanner's bracketed form ``[v0, v1, ...]`` (the original parses them by
stripping the brackets); the reader also accepts bare comma- or whitespace-separated values.
"""

from __future__ import annotations

import logging
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from PIL import Image, UnidentifiedImageError

from dearllava.errors import DataFormatError, echo

if TYPE_CHECKING:  # imported lazily at run time: geometry/costmap are separate sub-packages
    from dearllava.costmap import CostMap
    from dearllava.geometry.camera import PinholeCamera

log = logging.getLogger(__name__)

IPLANNER_MAP_NAME = "tsdf1"
"""Map name iPlanner's trainer hard-codes (``maps/data/tsdf1_map.txt``)."""

DEPTH_SCALE = 1000.0
"""Depth PNG units per metre (uint16 millimetres)."""

MAX_DEPTH_MM = 65535

DEPTH_PNG_MODES = ("I;16", "I;16B", "I;16L", "I")
"""Pillow modes of a single-channel 16-bit PNG (Pillow < 10 opens it as 32-bit ``"I"``)."""

_PNG_ERRORS = (OSError, UnidentifiedImageError, ValueError, Image.DecompressionBombError)

ODOM_FILE = "odom_ground_truth.txt"
INTRINSIC_FILE = "depth_intrinsic.txt"
EXTRINSIC_FILE = "camera_extrinsic.txt"
DEPTH_DIR = "depth"
RGB_DIR = "camera"
SEGMENTS_FILE = "segments.txt"

_SPLIT_RE = re.compile(r"[,\s]+")


# --------------------------------------------------------------------------------------------- parsing
def parse_values(text: str, path: str | os.PathLike, line_no: int, counts: tuple[int, ...]) -> np.ndarray:
    """Parse one line of numbers (``[a, b, c]``, ``a, b, c`` or ``a b c``) into float64.

    Raises :class:`DataFormatError` naming ``path:line_no`` if a value is not a finite number or the
    number of values is not one of ``counts``.
    """
    body = text.strip()
    body = body.removeprefix("[")
    body = body.removesuffix("]")
    tokens = [t for t in _SPLIT_RE.split(body.strip()) if t]
    try:
        values = np.array([float(t) for t in tokens], dtype=np.float64)
    except ValueError:
        raise DataFormatError(f"{path}:{line_no}: not a list of numbers: {echo(text.strip())}") from None
    if values.size not in counts:
        want = " or ".join(str(c) for c in counts)
        raise DataFormatError(f"{path}:{line_no}: expected {want} values, found {values.size}: {echo(text.strip())}")
    if not np.isfinite(values).all():
        raise DataFormatError(f"{path}:{line_no}: non-finite value in {echo(text.strip())}")
    return values


def format_values(values) -> str:
    """iPlanner's line form ``[v0, v1, ...]`` with round-trip-exact float reprs."""
    return "[" + ", ".join(repr(float(v)) for v in np.asarray(values, dtype=np.float64).ravel()) + "]"


def _data_lines(path: Path) -> list[tuple[int, str]]:
    """Non-empty lines of a text file with their 1-based numbers."""
    if not path.is_file():
        raise DataFormatError(f"{path}: file missing")
    data = path.read_bytes()
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line_no = data[:exc.start].count(b"\n") + 1
        raise DataFormatError(f"{path}:{line_no}: not UTF-8 text") from None
    lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    return [(i, line) for i, line in enumerate(lines, start=1) if line.strip()]


def _unit_quaternion(q: np.ndarray, path: Path, line_no: int) -> np.ndarray:
    """``q`` normalised; a zero, denormal or overflowing norm is an error naming ``path:line_no``."""
    scale = float(np.abs(q).max())
    n = float(np.linalg.norm(q / scale)) * scale if scale > 0 else 0.0
    u = q / n if n >= 1e-6 and np.isfinite(n) else None
    if u is None or not np.isfinite(u).all():
        raise DataFormatError(f"{path}:{line_no}: quaternion (qx, qy, qz, qw) has zero norm")
    return u


def read_odometry(path: str | os.PathLike) -> np.ndarray:
    """Read ``odom_ground_truth.txt``: ``[N, 7]`` float64 ``[x, y, z, qx, qy, qz, qw]`` (T_world_base, metres).

    Quaternions must have non-zero norm; they are normalised. Errors name the file and line.
    """
    path = Path(path)
    rows = []
    for line_no, line in _data_lines(path):
        v = parse_values(line, path, line_no, (7,))
        v[3:] = _unit_quaternion(v[3:], path, line_no)
        rows.append(v)
    if not rows:
        raise DataFormatError(f"{path}: no odometry lines")
    return np.stack(rows)


def read_intrinsic_values(path: str | os.PathLike) -> np.ndarray:
    """Read ``depth_intrinsic.txt`` and return the 3x3 K (pixels). Accepts 9, 12 (P) or 16 (4x4) values."""
    path = Path(path)
    lines = _data_lines(path)
    if not lines:
        raise DataFormatError(f"{path}: empty intrinsics file")
    line_no, line = lines[0]
    v = parse_values(line, path, line_no, (9, 12, 16))
    if v.size == 9:
        K = v.reshape(3, 3)
    elif v.size == 12:
        K = v.reshape(3, 4)[:, :3]
    else:
        K = v.reshape(4, 4)[:3, :3]
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise DataFormatError(f"{path}:{line_no}: focal lengths must be positive, got fx={K[0, 0]}, fy={K[1, 1]}")
    if np.abs(K[2] - (0.0, 0.0, 1.0)).max() > 1e-6 or K[1, 0] != 0.0:
        raise DataFormatError(f"{path}:{line_no}: not a pinhole K (rows [fx, s, cx], [0, fy, cy], [0, 0, 1]), "
                              f"got {echo(K.tolist())}")
    return K


def read_extrinsic(path: str | os.PathLike) -> np.ndarray:
    """Read ``camera_extrinsic.txt`` (``[qx, qy, qz, qw, tx, ty, tz]``) and return T_base_camera (4x4)."""
    from dearllava.geometry.frames import extrinsic7_to_matrix

    path = Path(path)
    lines = _data_lines(path)
    if not lines:
        raise DataFormatError(f"{path}: empty extrinsics file")
    line_no, line = lines[0]
    v = parse_values(line, path, line_no, (7,))
    v[:4] = _unit_quaternion(v[:4], path, line_no)
    return np.asarray(extrinsic7_to_matrix(v), dtype=np.float64)


def list_indexed_images(folder: str | os.PathLike) -> list[Path]:
    """``<folder>/<int>.png`` files sorted numerically (iPlanner's order). Other names are an error."""
    folder = Path(folder)
    if not folder.is_dir():
        raise DataFormatError(f"{folder}: image folder missing")
    items = []
    for p in folder.iterdir():
        if p.suffix.lower() != ".png":
            continue
        try:
            items.append((int(p.stem), p))
        except ValueError:
            raise DataFormatError(f"{p}: image names must be integers (<i>.png)") from None
    items.sort(key=lambda t: t[0])
    return [p for _, p in items]


def _depth_mode_problem(mode: str, bands: int) -> str | None:
    """Why a PNG of Pillow ``mode`` with ``bands`` channels is not a depth image (None: it is one)."""
    if mode in DEPTH_PNG_MODES:
        return None
    if bands != 1:
        return f"depth PNG must be single-channel 16-bit millimetres, got mode {mode} ({bands} channels)"
    bits = {"1": 1, "L": 8, "P": 8}.get(mode)
    if bits is not None:
        return (f"{bits}-bit depth PNG (mode {mode}); depth PNGs must be 16-bit millimetres (uint16): "
                f"read as millimetres it would be {(2 ** bits - 1) / DEPTH_SCALE:g} m at most")
    return f"depth PNG must be 16-bit millimetres (uint16), got mode {mode}"


def read_depth_png(path: str | os.PathLike, size: tuple[int, int] | None = None) -> np.ndarray:
    """Read a uint16 millimetre depth PNG as float32 metres ``[H, W]`` (0 stays 0 = no return).

    The PNG must be single-channel 16-bit (an 8-bit PNG read as millimetres would be 0.255 m at most);
    with ``size`` = ``(height, width)`` it must have that size (the folder's first frame and its
    intrinsics). Anything else raises :class:`DataFormatError` naming the file.
    """
    try:
        with Image.open(path) as im:
            mode, bands = im.mode, len(im.getbands())
            problem = _depth_mode_problem(mode, bands)
            arr = np.array(im) if problem is None else None
    except _PNG_ERRORS as exc:
        raise DataFormatError(f"{path}: unreadable depth PNG ({exc})") from None
    if problem is not None:
        raise DataFormatError(f"{path}: {problem}")
    if arr.ndim != 2:
        raise DataFormatError(f"{path}: depth PNG must be single-channel, got shape {arr.shape}")
    if arr.dtype != np.uint16 and (not np.issubdtype(arr.dtype, np.integer)
                                   or (arr.size and (arr.min() < 0 or arr.max() > MAX_DEPTH_MM))):
        raise DataFormatError(f"{path}: depth PNG must hold uint16 millimetres, got {arr.dtype}")
    if size is not None and arr.shape != tuple(size):
        raise DataFormatError(
            f"{path}: depth image is {arr.shape[1]} x {arr.shape[0]} (W x H), but the folder's first frame and "
            f"its intrinsics are {size[1]} x {size[0]}"
        )
    return (arr.astype(np.float32) / DEPTH_SCALE).astype(np.float32)


def read_rgb_png(path: str | os.PathLike, size: tuple[int, int] | None = None) -> np.ndarray:
    """Read an RGB PNG as uint8 ``[H, W, 3]`` (grey and RGBA are converted); with ``size`` =
    ``(height, width)`` it must have that size."""
    try:
        with Image.open(path) as im:
            arr = np.array(im.convert("RGB"))
    except _PNG_ERRORS as exc:
        raise DataFormatError(f"{path}: unreadable RGB PNG ({exc})") from None
    if size is not None and arr.shape[:2] != tuple(size):
        raise DataFormatError(
            f"{path}: RGB image is {arr.shape[1]} x {arr.shape[0]} (W x H), but the folder's first RGB frame is "
            f"{size[1]} x {size[0]}"
        )
    return arr


def _png_header(path: str | os.PathLike) -> tuple[int, int, str, int]:
    """``(height, width, mode, channels)`` of a PNG from its header."""
    try:
        with Image.open(path) as im:
            w, h = im.size
            return h, w, im.mode, len(im.getbands())
    except _PNG_ERRORS as exc:
        raise DataFormatError(f"{path}: unreadable PNG ({exc})") from None


def png_size(path: str | os.PathLike) -> tuple[int, int]:
    """``(height, width)`` of a PNG from its header."""
    return _png_header(path)[:2]


def depth_to_mm(depth_m: np.ndarray) -> np.ndarray:
    """float metres -> uint16 millimetres; non-finite, <= 0 or beyond 65.535 m -> 0 (no return)."""
    d = np.asarray(depth_m, dtype=np.float64)
    mm = np.round(d * DEPTH_SCALE)
    bad = ~np.isfinite(mm) | (mm <= 0) | (mm > MAX_DEPTH_MM)
    mm = np.where(bad, 0, mm)
    return mm.astype(np.uint16)


def find_map_name(env_dir: str | os.PathLike) -> str | None:
    """Name of the cost map stored in ``env_dir/maps`` (``tsdf1`` preferred, else the only one), or None."""
    params = Path(env_dir) / "maps" / "params"
    names = sorted(p.name[: -len("_param.txt")] for p in params.glob("*_param.txt")) if params.is_dir() else []
    if not names:
        return None
    if IPLANNER_MAP_NAME in names:
        return IPLANNER_MAP_NAME
    if Path(env_dir).name in names:
        return Path(env_dir).name
    if len(names) == 1:
        return names[0]
    raise DataFormatError(f"{params}: several maps ({', '.join(names)}); cannot tell which one to use")


# ---------------------------------------------------------------------------------------------- reader
@dataclass
class EnvFolder:
    """One parsed environment folder (images are not loaded; paths only).

    Attributes:
        path: the folder.
        depth_paths: depth PNGs in frame order.
        rgb_paths: RGB PNGs in frame order, or None when ``camera/`` is absent.
        odom: ``[N, 7]`` T_world_base per frame ``[x, y, z, qx, qy, qz, qw]`` (metres, unit quaternion).
        camera: intrinsics of the depth images (pixels, full PNG size).
        T_base_camera: 4x4 camera mounting (camera optical frame -> base frame).
        map_name: cost-map name under ``maps/`` or None when the folder has no map.
        segment_starts: first frame of each drive after the first (``segments.txt``), ascending,
            each in ``1 .. N - 1``; empty for one continuous drive.
    """

    path: Path
    depth_paths: list[Path]
    rgb_paths: list[Path] | None
    odom: np.ndarray
    camera: PinholeCamera
    T_base_camera: np.ndarray
    map_name: str | None
    segment_starts: tuple[int, ...] = ()
    _costmap: CostMap | None = field(default=None, repr=False)
    _rgb_size: tuple[int, int] | None = field(default=None, repr=False)

    @property
    def name(self) -> str:
        return self.path.name

    @property
    def num_frames(self) -> int:
        return len(self.depth_paths)

    @property
    def image_size(self) -> tuple[int, int]:
        """``(height, width)`` of the depth images."""
        return self.camera.height, self.camera.width

    def load_depth(self, i: int) -> np.ndarray:
        """Depth of frame i, float32 metres ``[H, W]``; a frame that is not 16-bit single-channel or not
        the first frame's size (that of :attr:`camera`) raises :class:`DataFormatError`."""
        return read_depth_png(self.depth_paths[i], size=self.image_size)

    def load_rgb(self, i: int) -> np.ndarray:
        """RGB of frame i, uint8 ``[H, W, 3]``, the size of the first RGB frame."""
        if self.rgb_paths is None:
            raise DataFormatError(f"{self.path / RGB_DIR}: folder missing (no RGB images)")
        if self._rgb_size is None:
            self._rgb_size = png_size(self.rgb_paths[0])
        return read_rgb_png(self.rgb_paths[i], size=self._rgb_size)

    def load_costmap(self) -> CostMap:
        """The folder's cost map (cached after the first call)."""
        if self._costmap is None:
            if self.map_name is None:
                raise DataFormatError(f"{self.path / 'maps'}: no cost map (maps/params/<name>_param.txt)")
            from dearllava.costmap.io import read_iplanner_maps

            self._costmap = read_iplanner_maps(self.path, self.map_name)
        return self._costmap


def read_env_folder(path: str | os.PathLike, require_map: bool = False) -> EnvFolder:
    """Parse an iPlanner environment folder (see the module docstring for the layout).

    Checks: depth images exist and are integer-named; the number of depth images equals the number
    of odometry lines; RGB (if present) has the same count; intrinsics and extrinsics parse; the first
    depth frame is a single-channel 16-bit PNG whose size holds the intrinsics' principal point (later
    frames are checked against it when loaded, :meth:`EnvFolder.load_depth`). With
    ``require_map`` a missing cost map is an error too. Every error is a :class:`DataFormatError`
    naming the file (and line).
    """
    from dearllava.geometry.camera import PinholeCamera

    path = Path(path)
    if not path.is_dir():
        raise DataFormatError(f"{path}: not an environment folder (directory missing)")
    depth_paths = list_indexed_images(path / DEPTH_DIR)
    if not depth_paths:
        raise DataFormatError(f"{path / DEPTH_DIR}: no depth images (<i>.png)")
    odom = read_odometry(path / ODOM_FILE)
    if len(odom) != len(depth_paths):
        raise DataFormatError(
            f"{path / ODOM_FILE}: {len(odom)} odometry lines but {len(depth_paths)} depth images in "
            f"{path / DEPTH_DIR}"
        )
    rgb_paths = None
    if (path / RGB_DIR).is_dir():
        rgb_paths = list_indexed_images(path / RGB_DIR)
        if len(rgb_paths) != len(depth_paths):
            raise DataFormatError(
                f"{path / RGB_DIR}: {len(rgb_paths)} RGB images but {len(depth_paths)} depth images"
            )
        if not rgb_paths:
            rgb_paths = None
    K = read_intrinsic_values(path / INTRINSIC_FILE)
    h, w, mode, bands = _png_header(depth_paths[0])
    problem = _depth_mode_problem(mode, bands)
    if problem is not None:
        raise DataFormatError(f"{depth_paths[0]}: {problem}")
    if not (0.0 < K[0, 2] < w and 0.0 < K[1, 2] < h):
        raise DataFormatError(
            f"{path / INTRINSIC_FILE}: principal point (cx {K[0, 2]:g}, cy {K[1, 2]:g}) lies outside the "
            f"{w} x {h} (W x H) depth images ({depth_paths[0].name}): the intrinsics do not belong to them"
        )
    camera = PinholeCamera(width=w, height=h, fx=float(K[0, 0]), fy=float(K[1, 1]), cx=float(K[0, 2]), cy=float(K[1, 2]))
    if (path / EXTRINSIC_FILE).is_file():
        T_base_camera = read_extrinsic(path / EXTRINSIC_FILE)
    else:
        raise DataFormatError(f"{path / EXTRINSIC_FILE}: file missing")
    map_name = find_map_name(path)
    if require_map and map_name is None:
        raise DataFormatError(f"{path / 'maps' / 'params'}: no cost map (<name>_param.txt) in this folder")
    segments = read_segment_starts(path / SEGMENTS_FILE, len(depth_paths)) if (path / SEGMENTS_FILE).is_file() else ()
    return EnvFolder(path, depth_paths, rgb_paths, odom, camera, T_base_camera, map_name, segments)


def read_segment_starts(path: str | os.PathLike, num_frames: int) -> tuple[int, ...]:
    """Read ``segments.txt``: the first frame of each drive after the first, one integer per line.

    The indices must be strictly ascending and lie in ``1 .. num_frames - 1`` (frame 0 always starts
    the first drive); anything else is a :class:`DataFormatError` naming the file and line."""
    path = Path(path)
    starts: list[int] = []
    for line_no, text in _data_lines(path):
        try:
            value = int(text)
        except ValueError:
            raise DataFormatError(f"{path}:{line_no}: expected one frame index, got {text!r}") from None
        if not 1 <= value < num_frames or (starts and value <= starts[-1]):
            raise DataFormatError(f"{path}:{line_no}: segment start {value} must be ascending and within "
                                  f"1..{num_frames - 1} (the folder has {num_frames} frames)")
        starts.append(value)
    return tuple(starts)


# ---------------------------------------------------------------------------------------------- writer


def map_name_for_world(world_name: str) -> str:
    """The cost-map name a simulator world's folder is written with (``office:3`` -> ``office_3``)."""
    return world_name.replace(":", "_").replace("/", "_")


class EnvFolderWriter:
    """Write an iPlanner environment folder frame by frame.

    Usage::

        w = EnvFolderWriter(out_dir, IPLANNER_MAP_NAME, camera, T_base_camera)
        for ...:
            w.add_frame(depth_m, odom7, rgb=rgb)   # depth float32 [H, W] metres, odom = T_world_base
        w.finish(costmap, cloud=points)             # writes odometry, intrinsics, extrinsics, maps

    Args:
        path: environment folder to create (existing ``depth/`` and ``camera/`` PNGs are removed so a
            re-run does not mix frames).
        name: map name for ``maps/*/<name>_*.txt``; use :data:`IPLANNER_MAP_NAME` (``tsdf1``) so
            iPlanner's own trainer finds it.
        camera: :class:`~dearllava.geometry.camera.PinholeCamera` of the depth images (size must match).
        T_base_camera: 4x4 camera mounting (optical frame -> base frame).

    Depth is stored as uint16 millimetres; non-finite, non-positive and > 65.535 m values become 0.
    Frames are numbered 0, 1, 2, ... in the order they are added.
    """

    def __init__(self, path: str | os.PathLike, name: str, camera: PinholeCamera, T_base_camera: np.ndarray):
        self.path = Path(path)
        self.name = name
        self.camera = camera
        self.T_base_camera = np.asarray(T_base_camera, dtype=np.float64)
        if self.T_base_camera.shape != (4, 4):
            raise ValueError(f"T_base_camera must be 4x4, got {self.T_base_camera.shape}")
        self._odom: list[np.ndarray] = []
        self._segment_starts: list[int] = []
        self._has_rgb: bool | None = None
        self._finished = False
        for sub in (DEPTH_DIR, RGB_DIR):
            d = self.path / sub
            if d.is_dir():
                for p in d.glob("*.png"):
                    p.unlink()
        (self.path / DEPTH_DIR).mkdir(parents=True, exist_ok=True)

    @property
    def num_frames(self) -> int:
        return len(self._odom)

    def start_segment(self) -> None:
        """The next frame starts a new drive (written to ``segments.txt``); a no-op before the first
        frame or right after another call."""
        n = len(self._odom)
        if n and (not self._segment_starts or self._segment_starts[-1] != n):
            self._segment_starts.append(n)

    def add_frame(self, depth_m: np.ndarray, odom7, rgb: np.ndarray | None = None) -> int:
        """Append one frame and return its index.

        Args:
            depth_m: float ``[H, W]`` metres (camera optical image grid), 0/NaN/inf = no return.
            odom7: ``[x, y, z, qx, qy, qz, qw]`` T_world_base of this frame (metres).
            rgb: optional uint8 ``[H, W, 3]``; either every frame has RGB or none does.
        """
        if self._finished:
            raise RuntimeError("EnvFolderWriter.add_frame after finish()")
        depth_m = np.asarray(depth_m)
        if depth_m.shape != (self.camera.height, self.camera.width):
            raise ValueError(
                f"depth shape {depth_m.shape} does not match the camera ({self.camera.height}, {self.camera.width})"
            )
        odom = np.asarray(odom7, dtype=np.float64).reshape(-1)
        if odom.shape != (7,) or not np.isfinite(odom).all() or np.linalg.norm(odom[3:]) < 1e-6:
            raise ValueError(f"odom7 must be 7 finite values with a non-zero quaternion, got {odom7!r}")
        has_rgb = rgb is not None
        if self._has_rgb is None:
            self._has_rgb = has_rgb
        elif self._has_rgb != has_rgb:
            raise ValueError("either every frame has an RGB image or none does")
        i = len(self._odom)
        Image.fromarray(depth_to_mm(depth_m)).save(self.path / DEPTH_DIR / f"{i}.png")
        if has_rgb:
            rgb = np.asarray(rgb)
            if rgb.shape[:2] != depth_m.shape or rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
                raise ValueError(f"rgb must be uint8 [H, W, 3] matching the depth, got {rgb.dtype} {rgb.shape}")
            (self.path / RGB_DIR).mkdir(exist_ok=True)
            Image.fromarray(rgb).save(self.path / RGB_DIR / f"{i}.png")
        self._odom.append(odom)
        return i

    def finish(self, costmap: CostMap | None, cloud: np.ndarray | None = None) -> Path:
        """Write odometry, intrinsics (16-value 4x4), extrinsics and the cost map; return the folder.

        ``costmap`` may be None for a folder without a map (it then cannot be trained on).
        ``cloud`` (``[P, 3]`` world points, metres) is stored as ``maps/cloud/<name>_cloud.txt``.
        """
        from dearllava.geometry.frames import matrix_to_extrinsic7

        if not self._odom:
            raise ValueError("no frames were added")
        with open(self.path / ODOM_FILE, "w", encoding="utf-8") as f:
            f.writelines(format_values(o) + "\n" for o in self._odom)
        K4 = np.eye(4)
        K4[:3, :3] = np.asarray(self.camera.K, dtype=np.float64)
        with open(self.path / INTRINSIC_FILE, "w", encoding="utf-8") as f:
            f.write(format_values(K4) + "\n")
        with open(self.path / EXTRINSIC_FILE, "w", encoding="utf-8") as f:
            f.write(format_values(matrix_to_extrinsic7(self.T_base_camera)) + "\n")
        starts = [i for i in self._segment_starts if i < len(self._odom)]
        if starts:
            with open(self.path / SEGMENTS_FILE, "w", encoding="utf-8") as f:
                f.writelines(f"{i}\n" for i in starts)
        elif (self.path / SEGMENTS_FILE).exists():
            (self.path / SEGMENTS_FILE).unlink()
        if costmap is not None:
            from dearllava.costmap.io import write_iplanner_maps

            write_iplanner_maps(self.path, self.name, costmap, cloud=cloud)
        self._finished = True
        log.info("wrote %d frames to %s", len(self._odom), self.path)
        return self.path
