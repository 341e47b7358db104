"""Depth images with geometric labels (floor / obstacle / depth bin) for vision-tower pretraining."""

from __future__ import annotations

import numpy as np
import pytest
import torch


def test_labels_of_a_floor_and_a_wall_follow_the_camera_geometry():
    from dearllava.data.depth_views import depth_label_maps
    from dearllava.geometry.camera import PinholeCamera
    from dearllava.geometry.frames import extrinsic7_to_matrix

    cam = PinholeCamera(width=32, height=18, fx=10.0, fy=10.0, cx=16.0, cy=9.0)
    T = np.asarray(extrinsic7_to_matrix([-0.5, 0.5, -0.5, 0.5, 0.0, 0.0, 0.5]))  # optical -> base, 0.5 m up
    v = np.arange(18) + 0.5
    depth = np.full((18, 32), 3.0, np.float32)  # a wall 3 m ahead ...
    below = (v - 9.0) > 0
    floor = 0.5 * 10.0 / (v[below] - 9.0)  # ... and the floor where it is nearer than the wall
    rows = np.where(below)[0][floor < 3.0]
    depth[rows] = floor[floor < 3.0][:, None]
    depth[0, :4] = 0.0  # no return
    depth[1, :4] = 12.0  # beyond max_depth: no return too
    maps = depth_label_maps(depth, cam, T, max_depth=10.0, floor_height_m=0.1, bin_m=1.25)
    assert maps["surface"].dtype == np.uint8 and maps["surface"].shape == (18, 32)
    assert (maps["surface"][rows] == 1).all()  # floor
    assert (maps["surface"][2:rows[0]] == 2).all()  # wall above the floor rows
    assert (maps["surface"][:2, :4] == 0).all() and (maps["depth_bin"][:2, :4] == 0).all()
    assert (maps["depth_bin"][5] == 1 + 2).all()  # 3 m -> bin 2 of 1.25 m bins, +1 for "no return"
    assert maps["depth_bin"][rows[-1], 0] == 1  # the nearest floor row (< 1.25 m)


def test_view_set_reads_only_the_training_split(iplanner_env_factory):
    from dearllava.data.dataset import load_or_make_split
    from dearllava.data.depth_views import DepthViewSet
    from dearllava.data.iplanner_format import read_env_folder

    env_dir = iplanner_env_factory("env0", num_frames=10)
    views = DepthViewSet([env_dir], val_fraction=0.2, seed=0)
    train, _ = load_or_make_split(read_env_folder(env_dir), 0.2, 0, persist=False)
    assert len(views) == len(train) == 8 and views.image_hw == (144, 256)
    assert views.label_classes == {"surface": 3, "depth_bin": 9}
    got = list(views)
    assert len(got) == 8
    for view in got:
        surface = view.label_maps["surface"]
        assert set(np.unique(surface)) <= {0, 1, 2} and (surface == 1).mean() > 0.2  # the floor is seen
        assert view.depth.max() <= 10.0
    assert DepthViewSet([env_dir], every=3, val_fraction=0.2).describe()["images"] == 3


def test_view_set_rejects_mixed_image_sizes(iplanner_env_factory):
    from dearllava.data.depth_views import DepthViewSet
    from dearllava.errors import DataFormatError

    a = iplanner_env_factory("a")
    b = iplanner_env_factory("b", image_size=(72, 128))
    with pytest.raises(DataFormatError, match="one image size"):
        DepthViewSet([a, b])


def test_depth_task_uses_the_planner_layout(iplanner_env_factory, tiny_backbone_dir):
    from dearllava.data.depth_views import DepthViewSet
    from dearllava.models.vlm.backbone import build_backbone
    from dearllava.models.vlm.inputs import AnyResSplitter, depth_to_image
    from dearllava.models.vlm.vision_pretrain import depth_token_task

    model, processor = build_backbone(str(tiny_backbone_dir))
    views = DepthViewSet([iplanner_env_factory("env0")])
    task = depth_token_task(model, processor, views, (1, 1), 10.0)
    assert task.pixel_values.shape == (len(views), 2, 3, 112, 112)  # global view + one tile
    assert set(task.labels) == {"surface", "depth_bin"} and task.labels["surface"].shape == (len(views), 2, 64)
    assert model.config.image_grid_pinpoints == [[224, 224]]  # the backbone's own grid is restored
    first = next(iter(views))
    want, _ = AnyResSplitter(processor.image_processor)(depth_to_image(torch.from_numpy(first.depth)[None, None], 10.0))
    assert torch.allclose(task.pixel_values[0, 0], want[0, 0])  # the global view is the same under any grid
