"""What the console shows, gathered off the control loop.

:class:`ConsoleFeed` is one more subscriber of :meth:`dearllava.robot.runtime.AgentRuntime.subscribe`,
next to the ROS 2 node. Its callback runs in the runtime's tick thread, so it only keeps references to
the newest event of each kind (and a short list of commands, for the Stop check): no copying, drawing
or encoding there. The console's render thread reads :meth:`ConsoleFeed.snapshot` at its own rate and
does the work. The driven path is collected there too, from the runtime's newest odometry
(:meth:`~dearllava.robot.runtime.AgentRuntime.latest_inputs`), so the robot and the simulator give the
same top view.

Frames and units: odom frame (= the simulator's world frame), metres, seconds.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass, field

import numpy as np


@dataclass
class FeedSnapshot:
    """The newest runtime events (None: none yet) and counters.

    Attributes:
        grounding: the last :class:`~dearllava.robot.messages.GroundingResult`.
        path: the last :class:`~dearllava.robot.messages.PlannedPath` (None again after Start or Stop).
        command: the last :class:`~dearllava.robot.messages.VelocityCommand`.
        status: the last :class:`~dearllava.robot.messages.StatusRecord`.
        events: events received so far (increases with every event).
        path_version / grounding_version: how many plans / groundings were received (to redraw on change).
    """

    grounding: object | None = None
    path: object | None = None
    command: object | None = None
    status: object | None = None
    events: int = 0
    path_version: int = 0
    grounding_version: int = 0


@dataclass
class DrivenTrack:
    """The driven path in the odom frame, one point every ``spacing_m`` (at most ``max_points``; any thread)."""

    spacing_m: float = 0.05
    max_points: int = 20000
    points: list = field(default_factory=list)
    version: int = 0
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def add(self, x: float, y: float) -> None:
        with self._lock:
            if self.points and np.hypot(x - self.points[-1][0], y - self.points[-1][1]) < self.spacing_m:
                return
            self.points.append((float(x), float(y)))
            if len(self.points) > self.max_points:
                del self.points[: len(self.points) - self.max_points]
            self.version += 1

    def clear(self) -> None:
        with self._lock:
            self.points.clear()
            self.version += 1

    def array(self) -> np.ndarray:
        with self._lock:
            return np.asarray(self.points, dtype=np.float64).reshape(-1, 2)


class ConsoleFeed:
    """Keeps the runtime's newest events for the console (see module doc).

    Args:
        runtime: an :class:`~dearllava.robot.runtime.AgentRuntime`.
        command_history: commands kept as ``(stamp_s, v, yaw_rate, emitted_s)`` for :meth:`commands_since`
            (``emitted_s``: the runtime clock when the command left the tick, as the node publishes it).
    """

    def __init__(self, runtime, command_history: int = 4000) -> None:
        self.runtime = runtime
        self._lock = threading.Lock()
        self._snap = FeedSnapshot()
        self._commands: deque[tuple[float, float, float, float]] = deque(maxlen=command_history)
        self._unsubscribe = runtime.subscribe(self._on_event)

    def _on_event(self, ev) -> None:  # the tick thread: references only
        with self._lock:
            s = self._snap
            s.events += 1
            if ev.kind == "command":
                s.command = ev.data
                self._commands.append((float(ev.data.stamp_s), float(ev.data.v), float(ev.data.yaw_rate),
                                       float(self.runtime.clock())))
            elif ev.kind == "status":
                s.status = ev.data
            elif ev.kind == "path":
                s.path = ev.data
                s.path_version += 1
            elif ev.kind == "grounding":
                s.grounding = ev.data
                s.grounding_version += 1

    def snapshot(self) -> FeedSnapshot:
        """A copy of the newest events (the event objects themselves are shared, never modified)."""
        with self._lock:
            s = self._snap
            return FeedSnapshot(s.grounding, s.path, s.command, s.status, s.events, s.path_version,
                                s.grounding_version)

    def clear_plan(self, grounding: bool = True) -> None:
        """Forget the shown plan (a stop) and, with ``grounding``, the last grounding too (a new query,
        another scenario)."""
        with self._lock:
            self._snap.path = None
            self._snap.path_version += 1
            if grounding:
                self._snap.grounding = None
                self._snap.grounding_version += 1

    def commands_since(self, t_s: float, emitted: bool = False) -> list[tuple[float, float, float, float]]:
        """Commands ``(stamp_s, v, yaw_rate, emitted_s)`` of ticks that started after ``t_s`` (runtime clock),
        or with ``emitted``, that were sent after it."""
        k = 3 if emitted else 0
        with self._lock:
            return [c for c in self._commands if c[k] > t_s]

    def close(self) -> None:
        self._unsubscribe()
