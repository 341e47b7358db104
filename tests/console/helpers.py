"""Shared pieces of the console tests: a free port, the system Chromium, the simulator session."""

from __future__ import annotations

import os
import shutil
import socket

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
#: WebGL on a machine without a GPU (the top view is a WebGL canvas).
CHROMIUM_ARGS = ["--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--no-sandbox",
                 "--disable-dev-shm-usage"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def find_chromium() -> str | None:
    """The system Chromium (``DEARLLAVA_CHROMIUM`` overrides); None when there is none."""
    env = os.environ.get("DEARLLAVA_CHROMIUM")
    if env:
        return env if os.path.exists(env) else None
    for name in CHROMIUM_NAMES:
        path = shutil.which(name)
        if path:
            return path
    return None


def sim_config():
    """The default run configuration with one torch thread (the tests' machines have 2 cores)."""
    from dearllava.robot.config import RobotRunConfig

    cfg = RobotRunConfig()
    cfg.agent.torch_threads = 1
    return cfg
