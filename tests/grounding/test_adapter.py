import numpy as np
import pytest
import torch

from dearllava.errors import CheckpointError, ConfigError, GroundingError
from dearllava.models.grounding.adapter import (
    GROUNDING_ADAPTER,
    GroundingAdapterConfig,
    add_grounding_adapter,
)
from dearllava.models.grounding.checkpoint import load_grounding_checkpoint, save_grounding_checkpoint
from dearllava.models.grounding.inference import Grounder
from dearllava.models.grounding.prompt import IGNORE_INDEX, encode_prompts, encode_training_batch
from dearllava.models.grounding.train import evaluate_loss
from dearllava.models.vlm.backbone import LoraSpec
from dearllava.train.grounding import GroundingTrainConfig, train_grounding


def _image(seed=0, box=(20, 10, 60, 40)):
    rng = np.random.default_rng(seed)
    rgb = (rng.random((60, 96, 3)) * 60 + 100).astype(np.uint8)
    x1, y1, x2, y2 = box
    rgb[y1:y2, x1:x2] = (200, 40, 40)
    return rgb


def _logits(bb, rgb):
    enc = bb.processor(images=[rgb], text=["USER: <image>\nred box ASSISTANT:"], return_tensors="pt")
    with torch.no_grad():
        return bb.model(**enc).logits.clone()


def _perturb(bb, adapter, scale=0.05):
    g = torch.Generator().manual_seed(1)
    with torch.no_grad():
        for n, p in bb.model.named_parameters():
            if f".{adapter}." in n:
                p.add_(torch.randn(p.shape, generator=g) * scale)


def test_labels_cover_only_the_answer(tiny_backbone):
    enc = encode_training_batch(tiny_backbone.processor, [_image(), _image(1)], ["red box", "injured person"],
                                [[0.2, 0.1, 0.6, 0.7], None])
    tok = tiny_backbone.processor.tokenizer
    for i, want in enumerate(["[0.20,0.10,0.60,0.70]</s>", "notfound</s>"]):
        lab = enc["labels"][i]
        ids = lab[lab != IGNORE_INDEX].tolist()
        assert "".join(tok.convert_ids_to_tokens(ids)) == want
        # everything before the answer (prompt, image tokens) and the padding is ignored
        assert (lab[: int(enc["attention_mask"][i].sum()) - len(ids)] == IGNORE_INDEX).all()


@pytest.mark.parametrize("order", ["image_first", "query_first"])
def test_labels_cover_only_the_answer_in_either_prompt_order(tiny_backbone, order):
    enc = encode_training_batch(tiny_backbone.processor, [_image()], ["red box"], [[0.2, 0.1, 0.6, 0.7]], order)
    lab = enc["labels"][0]
    tok = tiny_backbone.processor.tokenizer
    assert "".join(tok.convert_ids_to_tokens(lab[lab != IGNORE_INDEX].tolist())) == "[0.20,0.10,0.60,0.70]</s>"
    text = tok.decode(enc["input_ids"][0])
    query_before_image = text.index("red box") < text.index("<image>")
    assert query_before_image == (order == "query_first")


def test_only_the_query_first_order_lets_image_tokens_read_the_query(tiny_backbone):
    """In the causal language model an image token's hidden state can depend on the query only when
    the query comes first (the reason for ``prompt_order="query_first"``)."""
    bb = tiny_backbone
    image_id = bb.model.config.image_token_id

    def image_states(order, query):
        enc = encode_prompts(bb.processor, [_image()], [query], order)
        with torch.no_grad():
            out = bb.model(**enc, output_hidden_states=True)
        return out.hidden_states[-1][0][enc["input_ids"][0] == image_id]

    for order, depends in (("image_first", False), ("query_first", True)):
        a, b = image_states(order, "red box"), image_states(order, "the injured person")
        assert a.shape == b.shape and a.shape[0] > 100
        assert (not torch.allclose(a, b, atol=1e-5)) == depends, order
    with pytest.raises(ConfigError, match="prompt order must be one of image_first, query_first"):
        encode_prompts(bb.processor, [_image()], ["red box"], "query_last")


def test_switching_adapters_changes_outputs_and_restores_them_exactly(tiny_backbone):
    bb = tiny_backbone
    rgb = _image()
    bb.add_lora("planning", LoraSpec())
    _perturb(bb, "planning")
    planning_alone = _logits(bb, rgb)
    add_grounding_adapter(bb, GroundingAdapterConfig(train_projector=True))
    _perturb(bb, GROUNDING_ADAPTER)
    bb.use("planning")
    a = _logits(bb, rgb)
    bb.use(GROUNDING_ADAPTER)
    b = _logits(bb, rgb)
    bb.use("planning")
    c = _logits(bb, rgb)
    bb.use(GROUNDING_ADAPTER)
    d = _logits(bb, rgb)
    assert (a - b).abs().max() > 1e-3
    assert torch.equal(a, c) and torch.equal(b, d)  # bit-identical after switching back
    # adding (and changing) the grounding adapter with its projector copy leaves planning untouched
    assert torch.equal(a, planning_alone)


def test_empty_query_is_a_clear_error(tiny_backbone):
    add_grounding_adapter(tiny_backbone)
    with pytest.raises(GroundingError, match="empty"):
        Grounder(tiny_backbone).ground(_image(), "   ")


def test_generation_always_parses(tiny_backbone):
    add_grounding_adapter(tiny_backbone)
    ans = Grounder(tiny_backbone).ground(_image(), "red box")
    assert ans.status in ("found", "not_found", "malformed") and isinstance(ans.raw, str)


def test_checkpoint_roundtrip_and_missing_adapter(tiny_backbone, tiny_backbone_dir, tmp_path):
    from transformers import AutoProcessor, LlavaNextForConditionalGeneration

    from dearllava.models.vlm.backbone import VLMBackbone

    add_grounding_adapter(tiny_backbone)
    _perturb(tiny_backbone, GROUNDING_ADAPTER)
    before = _logits(tiny_backbone, _image())
    save_grounding_checkpoint(tiny_backbone, tmp_path / "ck")
    fresh = VLMBackbone(LlavaNextForConditionalGeneration.from_pretrained(tiny_backbone_dir).eval(),
                        AutoProcessor.from_pretrained(tiny_backbone_dir), "tiny")
    load_grounding_checkpoint(fresh, tmp_path / "ck")
    assert fresh.active == GROUNDING_ADAPTER
    assert torch.equal(_logits(fresh, _image()), before)
    with pytest.raises(CheckpointError, match="adapter 'grounding' missing"):
        load_grounding_checkpoint(fresh, tmp_path / "empty")


@pytest.mark.slow
def test_short_training_lowers_answer_token_loss(tiny_backbone):
    torch.manual_seed(0)
    add_grounding_adapter(tiny_backbone)
    items = []
    for k in range(6):
        x1, y1 = 8 + 10 * k, 5 + 4 * k
        box_px = (x1, y1, x1 + 24, y1 + 20)
        w, h = 96, 60
        items.append({"rgb": _image(k, box_px), "query": "red box",
                      "box": [box_px[0] / w, box_px[1] / h, box_px[2] / w, box_px[3] / h]})
    items.append({"rgb": _image(9, (0, 0, 0, 0)), "query": "injured person", "box": None})
    data = items
    before = evaluate_loss(tiny_backbone.model, tiny_backbone.processor, data)
    hist = train_grounding(tiny_backbone, data, None,
                           GroundingTrainConfig(epochs=4, batch_size=4, lr=2e-3, patience=4))
    after = evaluate_loss(tiny_backbone.model, tiny_backbone.processor, data)
    assert hist.steps == 8
    assert after < 0.7 * before, (before, after, hist.train_loss)


def test_same_backbone_by_name_alias_or_folder(tmp_path, monkeypatch):
    from dearllava.models.grounding.checkpoint import same_backbone
    from dearllava.models.vlm.tiny import tiny_asset_dir

    for name in ("a", "b"):
        (tmp_path / "bb" / name).mkdir(parents=True)
        (tmp_path / "bb" / name / "config.json").write_text("{}")
    monkeypatch.chdir(tmp_path)
    # A run saved from the repository root names its backbone by a relative path; a user who loads it
    # by the absolute path (or from a script elsewhere) means the same folder.
    assert same_backbone("bb/a", str(tmp_path / "bb" / "a"))
    assert same_backbone(str(tmp_path / "bb" / "a"), "bb/./a")
    assert not same_backbone("bb/a", "bb/b")
    assert not same_backbone("bb/missing", str(tmp_path / "bb" / "missing"))  # no folder: names decide
    if (tiny_asset_dir() / "config.json").is_file():
        assert same_backbone("tiny", str(tiny_asset_dir()))  # the alias and its asset folder
    assert not same_backbone("tiny", "llava-hf/llava-v1.6-vicuna-7b-hf")


def test_checkpoint_loads_into_the_same_backbone_named_by_its_folder(tiny_backbone, tiny_backbone_dir, tmp_path):
    from transformers import AutoProcessor, LlavaNextForConditionalGeneration

    from dearllava.models.vlm.backbone import VLMBackbone
    from dearllava.models.vlm.tiny import tiny_asset_dir

    add_grounding_adapter(tiny_backbone)
    save_grounding_checkpoint(tiny_backbone, tmp_path / "ck")  # trained on "tiny"

    def fresh(name):
        return VLMBackbone(LlavaNextForConditionalGeneration.from_pretrained(tiny_backbone_dir).eval(),
                           AutoProcessor.from_pretrained(tiny_backbone_dir), name)

    if tiny_backbone_dir.resolve() == tiny_asset_dir().resolve():  # "tiny" by its folder's absolute path
        load_grounding_checkpoint(fresh(str(tiny_backbone_dir)), tmp_path / "ck")
    other = tmp_path / "other-backbone"
    other.mkdir()
    (other / "config.json").write_text("{}")
    with pytest.raises(CheckpointError, match="trained on backbone 'tiny'"):
        load_grounding_checkpoint(fresh(str(other)), tmp_path / "ck")
