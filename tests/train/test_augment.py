"""Mirror augmentation (``TrainConfig.mirror_probability``): the mirrored view is planned, the plan is
mirrored back and scored on the sample's own ray-cast cost map."""

from __future__ import annotations

import contextlib

import pytest
import torch
from torch import nn

from dearllava.data.dataset import DatasetConfig, PlannerDataset
from dearllava.errors import ConfigError
from dearllava.geometry.spline import spline_trajectory
from dearllava.losses import imperative_loss
from dearllava.models.outputs import PlannerOutput
from dearllava.train.augment import mirror_inputs, mirror_mask, unmirror_output
from dearllava.train.config import TrainConfig
from dearllava.train.task import PlanningTask


class Ctx:
    def __init__(self, training: bool):
        self.training = training

    @staticmethod
    def autocast():
        return contextlib.nullcontext()


class SidedPlanner(nn.Module):
    """Keypoints k/5 of the way to the goal, bent ``bend_m`` to the left (+y); fear from the depth's
    left half, so both the plan and the fear change when the view is mirrored."""

    def __init__(self, bend_m: float):
        super().__init__()
        self.bend_m = bend_m
        self.seen = []

    def forward(self, batch):
        self.seen.append({k: v.clone() for k, v in batch.items() if torch.is_tensor(v)})
        goal = batch["goal"]
        frac = torch.arange(1, 6, dtype=goal.dtype)[None, :, None] / 5
        kp = frac * goal[:, None, :] + torch.tensor([0.0, self.bend_m, 0.0])
        w = batch["depth"].shape[-1]
        fear = torch.sigmoid(batch["depth"][..., : w // 2].mean(dim=(1, 2, 3)) - 1.0)
        return PlannerOutput(kp, spline_trajectory(kp), fear)


@pytest.fixture
def planning_batch(iplanner_env_factory):
    env = iplanner_env_factory("env_mirror", num_frames=12, image_size=(72, 128))
    data = PlannerDataset([env], "train", DatasetConfig(val_fraction=0.2, seed=0))
    return data, torch.utils.data.default_collate([data[i] for i in range(6)])


def _task(data, p):
    task = PlanningTask.from_config(TrainConfig(mirror_probability=p))
    task.setup(data, data, torch.device("cpu"))
    return task


def test_mirror_inputs_flips_only_the_chosen_rows():
    depth = torch.arange(2 * 1 * 2 * 3, dtype=torch.float32).view(2, 1, 2, 3)
    rgb = torch.rand(2, 3, 2, 3)
    goal = torch.tensor([[4.0, 1.5, 0.2], [3.0, -2.0, 0.0]])
    odom = torch.rand(2, 7)
    rows = torch.tensor([True, False])
    out = mirror_inputs({"depth": depth, "rgb": rgb, "goal": goal, "odom": odom}, rows)
    assert torch.equal(out["depth"][0, 0], torch.tensor([[2.0, 1.0, 0.0], [5.0, 4.0, 3.0]]))
    assert torch.equal(out["depth"][1], depth[1]) and torch.equal(out["rgb"][0], rgb[0].flip(-1))
    assert torch.equal(out["goal"], torch.tensor([[4.0, -1.5, 0.2], [3.0, -2.0, 0.0]]))
    assert out["odom"] is odom and torch.equal(goal[0], torch.tensor([4.0, 1.5, 0.2]))  # inputs untouched
    kp = torch.rand(2, 5, 3)
    back = unmirror_output(PlannerOutput(kp, kp, torch.zeros(2)), rows)
    assert torch.equal(back.keypoints[0], kp[0] * torch.tensor([1.0, -1.0, 1.0]))
    assert torch.equal(back.keypoints[1], kp[1])
    assert mirror_mask(1000, 0.0).sum() == 0 and mirror_mask(1000, 1.0).all()
    assert 400 < int(mirror_mask(1000, 0.5, generator=torch.Generator().manual_seed(0)).sum()) < 600


def test_a_mirrored_sample_is_scored_on_its_mirrored_plan_and_own_map(planning_batch):
    data, batch = planning_batch
    model = SidedPlanner(bend_m=0.6)
    mirrored = _task(data, 1.0).loss(model, batch, Ctx(training=True))
    plain = _task(data, 0.0).loss(model, batch, Ctx(training=True))
    # the network saw the flipped view and the mirrored goal ...
    assert torch.equal(model.seen[0]["depth"], batch["depth"].flip(-1))
    assert torch.equal(model.seen[0]["goal"][:, 1], -batch["goal"][:, 1])
    # ... so it bent right (-y) in the original view, and that plan is what the loss scored
    goal = batch["goal"]
    kp = torch.arange(1, 6, dtype=goal.dtype)[None, :, None] / 5 * goal[:, None, :] + torch.tensor([0.0, -0.6, 0.0])
    w = batch["depth"].shape[-1]
    fear = torch.sigmoid(batch["depth"][..., w - w // 2:].mean(dim=(1, 2, 3)) - 1.0)
    expected = imperative_loss(spline_trajectory(kp), fear, goal, batch["odom"], data.bank(), batch["map_index"])
    assert torch.allclose(mirrored.total, expected.total, rtol=1e-5)
    assert torch.allclose(mirrored.goal, plain.goal, rtol=1e-4)  # the goal term is symmetric
    assert not torch.allclose(mirrored.obstacle, plain.obstacle)  # the map is not: left and right differ


def test_a_planner_without_a_side_loses_nothing_and_validation_never_mirrors(planning_batch):
    data, batch = planning_batch
    straight = SidedPlanner(bend_m=0.0)
    # fear reads the left half, so compare the path terms: the straight plan is its own mirror image
    a = _task(data, 1.0).loss(straight, batch, Ctx(training=True))
    b = _task(data, 0.0).loss(straight, batch, Ctx(training=True))
    for term in ("obstacle", "goal", "motion", "height"):
        assert torch.allclose(getattr(a, term), getattr(b, term), rtol=1e-5, atol=1e-7)
    sided = SidedPlanner(bend_m=0.6)
    val = _task(data, 1.0).loss(sided, batch, Ctx(training=False))
    assert torch.equal(sided.seen[0]["depth"], batch["depth"])
    assert torch.allclose(val.total, _task(data, 0.0).loss(sided, batch, Ctx(training=False)).total)


def test_mirror_probability_is_checked():
    with pytest.raises(ConfigError, match="mirror_probability"):
        TrainConfig(mirror_probability=1.5)
