"""One checkpoint API (``from_pretrained`` / ``save_pretrained``, ``config.json["format_version"]``) for
PlannerNet, the VLM planner and the grounding adapter: round trips give bit-identical outputs, folders
from before the version key (the shipped checkpoints among them) load, newer versions are refused."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from dearllava.agent.checkpoints import DEFAULT_CHECKPOINT_ROOT
from dearllava.errors import CheckpointError
from dearllava.models.grounding.adapter import GROUNDING_ADAPTER, GroundingAdapter, grounding_backbone
from dearllava.models.grounding.checkpoint import load_grounding_checkpoint, read_grounding_config
from dearllava.models.plannernet import PlannerNet, PlannerNetConfig
from dearllava.models.pretrained import FORMAT_KEY
from dearllava.models.vlm.checkpoint import load_vlm_parts, read_vlm_config
from dearllava.models.vlm.planner import VLMPlanner, VLMPlannerConfig, load_vlm_planner

SMALL = (144, 256)


def _edit_config(directory, **changes) -> None:
    """Set (value) or drop (None) keys of ``directory/config.json``."""
    path = directory / "config.json"
    cfg = json.loads(path.read_text())
    for k, v in changes.items():
        if v is None:
            cfg.pop(k, None)
        else:
            cfg[k] = v
    path.write_text(json.dumps(cfg))


def _planner_batch(h=72, w=128):
    g = torch.Generator().manual_seed(0)
    return {"depth": torch.rand(2, 1, h, w, generator=g) * 9.5,
            "goal": torch.tensor([[3.0, 1.0, 0.0], [5.0, -2.0, 0.0]])}


def _plan(model, batch):
    with torch.no_grad():
        out = model(batch)
    return out.keypoints, out.fear


def _same(a, b) -> bool:
    return all(torch.equal(x, y) for x, y in zip(a, b, strict=True))


def _rgb(h=60, w=96):
    return (np.random.default_rng(0).random((h, w, 3)) * 255).astype(np.uint8)


def _logits(backbone, rgb):
    enc = backbone.processor(images=[rgb], text=["USER: <image>\nred box ASSISTANT:"], return_tensors="pt")
    with torch.no_grad():
        return backbone.model(**enc).logits.clone()


# ---------------------------------------------------------------------- PlannerNet
def test_plannernet_round_trip_old_folder_and_newer_version(tmp_path):
    torch.manual_seed(0)
    net = PlannerNet(PlannerNetConfig(image_size=SMALL, goal_channels=8)).eval()
    batch = _planner_batch(*SMALL)
    want = _plan(net, batch)
    assert net.save_pretrained(tmp_path / "ck") == tmp_path / "ck"
    assert json.loads((tmp_path / "ck" / "config.json").read_text())[FORMAT_KEY] == 1
    assert _same(_plan(PlannerNet.from_pretrained(tmp_path / "ck").eval(), batch), want)
    assert _same(_plan(PlannerNet.load_checkpoint(tmp_path / "ck").eval(), batch), want)  # the old name

    _edit_config(tmp_path / "ck", **{FORMAT_KEY: None})  # a folder from before the version key
    assert _same(_plan(PlannerNet.from_pretrained(tmp_path / "ck").eval(), batch), want)

    _edit_config(tmp_path / "ck", **{FORMAT_KEY: 2})
    with pytest.raises(CheckpointError, match=r"config.json: checkpoint format_version 2 is newer .*upgrade dearllava"):
        PlannerNet.from_pretrained(tmp_path / "ck")
    _edit_config(tmp_path / "ck", **{FORMAT_KEY: "1"})
    with pytest.raises(CheckpointError, match="format_version must be a positive integer, got '1'"):
        PlannerNet.from_pretrained(tmp_path / "ck")


def test_save_checkpoint_is_save_pretrained(tmp_path):
    net = PlannerNet(PlannerNetConfig(image_size=SMALL))
    net.save_checkpoint(tmp_path / "a")
    net.save_pretrained(tmp_path / "b")
    for name in ("config.json", "model.safetensors"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()


# ---------------------------------------------------------------------- VLM planner
def test_vlm_planner_round_trip_old_folders_and_newer_version(tiny_backbone, tmp_path, monkeypatch):
    torch.manual_seed(0)
    planner = VLMPlanner(VLMPlannerConfig(backbone="tiny"), backbone=tiny_backbone).eval()
    with torch.no_grad():  # a non-trivial adapter (LoRA B starts at zero)
        for n, p in planner.named_parameters():
            if "lora_B" in n:
                p.normal_(std=0.05)
    batch = _planner_batch()
    want = _plan(planner, batch)
    ck = planner.save_pretrained(tmp_path / "ck")
    cfg = json.loads((ck / "config.json").read_text())
    assert cfg[FORMAT_KEY] == 1 and "format" not in cfg
    assert _same(_plan(VLMPlanner.from_pretrained(ck), batch), want)

    # written before format_version: {"format": 1}, or no version at all
    _edit_config(ck, **{FORMAT_KEY: None, "format": 1})
    assert _same(_plan(load_vlm_planner(ck), batch), want)
    _edit_config(ck, format=None)
    assert _same(_plan(VLMPlanner.from_pretrained(ck), batch), want)

    # a newer folder is refused before any backbone is built
    from dearllava.models.vlm.backbone import VLMBackbone

    def no_backbone(*args, **kwargs):
        raise AssertionError("the backbone was built")

    monkeypatch.setattr(VLMBackbone, "from_name", no_backbone)
    for key in (FORMAT_KEY, "format"):
        _edit_config(ck, **{FORMAT_KEY: None, "format": None, key: 2})
        with pytest.raises(CheckpointError, match=rf"checkpoint {key} 2 is newer than this dearllava reads \(up to 1\)"):
            VLMPlanner.from_pretrained(ck)


# ---------------------------------------------------------------------- grounding adapter
def test_grounding_adapter_round_trip_old_folder_and_newer_version(tiny_backbone, tiny_backbone_dir, tmp_path):
    from transformers import AutoProcessor, LlavaNextForConditionalGeneration

    from dearllava.models.vlm.backbone import VLMBackbone

    def fresh():
        model = LlavaNextForConditionalGeneration.from_pretrained(tiny_backbone_dir).eval()
        return VLMBackbone(model, AutoProcessor.from_pretrained(tiny_backbone_dir), "tiny")

    torch.manual_seed(0)
    adapter = GroundingAdapter(tiny_backbone)
    g = torch.Generator().manual_seed(1)
    with torch.no_grad():
        for n, p in tiny_backbone.model.named_parameters():
            if f".{GROUNDING_ADAPTER}." in n:
                p.add_(torch.randn(p.shape, generator=g) * 0.05)
    want = _logits(tiny_backbone, _rgb())
    ck = adapter.save_pretrained(tmp_path / "ck", extra={"epoch": 3})
    cfg = json.loads((ck / "config.json").read_text())
    assert cfg["planner"] == "grounding" and cfg[FORMAT_KEY] == 1 and cfg["epoch"] == 3
    assert cfg["adapter"] == adapter.config.to_dict()

    loaded = GroundingAdapter.from_pretrained(ck, backbone=fresh())
    assert loaded.backbone.active == GROUNDING_ADAPTER and loaded.config == adapter.config
    assert loaded.info["epoch"] == 3
    assert torch.equal(_logits(loaded.backbone, _rgb()), want)

    _edit_config(ck, **{FORMAT_KEY: None})  # written before format_version
    assert torch.equal(_logits(GroundingAdapter.from_pretrained(ck, backbone=fresh()).backbone, _rgb()), want)

    _edit_config(ck, **{FORMAT_KEY: 7})
    other = fresh()
    with pytest.raises(CheckpointError, match="checkpoint format_version 7 is newer"):
        GroundingAdapter.from_pretrained(ck, backbone=other)
    with pytest.raises(CheckpointError, match="checkpoint format_version 7 is newer"):
        load_grounding_checkpoint(other, ck)  # the old loader checks it too
    assert other.adapters == []  # refused before anything was attached


# ---------------------------------------------------------------------- shipped checkpoints
def test_shipped_checkpoints_load_unchanged_through_new_and_old_api():
    """The shipped folders (written before format_version) give bit-identical outputs through
    ``from_pretrained`` and through the pieces the old loaders were made of."""
    planning, grounding = DEFAULT_CHECKPOINT_ROOT / "planning", DEFAULT_CHECKPOINT_ROOT / "grounding"

    cfg = read_vlm_config(planning)
    old = VLMPlanner(VLMPlannerConfig.from_dict(cfg["config"]), new_adapter=False)
    load_vlm_parts(old, planning, cfg)
    old.eval()
    batch = _planner_batch(180, 320)
    want = _plan(old, batch)
    assert _same(_plan(VLMPlanner.from_pretrained(planning), batch), want)
    assert _same(_plan(load_vlm_planner(planning), batch), want)

    bb = grounding_backbone(read_grounding_config(grounding)["backbone"])
    load_grounding_checkpoint(bb, grounding)
    rgb = _rgb(180, 320)
    adapter = GroundingAdapter.from_pretrained(grounding)
    assert adapter.backbone.name == bb.name and adapter.config.position_code
    assert torch.equal(_logits(adapter.backbone, rgb), _logits(bb, rgb))
