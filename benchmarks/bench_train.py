"""PlannerNet training speed (samples/s) with the shared Trainer on a synthetic iPlanner folder.

Usage: python benchmarks/bench_train.py [--image-size 180 320] [--frames 16] [--batch-size 8]
                                        [--steps 4] [--epochs 2] [--cpu]
Writes a synthetic env folder (floor + wall + pillar cost map) to a temp dir, trains PlannerNet
(imperative loss, AdamW) for ``epochs`` epochs of ``steps`` steps, and prints the samples/s of
every epoch; the last epoch (warm: allocator, threads and data pipeline started) is the figure to
quote. Throughput counts forward + loss + backward + optimizer step + data loading.
"""

from __future__ import annotations

import argparse
import csv
import tempfile
import time
from pathlib import Path

import torch


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--image-size", nargs=2, type=int, default=[180, 320], metavar=("H", "W"))
    ap.add_argument("--frames", type=int, default=16)
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--steps", type=int, default=4, help="training steps per epoch")
    ap.add_argument("--epochs", type=int, default=2)
    ap.add_argument("--num-workers", type=int, default=0)
    ap.add_argument("--cpu", action="store_true", help="CPU even if a GPU is present")
    args = ap.parse_args()

    from dearllava.data.dataset import DatasetConfig, PlannerDataset
    from dearllava.data.synthetic import write_synthetic_env
    from dearllava.train.config import TrainConfig
    from dearllava.train.factory import build_planner_model
    from dearllava.train.trainer import Trainer

    torch.manual_seed(0)
    size = tuple(args.image_size)
    with tempfile.TemporaryDirectory() as tmp:
        env = write_synthetic_env(Path(tmp) / "env", num_frames=args.frames, image_size=size)
        cfg = DatasetConfig()
        train, val = PlannerDataset(env, "train", cfg), PlannerDataset(env, "val", cfg)
        model = build_planner_model("iplanner", {}, train)
        n_params = sum(p.numel() for p in model.parameters())
        tcfg = TrainConfig(epochs=args.epochs, batch_size=args.batch_size, max_steps_per_epoch=args.steps,
                           max_val_steps=1, num_workers=args.num_workers, progress=False, cpu=args.cpu)
        t0 = time.perf_counter()
        trainer = Trainer(model, train, val, Path(tmp) / "out", tcfg)
        trainer.fit()
        wall = time.perf_counter() - t0
        with open(Path(tmp) / "out" / "metrics.csv", newline="") as f:
            rows = list(csv.DictReader(f))
    print(f"PlannerNet {size[0]}x{size[1]}, {n_params / 1e6:.1f} M parameters, batch {args.batch_size}, "
          f"device {trainer.accelerator.device}, torch threads {torch.get_num_threads()}")
    for r in rows:
        print(f"epoch {r['epoch']}: {float(r['samples_per_s']):.2f} samples/s "
              f"({int(float(r['train_samples']))} samples in {float(r['epoch_time_s']):.2f} s)")
    print(f"training speed: {float(rows[-1]['samples_per_s']):.2f} samples/s (last epoch); total wall {wall:.1f} s")


if __name__ == "__main__":
    main()
