"""Does a backbone's frozen vision tower tell the simulator's classes apart, token by token?

A linear probe (class-balanced cross-entropy, weights ``1 / sqrt(share)``) is fitted on the tower's
features of RGB views of training worlds, then scored per class on views of worlds never trained on
(recall of each class, and what its tokens are taken for). The features are those the projector
reads (``vision_feature_layer``), in the processor's own crop layout; with ``--adapter`` the grounding
adapter's vision LoRA is on, as when the adapter grounds.

    OMP_NUM_THREADS=1 python scripts/tower_probe.py --backbone tiny-sim-depth \\
        [--adapter src/dearllava/assets/checkpoints/grounding] [--mesh-colours] [--size 640 360 --grid 4 4] \\
        --out docs/results/grounding/tower_probe.json

``--size`` renders larger views and ``--grid`` splits them on more tiles (the tower's tile and patch stay the
backbone's), so a person covers more tokens: the "more pixels per person" lever. About 2 minutes on one thread
at 320 x 180 (rendering most of it); about four times that at 640 x 360.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch

TRAIN_WORLDS = ("office:1", "office:2", "office:3", "office:4", "campus:1", "indoor:1")
HELD_OUT_WORLDS = ("office:970", "office:971", "campus:970", "indoor:970")


def token_features(model, processor, worlds, views_per_world: int, seed: int, mesh_colours: bool = False,
                   image_hw: tuple[int, int] = (180, 320)):
    """Features ``[tokens, d]``, class labels ``[tokens]`` (-100 on canvas padding) and whether each token
    is a grid tile's (not the global view's) ``[tokens]``, of views rendered at ``image_hw`` (H, W)."""
    from dearllava.models.vlm.vision_pretrain import _features, _tower, token_centres, token_labels
    from dearllava.sim.semantic_views import SemanticViewSet

    views = SemanticViewSet(list(worlds), views_per_world, image_hw, seed, mesh_colours=mesh_colours)
    xs, ys = token_centres(model.config, image_hw)
    tile = torch.zeros(xs.shape, dtype=torch.bool)
    tile[1:] = True  # crop 0 is the global view
    tower = _tower(model)
    feats, labels, tiles = [], [], []
    for v in views:
        pv = processor.image_processor(images=[v.rgb], return_tensors="pt")["pixel_values"]
        with torch.no_grad():
            f = _features(model, tower, pv)
        feats.append(f.reshape(-1, f.shape[-1]))
        labels.append(torch.from_numpy(token_labels(v.class_map, xs, ys)).reshape(-1))
        tiles.append(tile.reshape(-1))
    return torch.cat(feats), torch.cat(labels), torch.cat(tiles)


def main(argv=None) -> int:
    from dearllava.models.grounding.adapter import grounding_backbone
    from dearllava.models.vlm.vision_pretrain import IGNORE, class_weights
    from dearllava.sim.semantic_views import SEMANTIC_CLASSES

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backbone", default="tiny-sim-depth", help="backbone name or folder (tiny-sim-depth)")
    ap.add_argument("--adapter", default=None, help="grounding checkpoint whose vision LoRA is switched on")
    ap.add_argument("--views", type=int, default=100, help="training views per world (100)")
    ap.add_argument("--held-out-views", type=int, default=200,
                    help="views per held-out world (200: people cover few tokens, so fewer views give noisy recalls)")
    ap.add_argument("--steps", type=int, default=1500, help="probe optimizer steps (1500)")
    ap.add_argument("--mesh-colours", action="store_true",
                    help="render people with skin, shirt and trousers (the meshes' own face colours)")
    ap.add_argument("--size", type=int, nargs=2, default=(320, 180), metavar=("W", "H"),
                    help="render size in pixels (320 180, the grounding samples')")
    ap.add_argument("--grid", type=int, nargs=2, default=None, metavar=("ROWS", "COLS"),
                    help="Any-Resolution grid of tiles (default: the backbone's, 2 x 2 for the tiny ones)")
    ap.add_argument("--out", type=Path, default=None, help="write the figures as JSON here")
    args = ap.parse_args(argv)
    image_hw = (args.size[1], args.size[0])

    torch.manual_seed(0)
    bb = grounding_backbone(args.backbone, "cpu")
    if args.adapter:
        from dearllava.models.grounding.checkpoint import load_grounding_checkpoint

        load_grounding_checkpoint(bb, args.adapter)
        bb.use("grounding", vision_adapters=True)
    if args.grid is not None:
        from dearllava.models.vlm.planner import set_anyres_grid

        set_anyres_grid(bb.model, bb.processor, *args.grid)
    bb.model.eval()
    t0 = time.perf_counter()
    x_train, y_train, _ = token_features(bb.model, bb.processor, TRAIN_WORLDS, args.views, 0, args.mesh_colours,
                                         image_hw)
    x_test, y_test, tile_test = token_features(bb.model, bb.processor, HELD_OUT_WORLDS, args.held_out_views, 1,
                                               args.mesh_colours, image_hw)
    n = len(SEMANTIC_CLASSES)
    keep = y_train != IGNORE
    x, y = x_train[keep], y_train[keep]
    mu, sd = x.mean(0), x.std(0) + 1e-6
    probe = torch.nn.Linear(x.shape[1], n)
    opt = torch.optim.Adam(probe.parameters(), lr=1e-2)
    weight = class_weights(y, n, "sqrt_inverse")
    gen = torch.Generator().manual_seed(0)
    for _ in range(args.steps):
        i = torch.randint(0, len(x), (4096,), generator=gen)
        loss = torch.nn.functional.cross_entropy(probe((x[i] - mu) / sd), y[i], weight=weight)
        opt.zero_grad()
        loss.backward()
        opt.step()
    keep = y_test != IGNORE
    with torch.no_grad():
        pred = probe((x_test[keep] - mu) / sd).argmax(1)
    truth, tile_test = y_test[keep], tile_test[keep]
    rows = {}
    for c in range(n):
        m = truth == c
        if int(m.sum()) < 50:
            continue
        counts = torch.bincount(pred[m], minlength=n)
        rows[SEMANTIC_CLASSES[c]] = {
            "tokens": int(m.sum()), "recall": round(float((pred[m] == c).float().mean()), 3),
            "taken_for": {SEMANTIC_CLASSES[j]: int(counts[j]) for j in counts.argsort(descending=True)[:3].tolist()},
        }
        print(f"{SEMANTIC_CLASSES[c]:16s} tokens {rows[SEMANTIC_CLASSES[c]]['tokens']:6d} "
              f"recall {rows[SEMANTIC_CLASSES[c]]['recall']:.2f}  taken for {rows[SEMANTIC_CLASSES[c]]['taken_for']}")
    # People by any pose: standing and walking people are one mesh, so what matters for grounding a person is
    # whether a person's token is read as some person, not as furniture.
    person = torch.tensor([c.startswith("person") for c in SEMANTIC_CLASSES])
    is_person = person[truth]
    person_recall = round(float(person[pred[is_person]].float().mean()), 3) if bool(is_person.any()) else None
    on_tiles = is_person & tile_test
    tile_recall = round(float(person[pred[on_tiles]].float().mean()), 3) if bool(on_tiles.any()) else None
    print(f"person tokens (any pose) read as some person: {person_recall} (grid tiles' tokens only: {tile_recall})")
    for name, row in rows.items():
        if name.startswith("person"):
            m = truth == SEMANTIC_CLASSES.index(name)
            row["read_as_some_person"] = round(float(person[pred[m]].float().mean()), 3)
            print(f"  {name}: read as some person {row['read_as_some_person']:.2f}")
    result = {"backbone": args.backbone, "adapter": args.adapter, "mesh_colours": args.mesh_colours,
              "size_wh": list(args.size), "grid": list(args.grid) if args.grid else None,
              "pinpoints": bb.model.config.image_grid_pinpoints,
              "train_worlds": list(TRAIN_WORLDS),
              "held_out_worlds": list(HELD_OUT_WORLDS), "views_per_train_world": args.views,
              "views_per_held_out_world": args.held_out_views,
              "token_accuracy": round(float((pred == truth).float().mean()), 4),
              "mean_recall": round(sum(r["recall"] for r in rows.values()) / len(rows), 4),
              "person_any_pose_recall": person_recall, "person_any_pose_recall_tiles": tile_recall,
              "person_tokens": int(is_person.sum()), "classes": rows, "seconds": round(time.perf_counter() - t0, 1)}
    print(f"held-out token accuracy {result['token_accuracy']:.3f}, mean recall over classes {result['mean_recall']:.3f}")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
