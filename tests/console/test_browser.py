"""The console as a person uses it: a real headless Chromium (the system's, driven by Playwright; no browser
download) on the simulator console with the shipped tiny checkpoints.

Run 1: type "injured person", press Start, wait until the status says the goal was reached (the demo's
trial: campus:1000, where the shipped adapters ground the right person and drive there collision-free).
Run 2: press "Load scenario" (the robot back at the start), Start, and Stop mid-way: every control tick
after the Stop commands zero and the simulated robot stands still. Screenshots go to the test's tmp_path
(and to ``$DEARLLAVA_CONSOLE_SCREENSHOT`` when set: how docs/console.png is made).

Budget: under 2 minutes on 2 CPU cores (every wait below has its own limit; the total is checked).
"""

from __future__ import annotations

import math
import os
import shutil
import time

import numpy as np
import pytest

pytest.importorskip("viser")
pytest.importorskip("zenoh")
pytest.importorskip("rosbags")
pytest.importorskip("xxhash")
sync_api = pytest.importorskip("playwright.sync_api")

from dearllava.console.scenarios import DEFAULT_SCENARIO

from .helpers import CHROMIUM_ARGS, find_chromium, free_port, sim_config

BUDGET_S = 120.0


def _wait(predicate, timeout_s: float, what: str, poll_s: float = 0.1):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        got = predicate()
        if got:
            return got
        time.sleep(poll_s)
    raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")


def _query_input(page):
    # viser's text field: a row whose <label> says "Query", its <input> beside it
    return page.locator("xpath=//label[normalize-space()='Query']/ancestor::div[2]//input").first


@pytest.mark.slow
def test_operator_types_a_target_drives_there_and_stops_a_second_run(tmp_path):
    chromium = find_chromium()
    if chromium is None:
        pytest.skip("no system Chromium found (install Debian's `chromium`: scripts/setup.sh does it where apt "
                    "is available; or set DEARLLAVA_CHROMIUM to a Chromium binary)")
    from dearllava.console.app import OperatorConsole
    from dearllava.console.session import sim_session

    t0 = time.monotonic()
    session = sim_session(sim_config(), DEFAULT_SCENARIO)
    console = OperatorConsole(session, port=free_port(), initial_query="")
    phases = []  # (stamp, phase, reason): for the failure messages

    def on_status(ev):
        if not phases or phases[-1][1:] != (ev.data.phase, ev.data.reason):
            phases.append((round(ev.stamp_s, 2), ev.data.phase, ev.data.reason))

    session.runtime.subscribe(on_status, kinds=("status",))
    console.start()
    shot = tmp_path / "console_success.png"
    try:
        with sync_api.sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=chromium, headless=True, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1440, "height": 900})
            try:
                _run_twice(page, console, session, shot, tmp_path, phases)
            except BaseException:
                page.screenshot(path=str(tmp_path / "console_failed.png"))
                print(page.inner_text("body")[:3000], "\nphases:", phases[-20:])
                raise
            finally:
                browser.close()
    finally:
        console.close()
    assert shot.stat().st_size > 10_000
    elapsed = time.monotonic() - t0
    print(f"console browser test: {elapsed:.1f} s")
    assert elapsed < BUDGET_S, f"the browser test took {elapsed:.0f} s (budget {BUDGET_S:.0f} s)"


def _run_twice(page, console, session, shot, tmp_path, phases):
    from dearllava.robot.simbridge import target_position

    page.goto(console.url)
    page.get_by_role("button", name="Start").wait_for(timeout=30_000)
    _wait(lambda: console.clients >= 1, 10, "the page's view")

    # --- run 1: to the goal
    box = _query_input(page)
    box.fill("injured person")
    box.press("Enter")
    time.sleep(0.3)  # let the text reach the server before the click
    page.get_by_role("button", name="Start").click()
    page.get_by_text("goal reached").first.wait_for(timeout=70_000)
    st = session.feed.snapshot().status
    assert st.phase == "stopped" and st.reason == "success", st
    assert st.query == "injured person"
    assert not session.bridge.state.collided
    x, y, _ = session.sim_pose()
    goal = np.asarray(st.goal_odom[:2])
    rc = session.runtime.config  # within the success radius, or the bumper stopped in front of the target
    reach = rc.success_radius + (0.41 + rc.stop_distance_m if "short of the target" in st.message else 0.0)
    assert math.hypot(x - goal[0], y - goal[1]) <= reach + 0.1, st
    # the goal is the person the query names, and the robot drove there
    assert np.hypot(*(goal - target_position(DEFAULT_SCENARIO.world, DEFAULT_SCENARIO.target_id))) < 1.5
    assert session.bridge.state.driven_m > 1.0
    track = session.track.array()  # the top view's driven path: from the start to the goal
    assert len(track) >= 5
    assert np.hypot(*(track[0] - DEFAULT_SCENARIO.start[:2])) < 0.3
    assert np.hypot(*(track[-1] - (x, y))) < 0.5
    _dismiss_notifications(page)
    time.sleep(0.5)  # one more render of the page (the last path and status)
    page.screenshot(path=str(shot))
    if os.environ.get("DEARLLAVA_CONSOLE_SCREENSHOT"):
        shutil.copyfile(shot, os.environ["DEARLLAVA_CONSOLE_SCREENSHOT"])

    # --- run 2: back to the start, Start, Stop mid-way. The drive is short (about 2 m, 2.5 s): should the
    # goal be reached before the click arrives (a very busy machine), the run is tried once more.
    for attempt in range(2):
        if _stop_mid_way(page, session, tmp_path):
            return
    raise AssertionError(f"the robot reached the goal before Stop arrived, twice; phases {phases[-12:]}")


def _dismiss_notifications(page) -> None:
    """Close viser's notice about software WebGL, if shown (it covers part of the top view)."""
    notes = page.locator(".mantine-Notification-root")
    for _ in range(3):
        if notes.count() == 0:
            return
        try:
            notes.first.locator("button.mantine-Notification-closeButton").click(force=True, timeout=3_000)
            notes.first.wait_for(state="detached", timeout=3_000)
        except Exception:  # noqa: BLE001, S110 - gone already, or closing slowly
            pass


def _stop_mid_way(page, session, tmp_path) -> bool:
    page.get_by_role("button", name="Load scenario").click()
    sx, sy, _ = DEFAULT_SCENARIO.start

    def back_at_start():
        p, odom = session.sim_pose(), session.runtime.latest_inputs()[2]
        return (p is not None and odom is not None and math.hypot(p[0] - sx, p[1] - sy) < 0.05
                and math.hypot(odom.xy_yaw[0] - sx, odom.xy_yaw[1] - sy) < 0.05)

    _wait(back_at_start, 20, "the robot back at the start")
    _wait(lambda: _query_input(page).input_value() == "injured person", 5, "the scenario's query in the box")
    stop_btn = page.get_by_role("button", name="Stop")
    bb = stop_btn.bounding_box()
    page.get_by_role("button", name="Start").click()
    page.mouse.move(bb["x"] + bb["width"] / 2, bb["y"] + bb["height"] / 2)  # the pointer waits over Stop
    _wait(lambda: (s := session.feed.snapshot().status) is not None and s.phase == "driving" and s.driven_m > 0.05,
          40, "the robot driving", poll_s=0.02)
    assert [c for c in session.feed.commands_since(time.time() - 0.5) if c[1] != 0.0], "no motion before Stop"
    n_stops = len(session.stop_stamps)
    t_click = time.time()
    page.mouse.down()  # a real mouse click where the pointer is (no waiting for the WebGL canvas to settle)
    page.mouse.up()
    _wait(lambda: len(session.stop_stamps) > n_stops, 5, "the Stop click to arrive", poll_s=0.02)
    print(f"Stop click to the console: {session.stop_stamps[-1] - t_click:.2f} s")
    t_stop = session.stop_stamps[-1]
    _wait(lambda: session.feed.commands_since(t_stop), 10.0, "a control tick after Stop", poll_s=0.01)
    st = session.feed.snapshot().status
    if st.phase == "idle":  # the run had ended (at the goal) before the click arrived: nothing to stop
        return False
    # within one control cycle: the first tick that starts after the Stop commands zero, so does every later
    # one, and no command sent after the Stop arrived moves the robot (not even one planned just before it)
    first = session.feed.commands_since(t_stop)[0]
    assert first[1] == 0.0 and first[2] == 0.0, first
    # (no wall-clock bound here: on a loaded CI machine one planning tick can take a second; that the very
    # next tick is zero is what "within one control cycle" means, and tests/console/test_console.py checks it
    # tick by tick on a simulated clock)
    sent = session.feed.commands_since(t_stop, emitted=True)
    assert sent and all(c[1] == 0.0 and c[2] == 0.0 for c in sent), sent[:3]
    page.get_by_text("query cancelled").first.wait_for(timeout=10_000)
    time.sleep(0.3)
    p1 = session.sim_pose()
    time.sleep(1.0)
    p2 = session.sim_pose()
    after = session.feed.commands_since(t_stop)
    assert after and all(c[1] == 0.0 and c[2] == 0.0 for c in after), after[:5]
    assert math.hypot(p2[0] - p1[0], p2[1] - p1[1]) < 0.01, (p1, p2)  # the robot stands
    st = session.feed.snapshot().status
    assert st.phase == "stopped" and st.reason == "cancelled", st
    assert session.bridge.state.driven_m > 0.05  # it had started (since the scenario was loaded) ...
    goal = session.feed.snapshot().grounding.goal_odom  # ... and stopped short of the goal
    assert math.hypot(p2[0] - goal[0], p2[1] - goal[1]) > session.runtime.config.success_radius
    _dismiss_notifications(page)
    page.screenshot(path=str(tmp_path / "console_stopped.png"))
    return True


def test_access_token_gates_every_control(tmp_path):
    """Off loopback the page asks for the token first: without it a browser gets no view and no button."""
    chromium = find_chromium()
    if chromium is None:
        pytest.skip("no system Chromium found (install Debian's `chromium`; or set DEARLLAVA_CHROMIUM)")
    from robot.helpers import T_BASE_CAMERA, FakeAgent  # tests/robot/helpers.py

    from dearllava.console.app import OperatorConsole
    from dearllava.console.session import ConsoleSession
    from dearllava.control.vehicle import HunterSEConfig
    from dearllava.robot.config import RobotRunConfig
    from dearllava.robot.runtime import AgentRuntime
    from dearllava.robot.zenoh_node import ZenohSessionConfig, open_session

    z = open_session(ZenohSessionConfig(connect=(), listen=(), mode="peer"))
    rt = AgentRuntime(FakeAgent(), HunterSEConfig(), T_BASE_CAMERA)
    session = ConsoleSession(RobotRunConfig(), rt, z, description="robot (test)")
    console = OperatorConsole(session, port=free_port(), token="s3cret-token")
    console.start()
    try:
        with sync_api.sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=chromium, headless=True, args=CHROMIUM_ARGS)
            page = browser.new_page()
            page.goto(console.url)
            page.get_by_role("button", name="Enter").wait_for(timeout=30_000)
            token_box = page.locator("xpath=//label[normalize-space()='Access token']/ancestor::div[2]//input").first
            assert page.get_by_role("button", name="Start").count() == 0 and console.clients == 0
            token_box.fill("wrong-token")
            token_box.press("Enter")
            time.sleep(0.3)
            page.get_by_role("button", name="Enter").click()
            page.get_by_text("wrong access token").first.wait_for(timeout=10_000)
            assert page.get_by_role("button", name="Start").count() == 0 and console.clients == 0
            other = browser.new_page()  # a second browser, never given the token
            other.goto(console.url)
            other.get_by_role("button", name="Enter").wait_for(timeout=30_000)
            token_box.fill("s3cret-token")
            token_box.press("Enter")
            time.sleep(0.3)
            page.get_by_role("button", name="Enter").click()
            # (generous timeouts: on a loaded 2-core machine the page renders its controls seconds apart)
            page.get_by_role("button", name="Start").wait_for(timeout=30_000)
            page.get_by_role("button", name="Stop").wait_for(timeout=30_000)
            _wait(lambda: console.clients == 1, 20, "the view to be registered")
            time.sleep(0.5)
            assert other.get_by_role("button", name="Start").count() == 0  # still gated
            browser.close()
    finally:
        console.close()
        z.close()
