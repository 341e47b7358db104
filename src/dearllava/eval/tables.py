"""Results tables of the reproduction (``docs/RESULTS.md``), generated from saved run outputs only.

Expected layout of a runs folder (what ``scripts/reproduce_cpu.sh`` writes)::

    RUNS/data/<world>/                      iPlanner env folders (training set)
    RUNS/train/<label>/metrics.csv          one row per epoch (dearllava train)
    RUNS/eval/paper/<label>/results.json    dearllava eval --scenario paper
    RUNS/eval/realworld/realworld.json      dearllava navigate --suite realworld

Labels: ``iplanner`` (PlannerNet), ``vlm`` (attention pooling, depth), ``vlm-mean`` (mean pooling),
``vlm-rgb`` (attention pooling, RGB input), and the references ``oracle`` and ``straight``.
Nothing here edits numbers: every figure is read from those files, and a missing run is shown as
"not run" rather than left out.
"""

from __future__ import annotations

import csv
import json
import shutil
from dataclasses import dataclass
from pathlib import Path

from dearllava.errors import DataFormatError

# Paper suite scenarios in the order of the paper's table (Indoors S1, S2; Forest S3, S4).
PAPER_SCENARIOS = ("indoor-1000", "indoor-1001", "forest-1000", "forest-1001")
PAPER_COLUMNS = ("Indoors S1", "Indoors S2", "Forest S3", "Forest S4")

ROW_NAMES = {
    "iplanner": "iPlanner (PlannerNet)",
    "vlm": "Ours (attention pooling, depth)",
    "vlm-mean": "Ours* (mean pooling)",
    "vlm-rgb": "Ours (RGB)",
    "vlm-2x": "Ours, twice the budget (24,000 samples; extra)",
    "vlm-sim": "Ours on `tiny-sim`, session-2 recipe (the agent's previous planning adapter)",
    "planning-sim": "Ours on `tiny-sim`, new recipe with optimum distillation",
    "planning-sim-labelfree": "Ours on `tiny-sim`, new recipe, label-free loss only (the agent's planning adapter in sessions 3-4)",
    "planning-depth-cosine": "Ours on `tiny-sim-depth` (tower also pretrained on depth), new recipe, label-free, cosine LR, 10 epochs",
    "planning-depth-distill": "Ours on `tiny-sim-depth`, new recipe with optimum distillation, cosine LR, 8 epochs (the agent's planning adapter in session 5's first step)",
    "planning-depth-distill-w4": "Ours on `tiny-sim-depth`, distillation weighted 4x, cosine LR, 8 epochs",
    "planning-depth-hard": "Ours on `tiny-sim-depth`, distillation + worst-plan weighting (worst quarter's obstacle cost), 8 epochs",
    "planning-depth-distill-16": "Ours on `tiny-sim-depth`, distillation continued to 16 epochs (second cosine), best epoch on `val`",
    "planning-depth-distill-24-last": "Ours on `tiny-sim-depth`, distillation continued to 24 epochs, chosen on `val-large` (the agent's planning adapter in session 5)",
    "planning-depth-distill-36": "Ours on `tiny-sim-depth`, distillation continued to 36 epochs, best epoch (35) on `val-large` (the agent's planning adapter in session 6)",
    "planning-more": "Ours on `tiny-sim-depth`, twice the training worlds (26), 10 epochs from the 36-epoch adapter, best epoch on `val-large` (the agent's planning adapter in session 7)",
    "planning-extra": "Ours on `tiny-sim-depth`, 44 training worlds (18 more, indoor and forest weighted), 6 epochs from `planning-more`, best epoch (4) on `val-large` (the agent's planning adapter in sessions 8-9)",
    "planning-wide": "Ours on `tiny-sim-depth`, 84 training worlds (40 more, indoor and forest weighted), 3 epochs from `planning-extra`, best epoch (3, the last) on `val-large` (session 9; not shipped: `realworld` SR 9/35 against 12)",
    "planning-balanced": "Ours on `tiny-sim-depth`, 104 training worlds (20 more office and campus), 1 epoch from `planning-wide` at 1e-4 (session 9; not shipped: validation below `planning-extra`)",
    "planning-balanced-long": "Ours on `tiny-sim-depth`, the same 104 worlds, 3 epochs from `planning-extra`, best epoch (3, the last) on `val-large` (session 10; not shipped: `realworld` SR 11/35 against 12)",
    "planning-balanced-long-e2": "Ours on `tiny-sim-depth`, the same run's epoch 2 (measured after, not selected)",
    "planning-new5": "Ours on `tiny-sim-depth`, five passes on 400 worlds no earlier run had trained on, one each from the last (100, 100, 50, 100, 50 worlds; mirror 0.5, a fresh cosine from 1.5e-4; sessions 22-24, `planning-new` to `planning-new5`; the agent's planning adapter in sessions 24-26)",
    "planning-onpolicy": "Ours on `tiny-sim-depth`, `planning-new5` one pass over its own closed-loop drives (on-policy frames: 80 worlds it trained on, 250 frames each, fear stops off) and the collected frames of 30 of those worlds (the passes' recipe; sessions 25-26, `dearllava collect --planner`)",
    "planning-onpolicy-control": "Ours on `tiny-sim-depth`, the control of `planning-onpolicy`: `planning-new5` one pass over the collected frames of the same 80 worlds, no on-policy frames (the passes' recipe; session 26)",
    "planning-onpolicy-control-refine": "Ours, `planning-onpolicy-control` with its plans refined on the depth image as the agent refines (`refine:vlm:CKPT`; session 26)",
    "planning-onpolicy-mirror": "Ours, `planning-onpolicy` asked on each depth image and on its mirror image, the two plans averaged where they agree (`mirror:vlm:CKPT`; session 26)",
    "planning-onpolicy-f0.9": "Ours, `planning-onpolicy` with the fear stop at a collision probability of 0.9 (the paper's 0.5), the threshold chosen on the validation suites (session 26)",
    "planning-new5-f0.9": "Ours, the agent's planning adapter in sessions 24-26 (`planning-new5`) with the fear stop at 0.9, chosen on the validation suites as for `planning-onpolicy` (session 26)",
    "planning-onpolicy2": "Ours on `tiny-sim-depth`, a second on-policy round: `planning-onpolicy` one pass over its own drives in 40 other worlds and the collected frames of 15 of them (the passes' recipe; session 26)",
    "planning-onpolicy2-refine": "Ours, `planning-onpolicy2` with its plans refined on the depth image as the agent refines (`refine:vlm:CKPT`; session 26)",
    "planning-onpolicy-refine": "Ours, `planning-onpolicy` with its plans refined on the depth image as the agent refines (`refine:vlm:CKPT`; session 26)",
    "planning-soup-oc": "Ours on `tiny-sim-depth`, the uniform weight mean of `planning-onpolicy` and its control, two sibling passes from `planning-new5` on different frames (`dearllava model average`; the agent's planning adapter since session 27)",
    "planning-soup3": "Ours on `tiny-sim-depth`, the uniform weight mean of three sibling passes from `planning-new5`: `planning-onpolicy`, its control and `planning-sib2` (one pass on the second on-policy round's frames; session 27; not shipped: pooled validation 0.621, 0.630 asked)",
    "planning-soup4": "Ours on `tiny-sim-depth`, the uniform weight mean of four sibling passes from `planning-new5`: those of `planning-soup3` and `planning-sib3` (one pass on the collected frames of the second round's 40 worlds; session 27; not shipped: pooled validation 0.606, 0.630 asked)",
    "planning-soup-oc-f0.9": "Ours, the agent's planning adapter since session 27 (`planning-soup-oc`) with the fear stop at 0.9, chosen on the validation suites as in session 26 (session 27)",
    "planning-soup-oc-mirror": "Ours, the agent's planning adapter since session 27 (`planning-soup-oc`) asked on each depth image and on its mirror image, the two plans averaged where they agree (`mirror:vlm:CKPT`; session 27)",
    "planning-soup-oc-refine": "Ours, `planning-soup-oc` with its plans refined on the depth image as the agent refines (`refine:vlm:CKPT`; session 27)",
    "planning-new5-mirror": "Ours, the agent's planning adapter in sessions 24-26 (`planning-new5`) asked on each depth image and on its mirror image, the two plans averaged where they agree (`mirror:vlm:CKPT`, session 15's option; sessions 25-26)",
    "planning-new5-refine": "Ours, the agent's planning adapter in sessions 24-26 (`planning-new5`) with its plans refined on the depth image as in session 12 (`refine:vlm:CKPT`, what the agent drives)",
    "planning-tower": "Ours on `tiny-sim-depth`, the shipped adapter given its own LoRA inside the vision tower (q,k,v,out,fc1,fc2 of the feature layer; they start at zero), 2 epochs on the 104 worlds at 3e-4, best epoch (2) on `val-large` (session 14, beyond the paper; the agent's planning adapter in sessions 14-23)",
    "planning-tower-refine": "Ours, the agent's planning adapter in sessions 14-23 (`planning-tower`) with its plans refined on the depth image as in session 12 (`refine:vlm:CKPT`, what the agent drives)",
    "planning-tower-mirror": "Ours, the agent's planning adapter in sessions 14-23 (`planning-tower`) asked on each depth image and on its mirror image (goal mirrored), the two plans averaged where every keypoint pair is within 1.0 m (session 15, beyond the paper; `mirror:vlm:CKPT`, an option)",
    "planning-tower-mirror-refine": "Ours, the same mirrored plans refined on the depth image as the agent refines (`refine:mirror:vlm:CKPT`, session 15; not the agent's default)",
    "planning-office": "Ours on `tiny-sim-depth`, the shipped adapter (`planning-tower`) on 119 worlds (15 more offices), the first epoch of a 2-epoch cosine from 3e-4 (stopped for time) (session 15; not shipped: pooled validation 0.493 against 0.530)",
    "planning-fresh": "Ours on `tiny-sim-depth`, the shipped adapter (`planning-tower`) one epoch, cosine from 3e-4, on 100 worlds no run had trained on (50 offices, 25 indoor, 10 forest, 15 others; session 15; not shipped: pooled validation 0.480 against 0.530)",
    "planning-all": "Ours on `tiny-sim-depth`, the shipped adapter (`planning-tower`) one epoch, cosine from 3e-4, on all 219 planning worlds (246,375 pairs; session 16; not shipped: pooled validation 0.488 against 0.530)",
    "planning-all-5m": "Ours on `tiny-sim-depth`, `planning-all-4m` a fifth pass over the 219 worlds, the same recipe (mirror 0.5, a fresh cosine from 1.5e-4 down to 1e-5, one whole pass; `val-large` 0.567; session 20; not shipped: pooled validation 0.531 beat 0.530, but the agent tied the shipped one on both suites, 16/35 and 30/70, and the rule asks one higher)",
    "planning-all-4m": "Ours on `tiny-sim-depth`, `planning-all-3m` a fourth pass over the 219 worlds, the same recipe (mirror 0.5, a fresh cosine from 1.5e-4 down to 1e-5, one whole pass; `val-large` 0.568; session 19; not shipped: pooled validation 0.523 against 0.530)",
    "planning-all-3m": "Ours on `tiny-sim-depth`, `planning-all-2` a third pass over the 219 worlds with mirror augmentation (`--mirror-augment 0.5`; a fresh cosine from 1.5e-4 down to 1e-5, one whole pass; `val-large` 0.536; session 18; not shipped: pooled validation 0.501 against 0.530)",
    "planning-all-2": "Ours on `tiny-sim-depth`, `planning-all` one more pass over the 219 worlds (the cosine from half its 3e-4 down to 1e-5), epoch 2 (best on `val-large`, 0.548; session 17; not shipped: pooled validation 0.493 against 0.530)",
    "planning-refine": "Ours, the agent's planning adapter in sessions 10-13 (`planning-balanced-long-2`) with every plan that meets an obstacle of its depth image re-optimised on that image's cost map, fear stop only where that map also sees a collision ahead (session 12, beyond the paper; `refine:vlm:CKPT`, what the agent drives)",
    "planning-balanced-long-2": "Ours on `tiny-sim-depth`, the same 104 worlds, one more epoch from `planning-balanced-long` at 1e-4 (the agent's planning adapter in sessions 10-13)",
    "planning-lora-all": "Ours on `tiny-sim-depth`, the shipped adapter grown to LoRA on every projection (q,k,v,o,gate,up,down; the new modules start at zero), 2 epochs on the 104 worlds at 3e-4, best epoch (2) on `val-large` (session 11; not shipped: pooled validation 0.507 against 0.513, `realworld` SR 10/35)",
    "planning-lora-all-2": "Ours on `tiny-sim-depth`, `planning-lora-all` one more epoch at 1e-4 (session 11; not shipped: pooled validation 0.516 but `realworld` SR 10/35)",
    "planning-extra-last": "Ours on `tiny-sim-depth`, the same run's last epoch (6; measured after, not selected)",
    "iplanner-recipe": "iPlanner (PlannerNet), same data, goals and label-free loss (4 x 350 steps)",
    "lossopt-g0.5": "loss optimum, gamma 0.5 (privileged; the new recipe's loss)",
    "lossopt": "loss optimum, paper weights (privileged)",
    "oracle": "oracle (geodesic, upper reference)",
    "oracle-reverse": "oracle (geodesic), the Hunter SE allowed to back up (`--reverse-speed 0.3`, session 13)",
    "straight": "straight (lower reference)",
    "refine-straight": "straight line refined on the depth image the same way (`refine:straight`, session 12: what the refinement does without the network)",
}

# Rows of the Hunter SE table only (runs with settings only an Ackermann base has), shown when they exist.
HUNTER_ROWS = ("oracle-reverse",)

# Optional rows of the SPL table, shown when their run exists.
EXTRA_ROWS = ("vlm-2x", "vlm-sim")

# The learning-the-loss table: learned rows, their reference (the optimum of the loss they were
# trained on) and the bounds. LOSS_REFERENCE is the row targets are measured against.
LOSS_ROWS = ("planning-soup-oc-refine", "planning-soup-oc", "planning-soup-oc-f0.9", "planning-soup-oc-mirror", "planning-soup3", "planning-soup4", "planning-onpolicy2-refine", "planning-onpolicy2", "planning-onpolicy-refine", "planning-onpolicy-control-refine", "planning-onpolicy", "planning-onpolicy-f0.9", "planning-onpolicy-mirror", "planning-onpolicy-control", "planning-new5-refine", "planning-new5", "planning-new5-f0.9", "planning-new5-mirror", "planning-tower-refine", "planning-tower-mirror-refine", "planning-tower", "planning-tower-mirror", "planning-office", "planning-fresh", "planning-all-5m", "planning-all-4m", "planning-all-3m", "planning-all-2", "planning-all", "planning-refine", "planning-balanced-long-2", "planning-lora-all", "planning-lora-all-2", "planning-wide", "planning-balanced", "planning-balanced-long", "planning-extra", "planning-extra-last", "planning-more", "planning-depth-distill-36", "planning-depth-distill-24-last", "planning-depth-distill-16", "planning-depth-distill", "planning-depth-distill-w4", "planning-depth-hard",
             "planning-depth-cosine", "planning-sim-labelfree", "planning-sim", "iplanner-recipe", "vlm-sim", "lossopt-g0.5", "lossopt",
             "oracle", "straight", "refine-straight")
LOSS_REFERENCE = "lossopt-g0.5"
LOSS_LEARNED = "planning-soup-oc"  # the shipped planning adapter (session 27)
LOSS_REFINED = "planning-soup-oc-refine"  # the same with run-time refinement on its depth image (session 12's)
LOSS_VARIANTS = ("planning-soup3", "planning-soup4", "planning-new5", "planning-onpolicy2", "planning-onpolicy", "planning-onpolicy-control", "planning-tower", "planning-tower-mirror", "planning-office", "planning-fresh", "planning-all-5m", "planning-all-4m", "planning-all-3m", "planning-all-2", "planning-all", "planning-balanced-long-2", "planning-extra", "planning-lora-all", "planning-lora-all-2", "planning-wide", "planning-balanced", "planning-balanced-long", "planning-extra-last", "planning-more", "planning-depth-distill-36", "planning-depth-distill-24-last", "planning-depth-distill-16", "planning-depth-distill", "planning-depth-distill-w4", "planning-depth-hard",
                 "planning-sim-labelfree", "planning-depth-cosine", "planning-sim")
LOSS_BASELINE = "iplanner-recipe"

# The paper's figures, for side-by-side reading (Tables "SPL" and "RGB vs depth", real-world summary).
PAPER_SPL = {
    "iplanner": (0.9748, 0.9763, 0.9827, 0.9505),
    "vlm": (0.9546, 0.9567, 0.9631, 0.9223),
    "vlm-mean": (0.9250, 0.9076, 0.8064, 0.6363),
}
PAPER_RGB = {"vlm-rgb": (0.8565, 0.8816, 0.0, 0.6362), "vlm": (0.9367, 0.9226, 0.9353, 0.8935)}
PAPER_REALWORLD_SR = 0.657


@dataclass
class PaperRun:
    """SPL per paper-suite scenario of one planner, read from ``results.json``."""

    label: str
    spl: dict[str, float]
    summary: dict

    @property
    def mean_spl(self) -> float:
        return float(self.summary["spl"])


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise DataFormatError(f"{path}:{exc.lineno}: not valid JSON ({exc.msg})") from exc


def load_paper_run(path: Path, label: str) -> PaperRun:
    """Read ``results.json`` of a ``paper``-suite evaluation."""
    data = _read_json(path)
    try:
        spl = {name: float(sc["summary"]["spl"]) for name, sc in data["scenarios"].items()}
        summary = data["summary"]
    except (KeyError, TypeError) as exc:
        raise DataFormatError(f"{path}: not a dearllava eval results file (missing {exc})") from exc
    return PaperRun(label, spl, summary)


def load_loss_gaps(runs: Path) -> dict[str, dict]:
    """``RUNS/eval/loss_gap/<label>.json`` (``dearllava loss-gap --out``) by label."""
    out = {}
    for path in sorted((runs / "eval" / "loss_gap").glob("*.json")):
        out[path.stem] = _read_json(path)
    return out


def loss_section(paper: dict[str, PaperRun], gaps: dict[str, dict], robot: dict[str, PaperRun] | None = None) -> str:
    """The planner-learns-its-loss section: SPL and collisions beside the loss optimum, the targets,
    the open-loop loss gap on unseen worlds, and (when run) the Hunter SE rows."""
    lines = ["| model | " + " | ".join(PAPER_COLUMNS) + " | mean SPL | collisions | fear stops | share of reference |",
             "|---|" + "---:|" * (len(PAPER_COLUMNS) + 4)]
    ref = paper.get(LOSS_REFERENCE)
    for label in LOSS_ROWS:
        run = paper.get(label)
        if run is None:
            lines.append(f"| {ROW_NAMES[label]} | " + " | ".join(["not run"] * (len(PAPER_COLUMNS) + 4)) + " |")
            continue
        s = run.summary
        share = f"{100 * run.mean_spl / ref.mean_spl:.0f}%" if ref and ref.mean_spl > 0 else "-"
        lines.append(f"| {ROW_NAMES[label]} | " + " | ".join(_fmt(run.spl.get(c)) for c in PAPER_SCENARIOS)
                     + f" | {run.mean_spl:.4f} | {100 * s['collision_rate']:.1f}% | {100 * s['fear_stop_rate']:.1f}% | {share} |")
    out = [("Every row drives the same 168 `paper` episodes (point robot). The reference is the imperative "
            "loss's own per-sample optimum, re-solved at every re-plan on the world's true cost map "
            "(`--planner lossopt`): what a planner that had learned its loss perfectly would drive."), "",
           "\n".join(lines), ""]
    learned, base = paper.get(LOSS_LEARNED), paper.get(LOSS_BASELINE)
    t = ["| target | measured | status |", "|---|---|---|"]
    if learned and ref:
        t.append(f"| VLM SPL >= 0.8 x the reference's | {learned.mean_spl:.4f} vs 0.8 x {ref.mean_spl:.4f} = "
                 f"{0.8 * ref.mean_spl:.4f} | {_target(learned.mean_spl >= 0.8 * ref.mean_spl)} |")
        col = learned.summary["collision_rate"]
        t.append(f"| VLM collisions <= 10% | {100 * col:.1f}% | {_target(col <= 0.10)} |")
        refined = paper.get(LOSS_REFINED)
        if refined is not None:
            t.append(f"| VLM + depth refinement SPL >= 0.8 x the reference's | {refined.mean_spl:.4f} vs "
                     f"{0.8 * ref.mean_spl:.4f} | {_target(refined.mean_spl >= 0.8 * ref.mean_spl)} |")
            col = refined.summary["collision_rate"]
            t.append(f"| VLM + depth refinement collisions <= 10% | {100 * col:.1f}% | {_target(col <= 0.10)} |")
    else:
        t.append("| VLM SPL >= 0.8 x the reference's | not run | not measured |")
    if learned and base:
        t.append(f"| VLM >= 0.97 x PlannerNet (same recipe) | {learned.mean_spl:.4f} vs {base.mean_spl:.4f} | "
                 f"{_target(learned.mean_spl >= 0.97 * base.mean_spl)} |")
    else:
        t.append("| VLM >= 0.97 x PlannerNet (same recipe) | not run | not measured |")
    for label in (LOSS_LEARNED, *LOSS_VARIANTS, LOSS_BASELINE):
        g = gaps.get(label)
        if g is not None:
            t.append(f"| `{label}` loss on unseen-world frames <= 1.5 x optimum | {g['ratio']:.2f} x "
                     f"({g['planner']['total']:.3f} vs {g['optimum']['total']:.3f}, {g['pairs']} pairs) | "
                     f"{_target(g['ratio'] <= 1.5)} |")
    out += ["\n".join(t), ""]
    if gaps:
        g_lines = ["| planner | goals | pairs | planner loss | optimum | straight (own fear label) | ratio | plans touching an obstacle |",
                   "|---|---|---:|---:|---:|---:|---:|---:|"]
        for label, g in gaps.items():
            g_lines.append(f"| `{label}` | {g.get('goal_source', '?')} | {g['pairs']} | {g['planner']['total']:.3f} | "
                           f"{g['optimum']['total']:.3f} | {g['straight']['total']:.3f} | {g['ratio']:.2f} | "
                           f"{100 * g['crossing_rate']:.0f}% |")
        out += [("Open loop, frames of worlds never trained on (`dearllava loss-gap`, loss weights of each row's "
                 "training run):"), "", "\n".join(g_lines), ""]
    if robot:
        r_lines = ["| model (Hunter SE) | mean SPL | success | collisions | fear stops |", "|---|---:|---:|---:|---:|"]
        for label in (*LOSS_ROWS, *HUNTER_ROWS):
            run = robot.get(label)
            if run is not None:
                s = run.summary
                r_lines.append(f"| {ROW_NAMES[label]} | {run.mean_spl:.4f} | {100 * s['success_rate']:.1f}% | "
                               f"{100 * s['collision_rate']:.1f}% | {100 * s['fear_stop_rate']:.1f}% |")
        out += ["The same episodes on the Hunter SE (Ackermann, 0.45 rad steering limit; `--robot hunter`):", "",
                "\n".join(r_lines), ""]
    return "\n".join(out)


def paper_check_section(runs: dict[str, PaperRun]) -> str:
    """The ``paper-check`` rows (the ``paper`` protocol on 8 other evaluation worlds), in ``LOSS_ROWS`` order."""
    lines = ["| model | episodes | SPL | success | collisions | fear stops | timeouts |", "|---|---:|---:|---:|---:|---:|---:|"]
    for label in LOSS_ROWS:
        run = runs.get(label)
        if run is not None:
            s = run.summary
            lines.append(f"| {ROW_NAMES[label]} | {s['episodes']} | {s['spl']:.4f} | {100 * s['success_rate']:.1f}% | "
                         f"{100 * s['collision_rate']:.1f}% | {100 * s['fear_stop_rate']:.1f}% | "
                         f"{100 * s['timeout_rate']:.1f}% |")
    return "\n".join(lines)


def load_paper_runs(runs: Path, suite: str = "paper") -> dict[str, PaperRun]:
    out = {}
    for label in ROW_NAMES:
        path = runs / "eval" / suite / label / "results.json"
        if path.is_file():
            out[label] = load_paper_run(path, label)
    return out


def _is_grounding_run(metrics_csv: Path) -> bool:
    """True for a grounding adapter's ``metrics.csv`` (its loss column is ``val_answer``)."""
    with metrics_csv.open(newline="", encoding="utf-8") as f:
        header = next(csv.reader(f), [])
    return "val_answer" in header and "val_total" not in header


def training_summary(metrics_csv: Path) -> dict:
    """Epochs, samples seen, wall time and first/best validation loss from a trainer's ``metrics.csv``."""
    with metrics_csv.open(newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise DataFormatError(f"{metrics_csv}: no epochs logged")
    try:
        val = [float(r["val_total"]) for r in rows]
        samples = sum(float(r.get("train_samples") or 0) for r in rows)
        wall = sum(float(r.get("epoch_time_s") or 0) for r in rows)
    except (KeyError, ValueError) as exc:
        raise DataFormatError(f"{metrics_csv}: unexpected columns ({exc})") from exc
    return {
        "epochs": len(rows),
        "samples": int(samples),
        "wall_min": wall / 60.0,
        "samples_per_s": samples / wall if wall > 0 else float("nan"),
        "val_first": val[0],
        "val_best": min(val),
        "val_drop": 1.0 - min(val) / val[0] if val[0] else float("nan"),
    }


def _fmt(x: float | None, digits: int = 4) -> str:
    return "not run" if x is None else f"{x:.{digits}f}"


def spl_table(runs: dict[str, PaperRun], labels: tuple[str, ...], paper: dict | None = None,
              skip_missing: bool = False) -> str:
    """Markdown SPL table: one row per label, the 4 paper scenarios and the mean; paper values beside.
    ``skip_missing``: leave out labels without a run (else they read "not run")."""
    head = "| model | " + " | ".join(PAPER_COLUMNS) + " | mean | episodes |"
    lines = [head, "|---|" + "---:|" * (len(PAPER_COLUMNS) + 2)]
    for label in labels:
        run = runs.get(label)
        if run is None and skip_missing:
            continue
        cells = [_fmt(run.spl.get(s) if run else None) for s in PAPER_SCENARIOS]
        cells.append(_fmt(run.mean_spl if run else None))
        cells.append(str(run.summary.get("episodes", "?")) if run else "-")
        lines.append(f"| {ROW_NAMES[label]} | " + " | ".join(cells) + " |")
    if paper:
        for label, vals in paper.items():
            mean = sum(vals) / len(vals)
            lines.append(f"| *paper: {ROW_NAMES[label]}* | " + " | ".join(f"*{v:.4f}*" for v in vals)
                         + f" | *{mean:.4f}* | *168* |")
    return "\n".join(lines)


def ratio_to_iplanner(runs: dict[str, PaperRun], label: str) -> dict[str, float] | None:
    """Per-scenario SPL of ``label`` divided by iPlanner's (None when either run is missing)."""
    if label not in runs or "iplanner" not in runs:
        return None
    ref, run = runs["iplanner"], runs[label]
    return {s: (run.spl[s] / ref.spl[s] if ref.spl.get(s) else float("nan")) for s in PAPER_SCENARIOS}


def load_realworld(runs: Path) -> dict | None:
    path = runs / "eval" / "realworld" / "realworld.json"
    return _read_json(path) if path.is_file() else None


def realworld_table(data: dict) -> str:
    """Trials / I / R / S / SR table with raw counts (the paper's real-world summary layout)."""
    from dearllava.eval.suites_realworld import table_markdown

    return table_markdown(data["summary"])


def _target(ok: bool | None) -> str:
    return "not measured" if ok is None else ("met" if ok else "**missed**")


def targets_section(runs: dict[str, PaperRun], realworld: dict | None) -> str:
    """Every issue target next to the measured figure."""
    lines = ["| target | measured | status |", "|---|---|---|"]
    oracle = runs.get("oracle")
    lines.append(f"| oracle SPL >= 0.98 on `paper` | {_fmt(oracle.mean_spl if oracle else None)} | "
                 f"{_target(None if oracle is None else oracle.mean_spl >= 0.98)} |")
    ratio = ratio_to_iplanner(runs, "vlm")
    if ratio is None:
        lines.append("| VLM >= 97% of iPlanner's SPL on every scenario | not run | not measured |")
    else:
        txt = ", ".join(f"{c} {100 * ratio[s]:.1f}%" for c, s in zip(PAPER_COLUMNS, PAPER_SCENARIOS))
        lines.append(f"| VLM >= 97% of iPlanner's SPL on every scenario | {txt} | "
                     f"{_target(all(v >= 0.97 for v in ratio.values()))} |")
    for a, b, what in (("vlm", "vlm-mean", "attention pooling beats mean pooling"),
                       ("vlm", "vlm-rgb", "depth beats RGB")):
        if a in runs and b in runs:
            lines.append(f"| {what} (mean SPL) | {runs[a].mean_spl:.4f} vs {runs[b].mean_spl:.4f} | "
                         f"{_target(runs[a].mean_spl > runs[b].mean_spl)} |")
        else:
            lines.append(f"| {what} (mean SPL) | not run | not measured |")
    if realworld is None:
        lines.append("| `realworld` SR >= 80% | not run | not measured |")
    else:
        tot = realworld["summary"]["total"]
        sr = tot["SR"] / max(tot["trials"], 1)
        lines.append(f"| `realworld` SR >= 80% | {100 * sr:.1f}% ({tot['SR']}/{tot['trials']}) | "
                     f"{_target(sr >= 0.8)} |")
    return "\n".join(lines)


def copy_figures(runs: Path, figures: Path, doc_dir: Path) -> list[str]:
    """Copy the bird's-eye PNGs of every paper-suite run into ``figures``; return Markdown image links.

    A run whose folder has no PNGs (the archives in ``docs/results/runs`` keep none) keeps the ones an earlier
    call copied to ``figures/<label>``: regenerating the tables from archived runs does not drop their plots."""
    links = []
    for label in ROW_NAMES:
        src = runs / "eval" / "paper" / label
        copied = []
        for png in sorted(src.glob("bev_*.png")):
            dst = figures / label / png.name
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(png, dst)
            copied.append(dst)
        if not copied:
            copied = sorted((figures / label).glob("bev_*.png"))
        for dst in copied:
            rel = dst.relative_to(doc_dir) if dst.is_relative_to(doc_dir) else dst
            links.append(f"![{label} {dst.stem}]({rel.as_posix()})")
    return links


def write_results(runs: Path, out_md: Path, figures: Path | None = None, command: str = "",
                  notes: Path | None = None) -> str:
    """Write ``out_md`` (and copy figures) from the run outputs in ``runs``; return the Markdown text.

    ``notes``: a hand-written Markdown file (the analysis: what limits the figures) inserted after the
    targets table; it must not restate numbers, which only come from the run outputs.
    """
    runs = Path(runs)
    if not runs.is_dir():
        raise FileNotFoundError(f"runs folder {runs} does not exist")
    paper = load_paper_runs(runs)
    realworld = load_realworld(runs)
    parts = ["# Results (CPU scale)", "",
             (f"Generated by `{command or 'dearllava results'}` from the run outputs in `{runs}`; "
              "do not edit by hand. How the runs were made: `docs/REPRODUCE.md`."), ""]
    parts += ["## Targets", "", targets_section(paper, realworld), ""]
    if notes is not None and Path(notes).is_file():
        parts += [Path(notes).read_text(encoding="utf-8").strip(), ""]
    parts += ["## The planner learns its loss", "",
              loss_section(paper, load_loss_gaps(runs), load_paper_runs(runs, "paper_hunter")), ""]
    check = load_paper_runs(runs, "paper-check")
    if check:
        parts += [("## A second draw of the test (`paper-check`: the `paper` protocol on 8 other evaluation worlds, "
                   "indoor and forest 1002-1005, 336 episodes; point robot)"), "", paper_check_section(check), ""]
    missing = [label for label in ("iplanner", "vlm", "vlm-mean", "vlm-rgb", *EXTRA_ROWS) if label not in paper]
    learned_rows = [x for x in LOSS_ROWS if x not in (*EXTRA_ROWS, "oracle", "straight")]
    parts += ["## SPL on the `paper` suite (168 episodes: 2 indoor + 2 forest scenarios, 42 goals each)", "",
              spl_table(paper, ("iplanner", "vlm", "vlm-mean", *EXTRA_ROWS, *learned_rows, "oracle", "straight"),
                        {k: PAPER_SPL[k] for k in ("iplanner", "vlm", "vlm-mean")}, skip_missing=True), "",
              "Paper rows (italic) are the paper's figures on its own simulator and 7B model, for reading only."
              + (f" Rows without a run in this runs folder ({', '.join(f'`{m}`' for m in missing)}) are in "
                 "`docs/results_history.md` with the session that measured them." if missing else ""), ""]
    ratio = ratio_to_iplanner(paper, "vlm")
    if ratio:
        parts += ["VLM SPL as a share of iPlanner's: "
                  + ", ".join(f"{c} {100 * ratio[s]:.1f}%" for c, s in zip(PAPER_COLUMNS, PAPER_SCENARIOS)), ""]
    if "vlm-rgb" in paper or "vlm" in paper:
        parts += ["## Depth vs RGB input (SPL)", "", spl_table(paper, ("vlm-rgb", "vlm"), PAPER_RGB), ""]
    parts += ["## `realworld` suite (the paper's real-world trials, in simulation)", ""]
    parts += [realworld_table(realworld) if realworld else "not run", ""]
    if realworld:
        parts += [f"Paper (real robot): SR {100 * PAPER_REALWORLD_SR:.1f}% (23/35).", ""]
    rows = []
    for metrics in sorted((runs / "train").glob("*/metrics.csv")):
        if _is_grounding_run(metrics):  # answer-token loss, not the imperative loss: docs/grounding.md
            continue
        t = training_summary(metrics)
        rows.append(f"| {metrics.parent.name} | {t['epochs']} | {t['samples']} | {t['wall_min']:.1f} | "
                    f"{t['samples_per_s']:.1f} | {t['val_first']:.3f} | {t['val_best']:.3f} | "
                    f"{100 * t['val_drop']:.0f}% |")
    if rows:
        parts += ["## Training runs", "",
                  "| run | epochs | samples seen | wall (min) | samples/s | val loss (epoch 1) | best val loss | drop |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|", *rows, ""]
    for label, run in paper.items():
        s = run.summary
        parts.append(f"- `{label}`: success {100 * s['success_rate']:.1f}%, collision "
                     f"{100 * s['collision_rate']:.1f}%, fear stops {100 * s['fear_stop_rate']:.1f}%, "
                     f"timeouts {100 * s['timeout_rate']:.1f}%, planner latency "
                     f"{1000 * s['latency_mean_s']:.1f} ms mean")
    parts.append("")
    if figures is not None:
        links = copy_figures(runs, Path(figures), out_md.parent)
        if links:
            parts += ["## Bird's-eye plots", "", *links, ""]
    text = "\n".join(parts)
    out_md.parent.mkdir(parents=True, exist_ok=True)
    out_md.write_text(text, encoding="utf-8")
    return text
