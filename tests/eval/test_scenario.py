import json

import pytest

from dearllava.errors import DataFormatError, UnreachableGoalError
from dearllava.eval.scenario import (
    EpisodeSpec,
    Scenario,
    load_scenario,
    prepare_scenario,
    sample_episodes,
    save_scenario,
)
from dearllava.eval.suites import SUITES, get_suite, register_suite, suite_names
from dearllava.sim.robot import HunterSEConfig, PointRobotConfig


def write(tmp_path, data, name="s.json"):
    p = tmp_path / name
    p.write_text(data if isinstance(data, str) else json.dumps(data))
    return p


def test_roundtrip(tmp_path, small_scenario):
    p = save_scenario(small_scenario, tmp_path / "a" / "small.json")
    back = load_scenario(p)
    assert back.world == "small" and back.name == "small" and back.pedestrians is True
    assert [e.start for e in back.episodes] == [e.start for e in small_scenario.episodes]
    assert [e.goal for e in back.episodes] == [e.goal for e in small_scenario.episodes]


@pytest.mark.parametrize(
    "content, message",
    [
        ("{\n \"format\": \"dearllava-scenario/1\",\n \"world\": \"indoor:1\",\n oops}", "invalid JSON at line 4"),
        ({"format": "other/1", "world": "indoor:1", "episodes": [{"start": [0, 0, 0], "goal": [1, 1, 0]}]}, "format"),
        ({"format": "dearllava-scenario/1", "episodes": [{"start": [0, 0, 0], "goal": [1, 1, 0]}]}, "world"),
        ({"format": "dearllava-scenario/1", "world": "indoor:1", "episodes": []}, "non-empty"),
        ({"format": "dearllava-scenario/1", "world": "indoor:1", "episodes": [{"start": [0, 0, 0]}]}, r"episodes\[0\] has no \"goal\""),
        ({"format": "dearllava-scenario/1", "world": "indoor:1", "episodes": [{"start": [0, 0], "goal": [1, 1, 0]}]}, r"episodes\[0\].start"),
        ({"format": "dearllava-scenario/1", "world": "indoor:1",
          "episodes": [{"start": [0, 0, 0], "goal": [1, 1, 0]}, {"start": [0, 0, 0], "goal": [1, "x", 0]}]}, r"episodes\[1\].goal"),
        ({"format": "dearllava-scenario/1", "world": "indoor:1", "pedestrians": "no",
          "episodes": [{"start": [0, 0, 0], "goal": [1, 1, 0]}]}, "pedestrians"),
    ],
)
def test_bad_files_name_file_and_entry(tmp_path, content, message):
    p = write(tmp_path, content)
    with pytest.raises(DataFormatError, match=message) as info:
        load_scenario(p)
    assert str(p) in str(info.value)


def test_missing_file():
    with pytest.raises(FileNotFoundError):
        load_scenario("/nonexistent/scenario.json")


def test_unreachable_goal_rejected_at_load(small_env):
    sc = Scenario("bad", "small", [EpisodeSpec((1.5, 4.0, 0.0), (10.5, 4.0, 0.0)),
                                   EpisodeSpec((1.5, 4.0, 0.0), (6.0, 4.0, 0.0))],  # goal inside the block
                  source="/data/bad.json", env=small_env)
    with pytest.raises(UnreachableGoalError, match=r"/data/bad.json: episodes\[1\]"):
        prepare_scenario(sc, PointRobotConfig())


def test_start_in_collision_rejected(small_env):
    # Hunter SE at 0.55 m from the block's face collides with its nose (half length 0.41 ok, but yaw 0.8 rad corner)
    sc = Scenario("bad", "small", [EpisodeSpec((5.0, 4.0, 0.8), (10.5, 4.0, 0.0))], source="x.json", env=small_env)
    with pytest.raises(DataFormatError, match=r"x.json: episodes\[0\].start"):
        prepare_scenario(sc, HunterSEConfig())
    # the point robot (radius 0.3) fits there
    prepared = prepare_scenario(sc, PointRobotConfig())
    assert prepared.shortest[0] > 5.5


def test_sampling_is_deterministic_and_in_range(small_env):
    a = sample_episodes(small_env, 6, seed=3, min_distance=3.0, max_distance=8.0)
    b = sample_episodes(small_env, 6, seed=3, min_distance=3.0, max_distance=8.0)
    assert [e.to_json() for e in a] == [e.to_json() for e in b]
    prepared = prepare_scenario(Scenario("s", "small", a, env=small_env), HunterSEConfig())
    assert all(3.0 - 0.1 <= d <= 8.0 + 0.1 for d in prepared.shortest)


def test_suite_registry_is_extensible(small_scenario):
    assert "paper" in suite_names()
    register_suite("tiny-test", lambda: [small_scenario])
    try:
        assert get_suite("tiny-test")[0].name == "small"
    finally:
        SUITES.pop("tiny-test")


@pytest.mark.parametrize(
    "start, message",
    [
        ((float("nan"), 4.0, 0.0), r"x\.json: episodes\[0\]\.start \[x, y, yaw\] must hold 3 finite numbers"),
        ((1.5, float("inf"), 0.0), r"must hold 3 finite numbers"),
        ((500.0, 4.0, 0.0), (r"x\.json: episodes\[0\]\.start \[500\.0, 4\.0, 0\.0\] is outside the world "
                             r"\(x 0\.00\.\.12\.00 m, y 0\.00\.\.8\.00 m\)")),
        ((6.0, 4.0, 0.0), (r"x\.json: episodes\[0\]\.start \[6\.0, 4\.0, 0\.0\] puts the point robot's footprint "
                           r"into an obstacle")),
    ],
)
def test_bad_starts_are_rejected_by_the_shared_check(small_env, start, message):
    """prepare_scenario and `navigate --start` share check_start: finite, inside the world, footprint free."""
    sc = Scenario("bad", "small", [EpisodeSpec(start, (10.5, 4.0, 0.0))], source="x.json", env=small_env)
    with pytest.raises(DataFormatError, match=message):
        prepare_scenario(sc, PointRobotConfig())
    from dearllava.errors import ConfigError
    from dearllava.eval.scenario import check_start

    with pytest.raises(ConfigError, match=message.replace(r"x\.json: episodes\[0\]\.start", "--start")):
        check_start(small_env, start, PointRobotConfig(), "--start", ConfigError)
    assert check_start(small_env, (1.5, 4.0, 0.0), PointRobotConfig(), "--start") == (1.5, 4.0, 0.0)


def test_huge_integer_in_a_pose_is_a_format_error_with_a_short_message(tmp_path):
    p = write(tmp_path, '{"format": "dearllava-scenario/1", "world": "indoor:1", '
                        '"episodes": [{"start": [1' + "0" * 400 + ', 0, 0], "goal": [1, 1, 0]}]}')
    with pytest.raises(DataFormatError, match=r"episodes\[0\]\.start \[x, y, yaw\] must hold 3 finite numbers") as info:
        load_scenario(p)
    assert len(str(info.value)) < 250 and "(4" in str(info.value)  # the 400-digit number is cut: "... (4xx characters)"
