import json

import pytest
from eval_test_planners import InterruptAfter, RaisingPlanner

from dearllava.errors import ConfigError
from dearllava.eval.runner import EPISODES_FILE, EvalOptions, evaluate

STABLE_KEYS = ("key", "reason", "spl", "shortest_m", "driven_m", "num_plans", "time_s", "final_pose", "driven_path")


def stable(records):
    return [{k: r[k] for k in STABLE_KEYS} for r in records]


def test_results_do_not_depend_on_worker_count(tmp_path, small_scenario):
    one = evaluate([small_scenario], "oracle", tmp_path / "w1", EvalOptions(workers=1))
    two = evaluate([small_scenario], "oracle", tmp_path / "w2", EvalOptions(workers=2))
    assert stable(one.records["small"]) == stable(two.records["small"])
    res = json.loads((tmp_path / "w2" / "results.json").read_text())
    assert res["summary"]["episodes"] == 4 and res["summary"]["spl"] > 0.95
    assert (tmp_path / "w2" / "results.md").read_text().count("| small |") == 1
    assert (tmp_path / "w2" / "bev_small.png").stat().st_size > 10_000


def test_failing_planner_fails_each_episode_and_run_goes_on(tmp_path, small_scenario):
    run = evaluate([small_scenario], RaisingPlanner(), tmp_path / "r", EvalOptions(limit=2))
    recs = run.records["small"]
    assert [r["reason"] for r in recs] == ["planner_error", "planner_error"]
    assert "model exploded" in recs[0]["message"]
    res = json.loads((tmp_path / "r" / "results.json").read_text())
    assert res["summary"]["planner_error_rate"] == 1.0 and res["summary"]["spl"] == 0.0


def test_interrupted_run_keeps_finished_episodes_and_resumes(tmp_path, small_scenario):
    out = tmp_path / "resume"
    with pytest.raises(KeyboardInterrupt):
        evaluate([small_scenario], InterruptAfter(2), out, EvalOptions())
    lines = (out / EPISODES_FILE).read_text().splitlines()
    assert len(lines) == 2
    # a torn last line (killed while writing) is dropped, not fatal
    with open(out / EPISODES_FILE, "a") as f:
        f.write('{"key": "small/2", "reas')
    run = evaluate([small_scenario], "oracle", out, EvalOptions())
    assert run.skipped == 2 and run.ran == 2
    assert len((out / EPISODES_FILE).read_text().splitlines()) == 4
    fresh = evaluate([small_scenario], "oracle", tmp_path / "fresh", EvalOptions())
    assert stable(run.records["small"]) == stable(fresh.records["small"])


def test_output_folder_of_another_run_is_refused(tmp_path, small_scenario):
    evaluate([small_scenario], "straight", tmp_path / "x", EvalOptions(limit=1))
    with pytest.raises(ConfigError, match="different evaluation"):
        evaluate([small_scenario], "oracle", tmp_path / "x", EvalOptions(limit=1))
    run = evaluate([small_scenario], "oracle", tmp_path / "x", EvalOptions(limit=1, fresh=True))
    assert run.ran == 1
