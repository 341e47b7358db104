"""Where one training step of the VLM planner spends its time on the CPU (``torch.profiler``).

The shipped planning recipe's options (``tiny-sim-depth``, 1x1 grid, short prompt, LoRA on q,k,v and in
the tower) on one iPlanner folder, batch 16, imperative loss, AdamW. It prints the seconds per step and
the operators with the most CPU time, then times the Any-Res split of a depth batch as the planner
feeds it (one channel seen three times) against the same pixels as three separate channels.

    OMP_NUM_THREADS=1 python benchmarks/profile_vlm_step.py --data runs/cpu/data/indoor_3 [--steps 20]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch


def main() -> int:
    from torch.profiler import ProfilerActivity, profile
    from torch.utils.data import DataLoader

    from dearllava.data.dataset import DatasetConfig, PlannerDataset
    from dearllava.data.processor import depth_to_image
    from dearllava.losses import ImperativeLossConfig, imperative_loss
    from dearllava.models.vlm.inputs import AnyResSplitter
    from dearllava.models.vlm.planner import anyres_grid, grid_pinpoints
    from dearllava.train.factory import build_planner_model

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True, help="one iPlanner env folder")
    ap.add_argument("--steps", type=int, default=20, help="profiled steps (after 5 warm-up steps)")
    ap.add_argument("--rows", type=int, default=15, help="operators listed")
    args = ap.parse_args()

    torch.manual_seed(0)
    train = PlannerDataset([args.data], "train", DatasetConfig(seed=0, modality="depth"))
    bank = train.bank()
    model = build_planner_model("vlm", {
        "backbone": "tiny-sim-depth", "pooling": "attention", "goal_encoding": "embedding", "modality": "depth",
        "head_keypoints": "straight_residual", "head_goal_skip": True, "grid": (1, 1), "prompt": "short",
        "vision_lora_targets": "q,k,v,out,fc1,fc2"}, train)
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-3)
    loss_config = ImperativeLossConfig()
    batches = iter(DataLoader(train, batch_size=16, shuffle=True, drop_last=True,
                              generator=torch.Generator().manual_seed(0)))

    def step(batch) -> None:
        out = model(batch)
        terms = imperative_loss(out.trajectory, out.fear, batch["goal"], batch["odom"], bank, batch["map_index"],
                                loss_config)
        opt.zero_grad(set_to_none=True)
        terms.total.backward()
        opt.step()

    for _ in range(5):
        step(next(batches))
    todo = [next(batches) for _ in range(args.steps)]
    t0 = time.perf_counter()
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for batch in todo:
            step(batch)
    print(f"{(time.perf_counter() - t0) / args.steps * 1000:.0f} ms per step (profiled), batch 16")
    print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=args.rows))

    backbone = model.backbone
    depth = torch.stack([train[i]["depth"] for i in range(16)]).reshape(16, 1, *train[0]["depth"].shape[-2:])
    images = depth_to_image(depth, 10.0)
    with anyres_grid(backbone.model, backbone.processor, grid_pinpoints(backbone.model, backbone.processor, 1, 1)):
        splitter = AnyResSplitter(backbone.processor.image_processor)
        for name, x in (("one channel seen three times (the planner's)", images),
                        ("three separate channels", images.contiguous())):
            splitter(x)
            t = time.perf_counter()
            for _ in range(10):
                splitter(x)
            print(f"Any-Res split of 16 depth images, {name}: {(time.perf_counter() - t) * 100:.1f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
