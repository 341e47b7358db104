"""One-world fit check: can a planner fit the imperative loss on the training images of one world?

Trains a fresh planner for a wall-time budget on one iPlanner folder (its training split), then
scores a fixed set of 128 of those training samples with the trained network, the straight line to
the goal and, where available, the loss's per-sample optimum (:mod:`dearllava.losses.optimum`).
A planner that has learned its loss ends near the optimum; the issue that added this check found
the shipped recipe flattening near 4.0 against an optimum near 0.7.

    OMP_NUM_THREADS=1 python benchmarks/bench_fit.py --data runs/cpu/data/indoor_3 --seconds 600 \\
        --option head_keypoints=straight_residual --option head_goal_skip=true --out runs/fit/residual.json

``--planner iplanner`` checks PlannerNet the same way. Every ``--option KEY=VALUE`` is passed to the
planner's builder as the CLI would (``dearllava train --planner vlm --KEY VALUE``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch


def _parse_option(text: str):
    key, sep, value = text.partition("=")
    if not sep:
        raise SystemExit(f"--option needs KEY=VALUE, got {text!r}")
    low = value.lower()
    if low in ("true", "false"):
        return key, low == "true"
    for cast in (int, float):
        try:
            return key, cast(value)
        except ValueError:
            pass
    if "," in value and key in ("grid", "image_size"):
        return key, tuple(int(v) for v in value.split(","))
    return key, value


def _score(model, batch, bank, loss_config):
    from dearllava.losses import imperative_loss

    with torch.no_grad():
        out = model(batch)
        return imperative_loss(out.trajectory, out.fear, batch["goal"], batch["odom"], bank,
                               batch["map_index"], loss_config).as_dict()


def _unfreeze(model, parts) -> int:
    """Make the backbone's ``parts`` (``language_model``, ``projector``) trainable, LoRA layers aside;
    returns how many weights that adds."""
    from dearllava.models.vlm.backbone import language_model_prefix

    hf = model.backbone.model
    prefixes = [language_model_prefix(hf) + "." if p == "language_model" else "multi_modal_projector" for p in parts]
    n = 0
    for name, p in hf.named_parameters():
        if "lora_" not in name and any(pre in name for pre in prefixes):
            p.requires_grad_(True)
            n += p.numel()
    print(f"training {n} more backbone weights ({', '.join(parts)}) in full", flush=True)
    return n


def _held_out_sets(args, data_cfg, loss_config) -> list:
    """``(name, batch, bank, optimum total)`` of up to ``--score-samples`` fixed pairs of the ``--data``
    folder's validation split and of each ``--score-held-out`` folder's training split (other worlds: never trained
    on either)."""
    from torch.utils.data import DataLoader, Subset

    from dearllava.data.dataset import PlannerDataset

    sets = []
    for folder, split in [(args.data, "val")] + [(d, "train") for d in args.score_held_out]:
        name = f"{folder.name}/{split}"
        ds = PlannerDataset([folder], split, data_cfg)
        n = min(args.score_samples, len(ds))
        idx = torch.randperm(len(ds), generator=torch.Generator().manual_seed(123))[:n]
        batch = next(iter(DataLoader(Subset(ds, idx.tolist()), batch_size=n)))
        bank = ds.bank()
        sets.append((name, batch, bank, _optimum_total(batch, bank, loss_config)))
    return sets


def _optimum_total(batch, bank, loss_config) -> float:
    """Mean imperative loss of the per-sample optimum of ``batch`` (the fit check's denominator)."""
    from dearllava.losses.optimum import optimise_keypoints

    best = optimise_keypoints(batch["goal"].float(), batch["odom"].float(), bank, batch["map_index"], loss_config)
    return float(best.loss.mean())


def main(argv=None) -> int:
    from torch.utils.data import DataLoader

    from dearllava.data.dataset import DatasetConfig, PlannerDataset
    from dearllava.geometry.spline import spline_trajectory, straight_reference
    from dearllava.losses import ImperativeLossConfig, imperative_loss
    from dearllava.train.augment import mirror_inputs, mirror_mask, unmirror_output
    from dearllava.train.factory import build_planner_model

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True, help="one iPlanner env folder")
    ap.add_argument("--planner", default="vlm", help="vlm (default) or iplanner")
    ap.add_argument("--seconds", type=float, default=300.0, help="training wall time (300)")
    ap.add_argument("--steps", type=int, default=None,
                    help="stop after this many optimizer steps instead (compares variants of one speed fairly "
                         "on a machine whose other jobs change)")
    ap.add_argument("--batch-size", type=int, default=16)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--option", action="append", default=[], help="builder option KEY=VALUE (repeatable)")
    ap.add_argument("--distill", type=float, default=0.0,
                    help="weight of an extra Huber loss pulling the keypoints to the per-sample optimum (0: off)")
    ap.add_argument("--score-samples", type=int, default=128, help="fixed training samples scored at the end")
    ap.add_argument("--score-every", type=int, default=0,
                    help="also score the fixed samples every N optimizer steps (0: only at the end); the curve "
                         "shows where a variant is heading, not only where it stands after the budget")
    ap.add_argument("--score-held-out", type=Path, nargs="*", default=None, metavar="DIR",
                    help="also score frames the network never trains on, with --score-every too: the --data "
                         "folder's own validation split, then each DIR's frames (other worlds): fit against "
                         "generalisation")
    ap.add_argument("--unfreeze", action="append", default=[], choices=("language_model", "projector"),
                    help="also train this part of the backbone in full (repeatable; VLM only): how fast a backbone "
                         "whose weights were trained for the task would fit, which LoRA on a frozen one cannot show")
    ap.add_argument("--mirror", type=float, default=0.0, metavar="P",
                    help="mirror augmentation as `dearllava train --mirror-augment P` (dearllava.train.augment): each "
                         "training sample shown flipped left-right with probability P, its plan mirrored back (0: off)")
    ap.add_argument("--out", type=Path, default=None, help="write the figures as JSON here")
    args = ap.parse_args(argv)

    torch.manual_seed(args.seed)
    data_cfg = DatasetConfig(seed=0, modality="depth")
    train = PlannerDataset([args.data], "train", data_cfg)
    bank = train.bank()
    options = dict(_parse_option(o) for o in args.option)
    model = build_planner_model(args.planner, options, train)
    if args.unfreeze:
        if args.planner != "vlm":
            raise SystemExit("--unfreeze trains parts of the VLM backbone: use it with --planner vlm")
        _unfreeze(model, args.unfreeze)
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=args.lr, weight_decay=1e-3)
    loss_config = ImperativeLossConfig()
    loader = DataLoader(train, batch_size=args.batch_size, shuffle=True, num_workers=0, drop_last=True,
                        generator=torch.Generator().manual_seed(args.seed))

    labels = None
    if args.distill > 0:  # the trainer's own targets (dearllava.train.optimum_targets), uncached
        from dearllava.train.optimum_targets import WithOptimumTargets, optimum_targets

        t_label = time.perf_counter()
        labels = optimum_targets(train, loss_config, progress=False)
        print(f"labelled {len(train)} samples with the loss optimum in {time.perf_counter() - t_label:.1f} s")
        train = WithOptimumTargets(train, labels)
        loader = DataLoader(train, batch_size=args.batch_size, shuffle=True, num_workers=0, drop_last=True,
                            generator=torch.Generator().manual_seed(args.seed))
    idx = torch.randperm(len(train), generator=torch.Generator().manual_seed(123))[: args.score_samples]
    fixed = next(iter(DataLoader(torch.utils.data.Subset(train, idx.tolist()), batch_size=len(idx))))
    optimum_total = _optimum_total(fixed, bank, loss_config) if args.score_every > 0 else None
    scored_curve = []
    held_out = [] if args.score_held_out is None else _held_out_sets(args, data_cfg, loss_config)
    curve, steps, samples = [], 0, 0
    t0 = time.perf_counter()
    model.train()
    done = False
    while not done:
        for batch in loader:
            rows = mirror_mask(batch["goal"].shape[0], args.mirror)
            out = unmirror_output(model(mirror_inputs(batch, rows)), rows)
            terms = imperative_loss(out.trajectory, out.fear, batch["goal"], batch["odom"], bank,
                                    batch["map_index"], loss_config)
            total = terms.total
            if labels is not None:
                total = total + args.distill * torch.nn.functional.smooth_l1_loss(
                    out.keypoints, batch["optimum_keypoints"], reduction="none").sum((1, 2)).mean()
            opt.zero_grad(set_to_none=True)
            total.backward()
            opt.step()
            steps += 1
            samples += batch["goal"].shape[0]
            curve.append(float(terms.total.detach()))
            if steps % 50 == 0:
                print(f"step {steps}: loss (mean of last 50) {np.mean(curve[-50:]):.3f}, "
                      f"{samples / (time.perf_counter() - t0):.1f} samples/s", flush=True)
            if args.score_every > 0 and steps % args.score_every == 0:
                model.eval()
                total = _score(model, fixed, bank, loss_config)["total"]
                point = {"step": steps, "seconds": time.perf_counter() - t0, "total": total,
                         "learned_over_optimum": total / max(optimum_total, 1e-9)}
                for name, batch, hbank, opt_total in held_out:
                    point[f"held_out:{name}"] = _score(model, batch, hbank, loss_config)["total"] / max(opt_total, 1e-9)
                model.train()
                scored_curve.append(point)
                print(f"step {steps}: fixed samples {total:.3f} = {total / max(optimum_total, 1e-9):.2f}x the optimum"
                      + "".join(f"; {k} {v:.2f}x" for k, v in point.items() if k.startswith("held_out:")), flush=True)
            if (steps >= args.steps) if args.steps else (time.perf_counter() - t0 >= args.seconds):
                done = True
                break
    elapsed = time.perf_counter() - t0

    model.eval()
    learned = _score(model, fixed, bank, loss_config)
    K = 5
    line = straight_reference(fixed["goal"].float(), K + 1)[:, 1:]
    line = spline_trajectory(line)
    labels = imperative_loss(line, torch.zeros(len(idx)), fixed["goal"], fixed["odom"], bank,
                             fixed["map_index"], loss_config).fear_labels
    # The straight line with a perfect fear prediction (its own labels): only its path is judged.
    straight = imperative_loss(line, labels, fixed["goal"], fixed["odom"], bank, fixed["map_index"],
                               loss_config).as_dict()
    result = {
        "planner": args.planner, "options": options, "data": str(args.data), "seconds": elapsed,
        "steps": steps, "samples": samples, "samples_per_s": samples / elapsed,
        "train_loss_first50": float(np.mean(curve[:50])), "train_loss_last50": float(np.mean(curve[-50:])),
        "scored_learned": learned, "scored_straight": straight, "unfreeze": args.unfreeze, "lr": args.lr,
        "mirror": args.mirror,
    }
    if scored_curve:
        result["scored_curve"] = scored_curve
    for name, batch, hbank, opt_total in held_out:
        result[f"held_out:{name}"] = {"pairs": len(batch["goal"]), "optimum_total": opt_total,
                                      "learned_over_optimum": _score(model, batch, hbank, loss_config)["total"]
                                      / max(opt_total, 1e-9)}
    if args.out:  # written now and again below: the optimum is the slow part
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2))
    if optimum_total is None:
        optimum_total = _optimum_total(fixed, bank, loss_config)
    result["scored_optimum_total"] = optimum_total
    result["learned_over_optimum"] = learned["total"] / max(optimum_total, 1e-9)
    print(json.dumps(result, indent=2))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
