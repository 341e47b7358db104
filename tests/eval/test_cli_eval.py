import json

from eval_world_data import small_world

from dearllava.cli.main import main
from dearllava.sim.worldio import export_world


def test_cli_eval_samples_episodes_in_a_world_folder(tmp_path, capsys):
    folder = tmp_path / "small_world"
    export_world(small_world(), folder)
    out = tmp_path / "out"
    rc = main(["eval", "--planner", "oracle", "--world", str(folder), "--episodes", "2", "--seed", "0",
               "--min-distance", "3", "--max-distance", "8", "--out", str(out),
               "--save-scenario", str(tmp_path / "sc.json")])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "SPL" in printed and "| **all** | 2 |" in printed
    res = json.loads((out / "results.json").read_text())
    assert res["summary"]["episodes"] == 2 and res["summary"]["success_rate"] == 1.0
    # the saved scenario file evaluates the same episodes (resumes into a second folder)
    rc = main(["eval", "--planner", "straight", "--scenario", str(tmp_path / "sc.json"), "--out", str(tmp_path / "o2")])
    assert rc == 0


def test_cli_eval_bad_scenario_is_one_line_error(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "dearllava-scenario/1", "world": "indoor:1000", "episodes": [{"start": [0, 0]}]}')
    rc = main(["eval", "--planner", "oracle", "--scenario", str(bad), "--out", str(tmp_path / "o")])
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert str(bad) in err and "\n" not in err


def test_cli_eval_reverse_speed_lets_the_hunter_turn_where_it_collided(tmp_path, capsys):
    """`paper` episode indoor-1000/15 (the oracle's path): forward only, the Hunter SE's 1.3 m turning
    radius puts its footprint into a wall; with --reverse-speed it backs up and reaches the goal."""
    from dearllava.eval.scenario import Scenario, save_scenario
    from dearllava.eval.suites import get_suite

    paper = {s.name: s for s in get_suite("paper")}["indoor-1000"]
    save_scenario(Scenario("indoor-1000-15", paper.world, [paper.episodes[15]]), tmp_path / "sc.json")
    outcome = {}
    for rev in ("0", "0.3"):
        out = tmp_path / f"rev{rev}"
        rc = main(["eval", "--planner", "oracle", "--scenario", str(tmp_path / "sc.json"), "--robot", "hunter",
                   "--reverse-speed", rev, "--out", str(out)])
        assert rc == 0
        run = json.loads((out / "run.json").read_text())
        assert run["episode_config"]["follower"]["reverse_speed"] == float(rev)  # a resume never mixes the two
        (ep,) = json.loads((out / "results.json").read_text())["scenarios"]["indoor-1000-15"]["episodes"]
        outcome[rev] = ep["reason"]
    assert outcome == {"0": "collision", "0.3": "success"}
    capsys.readouterr()
    assert main(["eval", "--planner", "oracle", "--scenario", str(tmp_path / "sc.json"), "--robot", "hunter",
                 "--reverse-speed", "-1", "--out", str(tmp_path / "bad")]) == 2
    assert "reverse-speed" in capsys.readouterr().err
