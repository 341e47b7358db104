"""The GPU-scale training options, checked on the CPU with the tiny backbone: bf16 autocast through the
Trainer, bf16 weights, gradient checkpointing (same gradients as without), 4-bit bitsandbytes layers
(CPU backend; skipped where bitsandbytes is not installed) and the error when bitsandbytes is missing."""

from __future__ import annotations

import importlib.util

import pytest
import torch

from dearllava.errors import ConfigError
from dearllava.models.vlm.planner import VLMPlanner, VLMPlannerConfig

HAS_BNB = importlib.util.find_spec("bitsandbytes") is not None


def _planner(**kw) -> VLMPlanner:
    torch.manual_seed(0)
    kw = {"backbone": "tiny", "image_size": (72, 128), "goal_encoding": "embedding", "lora_dropout": 0.0} | kw
    return VLMPlanner(VLMPlannerConfig(**kw))


def _loss_and_grads(planner, batch):
    planner.train()
    planner.zero_grad(set_to_none=True)
    out = planner(batch)
    loss = out.trajectory.pow(2).mean() + out.fear.mean()
    loss.backward()
    return loss.item(), {n: p.grad.detach().clone() for n, p in planner.named_parameters() if p.grad is not None}


def _lora_b(planner) -> dict[str, torch.Tensor]:
    return {n: p.detach().clone() for n, p in planner.named_parameters() if "lora_B" in n}


@pytest.fixture
def fresh_accelerator_state():
    """accelerate keeps one process-wide state: a Trainer built earlier in this worker process with
    another mixed-precision setting would make this one refuse bf16. Reset it before and after."""
    from accelerate.state import AcceleratorState

    AcceleratorState._reset_state(reset_partial_state=True)
    yield
    AcceleratorState._reset_state(reset_partial_state=True)


def test_bf16_autocast_training_through_the_trainer(iplanner_env_factory, tmp_path, fresh_accelerator_state):
    from dearllava.data.dataset import DatasetConfig, PlannerDataset
    from dearllava.train.config import TrainConfig
    from dearllava.train.trainer import Trainer

    env = iplanner_env_factory("env_bf16", num_frames=8, image_size=(72, 128))
    data = DatasetConfig(val_fraction=0.25, seed=0)
    train, val = PlannerDataset([env], "train", data), PlannerDataset([env], "val", data)
    model = _planner()
    seen: list[torch.dtype] = []
    q_proj = next(m for n, m in model.backbone.model.named_modules() if n.endswith("layers.0.self_attn.q_proj.base_layer"))
    q_proj.register_forward_hook(lambda mod, inp, out: seen.append(out.dtype))
    before = _lora_b(model)
    cfg = TrainConfig(epochs=1, batch_size=2, lr=1e-3, num_workers=0, progress=False, cpu=True, seed=0,
                      mixed_precision="bf16", max_steps_per_epoch=2, max_val_steps=1)
    result = Trainer(model, train, val, tmp_path / "run", cfg).fit()
    assert torch.bfloat16 in seen  # the backbone really ran under bf16 autocast
    assert result.epochs_done == 1 and torch.isfinite(torch.tensor(result.best_val_loss))
    after = _lora_b(model)
    assert any(not torch.equal(before[k], after[k]) for k in before)  # the adapter learned
    assert all(p.dtype == torch.float32 for p in model.head.parameters())  # master weights stay float32


def test_bf16_weights_forward_and_backward(make_batch):
    p = _planner(dtype="bfloat16")
    assert next(p.backbone.model.parameters()).dtype == torch.bfloat16
    loss, grads = _loss_and_grads(p, make_batch(2))
    assert torch.isfinite(torch.tensor(loss))
    assert any("lora_B" in n for n in grads) and all(torch.isfinite(g.float()).all() for g in grads.values())
    assert p.head.pool.score.weight.dtype == torch.float32  # the head computes in float32


def test_gradient_checkpointing_gives_the_same_gradients(make_batch):
    batch = make_batch(2)
    plain, ckpt = _planner(), _planner(gradient_checkpointing=True)
    calls = []
    # hooks on a checkpointed layer stay outside the checkpoint; one inside it runs in the recomputation too
    q = next(m for n, m in ckpt.backbone.model.named_modules() if n.endswith("language_model.layers.0.self_attn.q_proj"))
    q.register_forward_hook(lambda *a: calls.append(1))
    loss_a, grads_a = _loss_and_grads(plain, batch)
    loss_b, grads_b = _loss_and_grads(ckpt, batch)
    assert len(calls) == 2  # forward, and the recomputation in backward
    assert loss_a == pytest.approx(loss_b, rel=1e-6)
    assert grads_a.keys() == grads_b.keys() and grads_a
    for n in grads_a:
        torch.testing.assert_close(grads_a[n], grads_b[n], rtol=1e-4, atol=1e-7)


@pytest.mark.skipif(not HAS_BNB, reason="bitsandbytes not installed (pip install 'dearllava[quant]')")
def test_4bit_base_trains_its_lora_on_cpu(make_batch):
    import bitsandbytes as bnb

    p = _planner(quantization="4bit")
    model = p.backbone.model
    four = [n for n, m in model.named_modules() if isinstance(m, bnb.nn.Linear4bit)]
    assert four and all("language_model" in n for n in four), four  # vision tower and projector stay unquantised
    assert len(four) == 2 * 7  # q, k, v, o, gate, up, down of 2 layers
    batch = make_batch(2)
    with torch.no_grad():  # an inference pass first (as the pooling initialisation does)
        p.eval()(batch)
    loss, grads = _loss_and_grads(p, batch)
    lora_b = {n: g for n, g in grads.items() if "lora_B" in n}
    assert torch.isfinite(torch.tensor(loss)) and len(lora_b) == 6  # q, k, v of 2 layers
    assert all(g.abs().sum() > 0 for g in lora_b.values()), "no gradient through the 4-bit base"
    opt = torch.optim.SGD([q for q in p.parameters() if q.requires_grad], lr=1e-2)
    before = _lora_b(p)
    opt.step()
    assert all(not torch.equal(before[k], v) for k, v in _lora_b(p).items())


def test_4bit_without_bitsandbytes_names_what_is_missing(monkeypatch):
    from dearllava.models.vlm import backbone

    real = importlib.util.find_spec
    monkeypatch.setattr(backbone.importlib.util, "find_spec",
                        lambda name, *a: None if name == "bitsandbytes" else real(name, *a))
    with pytest.raises(ConfigError, match=r"bitsandbytes.*pip install 'dearllava\[quant\]'"):
        backbone.build_backbone("tiny", quantization="4bit")
