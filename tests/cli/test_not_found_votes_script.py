"""scripts/not_found_votes.py: one evaluation that grounded every view gives the metrics of every vote count."""

import json
import subprocess
import sys
from pathlib import Path

import pytest


def test_the_script_refuses_one_evaluation_for_every_vote_count(grounding_samples, tmp_path):
    """``grounding eval --not-found-votes 6`` records every view; the script's row for a count equals the
    evaluation run with that count (grounding_samples: real renders of office:900, tests/cli/conftest.py)."""
    from dearllava.agent.checkpoints import DEFAULT_CHECKPOINT_ROOT

    _, samples = grounding_samples
    ckpt = DEFAULT_CHECKPOINT_ROOT / "grounding"
    views = ["--mirror", "--view-shift", "8", "--shift-mirror", "--fuse", "consensus"]
    runs = {}
    for k in (0, 6):
        pred, out = tmp_path / f"pred{k}.jsonl", tmp_path / f"m{k}.json"
        subprocess.run([sys.executable, "-m", "dearllava.cli.main", "grounding", "eval", "--checkpoint", str(ckpt),
                        "--data", str(samples / "val"), "--limit", "6", *views, "--not-found-votes", str(k),
                        "--predictions", str(pred), "--out", str(out)], check=True, capture_output=True)
        runs[k] = json.loads(out.read_text())
    records = [json.loads(line) for line in (tmp_path / "pred6.jsonl").read_text().splitlines()]
    assert all(len(r["views"]) == 6 for r in records)
    script = Path(__file__).resolve().parents[2] / "scripts" / "not_found_votes.py"
    table = tmp_path / "votes.json"
    done = subprocess.run([sys.executable, str(script), str(tmp_path / "pred6.jsonl"), "--out", str(table)],
                          check=True, capture_output=True, text=True)
    assert done.stdout.startswith("votes  acc@0.5")
    rows = json.loads(table.read_text())
    assert sorted(rows, key=int) == [str(k) for k in range(7)]
    for k in (0, 6):
        for key in ("correct_positive", "not_found_precision", "not_found_recall", "mean_iou"):
            assert rows[str(k)][key] == pytest.approx(runs[k][key]), (k, key)
    bare = tmp_path / "bare.jsonl"  # an evaluation without further views records none
    bare.write_text(json.dumps({k: v for k, v in records[0].items() if k != "views"}) + "\n")
    lacking = subprocess.run([sys.executable, str(script), str(bare)], capture_output=True, text=True, check=False)
    assert lacking.returncode != 0 and "no 'views'" in lacking.stderr
