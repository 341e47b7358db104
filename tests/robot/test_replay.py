"""``dearllava replay``: a bag recorded from a simulator drive (the demo's start in campus:1000, facing the
injured person) replayed with the shipped tiny checkpoints grounds the target, plans in the odom frame and
computes a non-zero command that goes nowhere; the trace files are written. A bag without the RGB topic
ends with one line naming it (exit code 2)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("rosbags")

from dearllava.cli.demo import DEMO_QUERY, DEMO_START, DEMO_WORLD
from dearllava.cli.main import main
from dearllava.data.bag import BagRecorder
from dearllava.data.bag import messages as M
from dearllava.robot.config import FramesConfig, RobotRunConfig

START_NS = 1_700_000_000_000_000_000
SPEED = 0.5  # m/s, straight ahead from the demo's start
DURATION_S = 2.0
CAMERA_HZ = 5
ODOM_HZ = 50
OPTICAL = "camera_optical_frame"


def _pose(x, y, yaw):
    T = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:2, 3] = [x, y]
    return T


def _at(t):
    x0, y0, yaw = DEMO_START
    return _pose(x0 + SPEED * t * np.cos(yaw), y0 + SPEED * t * np.sin(yaw), yaw)


def write_drive_bag(path, rgb=True):
    from dearllava.eval.evalworld import open_world
    from dearllava.geometry.camera import IPLANNER_SIM_CAMERA
    from dearllava.sim.camera import Renderer

    cfg = RobotRunConfig()
    t = cfg.topics
    cam = IPLANNER_SIM_CAMERA.resized(320, 180)  # the shipped adapters' image size (simbridge's image_scale 0.5)
    renderer = Renderer(open_world(DEMO_WORLD), cam, FramesConfig.matrix(cfg.frames.T_base_camera))
    with BagRecorder(path, "mcap") as bag:
        ts = bag.typestore
        for k in range(int(DURATION_S * ODOM_HZ) + 1):
            s = k / ODOM_HZ
            st = START_NS + round(s * 1e9)
            bag.write(t.odometry.name, M.ODOMETRY, M.make_odometry(ts, _at(s), st, "odom", "base_link"), st + 1_000_000)
        for k in range(int(DURATION_S * CAMERA_HZ) + 1):
            s = k / CAMERA_HZ
            st = START_NS + round(s * 1e9)
            f = renderer.render(_at(s), s, rgb=rgb, labels=False)
            bag.write(t.camera_info.name, M.CAMERA_INFO, M.make_camera_info(ts, cam, st, OPTICAL), st + 2_000_000)
            bag.write(t.depth.name, M.IMAGE, M.make_depth_image(ts, f.depth, st, OPTICAL, "32FC1"), st + 5_000_000)
            if rgb:
                bag.write(t.rgb.name, M.IMAGE, M.make_image(ts, f.rgb, "rgb8", st, OPTICAL), st + 3_000_000)
    return path


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_replay_grounds_plans_and_commands_without_publishing(tmp_path, capsys):
    bag = write_drive_bag(tmp_path / "drive")
    out = tmp_path / "trace"
    assert main(["replay", str(bag), "--query", DEMO_QUERY, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "0 published" in printed
    rep = json.loads((out / "replay.json").read_text())
    assert rep["query"] == DEMO_QUERY and rep["published"] == 0
    assert rep["messages"]["rgb"] == rep["messages"]["depth"] == int(DURATION_S * CAMERA_HZ) + 1
    found = [g for g in rep["groundings"] if g["status"] == "found"]
    assert found and found[0]["box"] is not None and len(found[0]["box"]) == 4
    goal = np.asarray(found[0]["goal_odom"])
    assert np.isfinite(goal).all()
    # planned paths are in the odom frame: they start at the recorded pose, not at the base origin
    assert rep["paths"]
    odo = np.asarray(rep["odometry"])[:, 1:3]
    for p in rep["paths"]:
        pts = np.asarray(p["points_odom"])
        assert pts.shape[1] == 3
        assert np.min(np.hypot(*(odo - pts[0, :2]).T)) < 0.3
    assert np.hypot(*(np.asarray(rep["paths"][0]["points_odom"])[0, :2] - DEMO_START[:2])) < 0.3
    assert rep["commands"]["nonzero"] > 0 and rep["commands"]["max_v"] > 0
    assert rep["status"] and {"phase", "command"} <= set(rep["status"][-1])
    assert rep["status"][-1]["phase"] == "shutdown" and rep["status"][-1]["command"]["v"] == 0
    assert (out / "topview.png").is_file() and (out / "grounding_0.png").is_file()
    from PIL import Image

    assert Image.open(out / "grounding_0.png").size == (320, 180)


def test_replay_of_a_bag_without_the_rgb_topic_is_one_line_and_exit_2(tmp_path, capsys):
    bag = write_drive_bag(tmp_path / "no_rgb", rgb=False)
    rc = main(["replay", str(bag), "--query", DEMO_QUERY, "--out", str(tmp_path / "t")])
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1
    assert err.startswith("dearllava replay: error:")
    assert "no topic /zed/zed_node/rgb/color/rect/image (rgb)" in err and "/odom" in err  # and what the bag has
    assert "loading the agent" not in captured.out  # checked before any model loads
    assert not (tmp_path / "t").exists()


def test_replay_bag_raises_for_a_missing_topic(tmp_path):
    from dearllava.errors import DataFormatError
    from dearllava.robot.replay import check_bag

    bag = write_drive_bag(tmp_path / "no_rgb", rgb=False)
    with pytest.raises(DataFormatError, match="no topic /zed/zed_node/rgb"):
        check_bag(bag)
    with pytest.raises(DataFormatError, match="bag not found"):
        check_bag(tmp_path / "nothing")
