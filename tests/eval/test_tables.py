"""docs/RESULTS.md generation from saved run outputs (real files written by the test)."""

import json

import pytest

from dearllava.errors import DataFormatError
from dearllava.eval.tables import (
    LOSS_LEARNED,
    PAPER_SCENARIOS,
    ROW_NAMES,
    load_paper_runs,
    ratio_to_iplanner,
    write_results,
)


def _results(path, spls, episodes=42):
    scen = {s: {"world": s.replace("-", ":"), "summary": {"spl": v, "episodes": episodes}} for s, v in zip(PAPER_SCENARIOS, spls)}
    summary = {"episodes": episodes * 4, "spl": sum(spls) / 4, "success_rate": 1.0, "collision_rate": 0.0,
               "fear_stop_rate": 0.0, "timeout_rate": 0.0, "latency_mean_s": 0.01}
    path.mkdir(parents=True)
    (path / "results.json").write_text(json.dumps({"format": "x", "scenarios": scen, "summary": summary}))


def test_tables_ratios_and_targets(tmp_path):
    _results(tmp_path / "eval/paper/iplanner", [0.9, 0.8, 1.0, 0.5])
    _results(tmp_path / "eval/paper/vlm", [0.9, 0.78, 0.95, 0.6])
    _results(tmp_path / "eval/paper/vlm-mean", [0.5, 0.5, 0.5, 0.5])
    runs = load_paper_runs(tmp_path)
    ratio = ratio_to_iplanner(runs, "vlm")
    assert ratio["indoor-1001"] == pytest.approx(0.975)
    assert ratio["forest-1000"] == pytest.approx(0.95)
    text = write_results(tmp_path, tmp_path / "RESULTS.md")
    assert "| Ours (attention pooling, depth) | 0.9000 | 0.7800 | 0.9500 | 0.6000 | 0.8075 | 168 |" in text
    # forest S3 is at 95% < 97%: the target is reported as missed, not hidden
    assert "| VLM >= 97% of iPlanner's SPL on every scenario |" in text and "**missed**" in text
    assert "attention pooling beats mean pooling (mean SPL) | 0.8075 vs 0.5000 | met |" in text
    assert "depth beats RGB (mean SPL) | not run | not measured |" in text
    assert (tmp_path / "RESULTS.md").read_text() == text


def test_malformed_results_names_file(tmp_path):
    bad = tmp_path / "eval/paper/vlm"
    bad.mkdir(parents=True)
    (bad / "results.json").write_text("{not json")
    with pytest.raises(DataFormatError, match="results.json:1"):
        load_paper_runs(tmp_path)


def test_learning_the_loss_section_measures_against_the_loss_optimum(tmp_path):
    _results(tmp_path / "eval/paper/lossopt-g0.5", [0.9, 0.7, 0.9, 1.0])  # mean 0.875
    _results(tmp_path / f"eval/paper/{LOSS_LEARNED}", [0.7, 0.6, 0.8, 0.8])  # mean 0.725 >= 0.7
    _results(tmp_path / "eval/paper/iplanner-recipe", [0.8, 0.7, 0.8, 0.9])  # mean 0.8: VLM < 0.97x
    gap = {"pairs": 96, "planner": {"total": 1.2}, "optimum": {"total": 0.6}, "straight": {"total": 3.0},
           "ratio": 2.0, "crossing_rate": 0.05, "goal_source": "odometry"}
    (tmp_path / "eval/loss_gap").mkdir(parents=True)
    (tmp_path / f"eval/loss_gap/{LOSS_LEARNED}.json").write_text(json.dumps(gap))
    text = write_results(tmp_path, tmp_path / "RESULTS.md")
    assert "| VLM SPL >= 0.8 x the reference's | 0.7250 vs 0.8 x 0.8750 = 0.7000 | met |" in text
    assert "| VLM collisions <= 10% | 0.0% | met |" in text
    assert "| VLM >= 0.97 x PlannerNet (same recipe) | 0.7250 vs 0.8000 | **missed** |" in text
    assert (f"| `{LOSS_LEARNED}` loss on unseen-world frames <= 1.5 x optimum | 2.00 x (1.200 vs 0.600, 96 pairs)"
            " | **missed** |") in text
    assert "| Ours on `tiny-sim`, new recipe with optimum distillation | not run |" in text


def test_training_runs_table_lists_planner_runs_and_skips_grounding_runs(tmp_path):
    for name, loss in (("planning-x", "total"), ("grounding-x", "answer")):
        run = tmp_path / "train" / name
        run.mkdir(parents=True)
        (run / "metrics.csv").write_text(f"epoch,train_{loss},val_{loss},train_samples,epoch_time_s\n"
                                         "1,2.0,1.5,100,10\n2,1.5,1.2,100,10\n")
    text = write_results(tmp_path, tmp_path / "RESULTS.md")
    assert "| planning-x | 2 | 200 | 0.3 | 10.0 | 1.500 | 1.200 | 20% |" in text
    assert "grounding-x" not in text


def test_figures_of_runs_without_plots_keep_the_ones_copied_before(tmp_path):
    """Regenerating from archived runs (no PNGs) links the plots an earlier call copied; new PNGs replace them."""
    runs, doc = tmp_path / "runs", tmp_path / "docs"
    _results(runs / "eval/paper/oracle", [1.0, 1.0, 1.0, 1.0])
    _results(runs / "eval/paper/straight", [0.3, 0.3, 0.3, 0.3])
    (runs / "eval/paper/straight/bev_indoor-1000.png").write_bytes(b"new")
    kept = doc / "results/oracle/bev_forest-1000.png"
    kept.parent.mkdir(parents=True)
    kept.write_bytes(b"old")
    md = write_results(runs, doc / "RESULTS.md", figures=doc / "results")
    assert "![oracle bev_forest-1000](results/oracle/bev_forest-1000.png)" in md
    assert "![straight bev_indoor-1000](results/straight/bev_indoor-1000.png)" in md
    assert (doc / "results/straight/bev_indoor-1000.png").read_bytes() == b"new" and kept.read_bytes() == b"old"


def test_paper_check_runs_get_their_own_table_and_stay_out_of_the_paper_tables(tmp_path):
    _results(tmp_path / f"eval/paper/{LOSS_LEARNED}", [0.7, 0.6, 0.8, 0.8])
    _results(tmp_path / "eval/paper-check/planning-onpolicy", [0.6, 0.6, 0.7, 0.7], episodes=84)
    text = write_results(tmp_path, tmp_path / "RESULTS.md")
    table = text.split("## A second draw of the test")[1].split("\n## ")[0]
    assert "| Ours on `tiny-sim-depth`, `planning-new5` one pass over its own closed-loop drives" in table
    assert "| 336 | 0.6500 | 100.0% | 0.0% | 0.0% | 0.0% |" in table and ROW_NAMES[LOSS_LEARNED] not in table
    assert "0.6500" not in text.split("## A second draw of the test")[0]  # not a `paper` row
