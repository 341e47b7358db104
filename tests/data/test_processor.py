"""The one depth/RGB processor (dearllava.data.processor) and the dataset items it makes.

The dataset items are compared with ``torch.equal`` against a straightforward re-implementation of
the pipeline written out here (PNG -> metres -> no-return rule -> bilinear anti-aliased resize), so
a change of the processor that moves a training batch by one bit fails.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from PIL import Image

from dearllava.data.dataset import DatasetConfig, PlannerDataset
from dearllava.data.processor import (
    Processor,
    ProcessorConfig,
    backbone_image,
    check_depth,
    check_rgb,
    clean_depth,
    depth_to_image,
    resize_image,
)
from dearllava.errors import ConfigError

# ------------------------------------------------------------------------------ reference formulas


def ref_clean(d: np.ndarray, max_depth_m: float) -> np.ndarray:
    """iPlanner's rule: keep finite values in [0, max_depth_m], everything else is no return (0)."""
    d = np.asarray(d, dtype=np.float32)
    keep = np.isfinite(d) & (d >= 0) & (d <= max_depth_m)
    return np.where(keep, d, np.float32(0)).astype(np.float32)


def ref_resize(x: torch.Tensor, size) -> torch.Tensor:
    """[B, C, H, W] -> bilinear, anti-aliased, half-pixel centres."""
    if size is None or tuple(x.shape[-2:]) == tuple(size):
        return x
    return F.interpolate(x, size=tuple(size), mode="bilinear", align_corners=False, antialias=True)


def ref_depth_item(png_path, max_depth_m, size) -> torch.Tensor:
    mm = np.asarray(Image.open(png_path), dtype=np.float32)
    d = ref_clean(mm / np.float32(1000.0), max_depth_m)
    return ref_resize(torch.from_numpy(d)[None, None], size)[0]


def ref_rgb_item(png_path, size) -> torch.Tensor:
    rgb = np.array(Image.open(png_path).convert("RGB"))
    x = torch.from_numpy(rgb).permute(2, 0, 1).float() / 255.0
    return ref_resize(x[None], size)[0].clamp(0.0, 1.0)


def dirty_depth(shape, seed=0) -> np.ndarray:
    """Metres with every kind of no-return value: NaN, +-inf, negative, beyond 10 m, exact 0."""
    rng = np.random.default_rng(seed)
    d = rng.uniform(-1.0, 14.0, shape).astype(np.float32)
    f = d.reshape(-1)
    f[::7], f[3::11], f[5::13], f[1::17] = np.nan, np.inf, -np.inf, 0.0
    return d


# ------------------------------------------------------------------------------------------ config


def test_config_validates_and_normalises():
    c = ProcessorConfig(max_depth_m=np.float32(5), image_size=[np.int64(36), 64], modality="both")
    assert c.max_depth_m == 5.0 and isinstance(c.max_depth_m, float) and c.image_size == (36, 64)
    assert c.uses_depth and c.uses_rgb
    assert ProcessorConfig(max_depth_m=math.inf).max_depth_m == math.inf
    for bad in (0.0, -1.0, math.nan, "10", True, None):
        with pytest.raises(ConfigError, match="max_depth_m"):
            ProcessorConfig(max_depth_m=bad)
    for bad in ((0, 64), (36,), (36, 64, 3), (36.5, 64), (True, 64)):
        with pytest.raises(ConfigError, match="image_size"):
            ProcessorConfig(image_size=bad)
    with pytest.raises(ConfigError, match="modality"):
        ProcessorConfig(modality="ir")


def test_dataset_config_gives_the_processor_config():
    c = DatasetConfig(max_depth=5.0, image_size=(36, 64), modality="rgb").processor_config
    assert c == ProcessorConfig(max_depth_m=5.0, image_size=(36, 64), modality="rgb")


# ------------------------------------------------------------------------------------------ checks


def test_check_depth_accepts_float_metres_only():
    assert check_depth(np.zeros((4, 5))).dtype == np.float32  # float64 -> float32
    assert check_depth(torch.zeros(2, 4, 5, dtype=torch.float16)).shape == (2, 4, 5)
    assert check_depth([[1.0, 2.0], [3.0, 4.0]]).tolist() == [[1.0, 2.0], [3.0, 4.0]]
    with pytest.raises(ConfigError, match="millimetres"):
        check_depth(np.zeros((4, 5), np.uint16))
    for bad, match in [
        (None, "None"),
        (np.zeros((4, 5), bool), "float metres"),
        (np.zeros((4, 5), complex), "float metres"),
        (np.array([["a", "b"]]), "float metres"),
        (np.zeros(5), r"\[H, W\]"),
        (np.zeros((1, 2, 4, 5)), r"\[H, W\]"),
        (np.zeros((0, 5)), "empty"),
        ([[1.0, 2.0], [3.0]], "not an array"),
    ]:
        with pytest.raises(ConfigError, match=match):
            check_depth(bad, "plan")


def test_check_depth_float64_overflow_is_no_return():
    d = check_depth(np.array([[1e300, 2.0]]))  # beyond float32: inf, then 0 after cleaning
    assert clean_depth(d, 10.0).tolist() == [[0.0, 2.0]]


def test_check_rgb_is_uint8_hw3():
    assert check_rgb(np.zeros((4, 5, 3), np.uint8)).shape == (4, 5, 3)
    assert check_rgb(np.zeros((2, 4, 5, 3), np.uint8)).shape == (2, 4, 5, 3)
    for bad in (np.zeros((4, 5, 3), np.float32), np.zeros((4, 5), np.uint8), np.zeros((4, 5, 4), np.uint8),
                np.zeros((0, 5, 3), np.uint8)):
        with pytest.raises(ConfigError, match="uint8"):
            check_rgb(bad)


# --------------------------------------------------------------------------------------- cleaning


def test_clean_depth_is_ipanners_no_return_rule_and_idempotent():
    d = np.array([[np.nan, np.inf, -np.inf, -0.5, 0.0, 3.25, 10.0, 10.001, 1e9]], np.float32)
    out = clean_depth(d, 10.0)
    assert out.dtype == np.float32
    assert out.tolist() == [[0.0, 0.0, 0.0, 0.0, 0.0, 3.25, 10.0, 0.0, 0.0]]
    assert np.array_equal(clean_depth(out, 10.0), out)
    t = clean_depth(torch.from_numpy(d).double(), 10.0)
    assert t.dtype == torch.float64 and t.tolist() == out.tolist()
    big = dirty_depth((30, 40))
    assert np.array_equal(clean_depth(big, 10.0), ref_clean(big, 10.0))


def test_processor_depth_and_rgb_match_the_formulas():
    d = dirty_depth((3, 45, 80), seed=3)
    rgb = np.random.default_rng(4).integers(0, 256, (3, 45, 80, 3), dtype=np.uint8)
    for size in (None, (45, 80), (36, 64), (90, 160)):
        for max_depth_m in (10.0, 5.0):
            p = Processor(ProcessorConfig(max_depth_m=max_depth_m, image_size=size))
            want = ref_resize(torch.from_numpy(ref_clean(d, max_depth_m))[:, None], size)
            got = p.depth(d)
            assert got.dtype == torch.float32 and torch.equal(got, want)
            assert torch.equal(p.depth(d[0]), want[0])  # one image: [1, H, W]
            r = torch.from_numpy(rgb).permute(0, 3, 1, 2).float() / 255.0
            assert torch.equal(p.rgb(rgb), ref_resize(r, size).clamp(0, 1))
            assert torch.equal(p.rgb(rgb[0]), ref_resize(r[:1], size).clamp(0, 1)[0])


def test_rgb_scaling_is_exact_for_every_byte():
    v = np.arange(256, dtype=np.uint8).reshape(1, 16, 16, 1).repeat(3, axis=3)
    got = Processor().rgb(v)
    assert torch.equal(got[0, 0].reshape(-1), torch.from_numpy(np.arange(256, dtype=np.float32) / np.float32(255)))


def test_resize_image_keeps_size_and_layout():
    x = torch.rand(2, 1, 9, 16)
    assert resize_image(x, None) is x and resize_image(x, (9, 16)) is x
    assert resize_image(x[0], (18, 32)).shape == (1, 18, 32)
    assert torch.equal(resize_image(x[0], (18, 32)), resize_image(x, (18, 32))[0])


# ---------------------------------------------------------------------------------- backbone image


def test_backbone_image_is_depth_over_max_depth_replicated():
    g = torch.Generator().manual_seed(0)
    d = torch.from_numpy(ref_clean(dirty_depth((2, 1, 36, 64), seed=5), 10.0))
    img = depth_to_image(d, 10.0)
    assert img.shape == (2, 3, 36, 64)
    assert torch.equal(img, (d / 10.0).expand(-1, 3, -1, -1))
    # at another size: the 0..1 image is resized (bilinear, anti-aliased)
    cfg = ProcessorConfig(max_depth_m=10.0, image_size=(72, 128), modality="depth")
    assert torch.equal(backbone_image({"depth": d}, cfg), ref_resize((d / 10.0).expand(-1, 3, -1, -1), (72, 128)))
    rgb = torch.rand(2, 3, 36, 64, generator=g)
    assert torch.equal(backbone_image({"rgb": rgb}, ProcessorConfig(modality="rgb")), rgb)
    with pytest.raises(ConfigError, match="one image"):
        backbone_image({"depth": d}, ProcessorConfig(modality="both"))
    with pytest.raises(ConfigError, match="no 'depth'"):
        backbone_image({"rgb": rgb}, ProcessorConfig(modality="depth"))


def test_backbone_image_refuses_unclean_depth_instead_of_cleaning_again():
    d = torch.full((1, 1, 4, 4), 3.0)
    d[0, 0, 0, 0] = float("nan")
    with pytest.raises(ConfigError, match="1 of 16 values"):
        depth_to_image(d, 10.0)
    # the anti-aliased resize of clean depth may overshoot max_depth by a few ulps: clamped to 1
    e = torch.full((1, 1, 2, 2), 10.0)
    e[0, 0, 0, 0] = float(np.nextafter(np.float32(10.0), np.float32(11.0)))
    assert torch.equal(depth_to_image(e, 10.0), torch.ones(1, 3, 2, 2))


# ------------------------------------------------------------------------------- dataset items


@pytest.mark.parametrize(
    "max_depth, size",
    [(10.0, None), (10.0, (36, 64)), (5.0, (90, 160)), (5.0, None)],
)
def test_dataset_items_equal_the_reference_pipeline(iplanner_env_factory, max_depth, size):
    env = iplanner_env_factory("proc", num_frames=4, image_size=(72, 128), with_rgb=True)
    ds = PlannerDataset(env, "all", DatasetConfig(max_depth=max_depth, image_size=size, modality="both",
                                                  persist_split=False), require_maps=False)
    folder = ds.envs[0]
    assert str(ds.processor) == (f"Processor(max_depth_m={max_depth:g}, image_size="
                                 f"{'native' if size is None else f'{size[0]}x{size[1]}'}, modality='both')")
    seen_far = False
    for idx in range(0, len(ds), 3):
        item = ds[idx]
        i = int(item["frame_index"])
        want_d = ref_depth_item(folder.depth_paths[i], max_depth, size)
        want_rgb = ref_rgb_item(folder.rgb_paths[i], size)
        assert item["depth"].dtype == torch.float32 and item["depth"].is_contiguous()
        assert torch.equal(item["depth"], want_d), idx
        assert torch.equal(item["rgb"], want_rgb), idx
        raw = np.asarray(Image.open(folder.depth_paths[i]), dtype=np.float32) / 1000.0
        seen_far |= bool((raw > max_depth).any())
    if max_depth == 5.0:
        assert seen_far  # the no-return rule was exercised, not only copying
