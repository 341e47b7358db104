"""PlannerNet: original state-dict names/shapes, flatten size from the input size, outputs, checkpoints."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from dearllava.errors import CheckpointError, ConfigError
from dearllava.models.inference import ModulePlanner
from dearllava.models.plannernet import (
    PlannerNet,
    PlannerNetConfig,
    decoder_feature_size,
    load_iplanner_state_dict,
)
from dearllava.models.registry import load_planner, load_planner_module
from dearllava.planning import Plan, Planner

SMALL = (144, 256)


def expected_original_keys() -> set[str]:
    """State-dict keys of iPlanner's PlannerNet(16, 5), written out from its module structure."""
    keys = {"encoder.conv1.weight"}
    for layer in range(1, 5):
        for block in range(2):
            keys |= {f"encoder.layer{layer}.{block}.conv1.weight", f"encoder.layer{layer}.{block}.conv2.weight"}
        if layer > 1:
            p = f"encoder.layer{layer}.0.downsample"
            keys |= {f"{p}.0.weight"} | {f"{p}.1.{n}" for n in ("weight", "bias", "running_mean", "running_var",
                                                                 "num_batches_tracked")}
    for name in ("fg", "conv1", "conv2", "fc1", "fc2", "fc3", "frc1", "frc2"):
        keys |= {f"decoder.{name}.weight", f"decoder.{name}.bias"}
    return keys


def test_state_dict_matches_original_at_360x640():
    with torch.device("meta"):
        net = PlannerNet()
    sd = net.state_dict()
    assert set(sd) == expected_original_keys()
    shapes = {k: tuple(v.shape) for k, v in sd.items()}
    assert shapes["encoder.conv1.weight"] == (64, 3, 7, 7)
    assert shapes["encoder.layer4.1.conv2.weight"] == (512, 512, 3, 3)
    assert shapes["decoder.fg.weight"] == (16, 3)
    assert shapes["decoder.conv1.weight"] == (512, 512 + 16, 5, 5)
    assert shapes["decoder.conv2.weight"] == (256, 512, 3, 3)
    assert shapes["decoder.fc1.weight"] == (1024, 256 * 128)  # the original's hard-coded 256 * 128
    assert shapes["decoder.fc3.weight"] == (15, 512)
    assert shapes["decoder.frc2.weight"] == (1, 128)


@pytest.mark.parametrize("size, feat", [((360, 640), (8, 16)), ((180, 320), (2, 6)), ((144, 256), (1, 4))])
def test_flatten_size_derived_from_input(size, feat):
    assert decoder_feature_size(size) == feat
    with torch.device("meta"):
        net = PlannerNet(PlannerNetConfig(image_size=size))
    assert net.decoder.flatten_size == 256 * feat[0] * feat[1]
    assert net.decoder.fc1.in_features == 256 * feat[0] * feat[1]


def test_too_small_input_is_a_config_error():
    with pytest.raises(ConfigError, match="at least 129x129"):
        PlannerNetConfig(image_size=(96, 160))


@pytest.mark.parametrize("size", [SMALL, (180, 320)])
def test_forward_shapes_and_spline(size):
    torch.manual_seed(0)
    net = PlannerNet(PlannerNetConfig(image_size=size)).eval()
    depth = torch.rand(2, 1, *size) * 8
    goal = torch.tensor([[5.0, 1.0, 0.0], [3.0, -2.0, 0.0]])
    out = net({"depth": depth, "goal": goal, "odom": torch.zeros(2, 7)})
    assert out.keypoints.shape == (2, 5, 3)
    assert out.trajectory.shape == (2, 51, 3)  # origin + 5 keypoints, step 0.1 of the keypoint index
    assert out.fear.shape == (2,) and ((out.fear > 0) & (out.fear < 1)).all()
    torch.testing.assert_close(out.trajectory[:, 0], torch.zeros(2, 3))
    torch.testing.assert_close(out.trajectory[:, 10::10], out.keypoints, atol=1e-5, rtol=1e-5)
    # The 1-channel input is the original's 3-channel repeat.
    out3 = net({"depth": depth.expand(-1, 3, -1, -1), "goal": goal})
    torch.testing.assert_close(out3.keypoints, out.keypoints)


def test_gradients_reach_encoder_and_goal_changes_output():
    torch.manual_seed(0)
    net = PlannerNet(PlannerNetConfig(image_size=SMALL))
    depth = torch.rand(2, 1, *SMALL) * 5
    out = net({"depth": depth, "goal": torch.tensor([[4.0, 0.0, 0.0], [4.0, 0.0, 0.0]])})
    (out.trajectory.square().sum() + out.fear.sum()).backward()
    assert net.encoder.conv1.weight.grad.abs().sum() > 0
    assert net.decoder.fg.weight.grad.abs().sum() > 0
    net.eval()
    with torch.no_grad():
        a = net({"depth": depth[:1], "goal": torch.tensor([[4.0, 0.0, 0.0]])}).keypoints
        b = net({"depth": depth[:1], "goal": torch.tensor([[0.0, 4.0, 0.0]])}).keypoints
    assert (a - b).abs().max() > 1e-6


def test_wrong_input_size_is_a_clear_error():
    net = PlannerNet(PlannerNetConfig(image_size=SMALL))
    with pytest.raises(ConfigError, match="built for 144x256 input but got 160x256"):
        net({"depth": torch.zeros(1, 1, 160, 256), "goal": torch.zeros(1, 3)})


def test_checkpoint_round_trip_and_registry(tmp_path):
    torch.manual_seed(1)
    net = PlannerNet(PlannerNetConfig(image_size=SMALL, goal_channels=8)).eval()
    net.save_checkpoint(tmp_path / "ck")
    meta = json.loads((tmp_path / "ck" / "config.json").read_text())
    assert meta["planner"] == "iplanner" and meta["config"]["image_size"] == [144, 256]
    assert (tmp_path / "ck" / "model.safetensors").is_file()
    batch = {"depth": torch.rand(1, 1, *SMALL) * 5, "goal": torch.tensor([[3.0, 1.0, 0.0]])}
    with torch.no_grad():
        want = net(batch).keypoints
        for spec in (f"iplanner:{tmp_path / 'ck'}", str(tmp_path / "ck")):
            got = load_planner_module(spec).eval()(batch).keypoints
            torch.testing.assert_close(got, want)
    with pytest.raises(CheckpointError, match="is a 'iplanner' planner, not 'vlm'"):
        load_planner(f"vlm:{tmp_path / 'ck'}")
    with pytest.raises(CheckpointError, match="config.json missing"):
        load_planner(tmp_path / "nothing")
    # A checkpoint whose weights do not fit its config is refused with the file name.
    PlannerNet(PlannerNetConfig(image_size=(180, 320), goal_channels=8)).save_checkpoint(tmp_path / "other")
    (tmp_path / "other" / "config.json").write_text((tmp_path / "ck" / "config.json").read_text())
    with pytest.raises(CheckpointError, match="model.safetensors: does not match"):
        load_planner_module(tmp_path / "other")


def test_loads_original_style_state_dict():
    torch.manual_seed(2)
    src = PlannerNet(PlannerNetConfig(image_size=SMALL, goal_channels=16))
    sd = {"module." + k: v for k, v in src.state_dict().items()}  # as saved from DataParallel
    net = load_iplanner_state_dict(sd, PlannerNetConfig(image_size=SMALL))
    for k, v in src.state_dict().items():
        torch.testing.assert_close(net.state_dict()[k], v)


def test_module_planner_returns_finite_plan(tmp_path):
    torch.manual_seed(3)
    net = PlannerNet(PlannerNetConfig(image_size=SMALL))
    net.save_checkpoint(tmp_path / "ck")
    planner = load_planner(f"iplanner:{tmp_path / 'ck'}")
    assert isinstance(planner, Planner) and planner.name == "iplanner"
    depth = np.random.default_rng(0).uniform(0.5, 12.0, (180, 320)).astype(np.float32)  # resized to 144x256
    depth[:10] = np.nan
    plan = planner.plan(depth, np.array([4.0, 1.0, 0.0]))
    assert isinstance(plan, Plan) and plan.is_finite
    assert plan.keypoints.shape == (1, 5, 3) and plan.trajectory.shape == (1, 51, 3) and plan.fear.shape == (1,)
    batched = ModulePlanner(net, "iplanner").plan(np.stack([depth, depth * 0.5]), np.array([4.0, 1.0, 0.0]))
    assert batched.keypoints.shape == (2, 5, 3) and batched.is_finite
    np.testing.assert_allclose(batched.keypoints[0], plan.keypoints[0], atol=1e-5)
    with pytest.raises(ConfigError, match="2 depth images but 3 goals"):
        planner.plan(np.stack([depth, depth]), np.zeros((3, 3)))
