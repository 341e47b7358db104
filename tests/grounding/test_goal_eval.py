"""Goal error of the projection rules on re-rendered sample views (``dearllava grounding goal-error``)."""

import json

import numpy as np
import pytest

from dearllava.eval.goal_error import goal_error_eval, goal_error_markdown
from dearllava.models.grounding.answer import parse_answer
from dearllava.models.grounding.projection import ProjectionConfig
from dearllava.sim.grounding_samples import GroundingCollectConfig, collect_grounding_samples


@pytest.fixture(scope="module")
def sample_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("goal-eval")
    collect_grounding_samples(["indoor:1"], out, seed=3, config=GroundingCollectConfig(views_per_world=4, width=160,
                                                                                      height=90))
    return out


class NotFoundGrounder:
    def ground(self, rgb, query):
        return parse_answer("not found")


def test_true_boxes_are_rerendered_and_scored_per_rule(sample_dir):
    meta = json.loads((sample_dir / "meta.json").read_text())
    positives = meta["worlds"]["indoor:1"]["positives"]
    records = []
    rules = {"depth_mode": ProjectionConfig(), "centre_window": ProjectionConfig(rule="centre_window")}
    rep = goal_error_eval([sample_dir], rules, grounder=NotFoundGrounder(), records=records)
    assert rep["samples"] == positives == len(records) and rep["box_mismatch"] == 0
    for rule in rules:
        t = rep["true"][rule]
        assert t["samples"] == positives and t["goals"] + sum(t["not_found"].values()) == positives
        assert t["median_m"] is not None and 0.0 <= t["median_m"] < 1.0  # the true box, indoors: near the entity
        assert t["p90_m"] >= t["median_m"]
        p = rep["predicted"][rule]
        assert p["goals"] == 0 and p["not_found"] == {"answer_not_found": positives}
        assert rep["per_world"]["indoor:1"]["true"][rule]["samples"] == positives
    errs = [r["true:depth_mode"] for r in records if isinstance(r["true:depth_mode"], float)]
    assert np.median(errs) == pytest.approx(rep["true"]["depth_mode"]["median_m"])
    md = goal_error_markdown(rep)
    assert "| true | depth_mode |" in md and "| predicted | centre_window |" in md


class FixedBoxGrounder:
    """Answers one box for every view: correct exactly where the true box overlaps it at IoU >= 0.5."""

    def __init__(self, box):
        self.box = box

    def ground(self, rgb, query):
        return parse_answer("[" + ", ".join(f"{v:.2f}" for v in self.box) + "]")


def test_correct_boxes_are_the_predicted_ones_at_iou_half(sample_dir):
    from dearllava.data.grounding import read_samples
    from dearllava.models.grounding.answer import Box, iou

    positives = [s for s in read_samples(sample_dir) if s.box is not None and s.entity_id is not None]
    answer = parse_answer("[" + ", ".join(f"{v:.2f}" for v in positives[0].box) + "]").box
    want = [i for i, s in enumerate(positives) if iou(answer, Box(*s.box)) >= 0.5]
    assert 1 <= len(want) < len(positives)  # the first sample's box, and not every other sample's
    records = []
    rep = goal_error_eval([sample_dir], {"depth_mode": ProjectionConfig()}, grounder=FixedBoxGrounder(answer.as_list()),
                          records=records)
    c, p = rep["correct"]["depth_mode"], rep["predicted"]["depth_mode"]
    assert c["samples"] == len(want) and p["samples"] == len(positives)
    assert [i for i, r in enumerate(records) if r["iou"] >= 0.5] == want
    errs = [records[i]["correct:depth_mode"] for i in want if isinstance(records[i]["correct:depth_mode"], float)]
    assert c["goals"] == len(errs) and c["median_m"] == pytest.approx(float(np.median(errs)))
    assert all(records[i]["correct:depth_mode"] == records[i]["predicted:depth_mode"] for i in want)
    assert "| correct | depth_mode | " + str(len(want)) + " |" in goal_error_markdown(rep)


def test_cli_goal_error_true_boxes_only(sample_dir, tmp_path, capsys):
    from dearllava.cli.main import main

    out = tmp_path / "goal.json"
    assert main(["grounding", "goal-error", "--data", str(sample_dir), "--true-boxes-only", "--limit", "3",
                 "--out", str(out)]) == 0
    rep = json.loads(out.read_text())
    assert rep["samples"] == 3 and set(rep["true"]) == {"depth_mode", "centre_window"} and "predicted" not in rep
    assert "| true | depth_mode | 3 |" in capsys.readouterr().out
    assert main(["grounding", "goal-error", "--data", str(sample_dir), "--true-boxes-only", "--rules", "median"]) == 2
    spec = "depth_mode[mode_line_share=0.25,mode_fallback=widest]"
    assert main(["grounding", "goal-error", "--data", str(sample_dir), "--true-boxes-only", "--limit", "3",
                 "--rules", "depth_mode", spec, "--out", str(out)]) == 0
    rep = json.loads(out.read_text())
    assert set(rep["true"]) == {"depth_mode", spec} and rep["true"][spec]["samples"] == 3
    for bad in ("depth_mode[share=1]", "depth_mode[mode_fallback=farthest]", "depth_mode[mode_line_share=2"):
        assert main(["grounding", "goal-error", "--data", str(sample_dir), "--true-boxes-only", "--rules", bad]) == 2
