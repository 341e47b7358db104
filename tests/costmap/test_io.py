import numpy as np
import pytest
import torch

from dearllava.costmap import (
    CostMap,
    CostMapBank,
    load_npz,
    read_iplanner_maps,
    save_npz,
    write_iplanner_maps,
)
from dearllava.errors import DataFormatError


def _map(seed=0, with_esdf=True):
    rng = np.random.default_rng(seed)
    return CostMap(
        rng.uniform(0, 4, (12, 9)).astype(np.float32),
        0.05,
        (-3.125, 7.3),
        esdf=rng.normal(size=(12, 9)).astype(np.float32) if with_esdf else None,
        ground=rng.normal(size=(12, 9)).astype(np.float32),
        clear_dist=1.0,
    )


def test_iplanner_files_round_trip(tmp_path):
    cm = _map()
    paths = write_iplanner_maps(tmp_path, "tsdf1", cm, cloud=np.arange(12.0).reshape(4, 3))
    assert paths["map"] == tmp_path / "maps" / "data" / "tsdf1_map.txt"
    assert paths["params"].read_text().splitlines() == ["0.05", "-3.125", "7.3", "1.0"]
    back, cloud = read_iplanner_maps(tmp_path, "tsdf1", with_cloud=True)
    for layer in ("cost", "esdf", "ground"):
        np.testing.assert_array_equal(getattr(back, layer), getattr(cm, layer))
    assert (back.resolution, back.origin, back.clear_dist) == (cm.resolution, cm.origin, cm.clear_dist)
    np.testing.assert_array_equal(cloud, np.arange(12.0).reshape(4, 3))
    # iPlanner's own reader uses plain np.loadtxt: same orientation, [num_x, num_y]
    np.testing.assert_array_equal(np.loadtxt(paths["map"]).astype(np.float32), cm.cost)


def test_default_cloud_is_written_and_readable(tmp_path):
    cm = _map(with_esdf=True)
    write_iplanner_maps(tmp_path, "m", cm)
    _, cloud = read_iplanner_maps(tmp_path, "m", with_cloud=True)
    assert cloud.shape[1] == 3 and len(cloud) >= 1


def test_hand_written_iplanner_map_orientation(tmp_path):
    (tmp_path / "maps" / "data").mkdir(parents=True)
    (tmp_path / "maps" / "params").mkdir(parents=True)
    # 3 rows = 3 cells along x, 2 columns = 2 cells along y
    (tmp_path / "maps" / "data" / "env_map.txt").write_text("0 1\n2 3\n4 5\n")
    (tmp_path / "maps" / "data" / "env_ground.txt").write_text("0 0\n0 0\n0 0.5\n")
    (tmp_path / "maps" / "params" / "env_param.txt").write_text("0.5\n-1.0\n2.0\n0.3\n")
    cm = read_iplanner_maps(tmp_path, "env")
    assert cm.shape == (3, 2) and cm.origin == (-1.0, 2.0) and cm.resolution == 0.5 and cm.clear_dist == 0.3
    assert cm.esdf is None
    # cell (2, 1) has value 5 and centre (-1 + 2.5 * 0.5, 2 + 1.5 * 0.5)
    centre = (0.25, 2.75)
    assert cm.value_at(centre) == 5.0 and cm.value_at(centre, "ground") == 0.5
    bank = CostMapBank([cm])
    pts = torch.tensor([[centre, (-0.75, 2.25), (-0.25, 2.75)]])
    for mode in ("bilinear", "bicubic"):
        np.testing.assert_allclose(bank.cost(pts, 0, mode)[0].numpy(), [5.0, 0.0, 3.0], atol=1e-5)


def test_malformed_params_name_file_and_line(tmp_path):
    write_iplanner_maps(tmp_path, "m", _map())
    p = tmp_path / "maps" / "params" / "m_param.txt"
    p.write_text("0.05\nabc\n0\n1\n")
    with pytest.raises(DataFormatError, match=r"m_param.txt:2: start_x"):
        read_iplanner_maps(tmp_path, "m")
    p.write_text("0.05\n0\n")
    with pytest.raises(DataFormatError, match="expected 4 lines"):
        read_iplanner_maps(tmp_path, "m")
    p.write_text("0.05\n0\n0\n1\n")
    (tmp_path / "maps" / "data" / "m_ground.txt").write_text("0 0\n")
    with pytest.raises(DataFormatError, match="m_ground.txt: shape"):
        read_iplanner_maps(tmp_path, "m")
    (tmp_path / "maps" / "data" / "m_map.txt").write_text("1 nan\n1 1\n")
    with pytest.raises(DataFormatError, match="m_map.txt:1: non-finite"):
        read_iplanner_maps(tmp_path, "m")


def test_npz_round_trip(tmp_path):
    cm = _map(with_esdf=False)
    back = load_npz(save_npz(tmp_path / "m.npz", cm))
    np.testing.assert_array_equal(back.cost, cm.cost)
    np.testing.assert_array_equal(back.ground, cm.ground)
    assert back.esdf is None and back.origin == cm.origin and back.resolution == cm.resolution
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(DataFormatError, match="bad.npz"):
        load_npz(tmp_path / "bad.npz")
