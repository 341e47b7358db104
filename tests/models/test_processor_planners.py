"""A planning query is cleaned once, where it enters (``ModulePlanner``), by dearllava.data.processor.

Each planner's output on a fixed dirty query (NaN, +-inf, negative, beyond max_depth, another image
size) is compared with ``torch.equal`` against the module run on a batch built here by the plain
formulas (no-return rule, bilinear anti-aliased resize, uint8 / 255), for PlannerNet and for the
shipped VLM planner checkpoint (loaded through the public ``load_planner``). The shipped planner's
plan is also checked against the values the code gave before the processor existed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F

import dearllava
from dearllava.errors import ConfigError
from dearllava.models.inference import ModulePlanner
from dearllava.models.plannernet import PlannerNet, PlannerNetConfig
from dearllava.models.registry import load_planner

SHIPPED = Path(dearllava.__file__).resolve().parent / "assets" / "checkpoints" / "planning"


def dirty_depth(shape, rng) -> np.ndarray:
    """Metres in [-1, 14) with NaN, +inf, -inf and exact zeros sprinkled in."""
    d = rng.uniform(-1.0, 14.0, shape).astype(np.float32)
    f = d.reshape(-1)
    f[::7], f[3::11], f[5::13], f[1::17] = np.nan, np.inf, -np.inf, 0.0
    return d


def ref_batch(depth, goal, size, max_depth_m, rgb=None) -> dict:
    """The clean batch by the formulas: [B, H, W] metres -> [B, 1, h, w]; uint8 -> 0..1."""
    d = np.asarray(depth, dtype=np.float32)
    d = d[None] if d.ndim == 2 else d
    keep = np.isfinite(d) & (d >= 0) & (d <= max_depth_m)
    t = torch.from_numpy(np.where(keep, d, np.float32(0)))[:, None]
    if tuple(t.shape[-2:]) != tuple(size):
        t = F.interpolate(t, size=size, mode="bilinear", align_corners=False, antialias=True)
    g = torch.from_numpy(np.asarray(goal, dtype=np.float32).reshape(-1, 3))
    batch = {"depth": t, "goal": g.expand(t.shape[0], 3).contiguous() if g.shape[0] == 1 else g}
    if rgb is not None:
        r = np.asarray(rgb)
        r = r[None] if r.ndim == 3 else r
        x = torch.from_numpy(r.astype(np.float32) / np.float32(255)).permute(0, 3, 1, 2)
        if tuple(x.shape[-2:]) != tuple(size):
            x = F.interpolate(x, size=size, mode="bilinear", align_corners=False, antialias=True)
        batch["rgb"] = x.clamp(0, 1)
    return batch


def assert_same_plan(plan, out):
    assert np.array_equal(plan.keypoints, out.keypoints.numpy())
    assert np.array_equal(plan.trajectory, out.trajectory.numpy())
    assert np.array_equal(plan.fear, out.fear.numpy())


def test_module_planner_batch_is_the_formula_batch():
    rng = np.random.default_rng(1)
    torch.manual_seed(0)
    planner = ModulePlanner(PlannerNet(PlannerNetConfig(image_size=(144, 256), max_depth=7.5)))
    for shape, goal in [((90, 160), [4.0, -1.0, 0.2]), ((2, 288, 512), [[4.0, -1.0, 0.2], [2.0, 3.0, 0.0]]),
                        ((3, 144, 256), [1.0, 0.5, 0.0])]:
        depth = dirty_depth(shape, rng)
        rgb = rng.integers(0, 256, shape + (3,), dtype=np.uint8)
        got = planner.batch(depth, goal, rgb)
        want = ref_batch(depth, goal, (144, 256), 7.5, rgb)
        assert got.keys() == want.keys()
        for k in want:
            assert got[k].dtype == want[k].dtype and torch.equal(got[k], want[k]), (shape, k)
    assert planner.processor.config.max_depth_m == 7.5 and planner.processor.config.image_size == (144, 256)


def test_plannernet_plan_equals_the_module_on_the_formula_batch():
    rng = np.random.default_rng(2)
    torch.manual_seed(0)
    net = PlannerNet(PlannerNetConfig(image_size=(144, 256)))
    planner = ModulePlanner(net, "iplanner")
    depth = dirty_depth((2, 90, 160), rng)
    goal = np.array([[4.0, -1.0, 0.2], [2.0, 3.0, 0.0]], np.float32)
    with torch.no_grad():
        out = net.eval()(ref_batch(depth, goal, (144, 256), 10.0))
    assert_same_plan(planner.plan(depth, goal), out)


def test_module_planner_refuses_bad_queries_with_own_errors():
    torch.manual_seed(0)
    planner = ModulePlanner(PlannerNet(PlannerNetConfig(image_size=(144, 256))))
    d = np.ones((90, 160), np.float32)
    for depth, match in [(None, "None"), (np.ones((90, 160), np.uint16), "millimetres"),
                         (np.ones(5, np.float32), r"\[H, W\]"), (np.ones((0, 160), np.float32), "empty")]:
        with pytest.raises(ConfigError, match=match):
            planner.plan(depth, np.array([1.0, 0, 0]))
    with pytest.raises(ConfigError, match="goal must be"):
        planner.plan(d, np.zeros(2))
    with pytest.raises(ConfigError, match="finite"):
        planner.plan(d, np.array([np.nan, 0, 0]))
    with pytest.raises(ConfigError, match="uint8"):
        planner.plan(d, np.array([1.0, 0, 0]), rgb=np.zeros((90, 160, 3), np.float32))
    with pytest.raises(ConfigError, match="1 depth images but 2 RGB images"):
        planner.plan(d, np.array([1.0, 0, 0]), rgb=np.zeros((2, 90, 160, 3), np.uint8))


@pytest.fixture(scope="module")
def shipped_vlm():
    if not (SHIPPED / "config.json").is_file():
        pytest.skip("no shipped planning checkpoint")
    return load_planner(f"vlm:{SHIPPED}")


def test_shipped_vlm_plan_equals_the_module_on_the_formula_batch(shipped_vlm):
    vlm = shipped_vlm.module
    assert vlm.image_size == (180, 320) and vlm.config.max_depth == 10.0
    rng = np.random.default_rng(0)
    depth = dirty_depth((90, 160), rng)  # half the planner's size: resized at the door
    goal = np.array([4.0, -1.0, 0.2], np.float32)
    plan = shipped_vlm.plan(depth, goal)
    with torch.no_grad():
        out = vlm(ref_batch(depth, goal, (180, 320), 10.0))
    assert_same_plan(plan, out)
    # A recorded output of the shipped planning adapter (session 27: `planning-soup-oc`, the mean of two passes from
    # `planning-new5`; the processor's code unchanged since the first recording: the session-24 adapter's recorded
    # output was checked unchanged before this one was recorded): the trajectory head's keypoints and fear. A change
    # here means the preprocessing or the checkpoint changed. The tolerance is for other CPUs' float summation order only.
    before = np.array([[[0.5753432512, -0.1900911182, 0.0400000028], [1.3451926708, -0.3150532842, 0.0800000057],
                        [2.2788496017, -0.5685327053, 0.1200000048], [3.1430964470, -0.8116539717, 0.1600000113],
                        [3.9999978542, -1.0000057220, 0.2000000030]]], np.float32)
    np.testing.assert_allclose(plan.keypoints, before, atol=2e-5)
    np.testing.assert_allclose(plan.fear, [0.4328671694], atol=2e-5)


def test_shipped_vlm_resizes_a_clean_batch_of_another_size_as_before(shipped_vlm):
    """A direct forward on clean depth of another size: the 0..1 backbone image is resized."""
    vlm = shipped_vlm.module
    g = torch.Generator().manual_seed(1)
    clean = torch.rand(1, 1, 72, 128, generator=g) * 10
    goal = torch.tensor([[4.0, -1.0, 0.2]])
    img = F.interpolate((clean / 10.0).expand(-1, 3, -1, -1), size=(180, 320), mode="bilinear",
                        align_corners=False, antialias=True)
    assert torch.equal(vlm.processor.backbone_image({"depth": clean, "goal": goal}), img)
    with pytest.raises(ConfigError, match="clean"):
        vlm.encode_inputs({"depth": clean * 2, "goal": goal})  # up to 20 m: not cleaned
