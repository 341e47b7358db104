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
