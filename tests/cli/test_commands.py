"""Every ``dearllava`` subcommand once, with a tiny budget, as users call it (``main([...])``): the exit
code and what it prints and writes. The chained runs (collect -> train -> eval -> results) are the
session fixtures of ``conftest.py``."""

from __future__ import annotations

import json

from cli_helpers import SCENARIO, cli

from dearllava.models.grounding.mirror import AGENT_FUSE, AGENT_SHIFT_MIRROR


def test_collect(collected):
    run, env = collected
    run.check()
    assert "wrote 6 frames of maze:2" in run.out
    assert len(list((env / "depth").glob("*.png"))) == 6 and (env / "odom_ground_truth.txt").is_file()
    assert list((env / "maps" / "data").glob("*_map.txt"))


def test_data_info(env_dir):
    run = cli("data", "info", env_dir, "--check").check()
    assert "images      6 (depth + rgb); train 5, val 1" in run.out
    assert "pairs       30 (5 goals per image): train 25, val 5" in run.out
    assert "image size  256 x 144 (W x H)" in run.out and "check       all 6 frames read" in run.out


def test_train_iplanner(trained_iplanner):
    run, out = trained_iplanner
    run.check()
    assert run.out.startswith("training iplanner on 25 pairs (5 images), validating on 5")
    assert "done: 1 epochs" in run.out
    for ckpt in ("last", "best"):
        assert json.loads((out / ckpt / "config.json").read_text())["planner"] == "iplanner"
    assert (out / "metrics.csv").read_text().count("\n") == 2  # header + epoch 1


def test_train_vlm(trained_vlm):
    run, out = trained_vlm
    run.check()
    assert run.out.startswith("training vlm on 25 pairs (5 images), validating on 5") and "done: 1 epochs" in run.out
    cfg = json.loads((out / "last" / "config.json").read_text())
    assert cfg["planner"] == "vlm" and cfg["backbone"] == "tiny" and cfg["adapter"] == "planning"
    assert (out / "last" / "adapter" / "adapter_model.safetensors").is_file()


def test_train_keeps_every_epoch_then_averages_them(env_dir, tmp_path):
    out = tmp_path / "kept"
    cli("train", "--planner", "iplanner", "--data", env_dir, "--out", out, "--epochs", "2", "--max-steps", "1",
        "--batch-size", "4", "--num-workers", "0", "--no-progress", "--image-size", "144", "256",
        "--keep-epochs").check()
    epochs = sorted(p.name for p in (out / "epochs").iterdir())
    assert epochs == ["epoch_001", "epoch_002"] and not (out / "epochs" / "epoch_001" / "trainer_state.pt").exists()
    cli("model", "average", out / "epochs" / "epoch_001", out / "epochs" / "epoch_002", "--out", tmp_path / "avg").check()
    assert json.loads((tmp_path / "avg" / "averaged.json").read_text())["weights"] == "uniform"
    from safetensors.torch import load_file

    avg, last = (load_file(str(d / "model.safetensors")) for d in (tmp_path / "avg", out / "epochs" / "epoch_002"))
    counters = [k for k in last if not last[k].is_floating_point()]
    assert counters and all(int(avg[k]) == int(last[k]) for k in counters)  # BatchNorm counters: the last epoch's


def test_train_refuses_an_option_the_planner_cannot_honour(env_dir, tmp_path):
    run = cli("train", "--planner", "iplanner", "--modality", "rgb", "--data", env_dir, "--out", tmp_path / "r",
              "--epochs", "1", "--no-progress")
    assert run.rc == 2 and "--modality must be depth or both" in run.err


def test_eval_with_a_trained_checkpoint_and_a_gif(evaluated):
    run, out = evaluated
    run.check()
    assert f"| {SCENARIO} | 1 |" in run.out and "SPL " in run.out
    results = json.loads((out / "results.json").read_text())
    assert results["summary"]["episodes"] == 1
    assert (out / f"bev_{SCENARIO}.png").is_file() and (out / f"episode_{SCENARIO}_0.gif").stat().st_size > 1000
    again = cli("eval", "--planner", "straight", "--scenario", "nosuchsuite", "--out", out.parent / "x")
    assert again.rc == 2 and "nosuchsuite" in again.err and len(again.err.strip().splitlines()) == 1


def test_loss_gap(env_dir, iplanner_checkpoint, tmp_path):
    out = tmp_path / "gap.json"
    run = cli("loss-gap", "--planner", f"iplanner:{iplanner_checkpoint}", "--data", env_dir, "--limit", "4",
              "--out", out).check()
    assert "4 pairs" in run.out and "optimum" in run.out
    gap = json.loads(out.read_text())
    assert gap["pairs"] == 4


def test_results_from_the_runs_folder(runs, evaluated, trained_iplanner, trained_vlm, tmp_path):
    evaluated[0].check()
    out, notes = tmp_path / "RESULTS.md", tmp_path / "notes.md"
    notes.write_text("hand-written notes\n")
    run = cli("results", "--runs", runs, "--out", out, "--figures", tmp_path / "fig", "--notes", notes).check()
    assert f"wrote {out}" in run.out
    text = out.read_text()
    assert text.startswith("# Results (CPU scale)") and "hand-written notes" in text
    row = next(line for line in text.splitlines() if line.startswith("| iPlanner (PlannerNet) |"))
    assert row.endswith("| 1 |")  # the one evaluated episode, read from RUNS/eval/paper/iplanner
    assert "| iplanner | 1 |" in text and "| vlm | 1 |" in text  # training runs from RUNS/train/*/metrics.csv
    assert (tmp_path / "fig" / "iplanner" / f"bev_{SCENARIO}.png").is_file()


def test_navigate(tmp_path):
    from dearllava.cli.demo import DEMO_QUERY, DEMO_START, DEMO_WORLD

    start = ",".join(str(v) for v in DEMO_START)
    run = cli("navigate", "--world", DEMO_WORLD, "--query", DEMO_QUERY, f"--start={start}", "--no-reground",
              "--out", tmp_path).check()
    assert f"'{DEMO_QUERY}' in {DEMO_WORLD}" in run.out and "indicators:" in run.out
    trace = json.loads((tmp_path / "trace.json").read_text())
    assert trace["indicators"]["I"] is True
    assert (tmp_path / "topview.png").is_file() and (tmp_path / "grounding_0.png").is_file()


def test_demo(tmp_path):
    run = cli("demo", "--out", tmp_path).check()
    assert "[demo] grounding answer:" in run.out and '"SR": true' in run.out
    assert (tmp_path / "trace.json").is_file()


def test_grounding_collect_eval_and_goal_error(grounding_samples, tmp_path):
    from dearllava.agent.checkpoints import DEFAULT_CHECKPOINT_ROOT

    run, samples = grounding_samples
    run.check()
    assert (samples / "train" / "samples.jsonl").is_file() and (samples / "val" / "samples.jsonl").is_file()
    metrics = tmp_path / "metrics.json"
    ev = cli("grounding", "eval", "--checkpoint", DEFAULT_CHECKPOINT_ROOT / "grounding", "--data", samples / "val",
             "--limit", "2", "--out", metrics).check()
    assert ev.out.startswith("2 samples: grounding: acc@IoU>=0.5")
    m = json.loads(metrics.read_text())
    assert m["num_positive"] + m["num_negative"] == 2 and 0.0 <= m["accuracy_iou50"] <= 1.0
    report = tmp_path / "goal.json"
    cli("grounding", "goal-error", "--data", samples / "val", "--true-boxes-only", "--limit", "2",
        "--out", report).check()
    rep = json.loads(report.read_text())
    assert rep["samples"] >= 1 and set(rep["true"]) == {"depth_mode", "centre_window"}


def test_model_info():
    run = cli("model", "info", "--backbone", "llava-v1.6-vicuna-7b", "--json").check()
    info = json.loads(run.out)
    assert info["parameters"]["lora"] == 12_582_912
    text = cli("model", "info", "--backbone", "tiny").check()
    assert "tokens" in text.out


def test_world_show_and_export(tmp_path):
    run = cli("world", "export", "maze:2", "--out", tmp_path / "w").check()
    assert (tmp_path / "w" / "world.json").is_file() and str(tmp_path / "w") in run.out
    cli("world", "show", tmp_path / "w", "--out", tmp_path / "top.png").check()
    assert (tmp_path / "top.png").stat().st_size > 10_000
    bad = cli("world", "show", "nowhere:1", "--out", tmp_path / "x.png")
    assert bad.rc == 2 and "unknown world family" in bad.err


def test_navigate_with_the_papers_plans_and_with_refine_options(tmp_path):
    from dearllava.cli.demo import DEMO_QUERY, DEMO_START, DEMO_WORLD

    start = ",".join(str(v) for v in DEMO_START)
    run = cli("navigate", "--world", DEMO_WORLD, "--query", DEMO_QUERY, f"--start={start}", "--no-reground",
              "--no-refine", "--out", tmp_path).check()
    assert "indicators:" in run.out
    assert json.loads((tmp_path / "trace.json").read_text())["indicators"]["I"] is True
    bad = cli("navigate", "--world", DEMO_WORLD, "--query", DEMO_QUERY, f"--start={start}", "--refine", "colour=red",
              "--out", tmp_path / "bad")
    bad.check(2)  # a configuration error: one line, exit code 2
    assert "unknown option 'colour'" in bad.err and bad.err.count("\n") == 1
    both = cli("navigate", "--world", DEMO_WORLD, "--query", DEMO_QUERY, "--refine", "iterations=5", "--no-refine",
               "--out", tmp_path / "both")
    both.check(2)  # argparse: not allowed together
    assert "not allowed with" in both.err


def test_navigate_passes_the_mirror_the_goal_clearance_and_the_reverse_speed_to_the_agent(tmp_path, monkeypatch):
    """The agent the suite runs with: the defaults (mirrored view, goal clearance, no reversing) and each flag."""
    from dearllava.agent import realworld
    from dearllava.cli.main import main
    from dearllava.eval.suites_realworld import summary_table

    seen = []

    def fake_run(agent, out, follower=None, **kwargs):
        mirrored = agent.config.mirror_plans
        seen.append((agent.config.mirror.enabled, agent.config.goal_clearance, agent.grounder.mirror.shift_px,
                     agent.grounder.mirror.fuse, agent.grounder.mirror.shift_mirror,
                     None if follower is None else (follower.reverse_speed, follower.reverse_on),
                     None if mirrored is None else (mirrored.agree_m, agent.planner.name)))
        return summary_table([])

    monkeypatch.setattr(realworld, "run_realworld", fake_run)
    assert main(["navigate", "--suite", "realworld", "--out", str(tmp_path / "a")]) == 0
    assert main(["navigate", "--suite", "realworld", "--no-mirror", "--no-goal-clearance", "--reverse-speed", "0.3",
                 "--reverse-on", "behind", "--view-shift", "0", "--fuse", "consensus", "--shift-mirror",
                 "--mirror-plans", "agree_m=0.7", "--out", str(tmp_path / "b")]) == 0
    assert seen == [(True, True, 8, AGENT_FUSE, AGENT_SHIFT_MIRROR, None, None),
                    (False, False, 0, "consensus", True, (0.3, "behind"), (0.7, "vlm+mirror+refine"))]
