"""The one depth/RGB processor: a planner's images are checked, cleaned and resized here, once.

Every image a planner sees enters through one of two doors, and both use this module:

* training and validation items: :meth:`dearllava.data.dataset.PlannerDataset.__getitem__`;
* planning queries at inference (evaluation, the agent, the robot):
  :meth:`dearllava.models.inference.ModulePlanner.plan`.

After that door everything assumes **clean** input: ``depth`` float32 metres, 0 = no return, every
value in ``[0, max_depth_m]``, already at the model's image size; ``rgb`` float32 0..1 channels first.
The VLM planner turns that into its backbone image with :func:`backbone_image` (which checks the
contract instead of cleaning again).

Conventions (iPlanner's):

* **Depth** (:func:`check_depth`, :func:`clean_depth`): a value that is non-finite (NaN, +-inf),
  negative or beyond ``max_depth_m`` metres is no return and becomes 0. Depth must be a float array
  in metres; an integer array is refused (it is most likely uint16 millimetres, the PNG encoding).
* **RGB** (:func:`check_rgb`): uint8 ``[H, W, 3]`` (or ``[B, H, W, 3]``), divided by 255.
* **Resize** (:func:`resize_image`): bilinear with anti-aliasing (as iPlanner's PIL/torchvision
  resize), to ``image_size = (H, W)`` pixels; a no-op at that size. RGB is clamped to 0..1 after it.
* **Backbone image** (:func:`depth_to_image`): depth / ``max_depth_m`` replicated to 3 channels, so
  1 = ``max_depth_m`` metres, 0 = no return; RGB as is.

:class:`Processor` bundles these for one :class:`ProcessorConfig` (``max_depth_m``, ``image_size``,
``modality``). The functions are exact re-statements of the code they replaced (same operations in
the same order), so training batches and planner outputs are bit-identical to before.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from dearllava.data.config import ProcessorConfig  # defined without torch, for the CLI
from dearllava.errors import ConfigError

#: Relative slack of the clean-depth check in :func:`depth_to_image`: the anti-aliased resize of
#: clean depth can end a few float32 ulps above ``max_depth_m`` (the normalisation clamps that).
RESIZE_SLACK = 1e-4


def _as_array(x, what: str, expected: str) -> np.ndarray:
    """``x`` (a NumPy array, a tensor on any device, nested lists) as a NumPy array, or a
    :class:`~dearllava.errors.ConfigError` naming ``what``."""
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu()
    try:
        return np.asarray(x)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{what}: not {expected} ({type(x).__name__}: {exc})") from None


# --------------------------------------------------------------------------------------- depth
def check_depth(depth, what: str = "depth") -> np.ndarray:
    """Validate a depth image (or batch) where it enters; return it as float32 metres.

    ``depth``: float metres, ``[H, W]`` or ``[B, H, W]`` (a NumPy array, or anything
    ``np.asarray`` takes: a CPU tensor, nested lists). Values are not changed here (see
    :func:`clean_depth`). Raises :class:`~dearllava.errors.ConfigError` naming ``what`` for: no
    array, a non-float dtype (integers are refused as likely millimetres, bools, complex, strings),
    another rank, or an empty image.
    """
    if depth is None:
        raise ConfigError(f"{what}: no depth image (None); expected float metres [H, W] or [B, H, W]")
    arr = _as_array(depth, what, "an array of depths")
    if arr.dtype.kind != "f":
        hint = " (millimetres? divide by 1000 for metres)" if arr.dtype.kind in "iu" else ""
        raise ConfigError(f"{what}: depth must be float metres, got dtype {arr.dtype}{hint}")
    if arr.ndim not in (2, 3):
        raise ConfigError(f"{what}: depth must be [H, W] or [B, H, W] metres, got shape {list(arr.shape)}")
    if arr.size == 0:
        raise ConfigError(f"{what}: empty depth image, shape {list(arr.shape)}")
    with np.errstate(over="ignore"):  # float64 beyond float32's range -> inf, cleaned to 0 next
        return np.asarray(arr, dtype=np.float32)


def clean_depth(depth: np.ndarray | torch.Tensor, max_depth_m: float):
    """Depth metres with no-return values set to 0 (iPlanner's convention).

    Non-finite (NaN, +-inf), negative and > ``max_depth_m`` values become 0; the rest is unchanged.
    A NumPy input comes back as float32 NumPy, a tensor as a tensor of its dtype. Idempotent.
    """
    if isinstance(depth, torch.Tensor):
        bad = ~torch.isfinite(depth) | (depth > max_depth_m) | (depth < 0)
        return torch.where(bad, torch.zeros_like(depth), depth)
    d = np.asarray(depth, dtype=np.float32)
    bad = ~np.isfinite(d) | (d > max_depth_m) | (d < 0)
    return np.where(bad, np.float32(0), d).astype(np.float32)


# ----------------------------------------------------------------------------------------- rgb
def check_rgb(rgb, what: str = "rgb") -> np.ndarray:
    """Validate an RGB image (or batch) where it enters: uint8 ``[H, W, 3]`` or ``[B, H, W, 3]``.

    Returns it as a NumPy uint8 array; :class:`~dearllava.errors.ConfigError` otherwise (float
    images are refused: 0..1 floats would be divided by 255 again).
    """
    arr = _as_array(rgb, what, "an image array")
    if arr.dtype != np.uint8:
        raise ConfigError(f"{what}: RGB must be uint8 [H, W, 3] or [B, H, W, 3], got dtype {arr.dtype}")
    if arr.ndim not in (3, 4) or arr.shape[-1] != 3 or arr.size == 0:
        raise ConfigError(f"{what}: RGB must be uint8 [H, W, 3] or [B, H, W, 3], got shape {list(arr.shape)}")
    return arr


def rgb_to_tensor(rgb: np.ndarray) -> torch.Tensor:
    """uint8 ``[H, W, 3]`` / ``[B, H, W, 3]`` -> float32 0..1 ``[3, H, W]`` / ``[B, 3, H, W]``.

    Channels first over channels-last memory (the layout the resize has always read: a batch is
    ``torch.channels_last``, whatever the input's strides).
    """
    arr = np.asarray(rgb)
    if not arr.flags.writeable:  # e.g. a decoded ROS message's buffer: torch wants writable memory
        arr = arr.copy()
    t = torch.from_numpy(arr)
    if t.dim() == 3:
        return t.permute(2, 0, 1).float().div_(255.0)
    return t.permute(0, 3, 1, 2).to(torch.float32, memory_format=torch.channels_last).div_(255.0)


# -------------------------------------------------------------------------------------- resize
def resize_image(img: torch.Tensor, size: tuple[int, int] | None) -> torch.Tensor:
    """Bilinear, anti-aliased resize of ``[C, H, W]`` or ``[B, C, H, W]`` to ``size=(H, W)`` pixels
    (no-op when ``size`` is None or already the image's size)."""
    if size is None or tuple(img.shape[-2:]) == tuple(size):
        return img
    batched = img.dim() == 4
    x = img if batched else img.unsqueeze(0)
    x = F.interpolate(x, size=tuple(size), mode="bilinear", align_corners=False, antialias=True)
    return x if batched else x[0]


# ------------------------------------------------------------------------------ backbone image
def depth_to_image(depth: torch.Tensor, max_depth_m: float) -> torch.Tensor:
    """Clean depth ``[B, 1, H, W]`` (or ``[B, H, W]``) metres -> ``[B, 3, H, W]`` in ``[0, 1]``.

    ``depth / max_depth_m`` with the single channel replicated for the RGB-trained CLIP tower.
    The input must already be clean (the dataset and ``ModulePlanner`` clean it): a non-finite,
    negative or beyond-``max_depth_m`` value raises :class:`~dearllava.errors.ConfigError` instead of
    being cleaned a second time. The clamp to ``[0, max_depth_m]`` only absorbs the few-ulp
    overshoot of an anti-aliased resize of clean depth (within :data:`RESIZE_SLACK`).
    """
    if depth.dim() == 3:
        depth = depth.unsqueeze(1)
    if depth.dim() != 4 or depth.shape[1] != 1:
        raise ConfigError(f"depth must be [B, 1, H, W] metres, got shape {tuple(depth.shape)}")
    max_depth_m = float(max_depth_m)
    d = depth.float()
    bad = ~torch.isfinite(d) | (d < 0) | (d > max_depth_m * (1.0 + RESIZE_SLACK))
    if bool(bad.any()):
        n = int(bad.sum())
        raise ConfigError(
            f"depth must be clean metres in [0, {max_depth_m:g}] (0 = no return); {n} of {d.numel()} values are "
            "non-finite, negative or farther: clean it first (dearllava.data.processor.clean_depth, as "
            "PlannerDataset and ModulePlanner do)"
        )
    d = d.clamp(0.0, max_depth_m) / max_depth_m
    return d.expand(-1, 3, -1, -1)


def rgb_image(rgb: torch.Tensor) -> torch.Tensor:
    """RGB ``[B, 3, H, W]`` 0..1 as the backbone image (float32; checked, not changed)."""
    rgb = rgb.float()
    if rgb.dim() != 4 or rgb.shape[1] != 3:
        raise ConfigError(f"rgb must be [B, 3, H, W] in 0..1, got shape {tuple(rgb.shape)}")
    if rgb.numel() and float(rgb.max()) > 1.0 + 1e-3:
        raise ConfigError("rgb must be scaled to 0..1 (got values above 1)")
    return rgb


def backbone_image(batch: dict, config: ProcessorConfig) -> torch.Tensor:
    """The ``[B, 3, H, W]`` 0..1 image of a (clean) planner batch, at ``config.image_size``.

    ``config.modality`` picks ``batch["depth"]`` (:func:`depth_to_image`) or ``batch["rgb"]``
    (:func:`rgb_image`); the image is then resized to ``config.image_size`` if it is not at that size
    already (a batch from the dataset or ``ModulePlanner`` is).
    """
    if config.modality == "depth":
        if "depth" not in batch:
            raise ConfigError("the batch has no 'depth' (needed by a depth-modality VLM planner)")
        image = depth_to_image(batch["depth"], config.max_depth_m)
    elif config.modality == "rgb":
        rgb = batch.get("rgb")
        if rgb is None:
            raise ConfigError(
                "the batch has no 'rgb' (needed by an RGB-modality VLM planner; load RGB in the dataset)"
            )
        image = rgb_image(rgb)
    else:
        raise ConfigError(f"the backbone image is one image: modality 'depth' or 'rgb', got {config.modality!r}")
    return resize_image(image, config.image_size)


# ----------------------------------------------------------------------------------- processor
class Processor:
    """:class:`ProcessorConfig` applied: the one place depth and RGB are validated, cleaned, resized.

    Each method takes one image or a batch and keeps that layout:

    * :meth:`depth`: float metres ``[H, W]`` -> ``[1, H', W']``, ``[B, H, W]`` -> ``[B, 1, H', W']``
      (validated, cleaned, resized to ``image_size``);
    * :meth:`rgb`: uint8 ``[H, W, 3]`` -> float32 0..1 ``[3, H', W']``, ``[B, H, W, 3]`` ->
      ``[B, 3, H', W']`` (validated, scaled, resized, clamped to 0..1);
    * :meth:`backbone_image`: a clean batch -> the backbone's ``[B, 3, H', W']`` 0..1 image.
    """

    def __init__(self, config: ProcessorConfig | None = None):
        self.config = config or ProcessorConfig()

    def depth(self, depth, what: str = "depth") -> torch.Tensor:
        d = clean_depth(check_depth(depth, what), self.config.max_depth_m)
        t = torch.from_numpy(d)
        t = t[None] if t.dim() == 2 else t[:, None]
        return resize_image(t, self.config.image_size)

    def rgb(self, rgb, what: str = "rgb") -> torch.Tensor:
        return resize_image(rgb_to_tensor(check_rgb(rgb, what)), self.config.image_size).clamp_(0.0, 1.0)

    def backbone_image(self, batch: dict) -> torch.Tensor:
        return backbone_image(batch, self.config)

    def __repr__(self) -> str:
        c = self.config
        size = "native" if c.image_size is None else f"{c.image_size[0]}x{c.image_size[1]}"
        return f"Processor(max_depth_m={c.max_depth_m:g}, image_size={size}, modality={c.modality!r})"
