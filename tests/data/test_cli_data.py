"""``dearllava data info`` on a fixture folder, as text and JSON, and on a malformed folder."""

from __future__ import annotations

import json

from dearllava.cli.main import main


def test_data_info_text(iplanner_env_dir, capsys):
    assert main(["data", "info", str(iplanner_env_dir)]) == 0
    out = capsys.readouterr().out
    assert "images      8 (depth only); train 7, val 1" in out
    assert "pairs       40 (5 goals per image): train 35, val 5" in out
    assert "image size  256 x 144 (W x H)" in out
    assert "fx 82.188, fy 82.188" in out
    assert "tsdf1: 110 x 100 cells (x, y), 0.1 m/cell, origin (-2.000, -4.000) m" in out
    assert not (iplanner_env_dir / "split_seed0.json").exists()  # info does not write a split


def test_data_info_json_and_parent_folder(iplanner_env_factory, capsys):
    a = iplanner_env_factory("a", num_frames=4)
    iplanner_env_factory("b", num_frames=6)
    assert main(["data", "info", str(a), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["images"] == 4 and info["pairs"] == {"total": 20, "train": 15, "val": 5}
    assert info["map"]["shape"] == [110, 100] and info["map"]["origin"] == [-2.0, -4.0]
    assert info["image_size"] == {"height": 144, "width": 256}
    assert main(["data", "info", str(a.parent), "--json"]) == 0
    both = json.loads(capsys.readouterr().out)
    assert [i["images"] for i in both] == [4, 6]


def test_data_info_malformed_is_one_line(iplanner_env_dir, capsys):
    odom = iplanner_env_dir / "odom_ground_truth.txt"
    lines = odom.read_text().splitlines()
    lines[4] = "[0.0, 0.0, oops]"
    odom.write_text("\n".join(lines) + "\n")
    assert main(["data", "info", str(iplanner_env_dir)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert err.startswith("dearllava data: error: ") and "odom_ground_truth.txt:5:" in err


def test_data_info_check_lists_bad_frames(iplanner_env_dir, capsys):
    import numpy as np
    from PIL import Image

    assert main(["data", "info", str(iplanner_env_dir), "--check"]) == 0
    assert "check       all 8 frames read" in capsys.readouterr().out
    Image.fromarray(np.full((144, 256), 40, np.uint8)).save(iplanner_env_dir / "depth" / "3.png")
    Image.fromarray(np.full((72, 128), 4000, np.uint16)).save(iplanner_env_dir / "depth" / "5.png")
    assert main(["data", "info", str(iplanner_env_dir), "--check"]) == 1
    out = capsys.readouterr().out
    assert "check       2 bad image(s) in 8 frames:" in out
    bad = [s.strip() for s in out.splitlines() if s.startswith("  ")]
    assert len(bad) == 2 and "depth/3.png: 8-bit depth PNG" in bad[0] and "depth/5.png: depth image is 128 x 72" in bad[1]
    assert main(["data", "info", str(iplanner_env_dir), "--check", "--json"]) == 1
    check = json.loads(capsys.readouterr().out)["check"]
    assert check["frames"] == 8 and [b["file"].rsplit("/", 1)[-1] for b in check["bad"]] == ["3.png", "5.png"]
