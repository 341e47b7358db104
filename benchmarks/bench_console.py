"""Does the browser console slow the control loop? Tick times with and without it.

The demo's trial (campus:1007, "injured person", shipped tiny checkpoints) runs in the simulator console's
session: ``robot sim``'s simulated robot and ``robot run``'s node on one in-process Zenoh session, the
runtime ticking at 20 Hz in its own thread. Every ``AgentRuntime.tick`` call is timed (wall clock, the
whole call: watchdogs, the planner call when one is due, every subscriber's callback), from Start to the
goal. Three conditions, interleaved, ``--repeats`` times each:

* ``no console``: no console subscriber, no web server (what ``robot run`` + ``robot sim`` do);
* ``console``: the console's feed subscribed and its page served, no browser (the driven path is
  recorded; nothing is drawn while no browser is connected);
* ``console + client``: the same with a client that takes the page's messages and renders nothing (a
  websocket in this process): the console's whole own work (drawing, encoding and sending at 5 Hz);
* ``console + browser``: the same with a headless Chromium showing the page (software WebGL; it runs on
  the same CPU cores, as a laptop's browser would);

Ticks are split into those that planned (the model runs inside them) and the others. ``period`` is the
time between tick starts (the loop's rate: 50 ms at 20 Hz).

    python benchmarks/bench_console.py [--repeats 2] [--threads 1] [--no-browser]
"""

from __future__ import annotations

import argparse
import itertools
import shutil
import socket
import statistics
import threading
import time


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _pct(values, q):
    v = sorted(values)
    return v[min(len(v) - 1, round(q * (len(v) - 1)))] if v else float("nan")


class PageClient:
    """A websocket client of the page that receives everything and renders nothing."""

    def __init__(self, url: str) -> None:
        import msgspec
        import viser
        from websockets.sync.client import connect

        self.ws = connect(url.replace("http://", "ws://"), subprotocols=[f"viser-v{viser.__version__}"],
                          max_size=None, compression=None)
        # viser builds a client's page once the client has reported its camera (as the browser does)
        self.ws.send(msgspec.msgpack.encode({
            "type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0], "position": [0.0, 0.0, 20.0], "fov": 1.3,
            "near": 0.01, "far": 1000.0, "image_height": 900, "image_width": 1000, "look_at": [0.0, 0.0, 0.0],
            "up_direction": [0.0, 0.0, 1.0]}))
        self.bytes = 0
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        try:
            for msg in self.ws:
                self.bytes += len(msg)
        except Exception:  # noqa: BLE001, S110 - closed
            pass

    def close(self) -> None:
        self.ws.close()
        self._thread.join(timeout=5.0)


class TickTimer:
    """Wraps ``runtime.tick``: duration of every call, whether it planned, and its start time."""

    def __init__(self, runtime) -> None:
        self.runtime = runtime
        self._tick = runtime.tick
        self.rows: list[tuple[float, float, bool]] = []
        self.plan_s: list[float] = []
        self.recording = False
        self._planned = False
        self.status = None  # the last status record (a reference, as any subscriber keeps)
        runtime.subscribe(self._on_path, kinds=("path",))
        runtime.subscribe(self._on_status, kinds=("status",))
        runtime.tick = self._timed  # RobotNode.spin calls runtime.tick: the instance attribute wins

    def _on_path(self, ev) -> None:
        self._planned = True
        if self.recording:
            self.plan_s.append(self.runtime.latencies_s.get("plan", float("nan")))

    def _on_status(self, ev) -> None:
        self.status = ev.data

    def _timed(self, now_s):
        self._planned = False
        t0 = time.perf_counter()
        cmd = self._tick(now_s)
        if self.recording:
            self.rows.append((t0, time.perf_counter() - t0, self._planned))
        return cmd


def run_trial(session, timer, query, timeout_s=40.0) -> dict:
    session.load_scenario(session.scenario)
    time.sleep(1.0)  # sensors flowing again
    timer.rows, timer.plan_s = [], []
    timer.recording = True
    t0 = time.monotonic()
    session.start(query)
    st, started = None, False
    while time.monotonic() - t0 < timeout_s:
        st = timer.status
        started = started or (st is not None and st.query == query and st.phase in ("grounding", "driving"))
        if started and st.phase == "stopped":
            break
        time.sleep(0.02)
    timer.recording = False
    rows = timer.rows
    plain = [d for _, d, p in rows if not p]
    planned = [d for _, d, p in rows if p]
    starts = [t for t, _, _ in rows]
    periods = [b - a for a, b in itertools.pairwise(starts)]
    return {"reason": st.reason if st is not None else "timeout", "seconds": time.monotonic() - t0,
            "plain": plain, "planned": planned, "plan_model": list(timer.plan_s), "periods": periods}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--no-browser", action="store_true", help="skip the condition with a headless Chromium")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(args.threads)
    from dearllava.console.app import OperatorConsole
    from dearllava.console.feed import ConsoleFeed
    from dearllava.console.scenarios import DEFAULT_SCENARIO
    from dearllava.console.session import sim_session
    from dearllava.robot.config import RobotRunConfig

    cfg = RobotRunConfig()
    cfg.agent.torch_threads = args.threads
    session = sim_session(cfg, DEFAULT_SCENARIO)
    timer = TickTimer(session.runtime)
    session.start_loop()
    chromium = None if args.no_browser else (shutil.which("chromium") or shutil.which("chromium-browser"))
    conditions = ["no console", "console", "console + client"] + (["console + browser"] if chromium else [])
    results: dict[str, list[dict]] = {c: [] for c in conditions}
    console = client = None
    pw = browser = None
    try:
        for rep in range(args.repeats):
            for cond in conditions:
                if cond == "no console":
                    session.feed.close()  # unsubscribed: no console anywhere
                else:
                    session.feed = ConsoleFeed(session.runtime)
                    console = OperatorConsole(session, port=_free_port())
                    console.start()  # the render thread (the session's loop runs already)
                    client = PageClient(console.url) if cond == "console + client" else None
                    if client is not None:
                        deadline = time.monotonic() + 10
                        while console.clients == 0 and time.monotonic() < deadline:
                            time.sleep(0.05)
                    if "browser" in cond:
                        from playwright.sync_api import sync_playwright

                        pw = sync_playwright().start()
                        browser = pw.chromium.launch(executable_path=chromium, headless=True,
                                                     args=["--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                                                           "--no-sandbox", "--disable-dev-shm-usage"])
                        page = browser.new_page(viewport={"width": 1440, "height": 900})
                        page.goto(console.url)
                        page.get_by_role("button", name="Start").wait_for(timeout=30_000)
                r = run_trial(session, timer, DEFAULT_SCENARIO.query)
                results[cond].append(r)
                print(f"[{rep + 1}/{args.repeats}] {cond:>17}: {r['reason']} in {r['seconds']:.1f} s, "
                      f"{len(r['plain']) + len(r['planned'])} ticks", flush=True)
                if browser is not None:
                    browser.close()
                    pw.stop()
                    browser = pw = None
                if client is not None:
                    print(f"{'':>24}the client received {client.bytes / 1e6:.1f} MB", flush=True)
                    client.close()
                    client = None
                if console is not None:
                    console.close(session=False)
                    session.feed.close()
                    console = None
    finally:
        if browser is not None:
            browser.close()
            pw.stop()
        session.close()

    def ms(v, q=None):
        if not v:
            return "   -"
        return f"{1000 * (statistics.median(v) if q is None else _pct(v, q)):6.2f}"

    print()
    print(f"control-loop ticks, demo trial, {args.threads} torch thread(s), {args.repeats} run(s) per condition "
          "(ms; median / p95 / max)")
    print(f"{'condition':>17} | {'ticks':>5} | {'tick, no plan':>24} | {'tick with a plan':>24} | "
          f"{'model (plan)':>12} | {'period':>15} | {'to goal':>7}")
    for cond in conditions:
        rs = results[cond]
        plain = [d for r in rs for d in r["plain"]]
        planned = [d for r in rs for d in r["planned"]]
        model = [d for r in rs for d in r["plan_model"]]
        periods = [d for r in rs for d in r["periods"]]
        secs = statistics.median(r["seconds"] for r in rs)
        ok = sum(r["reason"] == "success" for r in rs)
        print(f"{cond:>17} | {len(plain) + len(planned):5d} | {ms(plain)} / {ms(plain, .95)} / {ms(plain, 1.0)} | "
              f"{ms(planned)} / {ms(planned, .95)} / {ms(planned, 1.0)} | {ms(model):>12} | "
              f"{ms(periods)} / {ms(periods, .95)} | {secs:5.1f} s  ({ok}/{len(rs)} reached the goal)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
