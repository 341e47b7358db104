"""Mirror and shift augmentation of grounding samples: the pixels, the box and the query move together, a
sample whose box a shift would cut is left as it is, the draws follow torch's seed, and training batches
(not validation ones) are the augmented ones."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dearllava.errors import ConfigError
from dearllava.train.grounding_augment import AugmentedGroundingDataset, augment_item, shifted_box

W, H = 96, 54


def _item(box_px, query="the red box on the left"):
    """A grey view with one red rectangle at ``box_px`` (x1, y1, x2, y2 pixel edges) and its normalised box."""
    rgb = np.full((H, W, 3), 90, np.uint8)
    x1, y1, x2, y2 = box_px
    rgb[y1:y2, x1:x2] = (230, 20, 20)
    return {"rgb": rgb, "query": query, "box": [x1 / W, y1 / H, x2 / W, y2 / H], "level": 2}


def _red_box(rgb):
    ys, xs = np.nonzero((rgb[..., 0] > 200) & (rgb[..., 1] < 60))
    return [xs.min() / W, ys.min() / H, (xs.max() + 1) / W, (ys.max() + 1) / H]


def test_a_mirrored_sample_flips_pixels_box_and_side_words():
    item = _item((10, 5, 30, 40))
    out = augment_item(item, 1.0, 0)
    assert out["query"] == "the red box on the right"
    assert out["box"] == pytest.approx([1 - 30 / W, 5 / H, 1 - 10 / W, 40 / H])
    assert _red_box(out["rgb"]) == pytest.approx(out["box"])
    assert item["query"].endswith("left") and _red_box(item["rgb"]) == pytest.approx(item["box"])  # not changed


def test_shifted_and_mirrored_draws_keep_the_box_on_the_red_pixels():
    torch.manual_seed(3)
    item = _item((30, 10, 50, 44))
    seen_shifts, mirrored = set(), 0
    for _ in range(60):
        out = augment_item(item, 0.5, 6)
        assert _red_box(out["rgb"]) == pytest.approx(out["box"], abs=1e-9)
        mirrored += out["query"].endswith("right")
        centre = (out["box"][0] + out["box"][2]) / 2
        seen_shifts.add(round((centre if out["query"].endswith("left") else 1 - centre) * W - 40))
    assert 15 <= mirrored <= 45
    assert seen_shifts == set(range(-6, 7))


def test_a_shift_that_would_cut_the_box_is_not_made_and_negatives_stay_not_found():
    item = _item((0, 10, 8, 40))  # at the left edge: a 6 px move left would cut 6 of its 8 px
    assert shifted_box(item["box"], -6, W) is None
    assert shifted_box(item["box"], 2, W) == pytest.approx([0.0, 10 / H, 10 / W, 40 / H])  # the edge repeated
    torch.manual_seed(0)
    outs = [augment_item(item, 0.0, 6) for _ in range(40)]
    assert all(_red_box(o["rgb"]) == pytest.approx(o["box"]) for o in outs)
    right_edges = {round(o["box"][2] * W) for o in outs}
    assert right_edges == set(range(6, 15))  # moved left by at most 2 px (a quarter of 8), right by up to 6
    negative = {**item, "box": None, "query": "a chair"}
    assert all(augment_item(negative, 1.0, 6)["box"] is None for _ in range(5))


def test_draws_follow_torchs_seed_and_the_wrapper_reads_as_the_dataset():
    data = [_item((10 + i, 5, 30 + i, 40)) for i in range(4)]

    folder = type("Folder", (list,), {})(data)
    folder.items = ["levels live here"]
    ds = AugmentedGroundingDataset(folder, 0.5, 4)
    torch.manual_seed(7)
    first = [ds[i]["box"] for i in range(4)]
    torch.manual_seed(7)
    again = [ds[i]["box"] for i in range(4)]
    assert first == again and len(ds) == 4 and ds.items == ["levels live here"]
    with pytest.raises(ConfigError):
        AugmentedGroundingDataset(data, 1.5, 0)
    with pytest.raises(ConfigError):
        AugmentedGroundingDataset(data, 0.0, -2)


def test_training_batches_are_augmented_and_validation_batches_are_not(tiny_backbone, monkeypatch):
    from dearllava.models.grounding.adapter import GroundingAdapterConfig, add_grounding_adapter
    from dearllava.train import grounding as grounding_train

    seen = []
    original = grounding_train.GroundingCollate.__call__

    def recording(self, items):
        seen.append([it["query"] for it in items])
        return original(self, items)

    monkeypatch.setattr(grounding_train.GroundingCollate, "__call__", recording)
    add_grounding_adapter(tiny_backbone, GroundingAdapterConfig(vision_lora=False, position_code=False))
    train = [_item((10 + 4 * i, 5, 30 + 4 * i, 40)) for i in range(4)]
    val = [_item((20, 5, 40, 40))]
    config = grounding_train.GroundingTrainConfig(epochs=1, batch_size=2, lr=1e-3, mirror_probability=1.0,
                                                  max_shift_px=3)
    grounding_train.train_grounding(tiny_backbone, train, val, config, trainer_options={"cpu": True})
    queries = [q for batch in seen for q in batch]
    assert queries.count("the red box on the right") == 4  # every training sample, mirrored
    assert queries.count("the red box on the left") >= 1  # the held-out one, as it is
    with pytest.raises(ConfigError):
        grounding_train.GroundingTrainConfig(max_shift_px=-1)
