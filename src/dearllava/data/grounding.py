"""Grounding samples on disk: RGB images plus one JSON line per (image, query, answer).

Layout of a sample folder (written by :class:`GroundingSampleWriter`, produced from simulator renders
by ``dearllava.sim.grounding_samples``)::

    <dir>/images/<k>.png     uint8 RGB render (camera optical frame image grid)
    <dir>/samples.jsonl      one JSON object per line, see :class:`GroundingSample`
    <dir>/meta.json          {"format": "dearllava-grounding/1", "count": N, ...free-form}

Several samples (a positive and a negative query) may share one image. The box is the bounding box
of the target's instance mask in normalised image coordinates ``[x1, y1, x2, y2]`` (x = column /
width, y = row / height, pixel edges, origin top-left); ``null`` for negatives ("not found").
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from dearllava.errors import DataFormatError
from dearllava.safeio import contained_path, unreadable

FORMAT = "dearllava-grounding/1"
SAMPLES_FILE = "samples.jsonl"
META_FILE = "meta.json"
IMAGES_DIR = "images"


@dataclass
class GroundingSample:
    """One supervised grounding example.

    Attributes:
        image: path of the RGB PNG relative to the sample folder.
        query: the user's words ("the injured person").
        box: normalised ``[x1, y1, x2, y2]`` of the target, or None when the target is absent.
        level: 1 = open-vocabulary (class, colour, synonyms), 2 = relational / semantic.
        entity_id: the target's instance id in the world (None for negatives).
        world: the world name the render comes from ("office:3").
        odom: ``T_world_base`` of the render as ``[x, y, z, qx, qy, qz, qw]`` (metres).
        time_s: simulation time of the render (seconds; pedestrians move with it).
        extra: free-form (e.g. visible pixel count, occlusion ratio).
    """

    image: str
    query: str
    box: list[float] | None
    level: int = 1
    entity_id: int | None = None
    world: str = ""
    odom: list[float] = field(default_factory=list)
    time_s: float = 0.0
    extra: dict = field(default_factory=dict)

    @property
    def is_negative(self) -> bool:
        return self.box is None


def _check_sample(obj: dict, path: Path, line_no: int) -> GroundingSample:
    where = f"{path}:{line_no}"
    if not isinstance(obj, dict):
        raise DataFormatError(f"{where}: expected a JSON object, got {type(obj).__name__}")
    for key in ("image", "query", "box"):
        if key not in obj:
            raise DataFormatError(f"{where}: missing key {key!r}")
    contained_path(path.parent, obj["image"], "image", where, DataFormatError)  # no ../ or absolute paths
    if not isinstance(obj["query"], str) or not obj["query"].strip():
        raise DataFormatError(f"{where}: 'query' must be a non-empty string")
    box = obj["box"]
    if box is not None:
        if not (isinstance(box, list) and len(box) == 4 and all(isinstance(v, (int, float)) for v in box)):
            raise DataFormatError(f"{where}: 'box' must be null or 4 numbers, got {box!r}")
        x1, y1, x2, y2 = (float(v) for v in box)
        if not (0.0 <= x1 < x2 <= 1.0 and 0.0 <= y1 < y2 <= 1.0):
            raise DataFormatError(f"{where}: 'box' {box} is not a normalised [x1, y1, x2, y2] with x1<x2, y1<y2")
        box = [x1, y1, x2, y2]
    known = {f for f in GroundingSample.__dataclass_fields__}
    kwargs = {k: v for k, v in obj.items() if k in known}
    kwargs["box"] = box
    try:
        return GroundingSample(**kwargs)
    except TypeError as exc:  # pragma: no cover - defensive
        raise DataFormatError(f"{where}: {exc}") from None


def read_samples(folder) -> list[GroundingSample]:
    """All samples of a folder, in file order. Errors name the file and line."""
    folder = Path(folder)
    path = folder / SAMPLES_FILE
    if not path.is_file():
        raise DataFormatError(f"{path}: grounding samples file not found (expected {SAMPLES_FILE} in {folder})")
    samples = []
    with path.open() as fh:
        for line_no, line in enumerate(fh, start=1):
            if not line.strip():
                continue
            try:
                obj = json.loads(line)
            except json.JSONDecodeError as exc:
                raise DataFormatError(f"{path}:{line_no}: invalid JSON ({exc.msg})") from None
            samples.append(_check_sample(obj, path, line_no))
    if not samples:
        raise DataFormatError(f"{path}: no samples")
    return samples


def load_rgb(path) -> np.ndarray:
    """PNG -> uint8 ``[H, W, 3]``; errors name the file."""
    path = Path(path)
    try:  # missing and unreadable files read the same: "PATH: cannot read image (why)"
        with Image.open(path) as im:
            return np.asarray(im.convert("RGB"), dtype=np.uint8)
    except UnidentifiedImageError:
        raise DataFormatError(unreadable(path, "image", ValueError("not a PNG/JPEG image file"))) from None
    except (OSError, ValueError) as exc:
        raise DataFormatError(unreadable(path, "image", exc)) from None


class GroundingDataset:
    """Samples of one or more folders; ``ds[i]`` -> dict ``{rgb uint8 [H,W,3], query, box, level, sample}``.

    Images shared by several samples are decoded once and cached (the sets are small).
    """

    def __init__(self, folders, cache_images: bool = True):
        if isinstance(folders, (str, Path)):
            folders = [folders]
        self.folders = [Path(f) for f in folders]
        if not self.folders:
            raise DataFormatError("GroundingDataset: no sample folders given")
        self.items: list[tuple[Path, GroundingSample]] = []
        for f in self.folders:
            self.items.extend((f, s) for s in read_samples(f))
        self._cache: dict[Path, np.ndarray] | None = {} if cache_images else None

    def __len__(self) -> int:
        return len(self.items)

    def image(self, i: int) -> np.ndarray:
        folder, s = self.items[i]
        p = contained_path(folder, s.image, "image", str(folder / SAMPLES_FILE), DataFormatError)
        if self._cache is not None and p in self._cache:
            return self._cache[p]
        rgb = load_rgb(p)
        if self._cache is not None:
            self._cache[p] = rgb
        return rgb

    def __getitem__(self, i: int) -> dict:
        _, s = self.items[i]
        return {"rgb": self.image(i), "query": s.query, "box": s.box, "level": s.level, "sample": s}


class GroundingSampleWriter:
    """Write a sample folder incrementally: ``add_image(rgb) -> name``, ``add(sample)``, ``finish(meta)``."""

    def __init__(self, folder):
        self.folder = Path(folder)
        (self.folder / IMAGES_DIR).mkdir(parents=True, exist_ok=True)
        self._fh = (self.folder / SAMPLES_FILE).open("w")
        self._num_images = 0
        self.count = 0

    def add_image(self, rgb: np.ndarray) -> str:
        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise DataFormatError(f"grounding image must be uint8 [H, W, 3], got {rgb.dtype} {rgb.shape}")
        name = f"{IMAGES_DIR}/{self._num_images}.png"
        Image.fromarray(rgb).save(self.folder / name)
        self._num_images += 1
        return name

    def add(self, sample: GroundingSample) -> None:
        self._fh.write(json.dumps(asdict(sample)) + "\n")
        self.count += 1

    def finish(self, meta: dict | None = None) -> Path:
        self._fh.close()
        info = {"format": FORMAT, "count": self.count, "images": self._num_images, **(meta or {})}
        (self.folder / META_FILE).write_text(json.dumps(info, indent=2))
        return self.folder
