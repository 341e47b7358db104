"""The VLM planner module: forward contract, variants, adapters, save/load, frozen vision tower."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dearllava.models.vlm.backbone import LoraSpec
from dearllava.models.vlm.planner import PLANNING_ADAPTER, VLMPlanner, VLMPlannerConfig
from dearllava.planning import Plan


def _planner(**kw) -> VLMPlanner:
    torch.manual_seed(0)
    return VLMPlanner(VLMPlannerConfig(**kw)).eval()


def test_forward_contract(tiny_planner, make_batch):
    batch = make_batch(3)
    with torch.no_grad():
        out = tiny_planner(batch)
    assert out.keypoints.shape == (3, 5, 3) and out.keypoints.dtype == torch.float32
    assert out.trajectory.shape == (3, 51, 3)  # spline step 0.1 over 5 keypoints
    assert torch.allclose(out.trajectory[:, 0], torch.zeros(3, 3), atol=1e-6)  # starts at the robot
    assert torch.allclose(out.trajectory[:, -1], out.keypoints[:, -1], atol=1e-5)
    assert out.fear.shape == (3,) and bool(((out.fear > 0) & (out.fear < 1)).all())
    # batched = one by one (padding of the text encoding is masked)
    with torch.no_grad():
        single = tiny_planner({k: v[1:2] for k, v in batch.items()})
    assert torch.allclose(single.keypoints, out.keypoints[1:2], atol=1e-5)


def test_only_adapter_head_and_goal_are_trainable(tiny_planner):
    names = [n for n, p in tiny_planner.named_parameters() if p.requires_grad]
    assert names and all(
        (f".{PLANNING_ADAPTER}." in n and "language_model" in n) or n.startswith(("head.", "goal_encoder."))
        for n in names
    )
    counts = tiny_planner.parameter_counts()
    assert counts["trainable"] == sum(p.numel() for p in tiny_planner.parameters() if p.requires_grad)
    # q, k, v of 2 layers, r = 16, in and out width 128
    assert counts["lora"] == 2 * 3 * 16 * (128 + 128)


def test_variants_run_and_differ(make_batch):
    batch = make_batch(2, rgb=True)
    outs = {}
    for name, kw in {
        "text": {},
        "embedding": {"goal_encoding": "embedding"},
        "mean": {"pooling": "mean"},
        "rgb": {"modality": "rgb"},
    }.items():
        with torch.no_grad():
            outs[name] = _planner(**kw)(batch).keypoints
        assert torch.isfinite(outs[name]).all()
    for other in ("embedding", "mean", "rgb"):
        assert not torch.allclose(outs["text"], outs[other], atol=1e-4), other
    # the goal reaches the output in both encodings
    moved = {k: v.clone() for k, v in batch.items()}
    moved["goal"] = moved["goal"] + torch.tensor([3.0, -2.0, 0.0])
    for enc in ("text", "embedding"):
        p = _planner(goal_encoding=enc)
        with torch.no_grad():
            assert not torch.allclose(p(batch).keypoints, p(moved).keypoints, atol=1e-5), enc


def test_pooling_starts_on_goal_token(tiny_planner, make_batch):
    batch = make_batch(1)
    pixels, sizes, tok = tiny_planner.encode_inputs(batch)
    with torch.no_grad():
        h = tiny_planner.backbone.hidden_states(
            tok.input_ids,
            tok.attention_mask,
            pixels,
            sizes,
            tok.goal_mask,
            tiny_planner.goal_encoder(batch["goal"]),
        )
        w = torch.softmax(tiny_planner.head.pool.score(h).squeeze(-1), dim=-1)[0]
    # 0.5 on the blank sample it was set on; far above the uniform 1 / T on a real one
    assert 0.3 < float(w[tok.goal_mask[0]]) < 0.9 and 1.0 / tok.attention_mask.sum() < 0.01


def _saved_nontrivial_planner(directory, make_batch):
    """A planner whose adapter is non-trivial (LoRA B starts at zero), saved to ``directory``:
    ``(planner, batch, its output on the batch)``."""
    p = _planner(goal_encoding="embedding")
    with torch.no_grad():
        for n, q in p.named_parameters():
            if "lora_B" in n:
                q.normal_(std=0.05)
    batch = make_batch(2)
    with torch.no_grad():
        ref = p(batch)
    p.save_checkpoint(directory)
    return p, batch, ref


def test_save_load_round_trip_through_registry(tmp_path, make_batch):
    from dearllava.models.registry import load_planner, load_planner_module

    _, batch, ref = _saved_nontrivial_planner(tmp_path / "ckpt", make_batch)
    files = sorted(
        str(f.relative_to(tmp_path / "ckpt")) for f in (tmp_path / "ckpt").rglob("*") if f.is_file()
    )
    assert files == [
        "adapter/adapter_config.json",
        "adapter/adapter_model.safetensors",
        "config.json",
        "goal.safetensors",
        "head.safetensors",
    ]
    size = sum((tmp_path / "ckpt" / f).stat().st_size for f in files)
    assert size < 5e6  # only what was trained, no base weights

    module = load_planner_module(f"vlm:{tmp_path / 'ckpt'}")
    with torch.no_grad():
        again = module(batch)
    assert torch.equal(again.keypoints, ref.keypoints) and torch.equal(again.fear, ref.fear)

    planner = load_planner(f"vlm:{tmp_path / 'ckpt'}")
    plan = planner.plan(batch["depth"][:, 0].numpy(), batch["goal"].numpy())
    assert isinstance(plan, Plan) and plan.keypoints.shape == (2, 5, 3)
    np.testing.assert_allclose(plan.keypoints, ref.keypoints.numpy(), atol=1e-5)


def _train_two_steps(planner, make_batch) -> None:
    """Two AdamW steps on a loss that moves every trainable weight."""
    opt = torch.optim.AdamW([q for q in planner.parameters() if q.requires_grad], lr=1e-2)
    for seed in range(2):
        out = planner(make_batch(2, seed=seed))
        (out.trajectory.pow(2).mean() + out.fear.mean()).backward()
        opt.step()
        opt.zero_grad()


def test_vision_tower_stays_bit_identical_while_training(make_batch):
    p = _planner()
    p.train()
    before = p.backbone.vision_state()
    lora_before = {n: q.detach().clone() for n, q in p.named_parameters() if "lora_B" in n}
    _train_two_steps(p, make_batch)
    after = p.backbone.vision_state()
    assert all(torch.equal(before[k], after[k]) for k in before)
    assert any(not torch.equal(lora_before[n], q) for n, q in p.named_parameters() if "lora_B" in n)


def test_second_adapter_on_the_same_backbone_and_vision_adapters_off(make_batch):
    p = _planner()
    batch = make_batch(2)
    with torch.no_grad():
        ref = p(batch).keypoints
    bb = p.backbone
    # a grounding-style adapter that also touches the vision tower's projections
    bb.add_lora("grounding", LoraSpec(targets=("q", "v"), extra_regex=r".*vision_tower.*\.(q_proj|v_proj)"))
    assert bb.adapters == [PLANNING_ADAPTER, "grounding"] and bb.active == "grounding"
    with torch.no_grad():
        for n, q in bb.model.named_parameters():
            if ".grounding." in n and "lora_B" in n:
                q.normal_(std=0.5)
    vision_lora = [n for n, _ in bb.model.named_parameters() if "vision_tower" in n and ".grounding." in n]
    assert vision_lora  # it really sits on the vision tower
    with torch.no_grad():
        again = p(batch).keypoints  # forward switches back to planning
    assert bb.active == PLANNING_ADAPTER
    assert torch.allclose(again, ref, atol=1e-6)
    assert not any(q.requires_grad for n, q in bb.model.named_parameters() if ".grounding." in n)
    with pytest.raises(Exception, match="already exists"):
        bb.add_lora("grounding")


def test_gradient_checkpointing_trains(make_batch):
    p = _planner(gradient_checkpointing=True)
    p.train()
    out = p(make_batch(2))
    out.trajectory.pow(2).mean().backward()
    grads = [q.grad for n, q in p.named_parameters() if "lora_A" in n]
    assert grads and all(g is not None and torch.isfinite(g).all() for g in grads)


def test_quantization_without_bitsandbytes_is_a_clear_error():
    import importlib.util

    from dearllava.errors import ConfigError
    from dearllava.models.vlm.backbone import build_backbone

    if importlib.util.find_spec("bitsandbytes") is not None:
        pytest.skip("bitsandbytes is installed here")
    with pytest.raises(ConfigError, match="bitsandbytes"):
        build_backbone("tiny", quantization="4bit")


def test_planner_grid_applies_only_inside_its_own_passes(make_batch):
    p = _planner(grid=(1, 1))
    model, ip = p.backbone.model, p.backbone.processor.image_processor
    shared = model.config.image_grid_pinpoints
    assert shared == [[224, 224]] and ip.image_grid_pinpoints == [[224, 224]]  # the backbone's (2x2)
    one = p.token_counts(72, 128)
    two = _planner().token_counts(72, 128)
    assert one["image"] < two["image"]  # global view + 1 tile against + 2x2 tiles
    with torch.no_grad():
        out = p(make_batch(2))
    assert out.keypoints.shape == (2, 5, 3)
    # a grounding adapter on the same backbone still sees the backbone's own grid
    assert model.config.image_grid_pinpoints == shared and ip.image_grid_pinpoints == shared


def test_straight_residual_planner_starts_on_the_line_to_the_goal(make_batch):
    from dearllava.models.vlm.prompt import SHORT_TEMPLATE

    p = _planner(head_keypoints="straight_residual", head_goal_skip=True, template=SHORT_TEMPLATE)
    assert p.token_counts(72, 128)["text"] < _planner().token_counts(72, 128)["text"] - 50
    batch = make_batch(2)
    with torch.no_grad():
        kp = p(batch).keypoints
    frac = torch.linspace(0.2, 1.0, 5)
    assert torch.allclose(kp, frac[None, :, None] * batch["goal"][:, None, :], atol=1e-6)


def test_goal_first_prompt_puts_the_goal_before_the_image_and_plans(make_batch):
    from dearllava.models.vlm.prompt import PROMPT_TEMPLATES

    p = _planner(head_keypoints="straight_residual", head_goal_skip=True,
                 template=PROMPT_TEMPLATES["short_goal_first"])
    tok = p.prompts(make_batch(1)["goal"], 72, 128)
    image_id = p.backbone.model.config.image_token_id
    first_image = int((tok.input_ids[0] == image_id).nonzero()[0, 0])
    assert int(tok.goal_mask[0].nonzero()[0, 0]) < first_image  # <goal> precedes every image token
    assert p.token_counts(72, 128) == _planner(template=PROMPT_TEMPLATES["short"]).token_counts(72, 128)
    with torch.no_grad():
        out = p(make_batch(2))
    assert out.keypoints.shape == (2, 5, 3) and torch.isfinite(out.fear).all()


def test_lora_on_more_projections_starts_as_the_checkpoint_drives(tmp_path, make_batch):
    """``--init-from`` a q,k,v checkpoint into a planner with LoRA on every projection: the new
    modules start at zero (the plans are the checkpoint's); training then moves them."""
    from dearllava.errors import CheckpointError

    p, batch, ref = _saved_nontrivial_planner(tmp_path / "ckpt", make_batch)
    all_targets = ("q", "k", "v", "o", "gate", "up", "down")
    grown = _planner(goal_encoding="embedding", lora_targets=all_targets)
    names = grown.load_weights(tmp_path / "ckpt")
    assert len(names) == 2 * 4 and all(("o_proj" in n) or ("mlp" in n) for n in names)  # 2 layers x o,gate,up,down
    with torch.no_grad():
        again = grown(batch)
    assert torch.allclose(again.keypoints, ref.keypoints, atol=1e-6) and torch.allclose(again.fear, ref.fear)
    assert grown.parameter_counts()["lora"] > 2 * p.parameter_counts()["lora"]
    # a grown module that is not at zero would not start as the checkpoint: refused
    other = _planner(goal_encoding="embedding", lora_targets=all_targets)
    with torch.no_grad():
        for n, q in other.named_parameters():
            if "o_proj.lora_B" in n:
                q.fill_(0.1)
    with pytest.raises(CheckpointError, match="not zero"):
        other.load_weights(tmp_path / "ckpt")
    # the other way round (a checkpoint with modules this planner lacks) stays an error
    grown.save_checkpoint(tmp_path / "all")
    with pytest.raises(CheckpointError, match="not in the model.*--lora-targets q,k,v,o,gate,up,down"):
        _planner(goal_encoding="embedding").load_weights(tmp_path / "all")


def test_vision_lora_adapts_the_tower_for_planning_only(tmp_path, make_batch):
    """``vision_lora_targets``: the planning adapter's own LoRA inside the tower. Grown from a checkpoint
    without it, the planner drives as the checkpoint; training moves the tower's LoRA (the tower's base
    weights never), and another adapter on the same backbone still sees the base tower."""
    from dearllava.errors import ConfigError
    from dearllava.models.registry import load_planner_module

    _, batch, ref = _saved_nontrivial_planner(tmp_path / "ckpt", make_batch)
    tower = _planner(goal_encoding="embedding", vision_lora_targets=("q", "k", "v", "out", "fc1", "fc2"))
    names = tower.load_weights(tmp_path / "ckpt")
    assert names and all("vision_tower" in n for n in names)  # layer 0 of the 2-layer tower feeds the features
    assert tower.backbone.has_vision_lora(PLANNING_ADAPTER)
    with torch.no_grad():
        again = tower(batch)
    assert torch.allclose(again.keypoints, ref.keypoints, atol=1e-6)
    base = tower.backbone.vision_state()
    tower.train()
    _train_two_steps(tower, make_batch)
    moved = [n for n, q in tower.named_parameters() if "vision_tower" in n and "lora_B" in n and q.abs().max() > 0]
    assert moved  # the tower's LoRA learned
    after = tower.backbone.vision_state()
    assert all(torch.equal(base[k], after[k]) for k in base if "lora_" not in k)  # its base weights did not
    tower.eval()
    with torch.no_grad():
        trained = tower(batch).keypoints
    # the same checkpoint saved and reloaded plans the same (the tower LoRA is in the adapter's files)
    tower.save_checkpoint(tmp_path / "tower")
    with torch.no_grad():
        reloaded = load_planner_module(f"vlm:{tmp_path / 'tower'}")(batch).keypoints
    assert torch.allclose(reloaded, trained, atol=1e-5)
    assert not torch.allclose(trained, ref.keypoints, atol=1e-4)
    # into a planner built without the tower's LoRA (``--init-from`` without the flag): the error names it
    from dearllava.errors import CheckpointError

    with pytest.raises(CheckpointError, match="--vision-lora-targets q,k,v,out,fc1,fc2: give the same"):
        _planner(goal_encoding="embedding").load_weights(tmp_path / "tower")
    # a second adapter without tower LoRA sees the base tower: its features are the untouched ones
    bb = tower.backbone
    vt = bb.model.get_submodule(bb._vision_prefix)
    size = int(bb.model.config.vision_config.image_size)
    pixels = torch.randn(1, 3, size, size, generator=torch.Generator().manual_seed(3))

    def features():
        with torch.no_grad():
            return vt(pixel_values=pixels, output_hidden_states=True).hidden_states[1]  # layer 0's output

    with bb.peft.disable_adapter():
        base_features = features()
    bb.use(PLANNING_ADAPTER)
    assert not torch.allclose(features(), base_features, atol=1e-6)  # planning: its trained tower LoRA
    bb.add_lora("grounding", LoraSpec(targets=("q",)))
    bb.use("grounding")
    assert not bb.has_vision_lora("grounding")
    assert torch.equal(features(), base_features)  # grounding: the base tower, bit for bit
    with pytest.raises(ConfigError, match="vision_lora_targets"):
        VLMPlannerConfig(vision_lora_targets=("conv",))
