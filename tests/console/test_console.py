"""The console's parts without a browser: Stop within one control cycle on the real runtime, the feed,
the drawings and text, access rules, the scenario table and the command line."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("zenoh")
pytest.importorskip("rosbags")
pytest.importorskip("xxhash")

# the runtime's test doubles (tests/robot/helpers.py; pytest puts tests/ on sys.path)
from robot.helpers import T_BASE_CAMERA, FakeAgent, Feed

from dearllava.console import render
from dearllava.console.feed import DrivenTrack
from dearllava.console.scenarios import BUILTIN_SCENARIOS, DEFAULT_SCENARIO, scenario_for
from dearllava.control.vehicle import HunterSEConfig
from dearllava.errors import ConfigError
from dearllava.robot.messages import GroundingResult, StatusRecord
from dearllava.robot.runtime import AgentRuntime, RuntimeConfig


class _Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


@pytest.fixture
def console_session():
    """A :class:`ConsoleSession` on the real runtime with a scripted agent, on an in-process Zenoh session
    (ticked by the test, not by its loop)."""
    from dearllava.console.session import ConsoleSession
    from dearllava.robot.config import RobotRunConfig
    from dearllava.robot.zenoh_node import ZenohSessionConfig, open_session

    clock = _Clock()
    rt = AgentRuntime(FakeAgent(goal_world=(6.0, 0.0, 0.0)), HunterSEConfig(), T_BASE_CAMERA, RuntimeConfig(),
                      clock=clock)
    z = open_session(ZenohSessionConfig(connect=(), listen=(), mode="peer"))
    session = ConsoleSession(RobotRunConfig(), rt, z, description="test")
    session.clock = clock
    yield session
    session.close()
    z.close()


def _drive(session, seconds):
    feed = Feed(session.runtime)
    session.feed_sim = feed

    def step():
        session.clock.t = feed.t
        return feed.step()

    cmds = [step() for _ in range(round(seconds / 0.05))]
    return feed, step, cmds


def test_stop_zeroes_the_command_from_the_next_control_tick(console_session):
    s = console_session
    s.start("person")
    _, step, cmds = _drive(s, 1.5)
    assert s.runtime.phase == "driving" and cmds[-1].v > 0.1  # moving
    t_stop = s.stop()
    cmd = step()  # the very next tick: zero, and so is every later one
    assert cmd.is_zero and cmd.reason == "cancelled"
    assert all(step().is_zero for _ in range(20))
    assert s.runtime.phase == "stopped"
    since = s.feed.commands_since(t_stop)
    assert since and all(c[1] == 0.0 and c[2] == 0.0 for c in since)
    assert s.stop_stamps == [t_stop]


def test_stop_while_a_tick_plans_zeroes_that_tick_already(console_session):
    """The Stop click arrives while the model runs inside a tick: that tick's command (planned from before
    the Stop) is not sent; it is zero, as is every later one."""
    s = console_session
    s.start("person")
    _, step, cmds = _drive(s, 1.0)
    assert cmds[-1].v > 0.1
    planner = s.runtime.agent.planner
    plan = planner.plan

    def plan_then_stop(*a, **kw):
        out = plan(*a, **kw)
        s.stop()  # pressed during the plan
        return out

    planner.plan = plan_then_stop
    s.runtime.config.replan_interval_s = 1e-6  # plan on the next tick
    n = len(planner.calls)
    cmd = step()
    assert len(planner.calls) == n + 1  # it did plan in this tick
    assert cmd.is_zero and cmd.reason == "cancelled"
    planner.plan = plan
    assert step().is_zero and s.runtime.phase == "stopped"
    sent = s.feed.commands_since(s.stop_stamps[-1], emitted=True)
    assert sent and all(c[1] == 0.0 and c[2] == 0.0 for c in sent)


def test_stop_during_grounding_and_reground_and_empty_query(console_session):
    s = console_session
    with pytest.raises(ConfigError):
        s.start("   ")
    with pytest.raises(ConfigError):
        s.reground("")
    s.start("person")
    _, step, _ = _drive(s, 1.0)
    assert s.runtime.phase == "driving"
    assert s.reground() == "person"  # the active query, grounded again; the robot stands meanwhile
    assert step().is_zero
    assert s.runtime.phase in ("grounding", "driving")
    cmds = [step() for _ in range(10)]
    assert any(not c.is_zero for c in cmds)  # and drives on
    s.stop()
    assert step().is_zero


def test_feed_keeps_references_and_the_last_event_of_each_kind(console_session):
    s = console_session
    seen = []
    s.runtime.subscribe(seen.append)
    s.start("person")
    _drive(s, 1.0)
    snap = s.feed.snapshot()
    assert snap.status is [e.data for e in seen if e.kind == "status"][-1]
    assert snap.path is [e.data for e in seen if e.kind == "path"][-1]
    assert snap.grounding is [e.data for e in seen if e.kind == "grounding"][-1]
    assert snap.path_version >= 1 and snap.grounding_version >= 1 and snap.events == len(seen)
    s.stop()
    snap = s.feed.snapshot()
    assert snap.path is None and snap.grounding is not None  # Stop hides the plan, keeps the answer
    s.start("person")
    assert s.feed.snapshot().grounding is None and len(s.track.array()) == 0


def test_console_composes_the_page_without_a_browser(console_session):
    from dearllava.console.app import OperatorConsole

    s = console_session
    console = OperatorConsole(s, port=0, render_hz=5.0)  # viser picks a free port
    try:
        s.start("person")
        _drive(s, 1.0)
        f = console.compose()
        assert f.rgb.shape == (36, 64, 3) and f.depth.shape == (36, 64, 3)
        assert f.plan is not None and f.plan.shape[1] == 2 and f.goal[0] == pytest.approx(6.0)
        assert "driving" in f.status_md and "person" in f.status_md
        assert "found" in f.answer_md and "[0.40, 0.40, 0.60, 0.60]" in f.answer_md
        assert "plan" in f.latency_md and "console_render" not in f.latency_md  # not rendered yet
        console.render_once()  # no browser: the driven path is recorded, nothing is drawn
        assert console.render_s is None and console.renders == 0 and len(s.track.array()) == 1
        assert f.world is None and f.pedestrians is None  # a robot: no map
    finally:
        console.server.stop()


def test_driven_track_spacing_and_limit():
    t = DrivenTrack(spacing_m=0.1, max_points=5)
    for x in np.arange(0, 1.0, 0.01):
        t.add(x, 0.0)
    a = t.array()
    assert len(a) == 5 and np.all(np.diff(a[:, 0]) >= 0.1 - 1e-9)
    t.clear()
    assert t.array().shape == (0, 2)


def test_depth_colours_and_no_return_black():
    d = np.array([[0.0, np.nan, np.inf, 11.0], [0.5, 2.0, 5.0, 9.9]], np.float32)
    img = render.depth_rgb(d, 10.0)
    assert img.shape == (2, 4, 3) and img.dtype == np.uint8
    assert (img[0] == 0).all()  # 0, NaN, inf and beyond max_depth: no return
    assert img[1, 0, 2] > img[1, 0, 0] and img[1, 3, 0] > img[1, 3, 2]  # near blue, far red


def test_box_and_map_drawing():
    rgb = np.zeros((20, 40, 3), np.uint8)
    out = render.rgb_with_box(rgb, [0.25, 0.25, 0.75, 0.75])
    assert (rgb == 0).all() and out[5, 20].tolist() == [255, 215, 0] and (out[10, 20] == 0).all()
    assert (render.rgb_with_box(rgb, None) == 0).all()
    occ = np.zeros((4, 3), bool)  # x index first
    occ[0, 2] = True  # smallest x, largest y: the map's top-left pixel
    img = render.occupancy_rgb(occ)
    assert img.shape == (3, 4, 3)
    assert img[0, 0].tolist() == [70, 74, 82] and (img.reshape(-1, 3) == [70, 74, 82]).all(1).sum() == 1


def test_status_answer_and_latency_text():
    assert "waiting" in render.status_markdown(None)
    st = StatusRecord(1.0, "stopped", "success", "goal reached (within 0.8 m)", "injured person", mu=0.12,
                      distance_to_goal_m=0.7, driven_m=2.0, plans=4, goal_odom=[1.0, 2.0, 0.0],
                      command={"v": 0.0, "yaw_rate": 0.0, "steer": 0.0})
    md = render.status_markdown(st)
    for text in ("`stopped`", "(success)", "goal reached", "injured person", "0.12", "0.70 m", "(1.00, 2.00) m"):
        assert text in md
    g = GroundingResult(1.0, "injured person", "not_found", "not found", None, None, "target not found", 0.2)
    assert "not found" in render.answer_markdown(g) and "200 ms" in render.answer_markdown(g)
    assert "no grounding" in render.answer_markdown(None)
    lat = render.latency_markdown({"plan": 0.045, "ground": 0.2, "decode_rgb": 0.001}, {"console_render": 0.004})
    rows = [r.split("|")[1].strip() for r in lat.splitlines()[2:]]
    assert rows == ["ground", "plan", "decode_rgb", "console_render"] and "45.0" in lat


def test_access_rules():
    from dearllava.console.app import access_token_for, is_loopback

    assert is_loopback("127.0.0.1") and is_loopback("localhost") and is_loopback("::1") and is_loopback("127.1.2.3")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.5") and not is_loopback("robot.local")
    assert access_token_for("127.0.0.1", None) is None
    tok = access_token_for("0.0.0.0", None)
    assert tok and len(tok) >= 12 and tok != access_token_for("0.0.0.0", None)
    assert access_token_for("0.0.0.0", None, no_token=True) is None
    assert access_token_for("127.0.0.1", "a-long-token") == "a-long-token"
    with pytest.raises(ConfigError, match="at least 8"):
        access_token_for("0.0.0.0", "short")


def test_scenario_table():
    from dearllava.cli.demo import DEMO_QUERY, DEMO_START, DEMO_TARGET, DEMO_WORLD

    assert len(BUILTIN_SCENARIOS) == 35 and len({s.name for s in BUILTIN_SCENARIOS}) == 35
    d = DEFAULT_SCENARIO
    assert (d.world, d.start, d.query, d.target_id) == (DEMO_WORLD, DEMO_START, DEMO_QUERY, DEMO_TARGET)
    assert scenario_for(DEMO_WORLD) is d
    assert scenario_for("office:1000").world == "office:1000"
    custom = scenario_for("maze:1", (1.0, 2.0, 0.5), "red chair")
    assert custom.start == (1.0, 2.0, 0.5) and custom.query == "red chair"
    with pytest.raises(ConfigError, match="--start"):
        scenario_for("maze:1")


@pytest.mark.slow
def test_scenario_table_is_the_realworld_suite():
    from dearllava.eval.suites_realworld import realworld_trials

    got = sorted((s.world, s.target_id, s.query, s.start) for s in BUILTIN_SCENARIOS)
    want = sorted((t.world, t.target_id, t.query, tuple(t.start)) for t in realworld_trials())
    assert [g[:3] for g in got] == [w[:3] for w in want]
    # the starts are computed (start_facing): another numpy build may round the last bit differently
    np.testing.assert_allclose(np.array([g[3] for g in got]), np.array([w[3] for w in want]), rtol=0, atol=1e-9)


@pytest.mark.parametrize("argv, message", [
    (["--zenoh", "tcp/127.0.0.1:7447", "--start", "1,2,3"], "--start is for the simulator"),
    (["--listen", "tcp/127.0.0.1:7447"], "--listen and --mode are for a robot"),
    (["--host", "0.0.0.0", "--token", "short"], "at least 8"),
    (["--port", "70000"], "--port"),
])
def test_cli_refuses_bad_options_before_loading_anything(argv, message, capsys):
    from dearllava.cli.main import main

    assert main(["console", *argv]) == 2
    assert message in capsys.readouterr().err


def test_cli_off_loopback_warns_and_prints_a_token(monkeypatch, capsys):
    """``--host 0.0.0.0``: a warning on stderr and the access token the page will ask for (the session and
    the web server are stand-ins here; nothing is bound)."""
    import dearllava.console.session as sessions
    from dearllava.cli.main import main
    from dearllava.console import app

    made = {}

    class FakeSession:
        description = "simulator campus:1000"

        def close(self):
            made["session_closed"] = True

    class FakeConsole:
        def __init__(self, session, host, port, token, render_hz, initial_query):
            made.update(host=host, token=token)
            self.port, self.url = port, f"http://{host}:{port}"

        def start(self):
            made["started"] = True

        def close(self):
            made["closed"] = True

    monkeypatch.setattr(sessions, "sim_session", lambda cfg, scenario: FakeSession())
    monkeypatch.setattr(app, "OperatorConsole", FakeConsole)
    assert main(["console", "--host", "0.0.0.0", "--duration", "0"]) == 0
    out, err = capsys.readouterr()
    assert "WARNING" in err and "0.0.0.0" in err
    assert made["host"] == "0.0.0.0" and made["token"] and f"access token: {made['token']}" in out
    assert made["started"] and made["closed"]
    assert main(["console", "--host", "0.0.0.0", "--no-token", "--duration", "0"]) == 0
    assert "no access token" in capsys.readouterr().err and made["token"] is None
    assert main(["console", "--duration", "0"]) == 0  # loopback: no warning, no token
    out, err = capsys.readouterr()
    assert "WARNING" not in err and "access token" not in out and made["host"] == "127.0.0.1"


def test_scenario_picker_moves_the_simulated_robot_to_another_world():
    """Load scenario: the running query is cancelled, the simulated robot starts over in the other world
    (its map, its start) on the same in-process Zenoh session, and its sensors reach the runtime."""
    import time

    from dearllava.console.session import SimConsoleSession
    from dearllava.robot.config import RobotRunConfig

    rt = AgentRuntime(FakeAgent(), HunterSEConfig(), T_BASE_CAMERA)
    office = next(sc for sc in BUILTIN_SCENARIOS if sc.world == "office:1000")
    session = SimConsoleSession(RobotRunConfig(), rt, DEFAULT_SCENARIO)
    try:
        assert session.scenario is DEFAULT_SCENARIO and session.world_version == 1
        assert session.description == "simulator campus:1000"
        first_map = session.world_map()
        session.load_scenario(office.name)
        assert session.scenario is office and session.world_version == 2
        assert session.bridge.env.spec == "office:1000" and session.world_map() is not first_map
        assert session.sim_pose() == pytest.approx(office.start)
        assert session.stop_stamps  # the query (if any) was cancelled first
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            odom = rt.latest_inputs()[2]
            if odom is not None and np.hypot(odom.xy_yaw[0] - office.start[0], odom.xy_yaw[1] - office.start[1]) < 1e-3:
                break
            time.sleep(0.05)
        else:
            raise AssertionError("no odometry from the new world")
        with pytest.raises(ConfigError, match="unknown scenario"):
            session.load_scenario("nowhere")
    finally:
        session.close()
