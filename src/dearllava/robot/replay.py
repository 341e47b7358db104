"""Replay a recorded bag through the agent, actuating nothing (``dearllava replay``).

The bag's RGB, depth, camera info and odometry (topic names and frames from ``robot.yaml``,
:class:`~dearllava.robot.config.RobotRunConfig`) are decoded with the bag reader of
``dearllava data from-bag`` (ROS 1 ``.bag``, ROS 2 sqlite3 or MCAP) and fed in stamp order
(``header.stamp``) into an :class:`~dearllava.robot.runtime.AgentRuntime`. The clock is simulated: the
bag's stamps. The query is given at the first stamp (plus ``query_at_s``) and :meth:`AgentRuntime.tick`
runs every control period (``runtime.control_rate_hz``) between the messages, so the runtime sees what
it would have seen on the robot, message for message. Every event (groundings, planned paths,
commands, status records) is recorded; the commands are computed but sent nowhere (the recorded
odometry is what the robot did when the bag was recorded, not what the agent commands now).

What it writes into ``out_dir`` (the trace ``dearllava navigate`` writes, without the simulator's
ground truth)::

    grounding_<k>.png   the RGB image of each grounding with the predicted box (yellow)
    topview.png         the recorded odometry path, the planned paths (odom frame) and the goal
    replay.json         the run: query, bag, counts, groundings, paths, commands and every status record

Messages are reordered by stamp within ``reorder_window_s`` of bag time (drivers write a message a
little after its stamp); a message stamped earlier than that is fed late, as it would arrive on a robot.
"""

from __future__ import annotations

import heapq
import json
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dearllava.errors import DataFormatError

log = logging.getLogger(__name__)

REPORT_FILE = "replay.json"


@dataclass
class ReplayConfig:
    """Options of :func:`replay_bag`.

    Attributes:
        query_at_s: give the query this long after the bag's first stamp (s).
        duration_s: replay at most this much of the bag (None: all of it).
        reorder_window_s: messages are sorted by stamp within this much bag time (s).
        max_status_records: status records kept in ``replay.json`` (the last ones; 0: none).
    """

    query_at_s: float = 0.0
    duration_s: float | None = None
    reorder_window_s: float = 0.5
    max_status_records: int = 20000


@dataclass
class ReplayResult:
    """What a replay produced (odom frame, seconds since the bag's stamps' epoch)."""

    bag: str
    query: str
    out_dir: Path
    first_stamp_s: float = math.nan
    last_stamp_s: float = math.nan
    messages: dict = field(default_factory=dict)
    ticks: int = 0
    groundings: list = field(default_factory=list)  # GroundingResult
    paths: list = field(default_factory=list)  # PlannedPath
    commands: list = field(default_factory=list)  # VelocityCommand
    statuses: list = field(default_factory=list)  # StatusRecord
    odometry: list = field(default_factory=list)  # (stamp_s, x, y, yaw)
    published: int = 0  # commands sent anywhere: always 0

    @property
    def nonzero_commands(self) -> int:
        return sum(1 for c in self.commands if not c.is_zero)

    @property
    def final_status(self):
        return self.statuses[-1] if self.statuses else None

    def to_dict(self) -> dict:
        st = self.final_status
        return {
            "bag": self.bag, "query": self.query, "first_stamp_s": self.first_stamp_s,
            "last_stamp_s": self.last_stamp_s, "duration_s": self.last_stamp_s - self.first_stamp_s,
            "messages": self.messages, "ticks": self.ticks, "published": self.published,
            "commands": {"computed": len(self.commands), "nonzero": self.nonzero_commands,
                         "max_v": max((c.v for c in self.commands), default=0.0),
                         "nonzero_list": [c.to_dict() for c in self.commands if not c.is_zero]},
            "final": None if st is None else {"phase": st.phase, "reason": st.reason, "message": st.message},
            "groundings": [g.to_dict() for g in self.groundings],
            "paths": [p.to_dict() for p in self.paths],
            "odometry": [[round(v, 4) for v in o] for o in self.odometry],
            "status": [s.to_dict() for s in self.statuses],
        }

    def summary(self) -> str:
        st = self.final_status
        found = sum(1 for g in self.groundings if g.status == "found")
        end = f"{st.phase}{' (' + st.reason + ')' if st and st.reason else ''}" if st else "no status"
        return (f"{self.last_stamp_s - self.first_stamp_s:.1f} s of bag, {self.ticks} ticks: "
                f"{len(self.groundings)} grounding(s) ({found} found), {len(self.paths)} plan(s), "
                f"{self.nonzero_commands} non-zero command(s) computed, {self.published} published; ends {end}")


def _topics(run_config):
    t = run_config.topics
    return {"rgb": t.rgb.name, "depth": t.depth.name, "camera_info": t.camera_info.name,
            "odometry": t.odometry.name}


def _require_topics(bag, topics: dict) -> None:
    from dearllava.data.bag import messages as M
    from dearllava.data.bag.ingest import _require_topic

    _require_topic(bag, topics["rgb"], "rgb", M.RGB_TYPES)
    _require_topic(bag, topics["depth"], "depth", M.DEPTH_TYPES)
    _require_topic(bag, topics["camera_info"], "camera info", (M.CAMERA_INFO,))
    _require_topic(bag, topics["odometry"], "odometry", M.POSE_TYPES)


def check_bag(bag_path, run_config=None) -> None:
    """Raise :class:`~dearllava.errors.DataFormatError` (one line) unless ``bag_path`` opens and holds the
    four input topics of ``run_config`` with messages of a usable type (before any model is loaded)."""
    from dearllava.data.bag.ingest import _Bag, resolve_bag
    from dearllava.robot.config import RobotRunConfig

    bag = _Bag(resolve_bag(bag_path))
    try:
        _require_topics(bag, _topics(run_config or RobotRunConfig()))
    finally:
        bag.close()


def replay_bag(bag_path, query: str, out_dir, agent, run_config=None, config: ReplayConfig | None = None,
               progress=None) -> ReplayResult:
    """Replay ``bag_path`` with ``query`` through ``agent`` (see module doc); writes the trace to ``out_dir``.

    Raises :class:`~dearllava.errors.DataFormatError` (one line) for a missing topic, a topic of the
    wrong type, an empty topic or an unreadable bag.
    """
    from dearllava.data.bag import messages as M
    from dearllava.data.bag.ingest import _Bag, _stamp, resolve_bag
    from dearllava.robot.config import FramesConfig, RobotRunConfig
    from dearllava.robot.messages import CameraIntrinsics, DepthImage, OdometryPose, RgbImage
    from dearllava.robot.runtime import AgentRuntime

    run_config = run_config or RobotRunConfig()
    config = config or ReplayConfig()
    if not query.strip():
        raise DataFormatError("replay needs a non-empty --query")
    path = resolve_bag(bag_path)
    topics = _topics(run_config)
    roles = {v: k for k, v in topics.items()}
    T_child_base = np.linalg.inv(FramesConfig.matrix(run_config.frames.T_base_odom_child))
    runtime = AgentRuntime(agent, run_config.robot.robot_config(),
                           FramesConfig.matrix(run_config.frames.T_base_camera), run_config.runtime)
    res = ReplayResult(str(bag_path), query, Path(out_dir), messages={k: 0 for k in topics})

    def record(ev):
        {"grounding": res.groundings, "path": res.paths, "command": res.commands,
         "status": res.statuses}[ev.kind].append(ev.data)

    runtime.subscribe(record)
    bag = _Bag(path)
    try:
        _require_topics(bag, topics)
        types = {t: bag.msgtype(t) for t in topics.values()}
        period = 1.0 / float(run_config.runtime.control_rate_hz)
        window = round(config.reorder_window_s * 1e9)
        heap: list = []
        state = {"next_tick": None, "t0": None, "query_sent": False, "seq": 0, "end": None}

        def advance_to(t_s: float, inclusive: bool = False) -> None:
            """Tick every control period before ``t_s`` (the stamp of the next message: a tick at ``now``
            sees every message stamped up to ``now``), or up to it with ``inclusive``."""
            if state["next_tick"] is None:
                state["next_tick"] = t_s
            while state["next_tick"] < t_s or (inclusive and state["next_tick"] <= t_s):
                now = state["next_tick"]
                if not state["query_sent"] and now >= state["t0"] + config.query_at_s:
                    # stamped just before this tick: the images stamped ``now`` count as taken after
                    # the query (an epoch stamp as a float resolves ~0.2 us, so not 1 ns before)
                    runtime.on_query(query, now - 1e-3)
                    state["query_sent"] = True
                runtime.tick(now)
                res.ticks += 1
                state["next_tick"] = now + period
                if progress is not None and res.ticks % 100 == 0:
                    progress(res, runtime)

        def feed(ns: int, topic: str, msg) -> None:
            t_s = ns * 1e-9
            if state["t0"] is None:
                state["t0"] = t_s
                res.first_stamp_s = t_s
                if config.duration_s is not None:
                    state["end"] = t_s + config.duration_s
            if state["end"] is not None and t_s > state["end"]:
                return
            advance_to(t_s)
            role, mt = roles[topic], types[topic]
            frame = getattr(msg.header, "frame_id", "")
            if role == "rgb":
                runtime.on_rgb(RgbImage(t_s, M.decode_rgb(msg, mt, topic), frame))
            elif role == "depth":
                runtime.on_depth(DepthImage(t_s, M.decode_depth(msg, mt, topic), frame))
            elif role == "camera_info":
                runtime.on_camera_info(CameraIntrinsics(t_s, M.camera_from_info(msg, topic), frame))
            else:
                _, _, T_odom_child = M.pose_from_message(msg, mt, topic)
                T = T_odom_child @ T_child_base
                runtime.on_odometry(OdometryPose(t_s, T))
                res.odometry.append((t_s, float(T[0, 3]), float(T[1, 3]), math.atan2(T[1, 0], T[0, 0])))
            res.messages[role] += 1
            res.last_stamp_s = t_s

        for topic, bag_ns, msg in bag.messages(list(topics.values())):
            ns = _stamp(msg, bag_ns)
            heapq.heappush(heap, (ns, state["seq"], topic, msg))
            state["seq"] += 1
            while heap and heap[0][0] <= bag_ns - window:
                feed(*_pop(heap))
        while heap:
            feed(*_pop(heap))
        if state["t0"] is not None:
            advance_to(res.last_stamp_s, inclusive=True)  # the ticks up to the last message
            runtime.shutdown(res.last_stamp_s, "end of bag")
    finally:
        bag.close()
    if config.max_status_records >= 0:
        res.statuses = res.statuses[-config.max_status_records:] if config.max_status_records else []
    write_replay_trace(res)
    return res


def _pop(heap):
    ns, _seq, topic, msg = heapq.heappop(heap)
    return ns, topic, msg


def write_replay_trace(res: ReplayResult) -> Path:
    """Write ``grounding_<k>.png``, ``topview.png`` and ``replay.json`` (module doc) into ``res.out_dir``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    from dearllava.agent.trace import _draw_box

    out = Path(res.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for k, g in enumerate(res.groundings):
        if g.rgb is None:
            continue
        img = Image.fromarray(np.asarray(g.rgb, dtype=np.uint8))
        if g.box is not None:
            _draw_box(img, g.box, (255, 220, 0), 3)
        img.save(out / f"grounding_{k}.png")

    fig, ax = plt.subplots(figsize=(7, 7))
    odo = np.asarray([o[1:3] for o in res.odometry]).reshape(-1, 2)
    for i, p in enumerate(res.paths):
        pts = np.asarray(p.points_odom)
        if pts.ndim == 2 and len(pts) > 1:
            ax.plot(pts[:, 0], pts[:, 1], color="tab:orange", lw=0.8, alpha=0.8,
                    label="planned paths" if i == 0 else None)
    if len(odo):
        ax.plot(odo[:, 0], odo[:, 1], color="tab:green", lw=1.5, label="recorded odometry")
        ax.plot(odo[0, 0], odo[0, 1], "o", color="tab:green", ms=6, label="start")
    goals = [g.goal_odom for g in res.groundings if g.goal_odom is not None]
    if goals:
        gx = np.asarray(goals[-1])
        ax.plot(gx[0], gx[1], "*", color="tab:blue", ms=12, label="grounded goal")
    st = res.final_status
    ax.set_title(f'replay "{res.query}": {st.phase + (" (" + st.reason + ")" if st.reason else "") if st else "-"}')
    ax.set_xlabel("x (m, odom)")
    ax.set_ylabel("y (m, odom)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, lw=0.3)
    ax.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "topview.png", dpi=110)
    plt.close(fig)
    (out / REPORT_FILE).write_text(json.dumps(res.to_dict(), indent=1, default=float) + "\n")
    return out
