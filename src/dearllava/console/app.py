"""The operator's page (viser): type a target, watch the robot ground it and drive there.

One page for the simulator and the robot alike (:mod:`dearllava.console.session`):

* right, the controls: the query box, **Start** / **Stop** / **Re-ground**, the scenario picker (simulator),
  the phase with its reason and message, mu, the distance to the goal, the command, and the per-stage
  latencies (the runtime's ``ground``, ``plan``, ``tick``, the transport's ``decode_*`` / ``encode_*``,
  the console's own ``console_render``);
* left, the camera: the live RGB image with the last grounded box and the raw answer, the depth image;
* middle, the top view (3D canvas seen from above): the map when known, the driven path (blue), the current
  plan (orange), the goal (green), walking people (red), the robot (its footprint and axes).

Rendering stays off the control loop: the runtime's callback (:class:`~dearllava.console.feed.ConsoleFeed`)
keeps references only; a render thread at ``render_hz`` draws and encodes the images and sends what
changed. Stop cancels the query at once (:meth:`~dearllava.console.session.ConsoleSession.stop`): the
next control tick commands zero.

Access: the page binds 127.0.0.1 unless told otherwise. With an access token every browser first sees
only a token box; the console's controls and views are built for that browser after the right token is
entered (viser's per-client GUI and scene), so nothing is shown to, and no button works for, a browser
without it.
"""

from __future__ import annotations

import hmac
import ipaddress
import logging
import secrets
import threading
import time

import numpy as np

from dearllava.console import render
from dearllava.errors import ConfigError

log = logging.getLogger(__name__)

#: Colours of the top view (RGB).
TRACK_COLOUR = (40, 110, 230)
PLAN_COLOUR = (250, 140, 20)
GOAL_COLOUR = (30, 180, 60)
PEDESTRIAN_COLOUR = (220, 40, 40)
ROBOT_COLOUR = (60, 60, 200)
#: The top view first shows this many metres around the robot (zoom with the mouse wheel).
VIEW_SPAN_M = 24.0


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and loopback addresses (127.0.0.0/8, ::1)."""
    if host.strip().lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def access_token_for(host: str, token: str | None, no_token: bool = False) -> str | None:
    """The token the page will ask for: the given one; on a non-loopback host a random one when none is
    given (unless ``no_token``); none on loopback unless given."""
    if token is not None:
        if len(token) < 8:
            raise ConfigError("--token must have at least 8 characters")
        return token
    if is_loopback(host) or no_token:
        return None
    return secrets.token_urlsafe(12)


def _segments(points_xy: np.ndarray, z: float) -> np.ndarray:
    """A polyline ``[N, 2]`` as line segments ``[N-1, 2, 3]`` at height ``z``."""
    p = np.asarray(points_xy, dtype=np.float32).reshape(-1, 2)
    if len(p) < 2:
        return np.zeros((0, 2, 3), dtype=np.float32)
    p3 = np.concatenate([p, np.full((len(p), 1), z, dtype=np.float32)], axis=1)
    return np.stack([p3[:-1], p3[1:]], axis=1)


def _yaw_wxyz(yaw: float) -> tuple[float, float, float, float]:
    return (float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2)))


def top_view_camera(session) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """``(position, look_at)`` of a camera looking down on the scenario's start (or the robot, or the map's
    centre) from high enough to see :data:`VIEW_SPAN_M` metres (world frame)."""
    m = session.world_map()
    pose = session.scenario.start if session.scenario is not None else session.robot_pose()
    span = VIEW_SPAN_M if m is None else min(max(m.size), VIEW_SPAN_M)
    if pose is not None:
        cx, cy = float(pose[0]), float(pose[1])
    elif m is not None:
        cx, cy = m.centre
    else:
        cx, cy = 0.0, 0.0
    height = max(10.0, span * 0.8)
    return (cx, cy - 0.02 * height, height), (cx, cy, 0.0)


class _Frame:
    """What the render thread composed this round (shared by every browser's view)."""

    __slots__ = (
        "answer_md",
        "depth",
        "depth_key",
        "goal",
        "latency_md",
        "pedestrians",
        "plan",
        "plan_key",
        "pose",
        "rgb",
        "rgb_key",
        "status_md",
        "track",
        "track_key",
        "world",
        "world_key",
    )

    def __init__(self) -> None:
        for k in self.__slots__:
            setattr(self, k, None)


class _ClientView:
    """One browser's controls and views (built per client: see the module doc on access)."""

    def __init__(self, console: OperatorConsole, client) -> None:
        import viser

        self.console = console
        self.client = client
        session = console.session
        gui, scene = client.gui, client.scene
        self.applied: dict = {}
        gui.set_panel_label("dearllava console")
        self.title = gui.add_markdown(self._title_text())
        self.query = gui.add_text("Query", console.initial_query, hint="the target in words, e.g. injured person")
        self.start_btn = gui.add_button("Start", color="green", icon=viser.Icon.PLAYER_PLAY,
                                        hint="ground the query in the camera image and drive there")
        self.stop_btn = gui.add_button("Stop", color="red", icon=viser.Icon.HAND_STOP,
                                       hint="zero command from the next control tick on")
        self.reground_btn = gui.add_button("Re-ground", icon=viser.Icon.TARGET,
                                           hint="ground the target again from here (the robot stands meanwhile)")
        self.scenario = self.load_btn = None
        if session.scenarios:
            labels = [sc.name for sc in session.scenarios]
            self.scenario = gui.add_dropdown("Scenario", labels, initial_value=session.scenario.name,
                                             hint="built-in worlds and starts (the realworld suite's trials)")
            self.load_btn = gui.add_button("Load scenario", icon=viser.Icon.MAP,
                                           hint="stop, and put the robot at the scenario's start")
        self.status_md = gui.add_markdown(render.status_markdown(None))
        with gui.add_folder("Latencies"):
            self.latency_md = gui.add_markdown(render.latency_markdown(None))
        blank = np.full((90, 160, 3), 30, dtype=np.uint8)
        panel = gui.add_panel()
        with panel.add_tab("Camera", icon=viser.Icon.CAMERA):
            self.rgb_img = gui.add_image(blank, label="RGB (last grounded box)", format="jpeg", jpeg_quality=85)
            self.answer_md = gui.add_markdown(render.answer_markdown(None))
            self.depth_img = gui.add_image(blank, label="depth (blue near, red far, black: no return)",
                                           format="jpeg", jpeg_quality=85)
        panel.dock_left()
        panel.set_width(400)
        self.panel = panel

        self.start_btn.on_click(lambda ev: self._guard(self._start))
        self.stop_btn.on_click(lambda ev: self._guard(self._stop))
        self.reground_btn.on_click(lambda ev: self._guard(self._reground))
        if self.load_btn is not None:
            self.load_btn.on_click(lambda ev: self._guard(self._load))

        scene.set_up_direction("+z")
        scene.add_grid("/grid", width=400.0, height=400.0, cell_size=1.0, section_size=10.0, position=(0, 0, -0.05),
                       plane="xy", cell_color=(215, 215, 215), section_color=(175, 175, 175), fade_distance=400.0)
        self.robot = scene.add_frame("/robot", axes_length=0.7, axes_radius=0.04)
        rc = session.runtime.robot
        length, width = float(getattr(rc, "length", 0.6)), float(getattr(rc, "width", 0.6))
        scene.add_box("/robot/body", color=ROBOT_COLOUR, dimensions=(length, width, 0.25), opacity=0.5,
                      position=(0.0, 0.0, 0.125))
        self.goal = scene.add_icosphere("/goal", radius=0.35, color=GOAL_COLOUR, visible=False)
        self._centre_camera()  # a browser let in by its token has reported its camera by now

    def _title_text(self) -> str:
        s = self.console.session
        sc = f" · scenario {s.scenario.name}" if s.scenario is not None else ""
        return f"{s.description}{sc}"

    def _centre_camera(self) -> None:
        """Move this browser's camera over the (new) start; a browser that has not reported its camera yet
        gets the server's initial camera instead (set by the console before it connects)."""
        position, look_at = top_view_camera(self.console.session)
        cam = self.client.camera
        if getattr(cam, "update_timestamp", 0.0):
            cam.look_at = look_at
            cam.position = position

    # ------------------------------------------------------------------ buttons
    def _guard(self, fn) -> None:
        try:
            fn()
        except ConfigError as exc:
            self.client.add_notification("dearllava", str(exc), color="yellow", auto_close_seconds=5.0)
        except Exception as exc:
            log.exception("console action failed")
            self.client.add_notification("dearllava: error", f"{type(exc).__name__}: {exc}", color="red",
                                         auto_close_seconds=8.0)

    def _start(self) -> None:
        self.console.session.start(self.query.value)

    def _stop(self) -> None:
        self.console.session.stop()

    def _reground(self) -> None:
        used = self.console.session.reground(self.query.value)
        if self.query.value.strip() != used:
            self.query.value = used

    def _load(self) -> None:
        session = self.console.session
        name = self.scenario.value
        note = self.client.add_notification("dearllava", f"loading {name} ...", loading=True, with_close_button=False)
        try:
            sc = session.load_scenario(name)
        finally:
            note.remove()
        if sc.query:
            self.query.value = sc.query

    # ------------------------------------------------------------------ updates (render thread)
    def apply(self, f: _Frame) -> None:
        a = self.applied
        scene = self.client.scene
        if f.rgb is not None and a.get("rgb") != f.rgb_key:
            self.rgb_img.image = f.rgb
            a["rgb"] = f.rgb_key
        if f.depth is not None and a.get("depth") != f.depth_key:
            self.depth_img.image = f.depth
            a["depth"] = f.depth_key
        for name, handle in (("status", self.status_md), ("answer", self.answer_md), ("latency", self.latency_md)):
            text = getattr(f, f"{name}_md")
            if text is not None and a.get(name) != text:
                handle.content = text
                a[name] = text
        title = self._title_text()
        if a.get("title") != title:
            self.title.content = title
            a["title"] = title
        if a.get("world") != f.world_key:
            first = "world" not in a  # this view's first update (its camera starts at the initial camera)
            a["world"] = f.world_key
            m = f.world
            if m is not None:
                w, h = m.size
                cx, cy = m.centre
                # viser's image frame has y down: its first row lies at -y, so the map goes in bottom row first
                scene.add_image("/map", np.ascontiguousarray(render.occupancy_rgb(m.occupied)[::-1]),
                                render_width=w, render_height=h,
                                format="png", position=(cx, cy, -0.02), cast_shadow=False, receive_shadow=False)
            current = self.console.session.scenario
            if self.scenario is not None and current is not None and self.scenario.value != current.name:
                self.scenario.value = current.name
            if not first:  # a scenario was loaded: over its start
                self._centre_camera()
        if a.get("plan") != f.plan_key:
            a["plan"] = f.plan_key
            scene.add_line_segments("/plan", _segments(f.plan, 0.08) if f.plan is not None else
                                    np.zeros((0, 2, 3), np.float32), PLAN_COLOUR, thickness=4.0, thickness_units="screen")
        if a.get("track") != f.track_key:
            a["track"] = f.track_key
            scene.add_line_segments("/track", _segments(f.track, 0.05), TRACK_COLOUR, thickness=3.0,
                                    thickness_units="screen")
        goal = None if f.goal is None else (float(f.goal[0]), float(f.goal[1]), 0.35)
        if a.get("goal") != goal:
            a["goal"] = goal
            if goal is None:
                self.goal.visible = False
            else:
                self.goal.position = goal
                self.goal.visible = True
        if f.pose is not None and a.get("pose") != f.pose:
            a["pose"] = f.pose
            self.robot.position = (f.pose[0], f.pose[1], 0.0)
            self.robot.wxyz = _yaw_wxyz(f.pose[2])
        ped = f.pedestrians
        key = None if ped is None else ped.round(2).tobytes()
        if a.get("ped") != key:
            a["ped"] = key
            if ped is not None and len(ped):
                pts = np.concatenate([ped[:, :2], np.full((len(ped), 1), 0.9)], axis=1).astype(np.float32)
                scene.add_point_cloud("/pedestrians", pts, PEDESTRIAN_COLOUR, point_size=0.7, point_shape="circle",
                                      precision="float32")
            else:
                scene.add_point_cloud("/pedestrians", np.zeros((0, 3), np.float32), PEDESTRIAN_COLOUR)


class OperatorConsole:
    """The console's web server on a :class:`~dearllava.console.session.ConsoleSession`.

    Args:
        session: the runtime behind the page (its control loop is started by :meth:`start`).
        host: the address to bind (127.0.0.1: this machine only).
        port: the port (viser takes the next free one if it is busy; :attr:`url` has the real one).
        token: access token the page asks for (None: none; see :func:`access_token_for`).
        render_hz: how often the page is updated (images, top view, status).
        initial_query: text pre-filled in the query box (the scenario's).
    """

    def __init__(self, session, host: str = "127.0.0.1", port: int = 8080, token: str | None = None,
                 render_hz: float = 5.0, initial_query: str | None = None) -> None:
        import viser

        if not render_hz > 0:
            raise ConfigError(f"render rate must be positive, got {render_hz}")
        self.session = session
        self.host = host
        self.token = token
        self.render_hz = float(render_hz)
        sc = getattr(session, "scenario", None)
        self.initial_query = initial_query if initial_query is not None else (sc.query if sc is not None else "")
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.server.gui.configure_theme(control_width="large", show_share_button=False, show_logo=False,
                                        brand_color=(40, 110, 230))
        self.server.gui.main_panel.dock_right()
        self.server.scene.set_up_direction("+z")
        self._set_initial_camera()
        self._views: dict[int, _ClientView] = {}
        self._views_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.render_s: float | None = None
        self.renders = 0
        self._keys: dict = {}
        self.server.on_client_connect(self._on_connect)
        self.server.on_client_disconnect(self._on_disconnect)

    def _set_initial_camera(self) -> None:
        if self.token is not None:
            return  # nothing about the robot before the token (views centre their own camera once built)
        position, look_at = top_view_camera(self.session)
        cam = self.server.initial_camera
        cam.position, cam.look_at, cam.up = position, look_at, (0.0, 0.0, 1.0)

    @property
    def port(self) -> int:
        return int(self.server.get_port())

    @property
    def url(self) -> str:
        host = self.host if self.host not in ("0.0.0.0", "::", "") else "127.0.0.1"
        if ":" in host and not host.startswith("["):
            host = f"[{host}]"
        return f"http://{host}:{self.port}"

    @property
    def clients(self) -> int:
        with self._views_lock:
            return len(self._views)

    # ------------------------------------------------------------------ clients
    def _on_connect(self, client) -> None:
        if self.token is None:
            self._add_view(client)
        else:
            self._gate(client)

    def _on_disconnect(self, client) -> None:
        with self._views_lock:
            self._views.pop(client.client_id, None)

    def _add_view(self, client) -> None:
        view = _ClientView(self, client)
        with self._views_lock:
            self._views[client.client_id] = view

    def _gate(self, client) -> None:
        gui = client.gui
        intro = gui.add_markdown("**dearllava console** · enter the access token printed where the console runs")
        box = gui.add_text("Access token", "")
        enter = gui.add_button("Enter")
        tries = {"n": 0}

        def check(_ev) -> None:
            if hmac.compare_digest(box.value.strip().encode(), self.token.encode()):
                for h in (intro, box, enter):
                    h.remove()
                self._add_view(client)
                return
            tries["n"] += 1
            time.sleep(min(0.5 * tries["n"], 5.0))  # slows guessing down
            client.add_notification("dearllava", "wrong access token", color="red", auto_close_seconds=4.0)

        enter.on_click(check)

    # ------------------------------------------------------------------ the render thread
    def start(self) -> None:
        """Start the session's control loop and the render thread."""
        self.session.start_loop()
        if self._thread is None:
            self._thread = threading.Thread(target=self._render_loop, name="dearllava-console-render", daemon=True)
            self._thread.start()

    def _render_loop(self) -> None:
        period = 1.0 / self.render_hz
        while not self._stop.is_set():
            tic = time.perf_counter()
            try:
                self.render_once()
            except Exception:
                log.exception("console render failed")
            self._stop.wait(max(period - (time.perf_counter() - tic), 0.01))

    def compose(self) -> _Frame:
        """Read the newest events and inputs; draw what changed (numpy/PIL work, this thread only)."""
        s = self.session
        snap = s.feed.snapshot()
        rgb, depth, odom = s.runtime.latest_inputs()
        f = _Frame()
        k = self._keys
        g = snap.grounding
        box = g.box if g is not None else None
        if rgb is not None:
            key = (rgb.stamp_s, snap.grounding_version)
            if k.get("rgb_key") != key:
                k["rgb_key"], k["rgb"] = key, render.rgb_with_box(rgb.rgb, box, g is not None and g.status == "found")
            f.rgb, f.rgb_key = k["rgb"], k["rgb_key"]
        if depth is not None:
            if k.get("depth_key") != depth.stamp_s:
                k["depth_key"], k["depth"] = depth.stamp_s, render.depth_rgb(depth.depth, s.runtime.config.max_depth)
            f.depth, f.depth_key = k["depth"], k["depth_key"]
        st = snap.status
        md = render.status_markdown(st, g)
        note = s.notes()
        f.status_md = md + (f"\n\n**Note:** {note}" if note else "")
        f.answer_md = render.answer_markdown(g)
        f.latency_md = render.latency_markdown(st.latencies_s if st is not None else None,
                                               {"console_render": self.render_s})
        active = st is not None and st.phase in ("grounding", "driving", "holding")
        # the plan is shown while it is followed (not after a stop, nor one that finished after the Stop)
        f.plan = None if snap.path is None or not active else np.asarray(snap.path.points_odom)[:, :2]
        f.plan_key = (snap.path_version, active)
        f.goal = None if st is None or st.goal_odom is None else st.goal_odom
        if odom is not None:
            x, y, yaw = odom.xy_yaw
            f.pose = (round(x, 3), round(y, 3), round(yaw, 3))
        f.track, f.track_key = s.track.array(), s.track.version
        f.pedestrians = s.pedestrians()
        f.world = s.world_map()
        f.world_key = s.world_version
        return f

    def _record_track(self) -> None:
        """Add the newest odometry to the driven path while a query runs (also with no browser open)."""
        s = self.session
        st = s.feed.snapshot().status
        _, _, odom = s.runtime.latest_inputs()
        if odom is not None and st is not None and st.phase in ("grounding", "driving", "holding"):
            x, y, _ = odom.xy_yaw
            s.track.add(x, y)

    def render_once(self) -> None:
        """One round: record the driven path; draw and send the page to every browser (none open: no drawing)."""
        tic = time.perf_counter()
        self._record_track()
        if self._keys.get("world_key") != self.session.world_version:
            self._keys["world_key"] = self.session.world_version
            self._set_initial_camera()  # another scenario: for browsers that connect later
        with self._views_lock:
            views = list(self._views.values())
        if not views:
            return
        frame = self.compose()
        for v in views:
            try:
                v.apply(frame)
            except Exception:
                log.debug("console view update failed", exc_info=True)
        self.renders += 1
        self.render_s = time.perf_counter() - tic

    # ------------------------------------------------------------------ end
    def close(self, session: bool = True) -> None:
        """Stop rendering and the web server; with ``session`` also the control loop (zero command first)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        with self._views_lock:
            self._views.clear()
        try:
            if session:
                self.session.close()
        finally:
            self.server.stop()
