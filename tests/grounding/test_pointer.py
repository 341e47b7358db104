"""The training-only pointer probe: token layout of the packed sequence, targets, gradients, training."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from dearllava.models.grounding.adapter import GroundingAdapterConfig, add_grounding_adapter
from dearllava.models.grounding.pointer import PointerProbe, inside_box, pointer_layer, pointer_loss
from dearllava.models.grounding.position import packed_token_positions
from dearllava.models.grounding.prompt import encode_training_batch


def _rgb(h, w, seed=0):
    return (np.random.default_rng(seed).random((h, w, 3)) * 255).astype(np.uint8)


@pytest.mark.parametrize("hw", [(180, 320), (360, 640), (320, 180), (112, 112)])
def test_packed_positions_cover_every_image_token(tiny_backbone, hw):
    bb = tiny_backbone
    enc = bb.processor(images=[_rgb(*hw)], text=["USER: <image>\nx ASSISTANT:"], return_tensors="pt")
    n_tokens = int((enc["input_ids"][0] == bb.model.config.image_token_id).sum())
    xs, ys = packed_token_positions(hw, bb.model.config)
    assert len(xs) == len(ys) == n_tokens
    newline = torch.isnan(xs)
    assert torch.equal(newline, torch.isnan(ys)) and int(newline.sum()) > 0
    inside = ~newline
    for v in (xs[inside], ys[inside]):  # edge rows (or columns) straddle the image border
        assert float(v.min()) >= -0.1 and float(v.max()) <= 1.1 and float(v.max() - v.min()) > 0.8
    assert (xs[:64].reshape(8, 8)[0] == (torch.arange(8) + 0.5) / 8).all()  # global view first


def test_inside_box_and_layer_choice(tiny_backbone):
    xs, ys = torch.tensor([0.1, 0.5, 0.9]), torch.tensor([0.5, 0.5, 0.5])
    assert inside_box(xs, ys, [0.4, 0.0, 1.0, 1.0]).tolist() == [0.0, 1.0, 1.0]
    assert inside_box(xs, ys, None).tolist() == [0.0, 0.0, 0.0]
    assert pointer_layer(tiny_backbone.model.config) == 1  # the middle of 2 decoder layers
    with pytest.raises(Exception, match="pointer layer"):
        pointer_layer(tiny_backbone.model.config, 5)


def test_pointer_loss_trains_the_grounding_lora(tiny_backbone):
    bb = tiny_backbone
    add_grounding_adapter(bb, GroundingAdapterConfig(vision_lora=False, train_vision_positions=False))
    bb.use("grounding")
    enc = encode_training_batch(bb.processor, [_rgb(180, 320, 0), _rgb(180, 320, 1)], ["red box", "person"],
                                [[0.2, 0.1, 0.6, 0.7], None])
    labels = enc.pop("labels")
    out = bb.model(**enc, output_hidden_states=True)
    probe = PointerProbe(bb.model.config.text_config.hidden_size)
    loss = pointer_loss(probe, out.hidden_states[1], enc["input_ids"], labels, enc["image_sizes"],
                        [[0.2, 0.1, 0.6, 0.7], None], bb.model.config)
    assert torch.isfinite(loss) and float(loss.detach()) > 0
    loss.backward()
    lora = [p for n, p in bb.model.named_parameters() if ".grounding." in n and "lora_" in n and p.grad is not None]
    assert lora and any(float(p.grad.abs().sum()) > 0 for p in lora)
    assert probe.query.weight.grad is not None and float(probe.query.weight.grad.abs().sum()) > 0


def test_training_with_the_pointer_records_its_loss_and_keeps_no_probe(tiny_backbone):
    from dearllava.train.grounding import GroundingTrainConfig, train_grounding

    torch.manual_seed(0)  # LoRA and probe initialisation: the same run whatever ran before in this process
    bb = tiny_backbone
    add_grounding_adapter(bb, GroundingAdapterConfig(vision_lora=False, train_vision_positions=False))
    data = [{"rgb": _rgb(90, 160, i), "query": q, "box": b, "level": 1}
            for i, (q, b) in enumerate([("red box", [0.1, 0.2, 0.4, 0.8]), ("person", [0.5, 0.1, 0.9, 0.9]),
                                        ("chair", None), ("tree", [0.0, 0.0, 0.3, 0.5])])]
    hist = train_grounding(bb, data, None, GroundingTrainConfig(epochs=3, batch_size=2, lr=3e-3, pointer_weight=1.0))
    assert len(hist.pointer_loss) == 3 and hist.pointer_loss[-1] < hist.pointer_loss[0]
    assert not any("probe" in n or "pointer" in n for n, _ in bb.model.named_parameters())


def test_training_continues_from_a_checkpoint(tmp_path, tiny_backbone_dir):
    from dearllava.data.grounding import GroundingSample, GroundingSampleWriter
    from dearllava.train.grounding import GroundingTrainConfig, train_from_folders

    w = GroundingSampleWriter(tmp_path / "data")
    for i, (q, b) in enumerate([("red box", [0.1, 0.2, 0.4, 0.8]), ("person", [0.5, 0.1, 0.9, 0.9]),
                                ("chair", None)]):
        w.add(GroundingSample(w.add_image(_rgb(90, 160, i)), q, b, level=1, world="t:0"))
    w.finish({"seed": 0})
    adapter = GroundingAdapterConfig(vision_lora=False, train_vision_positions=False, position_code=True)
    cfg = GroundingTrainConfig(epochs=2, batch_size=3, lr=3e-3, pointer_weight=1.0)
    first = train_from_folders([tmp_path / "data"], None, tmp_path / "run1", str(tiny_backbone_dir), adapter, cfg)
    again = train_from_folders([tmp_path / "data"], None, tmp_path / "run2", str(tiny_backbone_dir),
                               GroundingAdapterConfig(), cfg, init_from=tmp_path / "run1")
    # it starts where the first run ended (not from a fresh adapter) and keeps the first run's options
    assert again["history"]["train_loss"][0] < first["history"]["train_loss"][0]
    saved = json.loads((tmp_path / "run2" / "best" / "config.json").read_text())
    assert saved["adapter"]["position_code"] is True and saved["adapter"]["vision_lora"] is False
    assert saved["init_from"] == str(tmp_path / "run1")
