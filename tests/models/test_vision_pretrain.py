"""Vision-tower pretraining on simulator semantic labels: token geometry, labels, a real short run."""

from __future__ import annotations

import numpy as np
import pytest
import torch


@pytest.fixture(scope="module")
def tiny_config(tiny_backbone_dir):
    from transformers import AutoConfig

    return AutoConfig.from_pretrained(tiny_backbone_dir)


def test_token_centres_match_the_processor_layout(tiny_config):
    from dearllava.models.vlm.vision_pretrain import token_centres

    xs, ys = token_centres(tiny_config, (180, 320))
    assert xs.shape == ys.shape == (5, 64)  # global view + 2x2 tiles of 8x8 tokens
    # global view: the whole image squashed, row-major
    assert xs[0, 7] == pytest.approx(15 / 16) and ys[0, 7] == pytest.approx(1 / 16)
    assert ((xs[0] > 0) & (xs[0] < 1) & (ys[0] > 0) & (ys[0] < 1)).all()
    # tiles: a 16:9 image on a square canvas leaves the top and bottom rows on padding
    pad = (ys[1:] < 0) | (ys[1:] >= 1)
    assert 0.3 < pad.mean() < 0.5
    assert pad[0, :8].all() and not pad[2, :8].any()  # top-left tile's first row is padding
    assert xs[3, 0] == pytest.approx(1 / 32) and xs[3, 7] == pytest.approx(15 / 32)  # bottom-left tile (crops: global, then tiles row-major)


def test_token_labels_sample_the_map_and_skip_padding(tiny_config):
    from dearllava.models.vlm.vision_pretrain import IGNORE, token_centres, token_labels

    label = np.zeros((180, 320), np.uint8)
    label[:, 160:] = 7  # right half
    xs, ys = token_centres(tiny_config, (180, 320))
    lab = token_labels(label, xs, ys)
    assert (lab[0].reshape(8, 8)[:, :4] == 0).all() and (lab[0].reshape(8, 8)[:, 4:] == 7).all()
    assert set(np.unique(lab[1])) == {0, IGNORE} and set(np.unique(lab[2])) == {7, IGNORE}  # top-left, top-right tiles


def test_semantic_labels_split_people_by_pose():
    from dearllava.sim.generators import build_world
    from dearllava.sim.semantic_views import SEMANTIC_CLASSES, SEMANTIC_COLOURS, label_tables

    world = build_world("office:1")
    cls, col = label_tables(world)
    people = [e for e in world.entities if e.cls == "person"]
    assert people
    for e in people:
        name = SEMANTIC_CLASSES[cls[e.id]]
        want = "walking" if e.dynamic else e.attributes.get("pose", "standing")
        assert name == f"person_{want}"
        if "color" in e.attributes:
            assert SEMANTIC_COLOURS[col[e.id]] == e.attributes["color"]
    assert cls[0] == 0 and col[0] == 0


def test_mesh_colours_change_only_the_people_pixels_of_the_views():
    from dearllava.sim.semantic_views import SEMANTIC_CLASSES, SemanticViewSet

    flat = list(SemanticViewSet(["office:1"], 3, (90, 160), seed=4))
    detail_set = SemanticViewSet(["office:1"], 3, (90, 160), seed=4, mesh_colours=True)
    assert detail_set.describe()["mesh_colours"] is True
    people = [i for i, c in enumerate(SEMANTIC_CLASSES) if c.startswith("person")]
    changed_people = 0
    for a, b in zip(flat, detail_set, strict=True):
        np.testing.assert_array_equal(a.class_map, b.class_map)  # the same views, the same labels
        person = np.isin(a.class_map, people)
        np.testing.assert_array_equal(a.rgb[~person], b.rgb[~person])  # only people are drawn otherwise
        changed_people += int((a.rgb[person] != b.rgb[person]).any(axis=-1).sum())
    assert changed_people > 20  # heads, forearms and trousers


def test_pretrain_tiny_backbone_learns_and_saves_a_loadable_backbone(tmp_path, tiny_backbone_dir):
    from safetensors.torch import load_file

    from dearllava.models.vlm.backbone import VLMBackbone
    from dearllava.models.vlm.vision_pretrain import VisionPretrainConfig
    from dearllava.train.vision_pretrain import pretrain_tiny_backbone

    cfg = VisionPretrainConfig(max_seconds=120, max_steps=25, batch_size=8, log_every=0, val_fraction=0.25)
    rec = pretrain_tiny_backbone(["office:1"], tmp_path / "bb", backbone=str(tiny_backbone_dir), views_per_world=12,
                                 config=cfg, progress=False)
    first, last = rec["result"]["history"][0], rec["result"]["final"]
    assert rec["result"]["steps"] == 25
    assert last["val_loss"] < first["val_loss"]
    assert last["class_accuracy"] > first["class_accuracy"] + 0.2
    before = load_file(str(tiny_backbone_dir / "model.safetensors"))
    after = load_file(str(tmp_path / "bb" / "model.safetensors"))
    assert before.keys() == after.keys()
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    assert changed and all("vision_tower" in k for k in changed)  # projector and language model untouched
    bb = VLMBackbone.from_name(str(tmp_path / "bb"))
    assert (tmp_path / "bb" / "vision_pretrain.json").is_file() and bb.model.config.vision_feature_layer == -2


def test_shipped_tiny_sim_is_tiny_with_a_pretrained_vision_tower():
    import json

    from safetensors.torch import load_file

    from dearllava.models.vlm.backbone import is_tiny_backbone, resolve_backbone
    from dearllava.models.vlm.tiny import tiny_asset_dir, tiny_sim_asset_dir

    sim_dir = tiny_sim_asset_dir()
    assert resolve_backbone("tiny-sim") == str(sim_dir) and is_tiny_backbone("tiny-sim") and is_tiny_backbone(str(sim_dir))
    base, sim = load_file(str(tiny_asset_dir() / "model.safetensors")), load_file(str(sim_dir / "model.safetensors"))
    assert base.keys() == sim.keys()
    changed = {k for k in base if not torch.equal(base[k], sim[k])}
    assert changed and all("vision_tower" in k for k in changed)
    record = json.loads((sim_dir / "vision_pretrain.json").read_text())
    assert record["result"]["final"]["class_accuracy"] > 0.85 and record["result"]["final"]["colour_accuracy"] > 0.95


def test_shipped_tiny_sim_depth_is_tiny_sim_with_a_depth_taught_tower():
    """The backbone of the shipped adapters: only tiny-sim's vision tower changed, and it was taught
    both the RGB semantics and the depth labels (its record says so and how well)."""
    import json

    from safetensors.torch import load_file

    from dearllava.models.vlm.backbone import is_tiny_backbone, resolve_backbone
    from dearllava.models.vlm.tiny import tiny_sim_asset_dir, tiny_sim_depth_asset_dir

    depth_dir = tiny_sim_depth_asset_dir()
    assert resolve_backbone("tiny-sim-depth") == str(depth_dir) and is_tiny_backbone("tiny-sim-depth")
    sim, dep = load_file(str(tiny_sim_asset_dir() / "model.safetensors")), load_file(str(depth_dir / "model.safetensors"))
    assert sim.keys() == dep.keys()
    changed = {k for k in sim if not torch.equal(sim[k], dep[k])}
    assert changed and all("vision_tower" in k for k in changed)
    record = json.loads((depth_dir / "vision_pretrain.json").read_text())
    final = record["result"]["final"]
    assert record["base"] == "tiny-sim" and record["depth"]["grid"] == [1, 1] and record["depth"]["images"] > 1000
    assert final["surface_accuracy"] > 0.95 and final["depth_bin_accuracy"] > 0.9 and final["class_accuracy"] > 0.85


def test_a_missing_tiny_asset_names_the_command_that_rebuilds_it(monkeypatch, tmp_path):
    from dearllava.errors import CheckpointError
    from dearllava.models.vlm import backbone

    monkeypatch.setattr(backbone, "tiny_backbone_asset_dir", lambda name: tmp_path / name)
    with pytest.raises(CheckpointError, match="pretrain-tiny --backbone tiny-sim --depth-data"):
        backbone.resolve_backbone("tiny-sim-depth")
    with pytest.raises(CheckpointError, match="build-tiny"):
        backbone.resolve_backbone("tiny")


def test_pretraining_with_depth_learns_both_tasks(tmp_path, tiny_backbone_dir, iplanner_env_factory):
    from dearllava.models.vlm.vision_pretrain import VisionPretrainConfig
    from dearllava.train.vision_pretrain import pretrain_tiny_backbone

    env = iplanner_env_factory("env0", num_frames=12)
    cfg = VisionPretrainConfig(max_seconds=120, max_steps=30, batch_size=8, log_every=0, val_fraction=0.25)
    rec = pretrain_tiny_backbone(["office:1"], tmp_path / "bb", backbone=str(tiny_backbone_dir), views_per_world=8,
                                 config=cfg, progress=False, depth_data=[env], depth_grid=(1, 1))
    first, last = rec["result"]["history"][0], rec["result"]["final"]
    assert {"class_accuracy", "colour_accuracy", "surface_accuracy", "depth_bin_accuracy"} <= set(last)
    assert last["surface_accuracy"] > first["surface_accuracy"] + 0.2
    assert last["class_accuracy"] > first["class_accuracy"]
    assert rec["depth"]["grid"] == [1, 1] and rec["depth"]["label_classes"] == {"surface": 3, "depth_bin": 9}
    assert rec["depth"]["images"] == 11  # the training split of 12 frames (val fraction 0.1: one held out)


def test_class_weights_favour_rare_classes_and_skip_absent_ones():
    from dearllava.errors import ConfigError
    from dearllava.models.vlm.vision_pretrain import IGNORE, class_weights, per_class_hits

    labels = torch.tensor([[0] * 90 + [1] * 9 + [3] + [IGNORE] * 5])
    assert class_weights(labels, 4, "none") is None
    w = class_weights(labels, 4, "sqrt_inverse")
    share = torch.tensor([0.9, 0.09, 0.0, 0.01])
    want = torch.zeros(4)
    want[[0, 1, 3]] = share[[0, 1, 3]] ** -0.5
    want = want / want[[0, 1, 3]].mean()
    assert torch.allclose(w, want, atol=1e-5) and w[2] == 0 and w[3] > w[1] > w[0]
    with pytest.raises(ConfigError, match="class_weighting"):
        from dearllava.models.vlm.vision_pretrain import VisionPretrainConfig

        VisionPretrainConfig(class_weighting="focal")
    hits = per_class_hits(torch.tensor([0, 0, 1, 0]), torch.tensor([0, 1, 1, 1]), 3)
    assert hits.tolist() == [[1, 1], [1, 3], [0, 0]]


def test_weighted_pretraining_reports_the_mean_recall_per_class(tmp_path, tiny_backbone_dir):
    from dearllava.models.vlm.vision_pretrain import VisionPretrainConfig
    from dearllava.train.vision_pretrain import pretrain_tiny_backbone

    cfg = VisionPretrainConfig(max_seconds=120, max_steps=25, batch_size=8, log_every=0, val_fraction=0.25,
                               class_weighting="sqrt_inverse")
    rec = pretrain_tiny_backbone(["office:1"], tmp_path / "bb", backbone=str(tiny_backbone_dir), views_per_world=12,
                                 config=cfg, progress=False)
    first, last = rec["result"]["history"][0], rec["result"]["final"]
    assert rec["config"]["class_weighting"] == "sqrt_inverse"
    assert 0 <= first["class_mean_recall"] <= 1 and 0 <= last["colour_mean_recall"] <= 1
    # the mean recall counts every class once, so it sits below the accuracy that floor and wall carry
    assert last["class_mean_recall"] > first["class_mean_recall"]
    assert last["class_mean_recall"] < last["class_accuracy"]


def test_pretraining_on_a_finer_grid_trains_every_tile_and_keeps_the_backbones_grid(tmp_path, tiny_backbone_dir):
    """``--grid 3 3`` at 480 x 270: each view is split on nine tiles plus the global view (the backbone's own
    2 x 2 makes five crops); the tower still learns, and the saved processor keeps the backbone's pinpoints."""
    import json

    from dearllava.errors import ConfigError
    from dearllava.models.vlm.vision_pretrain import VisionPretrainConfig
    from dearllava.train.vision_pretrain import pretrain_tiny_backbone

    cfg = VisionPretrainConfig(max_seconds=120, max_steps=20, batch_size=8, log_every=0, val_fraction=0.25)
    rec = pretrain_tiny_backbone(["office:1"], tmp_path / "bb", backbone=str(tiny_backbone_dir), views_per_world=8,
                                 image_hw=(270, 480), config=cfg, progress=False, grid=(3, 3))
    assert rec["grid"] == [3, 3] and rec["crops_per_view"] == 10
    first, last = rec["result"]["history"][0], rec["result"]["final"]
    assert last["val_loss"] < first["val_loss"]
    saved = json.loads((tmp_path / "bb" / "processor_config.json").read_text())["image_processor"]
    original = json.loads((tiny_backbone_dir / "processor_config.json").read_text())["image_processor"]
    assert saved["image_grid_pinpoints"] == original["image_grid_pinpoints"] != [[336, 336]]
    with pytest.raises(ConfigError, match="grid"):
        pretrain_tiny_backbone(["office:1"], tmp_path / "bad", backbone=str(tiny_backbone_dir), views_per_world=2,
                               config=cfg, progress=False, grid=(0, 2))
