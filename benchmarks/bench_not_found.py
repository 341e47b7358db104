"""Can the grounding adapter tell that the named target is absent? ("not found" separability)

For every sample of grounding sample folders, one forward pass of the prompt gives the adapter's
log-probabilities of the two ways an answer can start: ``not`` (of ``not found``) and ``[`` (a box).
Their difference is a "not found" score. The script reports its AUROC between negatives (queries
naming nothing in view) and positives, and, for target "not found" recalls, the share of positives
a threshold on that score would also reject and the precision that gives. An AUROC near 0.5 means
no threshold on the answer's first token can reach the issue's 80 % precision and recall: the model
itself does not know.

    OMP_NUM_THREADS=1 python benchmarks/bench_not_found.py \\
        --checkpoint src/dearllava/assets/checkpoints/grounding --data runs/cpu/grounding_data2/val
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch


def not_found_scores(checkpoint, data_dirs, limit=None, batch_size: int = 8):
    """``(scores, is_negative)``: ``log p(not) - log p([)`` at the first answer token, per sample."""
    from dearllava.data.grounding import GroundingDataset
    from dearllava.models.grounding.answer import NOT_FOUND
    from dearllava.models.grounding.pipeline import eval_indices, load_grounder
    from dearllava.models.grounding.prompt import clean_query, encode_prompts

    grounder = load_grounder(checkpoint)
    backbone = grounder.backbone
    backbone.use(grounder.adapter)
    model, processor = backbone.model.eval(), backbone.processor
    tok = processor.tokenizer
    not_id = tok(NOT_FOUND, add_special_tokens=False)["input_ids"][0]
    box_id = tok("[", add_special_tokens=False)["input_ids"][0]
    dataset = GroundingDataset(data_dirs)
    index = eval_indices(len(dataset), limit)
    scores, negative = [], []
    with torch.no_grad():
        for start in range(0, len(index), batch_size):
            items = [dataset[i] for i in index[start:start + batch_size]]
            enc = encode_prompts(processor, [it["rgb"] for it in items], [clean_query(it["query"]) for it in items],
                                 grounder.prompt_order)
            logits = model(**enc).logits[:, -1].float()  # prompts are left-padded: the last position answers
            logp = torch.log_softmax(logits, dim=-1)
            scores += (logp[:, not_id] - logp[:, box_id]).tolist()
            negative += [it["box"] is None for it in items]
    return np.asarray(scores), np.asarray(negative)


def separability(scores: np.ndarray, negative: np.ndarray, recalls=(0.5, 0.8, 0.9)) -> dict:
    """AUROC of the score (negatives high) and, per target recall on negatives, the positives a
    threshold at that recall also flags and the resulting "not found" precision."""
    neg, pos = scores[negative], scores[~negative]
    if len(neg) == 0 or len(pos) == 0:
        raise SystemExit("need both negatives and positives")
    auroc = float((neg[:, None] > pos[None, :]).mean() + 0.5 * (neg[:, None] == pos[None, :]).mean())
    rows = []
    for r in recalls:
        t = float(np.quantile(neg, 1.0 - r))
        flagged = float((pos >= t).mean())
        tp, fp = float((neg >= t).sum()), flagged * len(pos)
        rows.append({"recall": r, "threshold": t, "positives_flagged": flagged, "precision": tp / max(tp + fp, 1e-9)})
    return {"samples": len(scores), "negatives": len(neg), "auroc": auroc, "at_recall": rows}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", required=True, type=Path)
    p.add_argument("--data", required=True, nargs="+", type=Path)
    p.add_argument("--limit", type=int, default=None, help="evenly spaced samples (default: all)")
    p.add_argument("--out", type=Path, default=None, help="write the result as JSON here")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    result = separability(*not_found_scores(args.checkpoint, args.data, args.limit))
    result["checkpoint"] = str(args.checkpoint)
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
