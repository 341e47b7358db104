"""``dearllava train --planner grounding`` on the shared trainer: resume, gradient accumulation, mixed
precision, cut validation and workers work as for the planners; options it cannot honour exit 2.

Tiny sample folders (a few 160x90 images written directly, no rendering) on the tiny backbone with
the cheap adapter options (no vision LoRA, no position code, plain cross-entropy, pointer probe on).
"""

from __future__ import annotations

import csv
import json
import shutil

import numpy as np
import pytest
import torch
from cli_helpers import cli

BOXES = [("red box", [0.1, 0.2, 0.4, 0.8]), ("person", [0.5, 0.1, 0.9, 0.9]), ("chair", None),
         ("tree", [0.0, 0.0, 0.3, 0.5])]


def _rgb(seed: int) -> np.ndarray:
    return (np.random.default_rng(seed).random((90, 160, 3)) * 255).astype(np.uint8)


@pytest.fixture(scope="module")
def samples(tmp_path_factory):
    from dearllava.data.grounding import GroundingSample, GroundingSampleWriter

    root = tmp_path_factory.mktemp("grounding-samples")
    for split, offset in (("train", 0), ("val", 10)):
        w = GroundingSampleWriter(root / split)
        for i, (q, b) in enumerate(BOXES):
            w.add(GroundingSample(w.add_image(_rgb(offset + i)), q, b, level=1 + i % 2, world="t:0"))
        w.finish({"seed": 0})
    return root


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def train(samples, out, *extra):
    return cli("train", "--planner", "grounding", "--data", samples / "train", "--val-data", samples / "val",
               "--out", out, "--backbone", "tiny", "--batch-size", "2", "--lr", "3e-3", "--no-vision-lora",
               "--no-position-code", "--coord-sigma", "0", "--pointer-weight", "1", "--num-workers", "0",
               "--eval-limit", "2", "--cpu", "--no-progress", *extra)


@pytest.fixture
def fresh_accelerator_state():
    """accelerate keeps one process-wide state: a Trainer built earlier in this process with another
    mixed-precision setting would make this one refuse bf16. Reset it before and after."""
    from accelerate.state import AcceleratorState

    AcceleratorState._reset_state(reset_partial_state=True)
    yield
    AcceleratorState._reset_state(reset_partial_state=True)


def rows(out):
    with open(out / "metrics.csv", newline="") as f:
        return list(csv.DictReader(f))


def state(out):
    return torch.load(out / "last" / "trainer_state.pt", weights_only=True)


def test_resume_continues_steps_and_rows_like_an_uninterrupted_run(samples, tmp_path):
    whole = tmp_path / "whole"
    train(samples, whole, "--epochs", "2").check()
    part = tmp_path / "part"
    train(samples, part, "--epochs", "1").check()
    assert [int(r["epoch"]) for r in rows(part)] == [1] and state(part)["optimizer_steps"] == 2
    run = train(samples, part, "--epochs", "2", "--resume").check()
    assert "2 epochs (epochs)" in run.out
    # the step count and the CSV continue (not restart) ...
    st = state(part)
    assert st["epoch"] == 2 and st["optimizer_steps"] == 4 and st["global_step"] == 4
    got, want = rows(part), rows(whole)
    assert [int(r["epoch"]) for r in got] == [1, 2]
    assert {"train_answer", "train_pointer", "val_answer"} <= set(got[0])
    # ... and give the numbers of the run that was never interrupted (weights, optimizer, probe, RNG)
    for key in ("lr", "train_answer", "train_pointer", "val_answer"):
        assert [float(r[key]) for r in got] == pytest.approx([float(r[key]) for r in want], rel=1e-5), key
    hist = json.loads((part / "last" / "config.json").read_text())["history"]
    assert hist["steps"] == 4 and len(hist["train_loss"]) == 2 and len(hist["pointer_loss"]) == 2
    assert (part / "last" / "pointer_probe.safetensors").is_file()
    assert not (part / "best" / "pointer_probe.safetensors").exists()


def test_grad_accum_halves_the_optimizer_steps_with_workers_bf16_and_cut_validation(samples, tmp_path,
                                                                                     fresh_accelerator_state):
    out = tmp_path / "accum"
    train(samples, out, "--epochs", "1", "--grad-accum", "2", "--num-workers", "1", "--mixed-precision", "bf16",
          "--max-val-steps", "1").check()
    st = state(out)
    assert st["global_step"] == 2 and st["optimizer_steps"] == 1  # 2 batches, one update
    (row,) = rows(out)
    assert np.isfinite(float(row["train_answer"])) and np.isfinite(float(row["val_answer"]))
    saved = json.loads((out / "last" / "train_config.json").read_text())
    assert saved["grad_accum_steps"] == 2 and saved["mixed_precision"] == "bf16" and saved["max_val_steps"] == 1
    assert saved["num_workers"] == 1


@pytest.mark.parametrize("extra", [["--hard-fraction", "0.5"], ["--modality", "rgb"], ["--max-depth", "5"],
                                   ["--select-every", "2"], ["--lr-schedule", "cosine", "--lr-patience", "2"],
                                   ["--resume", "--init-from", "x"]])
def test_options_grounding_cannot_honour_exit_2_with_one_line(samples, tmp_path, extra):
    out = tmp_path / "refused"
    if "--resume" in extra:  # a run to resume, so that --init-from clashes with it
        (out / "last").mkdir(parents=True)
        (out / "last" / "config.json").write_text("{}")
    run = train(samples, out, "--epochs", "1", *extra)
    assert run.rc == 2, run.out + run.err
    lines = [ln for ln in run.err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in run.err, run.err
    assert not (out / "metrics.csv").exists()


def test_every_train_option_is_honoured_or_refused_by_grounding():
    import argparse

    from dearllava.cli.grounding import GROUNDING_TRAIN_OPTIONS, NOT_FOR_GROUNDING
    from dearllava.cli.train import register

    parser = argparse.ArgumentParser()
    register(parser.add_subparsers(dest="command"))
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices["train"]
    dests = {a.dest for a in sub._actions if a.dest not in ("help",)}
    assert dests - GROUNDING_TRAIN_OPTIONS - set(NOT_FOR_GROUNDING) == set()
    assert not GROUNDING_TRAIN_OPTIONS & set(NOT_FOR_GROUNDING)
    defaults = {a.dest: a.default for a in sub._actions}
    assert all(defaults[k] == v for k, v in NOT_FOR_GROUNDING.items() if k in defaults)


def test_mirror_and_shift_augmentation_are_trained_with_and_saved_and_bad_values_exit_2(samples, tmp_path):
    out = tmp_path / "aug"
    run = train(samples, out, "--epochs", "1", "--mirror-augment", "0.5", "--shift-augment", "4").check()
    assert "mirror_probability=0.5" in run.out and "max_shift_px=4" in run.out
    saved = json.loads((out / "best" / "config.json").read_text())["train"]
    assert saved["mirror_probability"] == 0.5 and saved["max_shift_px"] == 4
    for extra in (["--mirror-augment", "1.5"], ["--shift-augment", "-1"]):
        bad = train(samples, tmp_path / "bad", "--epochs", "1", *extra)
        assert bad.rc == 2 and len(bad.err.strip().splitlines()) == 1 and "Traceback" not in bad.err, bad.err
    assert not (tmp_path / "bad" / "metrics.csv").exists()


def test_best_loads_with_the_grounding_loader_and_answers(samples, tmp_path):
    from dearllava.models.grounding.adapter import GroundingAdapter
    from dearllava.models.grounding.inference import Grounder

    out = tmp_path / "run"
    run = train(samples, out, "--epochs", "1").check()
    assert "held-out (2 samples)" in run.out
    best = out / "best"
    for name in ("config.json", "adapter_config.json", "adapter_model.safetensors", "metrics.json",
                 "selection.json"):
        assert (best / name).is_file(), name
    cfg = json.loads((best / "config.json").read_text())
    assert cfg["planner"] == "grounding" and cfg["epoch"] == 1 and cfg["history"]["best_epoch"] == 1
    metrics = json.loads((best / "metrics.json").read_text())
    assert metrics["heldout"] is not None and metrics["history"]["steps"] == 2
    adapter = GroundingAdapter.from_pretrained(best)
    answer = Grounder(adapter.backbone, adapter.name).ground(_rgb(3), "red box")
    assert answer.status in ("found", "not_found", "malformed") and answer.raw is not None
    ev = cli("grounding", "eval", "--checkpoint", best, "--data", samples / "val", "--limit", "2").check()
    assert ev.out.startswith("2 samples: grounding: acc@IoU>=0.5")
    beams = cli("grounding", "eval", "--checkpoint", best, "--data", samples / "val", "--limit", "2",
                "--num-beams", "3").check()
    assert beams.out.startswith("2 samples: grounding: acc@IoU>=0.5")
    bad = cli("grounding", "eval", "--checkpoint", best, "--data", samples / "val", "--num-beams", "0")
    assert bad.rc == 2 and "num_beams must be >= 1" in bad.err


def test_the_adapters_own_grid_is_saved_used_around_its_passes_and_kept_or_replaced_by_init_from(samples, tmp_path):
    from dearllava.models.grounding.pipeline import load_grounder

    out = tmp_path / "grid"
    train(samples, out, "--epochs", "1", "--grid", "1", "2").check()
    assert json.loads((out / "best" / "config.json").read_text())["adapter"]["grid"] == [1, 2]
    g = load_grounder(out / "best")
    model = g.backbone.model
    own = [list(p) for p in model.config.image_grid_pinpoints]
    assert g.grid == (1, 2) and own == [[224, 224]]  # the tiny backbone's 2 x 2 of 112 px tiles
    seen = []
    generate = model.generate

    def spy(**kw):  # the pinpoints and the image-token count while the adapter generates
        seen.append(([list(p) for p in model.config.image_grid_pinpoints], int(kw["input_ids"].shape[1])))
        return generate(**kw)

    model.generate = spy
    g.ground(_rgb(3), "red box")
    g.grid, g._pinpoints = None, None  # the same adapter on the backbone's own grid
    g.ground(_rgb(3), "red box")
    (pins, n_grid), (pins_own, n_own) = seen
    assert pins == [[112, 224]] and pins_own == own
    assert n_grid != n_own  # a 1 x 2 canvas packs another number of tokens than 2 x 2
    assert [list(p) for p in model.config.image_grid_pinpoints] == own  # restored after each call
    # --init-from keeps the checkpoint's grid, or takes a new one
    for extra, want in (((), [1, 2]), (("--grid", "2", "3"), [2, 3])):
        run = tmp_path / f"init{len(extra)}"
        train(samples, run, "--epochs", "1", "--init-from", out / "best", *extra).check()
        assert json.loads((run / "best" / "config.json").read_text())["adapter"]["grid"] == want


def test_the_prompt_order_is_saved_used_by_the_loaders_and_kept_or_replaced_by_init_from(samples, tmp_path):
    from dearllava.agent.checkpoints import DEFAULT_CHECKPOINT_ROOT, GROUNDING_DIR
    from dearllava.models.grounding.pipeline import load_grounder

    out = tmp_path / "qfirst"
    train(samples, out, "--epochs", "1", "--prompt-order", "query_first").check()
    assert json.loads((out / "best" / "config.json").read_text())["adapter"]["prompt_order"] == "query_first"
    g = load_grounder(out / "best")
    assert g.prompt_order == "query_first"
    seen = []
    model, tok = g.backbone.model, g.backbone.processor.tokenizer
    generate = model.generate

    def spy(**kw):  # the prompt the adapter answers
        seen.append(tok.decode(kw["input_ids"][0]))
        return generate(**kw)

    model.generate = spy
    g.ground(_rgb(3), "red box")
    prompt = seen[0]
    assert prompt.index("red box") < prompt.index("<image>") < prompt.lower().rindex("assistant")
    # a checkpoint written before the option (the shipped adapter's config without the key) reads as LLaVA's order
    older = tmp_path / "older"
    shutil.copytree(DEFAULT_CHECKPOINT_ROOT / GROUNDING_DIR, older)
    config = json.loads((older / "config.json").read_text())
    del config["adapter"]["prompt_order"]  # the shipped adapter has it (session 20 on)
    (older / "config.json").write_text(json.dumps(config))
    assert load_grounder(older).prompt_order == "image_first"
    # --init-from keeps the checkpoint's order, or takes a new one; a resume cannot switch it
    for extra, want in (((), "query_first"), (("--prompt-order", "image_first"), "image_first")):
        run = tmp_path / f"init{len(extra)}"
        train(samples, run, "--epochs", "1", "--init-from", out / "best", *extra).check()
        assert json.loads((run / "best" / "config.json").read_text())["adapter"]["prompt_order"] == want
    bad = train(samples, out, "--epochs", "2", "--resume", "--prompt-order", "image_first")
    assert bad.rc == 2 and "cannot switch it to 'image_first'" in bad.err
