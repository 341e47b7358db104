"""Can the grounding adapter tell that the target is absent, and does a kept pointer probe find it better?

A diagnostic (session 15, docs/grounding.md): the shipped adapter answers ``not found`` from the first
view alone, greedily, and misses the 80/80 precision/recall target. This script measures what a
threshold or a small probe on the adapter's own hidden states could reach, without training the adapter:

* ``first_token``: the log-odds of ``not`` against ``[`` as the answer's first token (what greedy
  decoding compares, less the other tokens), as a score for "absent";
* ``answer_state``: logistic regression on the language model's hidden states (middle and last layer) at
  the position that predicts the first answer token, fitted on training samples;
* ``pointer``: the training-only pointer probe (:class:`~dearllava.models.grounding.pointer.PointerProbe`)
  refitted on the frozen adapter's states of training samples; "present" is its highest token score, and
  ``argmax_in_box`` is how often its best token lies inside the true box (against the answers' own
  "centre on target" rate, it says whether a kept probe would pick the object better).

For each score: AUROC and the best ``min(precision, recall)`` of "absent" over thresholds (the held-out
folder's negatives against its positives).

    OMP_NUM_THREADS=1 python scripts/grounding_absence.py --train runs/cpu/grounding_data2/train \
        --val runs/cpu/grounding_data2/val --out docs/results/grounding/absence_s15.json
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict

import numpy as np
import torch
from scipy.stats import rankdata
from torch import nn

from dearllava.data.grounding import GroundingDataset
from dearllava.models.grounding.metrics import world_family
from dearllava.models.grounding.pipeline import eval_indices, load_grounder
from dearllava.models.grounding.pointer import PointerProbe, inside_box, pointer_layer
from dearllava.models.grounding.position import packed_token_positions
from dearllava.models.grounding.prompt import clean_query, encode_prompts
from dearllava.models.vlm.planner import anyres_grid


@torch.no_grad()
def features(grounder, folder: str, limit: int | None) -> dict:
    """Per sample: answer-position states (middle, last layer), image-token states (middle layer), the
    in-box mask of those tokens, the first token's "not" - "[" log-odds, presence and world family."""
    model, proc = grounder.backbone.model, grounder.backbone.processor
    grounder.backbone.use(grounder.adapter)
    model.eval()
    cfg = model.config
    layer = pointer_layer(cfg)
    tok = proc.tokenizer
    not_id = tok("not", add_special_tokens=False)["input_ids"][0]
    open_id = tok("[", add_special_tokens=False)["input_ids"][0]
    ds = GroundingDataset(folder)
    out = defaultdict(list)
    with anyres_grid(model, proc, grounder._pinpoints):
        for i in eval_indices(len(ds), limit):
            item = ds[i]
            enc = encode_prompts(proc, [item["rgb"]], [clean_query(item["query"])], grounder.prompt_order)
            o = model(**enc, output_hidden_states=True)
            ids = enc["input_ids"][0]
            pos = (ids == cfg.image_token_id).nonzero()[:, 0]
            xs, ys = packed_token_positions(enc["image_sizes"][0].tolist(), cfg)
            keep = ~torch.isnan(xs)
            mid, last = o.hidden_states[layer][0], o.hidden_states[-1][0]
            out["answer"].append(torch.cat([mid[-1], last[-1]]).float())
            out["answer_mid"].append(mid[-1].float())
            out["tokens"].append(mid[pos[keep]].to(torch.float16))
            out["inbox"].append(inside_box(xs[keep], ys[keep], item["box"]).float())
            logp = torch.log_softmax(o.logits[0, -1].float(), -1)
            out["first_token"].append(float(logp[not_id] - logp[open_id]))
            out["present"].append(item["box"] is not None)
            out["family"].append(world_family(getattr(item["sample"], "world", "")))
    return out


def auroc(score: np.ndarray, positive: np.ndarray) -> float:
    r = rankdata(score)
    n_pos, n_neg = int(positive.sum()), int((~positive).sum())
    return float((r[positive].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def best_balanced(score_absent: np.ndarray, absent: np.ndarray) -> dict:
    """The threshold on an "absent" score with the highest min(precision, recall)."""
    best = {"min_pr": -1.0}
    for thr in np.unique(score_absent):
        pred = score_absent >= thr
        tp = int((pred & absent).sum())
        p, r = tp / max(int(pred.sum()), 1), tp / max(int(absent.sum()), 1)
        if min(p, r) > best["min_pr"]:
            best = {"min_pr": round(min(p, r), 3), "precision": round(p, 3), "recall": round(r, 3),
                    "threshold": round(float(thr), 3)}
    return best


def fit_logistic(x: torch.Tensor, y: torch.Tensor, steps: int = 500) -> nn.Module:
    torch.manual_seed(0)
    mu, sd = x.mean(0), x.std(0) + 1e-6
    lin = nn.Linear(x.shape[1], 1)
    opt = torch.optim.Adam(lin.parameters(), 1e-2, weight_decay=1e-3)
    for _ in range(steps):
        opt.zero_grad()
        nn.functional.binary_cross_entropy_with_logits(lin((x - mu) / sd)[:, 0], y).backward()
        opt.step()
    return lambda z: lin((z - mu) / sd)[:, 0]


def fit_pointer(train: dict, epochs: int, batch: int = 16) -> PointerProbe:
    torch.manual_seed(0)
    probe = PointerProbe(train["answer_mid"][0].shape[0])
    opt = torch.optim.Adam(probe.parameters(), 3e-3)
    weight = torch.tensor(5.0)  # in-box tokens, as in training (targets are small)
    n = len(train["present"])
    for ep in range(epochs):
        order = np.random.RandomState(ep).permutation(n)
        for j in range(0, n, batch):
            opt.zero_grad()
            losses = [nn.functional.binary_cross_entropy_with_logits(
                probe(train["answer_mid"][i], train["tokens"][i].float()), train["inbox"][i], pos_weight=weight)
                for i in order[j:j + batch]]
            torch.stack(losses).mean().backward()
            opt.step()
    return probe


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default="src/dearllava/assets/checkpoints/grounding")
    ap.add_argument("--train", required=True, help="sample folder the probes are fitted on")
    ap.add_argument("--train-limit", type=int, default=3000, help="evenly spaced training samples (3000)")
    ap.add_argument("--val", required=True, help="held-out sample folder they are scored on")
    ap.add_argument("--epochs", type=int, default=4, help="pointer probe epochs (4)")
    ap.add_argument("--out", default=None, help="JSON report")
    args = ap.parse_args()
    torch.set_num_threads(1)
    grounder = load_grounder(args.checkpoint)
    train, val = features(grounder, args.train, args.train_limit), features(grounder, args.val, None)
    present = np.array(val["present"])
    absent = ~present
    report = {"checkpoint": args.checkpoint, "train": args.train, "train_samples": len(train["present"]),
              "val": args.val, "val_positives": int(present.sum()), "val_negatives": int(absent.sum())}
    scores = {"first_token": np.array(val["first_token"])}
    lr = fit_logistic(torch.stack(train["answer"]), torch.tensor(train["present"]).logical_not().float())
    probe = fit_pointer(train, args.epochs)
    with torch.no_grad():
        scores["answer_state"] = lr(torch.stack(val["answer"])).numpy()
        best_score, hits = [], defaultdict(list)
        for i in range(len(present)):
            s = probe(val["answer_mid"][i], val["tokens"][i].float())
            best_score.append(float(s.max()))
            if present[i]:
                hit = float(val["inbox"][i][int(s.argmax())])
                hits["all"].append(hit)
                hits[val["family"][i]].append(hit)
    scores["pointer"] = -np.array(best_score)  # a low best token score says "absent"
    for name, sc in scores.items():
        report[name] = {"auroc_absent": round(auroc(sc, absent), 3), **best_balanced(sc, absent)}
    report["pointer"]["argmax_in_box"] = {k: round(float(np.mean(v)), 3) for k, v in sorted(hits.items())}
    text = json.dumps(report, indent=1)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")


if __name__ == "__main__":
    main()
