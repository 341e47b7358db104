"""The 7B path measured on one GPU with random weights of the exact architecture (no download).

Latency and memory do not depend on weight values, so ``llava-v1.6-vicuna-7b`` is built from its
configuration (:func:`dearllava.models.vlm.params.llava_v16_vicuna_7b_config`, the published
``llava-hf/llava-v1.6-vicuna-7b-hf`` sizes) with randomly initialised bf16 weights, directly on the
device. Then, in this order:

1. the ``planning`` LoRA + trajectory head (:class:`~dearllava.models.vlm.planner.VLMPlanner`, the
   paper's configuration: text goal, attention pooling, 2 x 2 grid) and the ``grounding`` adapter;
   their parameter counts are checked against ``dearllava model info`` (meta-device counts);
2. planning-step latency p50/p95 of ``Planner.plan`` (end to end: depth cleaning, Any-Res split,
   prompt, forward, spline) at 640 x 360 (1948 image tokens) for batch 1 and 8;
3. grounding latency: one greedy generation of a box answer (exactly ``--box-tokens`` new tokens:
   ``[0.12, 0.34, 0.56, 0.78]</s>`` is ~25 tokens for the Llama tokenizer, which splits digits);
4. adapter switch time (``VLMBackbone.use``, planning <-> grounding);
5. one training step (forward under bf16 autocast, a loss on the trajectory and mu, backward,
   AdamW step on the trainable parameters): peak memory and samples/s, without and with gradient
   checkpointing;
6. with bitsandbytes importable: the same base rebuilt with 4-bit NF4 layers (double quantisation,
   bf16 compute; vision tower, projector and lm_head unquantised, as ``--quantization 4bit``), and
   steps 2 and 5 again.

Text tokens come from a stand-in tokenizer (the package's tiny one; the Vicuna tokenizer cannot be
downloaded here): the prompt's text part is ~100 tokens either way, next to 1948 image tokens. The
training loss stands in for the imperative loss (same backward through the backbone; the cost-map
lookup it skips is milliseconds).

Writes ``gpu_7b.json`` and ``gpu_7b.md`` (a Markdown table) into ``--out``. Meant for one H100/H200
(under 8 minutes); ``--backbone tiny`` (``--smoke``: tiny, CPU, small sizes, 1-2 repeats) runs the
same code on the tiny backbone, which is what the test does.

Usage::

    python benchmarks/gpu_7b.py --out outputs/gpu_7b                 # the 7B on cuda
    python benchmarks/gpu_7b.py --smoke --out /tmp/gpu_7b_smoke      # the same code, tiny, CPU
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import importlib.util
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch

VICUNA_7B = "llava-v1.6-vicuna-7b"
TINY = "tiny"
#: Tokens of a box answer ``[0.12, 0.34, 0.56, 0.78]</s>`` with the Llama tokenizer (digits split).
LLAMA_BOX_TOKENS = 25
#: Planning calls of one ``paper``-suite evaluation (168 episodes, ~38 re-plans each, measured on the
#: CPU with the tiny planners); the projection below multiplies it by the per-sample latency.
PAPER_SUITE_PLANS = 6400


# ----------------------------------------------------------------------------------------- build
def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


@contextlib.contextmanager
def _default_dtype(dtype: torch.dtype):
    old = torch.get_default_dtype()
    torch.set_default_dtype(dtype)
    try:
        yield
    finally:
        torch.set_default_dtype(old)


def model_config_and_processor(backbone: str):
    """``(LlavaNextConfig, processor)`` for ``backbone`` without any download.

    ``tiny``: the shipped tiny backbone's config and processor. The 7B: its configuration built in
    code, the llava-v1.6 image processor (336 px tiles, its pinpoints) and the tiny tokenizer as a
    stand-in, with ``image_token_index`` set to that tokenizer's ``<image>`` id (inside the 32064 rows).
    """
    from transformers import AutoConfig, AutoProcessor

    from dearllava.models.vlm.backbone import resolve_backbone

    if backbone == TINY:
        path = resolve_backbone(TINY)
        return AutoConfig.from_pretrained(path), AutoProcessor.from_pretrained(path)
    if backbone != VICUNA_7B:
        raise SystemExit(f"--backbone must be {VICUNA_7B!r} or {TINY!r}, got {backbone!r}")
    from transformers import LlavaNextProcessor
    from transformers.models.llava_next.image_processing_pil_llava_next import LlavaNextImageProcessorPil

    from dearllava.models.vlm.params import LLAVA_V16_PINPOINTS, llava_v16_vicuna_7b_config
    from dearllava.models.vlm.tiny import IMAGE_TOKEN, build_tiny_tokenizer

    tokenizer = build_tiny_tokenizer()
    config = llava_v16_vicuna_7b_config()
    config.image_token_index = tokenizer.convert_tokens_to_ids(IMAGE_TOKEN)
    ip = LlavaNextImageProcessorPil(size={"shortest_edge": 336}, crop_size={"height": 336, "width": 336},
                                    image_grid_pinpoints=LLAVA_V16_PINPOINTS)
    processor = LlavaNextProcessor(image_processor=ip, tokenizer=tokenizer, patch_size=14,
                                   vision_feature_select_strategy="default", image_token=IMAGE_TOKEN,
                                   num_additional_image_tokens=1)
    return config, processor


def random_base(config, device: torch.device, dtype: torch.dtype):
    """``LlavaNextForConditionalGeneration(config)`` with random weights, created on ``device`` in ``dtype``."""
    from transformers import LlavaNextForConditionalGeneration

    torch.manual_seed(0)
    with torch.device(device), _default_dtype(dtype):
        model = LlavaNextForConditionalGeneration._from_config(config, dtype=dtype)
    return model.eval()


def quantize_4bit(model, compute_dtype: torch.dtype) -> int:
    """Replace the language model's ``nn.Linear`` layers (not ``lm_head``, not the vision tower or the
    projector) by bitsandbytes NF4 ``Linear4bit`` (double quantisation), as ``--quantization 4bit``
    loads them; returns how many were replaced."""
    import bitsandbytes as bnb

    from dearllava.models.vlm.backbone import keep_4bit_trainable_on_cpu, language_model_prefix

    prefix = language_model_prefix(model)
    lm = model.get_submodule(prefix)
    targets = [(n, m) for n, m in lm.named_modules() if isinstance(m, torch.nn.Linear)]
    for name, lin in targets:
        device = lin.weight.device
        q = bnb.nn.Linear4bit(lin.in_features, lin.out_features, bias=lin.bias is not None,  # no allocation:
                              compute_dtype=compute_dtype, compress_statistics=True, quant_type="nf4",
                              device="meta")  # the weight is replaced just below
        q.weight = bnb.nn.Params4bit(lin.weight.data.to("cpu" if device.type == "cpu" else device),
                                     requires_grad=False, quant_type="nf4", compress_statistics=True)
        if lin.bias is not None:
            q.bias = torch.nn.Parameter(lin.bias.data, requires_grad=False)
        q = q.to(device)  # quantises
        parent, _, child = name.rpartition(".")
        setattr(lm.get_submodule(parent) if parent else lm, child, q)
    keep_4bit_trainable_on_cpu(model)
    return len(targets)


def build_planner(backbone: str, device: torch.device, dtype: torch.dtype, four_bit: bool = False):
    """Random base (optionally 4-bit) + ``planning`` adapter and head + ``grounding`` adapter."""
    from dearllava.models.grounding.adapter import add_grounding_adapter
    from dearllava.models.vlm.backbone import VLMBackbone
    from dearllava.models.vlm.planner import VLMPlanner, VLMPlannerConfig

    config, processor = model_config_and_processor(backbone)
    model = random_base(config, device, dtype)
    replaced = quantize_4bit(model, dtype) if four_bit else 0
    bb = VLMBackbone(model, processor, backbone)
    cfg = VLMPlannerConfig(backbone=backbone, dtype=str(dtype).removeprefix("torch."),
                           quantization="4bit" if four_bit else None)
    torch.manual_seed(0)
    planner = VLMPlanner(cfg, backbone=bb)
    add_grounding_adapter(bb)
    bb.use("planning")
    bb.model.eval()
    return planner, replaced


# ------------------------------------------------------------------------------------- measures
def _percentiles(times: list[float]) -> dict:
    return {"p50_ms": 1e3 * float(np.percentile(times, 50)), "p95_ms": 1e3 * float(np.percentile(times, 95)),
            "n": len(times)}


def _inputs(b: int, h: int, w: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    depth = rng.uniform(0.5, 9.0, (b, h, w)).astype(np.float32)
    goal = np.stack([rng.uniform(1, 8, b), rng.uniform(-3, 3, b), np.zeros(b)], axis=1).astype(np.float32)
    return depth, goal


def plan_latency(planner, device, batches, h, w, repeats, warmup) -> dict:
    from dearllava.models.inference import ModulePlanner

    mp = ModulePlanner(planner, "vlm", device=device)
    out = {}
    for b in batches:
        depth, goal = _inputs(b, h, w)
        for _ in range(warmup):
            mp.plan(depth, goal)
        _sync(device)
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            mp.plan(depth, goal)
            _sync(device)
            times.append(time.perf_counter() - t)
        r = _percentiles(times)
        r["per_sample_ms"] = r["p50_ms"] / b
        out[f"batch_{b}"] = r
    return out


def grounding_latency(planner, device, h, w, box_tokens, repeats, warmup) -> dict:
    from dearllava.models.grounding.prompt import encode_prompts

    bb = planner.backbone
    rgb = (np.random.default_rng(0).random((h, w, 3)) * 255).astype(np.uint8)
    bb.use("grounding")
    tok = bb.processor.tokenizer
    times, prompt_tokens = [], 0
    for k in range(warmup + repeats):
        _sync(device)
        t = time.perf_counter()
        enc = {key: v.to(device) for key, v in encode_prompts(bb.processor, [rgb], ["injured person"]).items()}
        with torch.no_grad():
            out = bb.model.generate(**enc, max_new_tokens=box_tokens, min_new_tokens=box_tokens, do_sample=False,
                                    num_beams=1, pad_token_id=tok.pad_token_id, eos_token_id=tok.eos_token_id)
        _sync(device)
        if k >= warmup:
            times.append(time.perf_counter() - t)
        prompt_tokens = int(enc["input_ids"].shape[1])
        new_tokens = int(out.shape[1] - enc["input_ids"].shape[1])
    bb.use("planning")
    r = _percentiles(times)
    r.update(prompt_tokens=prompt_tokens, new_tokens=new_tokens)
    return r


def switch_time(planner, device, repeats) -> dict:
    bb = planner.backbone
    times = []
    for k in range(2 * repeats):
        _sync(device)
        t = time.perf_counter()
        bb.use("grounding" if k % 2 == 0 else "planning")
        _sync(device)
        times.append(time.perf_counter() - t)
    bb.use("planning")
    return _percentiles(times)


def _set_checkpointing(planner, on: bool) -> None:
    model = planner.backbone.model
    if on:
        planner.backbone.enable_gradient_checkpointing()
    elif hasattr(model, "activation_checkpointing_disable"):
        model.activation_checkpointing_disable()
    else:
        model.gradient_checkpointing_disable()


def train_step(planner, device, dtype, batch_size, h, w, steps, checkpointing) -> dict:
    """Peak memory and samples/s of ``steps`` training steps (after one warm-up step)."""
    _set_checkpointing(planner, checkpointing)
    params = [p for p in planner.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=1e-5)
    depth, goal = _inputs(batch_size, h, w, seed=1)
    batch = {"depth": torch.from_numpy(depth)[:, None].to(device), "goal": torch.from_numpy(goal).to(device)}
    planner.train()
    autocast = torch.autocast(device_type=device.type, dtype=dtype) if dtype != torch.float32 else contextlib.nullcontext()

    def step():
        opt.zero_grad(set_to_none=True)
        with autocast:
            out = planner(batch)
        loss = out.trajectory.float().pow(2).mean() + out.fear.float().mean()
        loss.backward()
        opt.step()
        return loss.item()

    try:
        step()  # warm-up (optimizer state allocated)
        _sync(device)
        if device.type == "cuda":
            torch.cuda.reset_peak_memory_stats(device)
        t = time.perf_counter()
        for _ in range(steps):
            loss = step()
        _sync(device)
        dt = time.perf_counter() - t
        res = {"batch": batch_size, "steps": steps, "samples_per_s": batch_size * steps / dt,
               "step_s": dt / steps, "loss_finite": bool(np.isfinite(loss))}
        if device.type == "cuda":
            res["peak_mem_gib"] = torch.cuda.max_memory_allocated(device) / 2**30
    except torch.OutOfMemoryError as exc:
        res = {"batch": batch_size, "error": f"out of memory: {str(exc).splitlines()[0]}"}
    finally:
        opt.zero_grad(set_to_none=True)
        planner.eval()
        _set_checkpointing(planner, False)
        gc.collect()
        if device.type == "cuda":
            torch.cuda.empty_cache()
    return res


def check_counts(planner, backbone: str) -> dict:
    """Trainable parts of the built planner against ``dearllava model info``'s meta-device counts."""
    from dearllava.models.vlm.params import planner_parameter_counts

    got = planner.parameter_counts()
    want = planner_parameter_counts(backbone).to_dict()
    keys = ("lora", "head") + (("backbone",) if backbone == VICUNA_7B else ())
    return {"built": {k: got[k] for k in keys}, "model_info": {k: want[k] for k in keys},
            "match": all(got[k] == want[k] for k in keys)}


# ----------------------------------------------------------------------------------------- main
def run(args) -> dict:
    device = torch.device(args.device)
    dtype = {"bfloat16": torch.bfloat16, "float32": torch.float32}[args.dtype]
    h, w = args.height, args.width
    res: dict = {
        "backbone": args.backbone, "device": str(device), "dtype": args.dtype, "image": [h, w],
        "torch": torch.__version__, "python": platform.python_version(),
        "card": torch.cuda.get_device_name(device) if device.type == "cuda" else platform.processor() or "cpu",
        "weights": "random (latency and memory do not depend on weight values)",
    }
    t0 = time.perf_counter()
    planner, _ = build_planner(args.backbone, device, dtype)
    res["build_s"] = time.perf_counter() - t0
    res["tokens"] = planner.token_counts(h, w)
    res["counts"] = check_counts(planner, args.backbone)
    box = args.box_tokens or (LLAMA_BOX_TOKENS if args.backbone == VICUNA_7B else
                              len(planner.backbone.processor.tokenizer("[0.12, 0.34, 0.56, 0.78]")["input_ids"]))
    bf16 = res["bf16"] = {}
    bf16["plan"] = plan_latency(planner, device, args.batches, h, w, args.repeats, args.warmup)
    bf16["ground"] = grounding_latency(planner, device, h, w, box, max(2, args.repeats // 4), 1)
    bf16["switch"] = switch_time(planner, device, args.repeats)
    bf16["train"] = {f"checkpointing_{on}": train_step(planner, device, dtype, args.train_batch, h, w,
                                                        args.train_steps, on) for on in (False, True)}
    if device.type == "cuda":
        bf16["weights_gib"] = sum(p.numel() * p.element_size() for p in planner.parameters()) / 2**30
    del planner
    gc.collect()
    if device.type == "cuda":
        torch.cuda.empty_cache()

    if args.skip_4bit:
        res["4bit"] = {"skipped": "--skip-4bit"}
    elif importlib.util.find_spec("bitsandbytes") is None:
        res["4bit"] = {"skipped": "bitsandbytes is not installed (pip install 'dearllava[quant]')"}
    else:
        q = res["4bit"] = {}
        t0 = time.perf_counter()
        planner, q["linear4bit_layers"] = build_planner(args.backbone, device, dtype, four_bit=True)
        q["build_s"] = time.perf_counter() - t0
        if device.type == "cuda":
            q["weights_gib"] = torch.cuda.memory_allocated(device) / 2**30
        q["plan"] = plan_latency(planner, device, args.batches, h, w, args.repeats, args.warmup)
        q["train"] = {f"checkpointing_{on}": train_step(planner, device, dtype, args.train_batch, h, w,
                                                         args.train_steps, on) for on in (False, True)}
        del planner
    big = max(args.batches)
    per = res["bf16"]["plan"][f"batch_{big}"]["per_sample_ms"]
    res["paper_suite_projection"] = {
        "plans": PAPER_SUITE_PLANS, "batch": big, "planning_s": PAPER_SUITE_PLANS * per / 1e3,
        "note": f"planning time only ({PAPER_SUITE_PLANS} plans x p50 per sample at batch {big}, "
                "`dearllava eval --batch-episodes`); rendering and the simulation come on top (CPU)",
    }
    return res


def markdown(res: dict) -> str:
    title = (f"# `benchmarks/gpu_7b.py`: {res['backbone']} on {res['card']} ({res['device']}, {res['dtype']}, "
             f"random weights, torch {res['torch']})")
    counts = (f"Input {res['image'][1]} x {res['image'][0]}: {res['tokens']['image']} image + "
              f"{res['tokens']['text']} text tokens. Parameter counts vs `dearllava model info`: "
              f"{'match' if res['counts']['match'] else 'MISMATCH'} ({res['counts']['built']}).")
    lines = [title, "", counts, "", "| measure | bf16 | 4-bit |", "|---|---|---|"]
    q = res["4bit"]

    def cell(d, *keys, fmt="{:.1f}"):
        for k in keys:
            if not isinstance(d, dict) or k not in d:
                return "-"
            d = d[k]
        return fmt.format(d) if isinstance(d, (int, float)) else str(d)

    for b in [k for k in res["bf16"]["plan"]]:
        n = b.split("_")[1]
        for p in ("p50_ms", "p95_ms"):
            lines.append(f"| planning step, batch {n}, {p.replace('_', ' ')} | {cell(res['bf16'], 'plan', b, p)} | "
                         f"{cell(q, 'plan', b, p)} |")
        lines.append(f"| planning step, batch {n}, ms / sample | {cell(res['bf16'], 'plan', b, 'per_sample_ms')} | "
                     f"{cell(q, 'plan', b, 'per_sample_ms')} |")
    g = res["bf16"]["ground"]
    lines.append(f"| grounding, box answer ({g['new_tokens']} new tokens, {g['prompt_tokens']}-token prompt), "
                 f"p50 / p95 ms | {g['p50_ms']:.1f} / {g['p95_ms']:.1f} | - |")
    s = res["bf16"]["switch"]
    lines.append(f"| adapter switch planning <-> grounding, p50 / p95 ms | {s['p50_ms']:.2f} / {s['p95_ms']:.2f} | - |")
    for on in (False, True):
        k = f"checkpointing_{on}"
        t = res["bf16"]["train"][k]
        what = f"training step, batch {t['batch']}, gradient checkpointing {'on' if on else 'off'}"
        if "error" in t:
            lines.append(f"| {what} | {t['error']} | {cell(q, 'train', k, 'error', fmt='{}')} |")
            continue
        lines.append(f"| {what}: samples/s | {cell(t, 'samples_per_s', fmt='{:.2f}')} | "
                     f"{cell(q, 'train', k, 'samples_per_s', fmt='{:.2f}')} |")
        lines.append(f"| {what}: peak memory GiB | {cell(t, 'peak_mem_gib', fmt='{:.1f}')} | "
                     f"{cell(q, 'train', k, 'peak_mem_gib', fmt='{:.1f}')} |")
    if "skipped" in q:
        lines += ["", f"4-bit: skipped ({q['skipped']})."]
    p = res["paper_suite_projection"]
    projection = (f"Projected `paper`-suite planning time (168 episodes, {p['plans']} plans, batch {p['batch']}): "
                  f"{p['planning_s']:.0f} s; {p['note']}.")
    lines += ["", projection, f"Whole benchmark: {res['total_s']:.0f} s."]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    t_start = time.perf_counter()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backbone", default=VICUNA_7B, help=f"{VICUNA_7B} (default) or {TINY}")
    ap.add_argument("--smoke", action="store_true", help="tiny backbone on the CPU, small sizes, 2 repeats")
    ap.add_argument("--device", default=None, help="default: cuda if available, else cpu")
    ap.add_argument("--dtype", default="bfloat16", choices=("bfloat16", "float32"))
    ap.add_argument("--height", type=int, default=360)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 8])
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--box-tokens", type=int, default=None,
                    help=f"new tokens of the grounding answer (default {LLAMA_BOX_TOKENS} for the 7B)")
    ap.add_argument("--train-batch", type=int, default=3, help="samples per training step (paper: 3 per GPU)")
    ap.add_argument("--train-steps", type=int, default=3)
    ap.add_argument("--skip-4bit", action="store_true")
    ap.add_argument("--out", type=Path, required=True, help="folder for gpu_7b.json and gpu_7b.md")
    args = ap.parse_args(argv)
    if args.smoke:
        args.backbone = TINY
        args.device = args.device or "cpu"
        args.height, args.width = 90, 160
        args.batches, args.repeats, args.warmup = [1, 3], 2, 1
        args.train_batch, args.train_steps = 2, 1
    args.device = args.device or ("cuda" if torch.cuda.is_available() else "cpu")
    res = run(args)
    res["total_s"] = time.perf_counter() - t_start
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "gpu_7b.json").write_text(json.dumps(res, indent=1) + "\n", encoding="utf-8")
    md = markdown(res)
    (args.out / "gpu_7b.md").write_text(md, encoding="utf-8")
    print(md)
    return 0 if res["counts"]["match"] else 1


if __name__ == "__main__":
    sys.exit(main())
