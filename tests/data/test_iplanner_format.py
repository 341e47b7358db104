"""iPlanner env folder reader/writer: exact round trips and errors naming file and line."""

from __future__ import annotations

import numpy as np
import pytest

from dearllava.costmap.build import costmap_from_occupancy
from dearllava.data.iplanner_format import (
    IPLANNER_MAP_NAME,
    EnvFolderWriter,
    depth_to_mm,
    read_depth_png,
    read_env_folder,
    read_odometry,
)
from dearllava.errors import DataFormatError
from dearllava.geometry.camera import PinholeCamera
from dearllava.geometry.frames import camera_mount, matrix_to_pose7, se2_to_matrix

CAM = PinholeCamera(8, 6, 5.0, 5.5, 3.5, 2.5)


def write_small_env(path, n=4, rgb=False, with_map=True):
    T_bc = camera_mount(0.6, 0.2, x_m=0.1)
    w = EnvFolderWriter(path, IPLANNER_MAP_NAME, CAM, T_bc)
    odoms = []
    for k in range(n):
        odom = matrix_to_pose7(se2_to_matrix(0.5 * k, 0.1 * k, 0.3 * k))
        odom[2] = 0.05 * k
        depth = np.full((6, 8), 1.0 + k, dtype=np.float32)
        img = np.full((6, 8, 3), 10 * k, dtype=np.uint8) if rgb else None
        w.add_frame(depth, odom, rgb=img)
        odoms.append(odom)
    occ = np.zeros((20, 10), dtype=bool)
    occ[12:, :] = True
    cm = costmap_from_occupancy(occ, (-1.0, -0.5), 0.1) if with_map else None
    w.finish(cm)
    return np.array(odoms), T_bc, cm


def test_writer_reader_round_trip(tmp_path):
    odoms, T_bc, cm = write_small_env(tmp_path / "e", n=4, rgb=True)
    env = read_env_folder(tmp_path / "e", require_map=True)
    assert env.num_frames == 4 and env.image_size == (6, 8)
    np.testing.assert_allclose(env.odom, odoms, atol=1e-12)
    np.testing.assert_allclose(env.T_base_camera, T_bc, atol=1e-12)
    assert (env.camera.fx, env.camera.fy, env.camera.cx, env.camera.cy) == (5.0, 5.5, 3.5, 2.5)
    assert env.map_name == "tsdf1"
    assert [p.name for p in env.depth_paths] == ["0.png", "1.png", "2.png", "3.png"]
    np.testing.assert_allclose(env.load_depth(2), 3.0)
    assert env.load_rgb(3)[0, 0].tolist() == [30, 30, 30]
    m = env.load_costmap()
    assert m.shape == (20, 10) and m.resolution == pytest.approx(0.1) and m.origin == pytest.approx((-1.0, -0.5))
    np.testing.assert_allclose(m.cost, cm.cost, atol=1e-5)


def test_written_lines_use_iplanner_bracket_form(tmp_path):
    odoms, _, _ = write_small_env(tmp_path / "e", n=2)
    lines = (tmp_path / "e" / "odom_ground_truth.txt").read_text().splitlines()
    assert len(lines) == 2
    # iPlanner parses a line by dropping the brackets and splitting on ", ".
    for line, odom in zip(lines, odoms):
        assert line[0] == "[" and line[-1] == "]"
        np.testing.assert_allclose([float(v) for v in line[1:-1].split(", ")], odom, atol=1e-15)
    intr = (tmp_path / "e" / "depth_intrinsic.txt").read_text().strip()
    vals = [float(v) for v in intr[1:-1].split(", ")]
    assert vals == [5.0, 0.0, 3.5, 0.0, 0.0, 5.5, 2.5, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]


def test_depth_mm_encoding(tmp_path):
    d = np.array([[np.nan, np.inf, -1.0, 0.0], [70.0, 12.3456, 0.0004, 65.535]], dtype=np.float32)
    mm = depth_to_mm(d)
    assert mm.dtype == np.uint16
    assert mm.tolist() == [[0, 0, 0, 0], [0, 12346, 0, 65535]]
    from PIL import Image

    Image.fromarray(mm).save(tmp_path / "0.png")
    back = read_depth_png(tmp_path / "0.png")
    assert back.dtype == np.float32
    np.testing.assert_allclose(back, [[0, 0, 0, 0], [0, 12.346, 0, 65.535]], atol=1e-6)


def test_numeric_image_order(tmp_path):
    write_small_env(tmp_path / "e", n=12)
    env = read_env_folder(tmp_path / "e")
    assert [int(p.stem) for p in env.depth_paths] == list(range(12))  # 10 after 9, not after 1


def test_bare_and_whitespace_lines_are_accepted(tmp_path):
    p = tmp_path / "odom.txt"
    p.write_text("1 2 3 0 0 0 2\n\n4, 5, 6, 0, 0, 1, 0\n")
    o = read_odometry(p)
    np.testing.assert_allclose(o, [[1, 2, 3, 0, 0, 0, 1], [4, 5, 6, 0, 0, 1, 0]])  # quaternion normalised


@pytest.mark.parametrize(
    "bad_line, message",
    [
        ("[1.0, 2.0, x, 0.0, 0.0, 0.0, 1.0]", "odom_ground_truth.txt:3: not a list of numbers"),
        ("[1.0, 2.0, 0.0, 0.0, 0.0, 1.0]", "odom_ground_truth.txt:3: expected 7 values, found 6"),
        ("[1.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0]", "odom_ground_truth.txt:3: quaternion"),
        ("[1.0, nan, 0.0, 0.0, 0.0, 0.0, 1.0]", "odom_ground_truth.txt:3: non-finite"),
    ],
)
def test_bad_odometry_line_names_file_and_line(tmp_path, bad_line, message):
    write_small_env(tmp_path / "e", n=4)
    path = tmp_path / "e" / "odom_ground_truth.txt"
    lines = path.read_text().splitlines()
    lines[2] = bad_line
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataFormatError, match=message.replace(".", r"\.").replace("[", r"\[")):
        read_env_folder(tmp_path / "e")


def test_count_mismatch(tmp_path):
    write_small_env(tmp_path / "e", n=4)
    (tmp_path / "e" / "depth" / "3.png").unlink()
    with pytest.raises(DataFormatError, match=r"odom_ground_truth\.txt: 4 odometry lines but 3 depth images"):
        read_env_folder(tmp_path / "e")


def test_missing_intrinsics(tmp_path):
    write_small_env(tmp_path / "e", n=2)
    (tmp_path / "e" / "depth_intrinsic.txt").unlink()
    with pytest.raises(DataFormatError, match=r"depth_intrinsic\.txt: file missing"):
        read_env_folder(tmp_path / "e")


def test_bad_intrinsics_line(tmp_path):
    write_small_env(tmp_path / "e", n=2)
    (tmp_path / "e" / "depth_intrinsic.txt").write_text("[1.0, 2.0, 3.0]\n")
    with pytest.raises(DataFormatError, match=r"depth_intrinsic\.txt:1: expected 9 or 12 or 16 values, found 3"):
        read_env_folder(tmp_path / "e")


def test_unreadable_png_and_bad_names(tmp_path):
    write_small_env(tmp_path / "e", n=3)
    (tmp_path / "e" / "depth" / "2.png").write_bytes(b"not a png")
    env = read_env_folder(tmp_path / "e")  # only the first image's header is read up front
    with pytest.raises(DataFormatError, match=r"depth/2\.png: unreadable depth PNG"):
        env.load_depth(2)
    (tmp_path / "e" / "depth" / "extra.png").write_bytes(b"")
    with pytest.raises(DataFormatError, match=r"extra\.png: image names must be integers"):
        read_env_folder(tmp_path / "e")


def test_require_map(tmp_path):
    write_small_env(tmp_path / "e", n=2, with_map=False)
    assert read_env_folder(tmp_path / "e").map_name is None
    with pytest.raises(DataFormatError, match="no cost map"):
        read_env_folder(tmp_path / "e", require_map=True)


def test_writer_rejects_bad_frames(tmp_path):
    w = EnvFolderWriter(tmp_path / "e", IPLANNER_MAP_NAME, CAM, np.eye(4))
    with pytest.raises(ValueError, match="does not match the camera"):
        w.add_frame(np.zeros((5, 8)), [0, 0, 0, 0, 0, 0, 1])
    with pytest.raises(ValueError, match="odom7"):
        w.add_frame(np.zeros((6, 8)), [0, 0, 0, 0, 0, 0, 0])
    w.add_frame(np.zeros((6, 8)), [0, 0, 0, 0, 0, 0, 1])
    with pytest.raises(ValueError, match="every frame has an RGB"):
        w.add_frame(np.zeros((6, 8)), [0, 0, 0, 0, 0, 0, 1], rgb=np.zeros((6, 8, 3), np.uint8))


# ------------------------------------------------------------------ depth PNGs checked where they enter
def _save(path, arr):
    from PIL import Image

    Image.fromarray(arr).save(path)


def test_8bit_depth_png_is_refused_not_read_as_millimetres(tmp_path):
    write_small_env(tmp_path / "e", n=3)
    _save(tmp_path / "e" / "depth" / "1.png", np.full((6, 8), 50, np.uint8))  # was read as 0.05 m everywhere
    env = read_env_folder(tmp_path / "e")
    with pytest.raises(DataFormatError, match=r"depth/1\.png: 8-bit depth PNG \(mode L\); depth PNGs must be 16-bit"):
        env.load_depth(1)
    _save(tmp_path / "e" / "depth" / "0.png", np.full((6, 8), 50, np.uint8))  # the first frame: at read time
    with pytest.raises(DataFormatError, match=r"depth/0\.png: 8-bit depth PNG"):
        read_env_folder(tmp_path / "e")


def test_multichannel_depth_png_is_refused(tmp_path):
    write_small_env(tmp_path / "e", n=2)
    _save(tmp_path / "e" / "depth" / "1.png", np.zeros((6, 8, 3), np.uint8))
    with pytest.raises(DataFormatError, match=r"depth/1\.png: depth PNG must be single-channel 16-bit millimetres, "
                                              r"got mode RGB \(3 channels\)"):
        read_env_folder(tmp_path / "e").load_depth(1)


def test_depth_frame_of_another_size_names_the_file(tmp_path):
    from dearllava.data.dataset import DatasetConfig, PlannerDataset

    write_small_env(tmp_path / "e", n=4)
    _save(tmp_path / "e" / "depth" / "2.png", np.full((12, 16), 1000, np.uint16))
    env = read_env_folder(tmp_path / "e")
    message = r"depth/2\.png: depth image is 16 x 12 \(W x H\), but the folder's first frame and its intrinsics are 8 x 6"
    with pytest.raises(DataFormatError, match=message):
        env.load_depth(2)
    np.testing.assert_allclose(env.load_depth(1), 2.0)
    # with a training image size the frame used to be resized silently (intrinsics no longer matching)
    ds = PlannerDataset(tmp_path / "e", "all", DatasetConfig(max_episode=2, goal_step=1, image_size=(6, 8),
                                                               persist_split=False))
    row = next(k for k in range(len(ds)) if int(ds._rows[k][1]) == 2)
    with pytest.raises(DataFormatError, match=message):
        ds[row]


def test_rgb_frame_of_another_size_names_the_file(tmp_path):
    write_small_env(tmp_path / "e", n=2, rgb=True)
    _save(tmp_path / "e" / "camera" / "1.png", np.zeros((3, 4, 3), np.uint8))
    env = read_env_folder(tmp_path / "e")
    assert env.load_rgb(0).shape == (6, 8, 3)
    with pytest.raises(DataFormatError, match=r"camera/1\.png: RGB image is 4 x 3 \(W x H\), but the folder's first"):
        env.load_rgb(1)


@pytest.mark.parametrize(
    "line, message",
    [
        ("[50.0, 0.0, 350.0, 0.0, 50.0, 250.0, 0.0, 0.0, 1.0]",
         r"depth_intrinsic\.txt: principal point \(cx 350, cy 250\) lies outside the 8 x 6 \(W x H\) depth images"),
        ("[5.0, 0.0, 3.5, 0.0, 5.5, 2.5, 0.0, 0.0, 2.0]", r"depth_intrinsic\.txt:1: not a pinhole K"),
    ],
)
def test_intrinsics_that_do_not_belong_to_the_images(tmp_path, line, message):
    write_small_env(tmp_path / "e", n=2)
    (tmp_path / "e" / "depth_intrinsic.txt").write_text(line + "\n")
    with pytest.raises(DataFormatError, match=message):
        read_env_folder(tmp_path / "e")


def test_odometry_bytes_and_overflowing_quaternion(tmp_path):
    p = tmp_path / "odom.txt"
    p.write_text("[0, 0, 0, 0, 0, 1e300, 1e300]\n")  # the norm overflows to inf: was silently (0, 0, 0, 0)
    np.testing.assert_allclose(read_odometry(p)[0, 3:], [0, 0, 2 ** -0.5, 2 ** -0.5])
    p.write_bytes(b"[0, 0, 0, 0, 0, 0, 1]\n[0, 0, \xff\xfe]\n")
    with pytest.raises(DataFormatError, match=r"odom\.txt:2: not UTF-8 text"):
        read_odometry(p)
    p.write_text("[" + "1" * 10000 + "]\n")
    with pytest.raises(DataFormatError, match=r"odom\.txt:1: expected 7 values, found 1") as info:
        read_odometry(p)
    assert len(str(info.value)) < 250  # the 10 KB line is not echoed whole


def test_segments_round_trip_and_goals_stay_on_their_drive(tmp_path):
    """Frames of several drives: segments.txt lists where each later drive starts, and odometry goals
    never reach into the next drive (they stop at the drive's last frame, as at the folder's end)."""
    from dearllava.data.dataset import goals_for_folder

    w = EnvFolderWriter(tmp_path / "e", IPLANNER_MAP_NAME, CAM, camera_mount(0.5, 0.0))
    w.start_segment()  # before any frame: no-op
    xs = [0.0, 1.0, 2.0, 10.0, 11.0, 20.0]
    for k, x in enumerate(xs):
        if k in (3, 5):
            w.start_segment()
            w.start_segment()  # twice: one start
        w.add_frame(np.full((6, 8), 2.0, dtype=np.float32), matrix_to_pose7(se2_to_matrix(x, 0.0, 0.0)))
    w.finish(None)
    assert (tmp_path / "e" / "segments.txt").read_text() == "3\n5\n"
    env = read_env_folder(tmp_path / "e")
    assert env.segment_starts == (3, 5)
    g = goals_for_folder(env.odom, [1, 2], env.segment_starts)[:, :, 0]
    np.testing.assert_allclose(g, [[1, 2], [1, 1], [0, 0], [1, 1], [0, 0], [0, 0]])
    # without segments the same odometry runs on across the drives (iPlanner's rule)
    np.testing.assert_allclose(goals_for_folder(env.odom, [1])[2, 0, 0], 8.0)
    # a rewrite without drives removes the stale file
    write_small_env(tmp_path / "e", n=4, with_map=False)
    assert not (tmp_path / "e" / "segments.txt").exists() and read_env_folder(tmp_path / "e").segment_starts == ()


@pytest.mark.parametrize("text, message", [("2\n1\n", "ascending"), ("0\n", "within 1..3"), ("4\n", "within 1..3"),
                                           ("x\n", "expected one frame index")])
def test_bad_segments_file_names_file_and_line(tmp_path, text, message):
    write_small_env(tmp_path / "e", n=4)
    (tmp_path / "e" / "segments.txt").write_text(text)
    with pytest.raises(DataFormatError, match=message) as err:
        read_env_folder(tmp_path / "e")
    assert "segments.txt:" in str(err.value)
