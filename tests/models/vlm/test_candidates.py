"""A trajectory head with several candidate plans (``head_hypotheses``): growth from a one-plan checkpoint,
the choice, and the training objective on a real cost map."""

from __future__ import annotations

import pytest
import torch

from dearllava.data.dataset import DatasetConfig, PlannerDataset
from dearllava.models.vlm.head import HeadConfig, TrajectoryHead, hypothesis_offsets, select_hypothesis
from dearllava.models.vlm.planner import VLMPlanner, VLMPlannerConfig
from dearllava.train.config import TrainConfig
from dearllava.train.task import PlanningTask


def _planner(**kw) -> VLMPlanner:
    torch.manual_seed(0)
    return VLMPlanner(VLMPlannerConfig(goal_encoding="embedding", head_keypoints="straight_residual",
                                       head_goal_skip=True, **kw)).eval()


def test_offsets_bend_left_then_right_and_keep_the_goal():
    off = hypothesis_offsets(5, 5)
    assert torch.equal(off[0], torch.zeros(5, 3))
    assert torch.equal(off[:, -1], torch.zeros(5, 3))  # the last keypoint stays on the goal
    assert torch.equal(off[..., 0], torch.zeros(5, 5)) and torch.equal(off[..., 2], torch.zeros(5, 5))
    peak = off[:, 2, 1]  # sin(3 pi / 5) = 0.951
    assert torch.allclose(peak, torch.tensor([0.0, 1.0, -1.0, 2.0, -2.0]) * 0.9511, atol=1e-4)


def test_choice_is_the_best_score_ties_to_the_first():
    cand = torch.arange(2 * 3 * 5 * 3, dtype=torch.float32).view(2, 3, 5, 3)
    logits = torch.tensor([[0.0, 0.0, 0.0], [0.1, 2.0, -1.0]])
    picked = select_hypothesis(cand, logits)
    assert torch.equal(picked[0], cand[0, 0]) and torch.equal(picked[1], cand[1, 1])
    with pytest.raises(Exception, match="hypotheses"):
        HeadConfig(hidden=8, hypotheses=0)


def test_grown_from_a_one_plan_checkpoint_drives_as_it(tmp_path, make_batch):
    one = _planner()
    with torch.no_grad():  # a head that does not plan the straight line
        one.head.fc3.weight.normal_(std=0.05)
        one.head.fc3.bias.normal_(std=0.3)
    batch = make_batch(3)
    with torch.no_grad():
        ref = one(batch)
    one.save_checkpoint(tmp_path / "one")
    three = _planner(head_hypotheses=3)
    assert three.load_weights(tmp_path / "one") == []
    with torch.no_grad():
        out = three(batch)
    assert torch.allclose(out.keypoints, ref.keypoints, atol=1e-5) and torch.allclose(out.fear, ref.fear)
    assert out.candidates.shape == (3, 3, 5, 3) and out.candidate_trajectories.shape == (3, 3, 51, 3)
    assert torch.equal(out.candidate_logits, torch.zeros(3, 3))
    bend = out.candidates - out.candidates[:, :1]  # the other candidates: the plan bent left and right
    assert torch.allclose(bend[0], hypothesis_offsets(3, 5), atol=1e-5)
    # a saved three-candidate planner reloads exactly; into a one-plan planner it is refused
    three.save_checkpoint(tmp_path / "three")
    from dearllava.errors import CheckpointError
    from dearllava.models.registry import load_planner_module

    again = load_planner_module(tmp_path / "three")
    with torch.no_grad():
        assert torch.allclose(again(batch).candidates, out.candidates, atol=1e-6)
    with pytest.raises(CheckpointError, match="3 candidate plans.*--head-hypotheses 3"):
        _planner().load_weights(tmp_path / "three")


def test_objective_trains_the_cheapest_and_teaches_the_choice(iplanner_env_factory):
    env = iplanner_env_factory("env_candidates", num_frames=12, image_size=(72, 128))
    data = PlannerDataset([env], "train", DatasetConfig(val_fraction=0.2, seed=0))
    batch = torch.utils.data.default_collate([data[i] for i in range(4)])
    model = _planner(head_hypotheses=3)  # eval mode: no LoRA dropout, so a second forward gives the same plans
    task = PlanningTask.from_config(TrainConfig(candidate_spread=0.0))  # the default pick: cross-entropy
    task.check_model(model)
    assert task.term_names[-2:] == ["best", "choice"]
    task.setup(data, None, torch.device("cpu"))

    class Ctx:
        training = True

        @staticmethod
        def autocast():
            import contextlib
            return contextlib.nullcontext()

    terms = task.loss(model, batch, Ctx())
    out = model(batch)
    from dearllava.losses import imperative_loss

    per = torch.stack([imperative_loss(out.candidate_trajectories[:, h], out.fear, batch["goal"], batch["odom"],
                                       task.banks[True], batch["map_index"], task.loss_config, reduction="none").total
                       for h in range(3)], dim=1)
    # logged: the chosen candidate's loss (candidate 0, the scores start equal); trained: the cheapest's
    assert torch.allclose(terms.total, per[:, 0].mean(), rtol=1e-4)
    assert torch.allclose(terms.best, per.min(dim=1).values.mean(), rtol=1e-4)
    assert torch.allclose(terms.choice, torch.tensor(3.0).log(), atol=1e-5)  # uniform over 3
    assert torch.allclose(terms.objective, terms.best + terms.choice, rtol=1e-4)
    terms.objective.backward()
    # the score is taught to pick the cheapest: its gradient raises that candidate's logit
    cheapest = per.detach().argmin(dim=1)
    grad = model.head.score.bias.grad
    counts = torch.bincount(cheapest, minlength=3).float()
    assert torch.allclose(-grad, (counts - counts.sum() / 3) / counts.sum(), atol=1e-5)
    # only the cheapest candidates' rows of fc3 move (spread 0); a candidate no sample prefers gets none
    g = model.head.fc3.bias.grad.view(3, 5, 3).abs().sum(dim=(1, 2))
    assert all(bool(g[h] > 0) == bool(counts[h] > 0) for h in range(3)), (g, counts)
    # the other pick: the expected extra loss of the pick (uniform scores: the mean regret)
    regret_task = PlanningTask.from_config(TrainConfig(candidate_spread=0.0, candidate_choice="regret"))
    regret_task.check_model(model)
    regret_task.setup(data, None, torch.device("cpu"))
    model.zero_grad()
    terms = regret_task.loss(model, batch, Ctx())
    with torch.no_grad():
        out = model(batch)
        per = torch.stack([imperative_loss(out.candidate_trajectories[:, h], out.fear, batch["goal"], batch["odom"],
                                           task.banks[True], batch["map_index"], task.loss_config,
                                           reduction="none").total for h in range(3)], dim=1)
    regret = per - per.min(dim=1, keepdim=True).values
    assert torch.allclose(terms.choice, regret.mean(), rtol=1e-4)
    terms.objective.backward()
    # d/d logit_h of mean_b sum_h softmax_h regret_bh at uniform scores: (regret_bh - mean_h regret_b) / (3 B)
    expect = ((regret - regret.mean(dim=1, keepdim=True)) / 3).mean(dim=0)
    assert torch.allclose(model.head.score.bias.grad, expect, atol=1e-5)
    with pytest.raises(Exception, match="candidate_choice"):
        TrainConfig(candidate_choice="vote")


def test_head_shapes_fresh(make_batch):
    head = TrajectoryHead(HeadConfig(hidden=16, hypotheses=4, keypoints="straight_residual", goal_skip=True))
    cand, logits, fear = head.forward_hypotheses(torch.randn(2, 7, 16), torch.ones(2, 7), torch.tensor(
        [[4.0, 0.0, 0.0], [2.0, 1.0, 0.0]]))
    assert cand.shape == (2, 4, 5, 3) and logits.shape == (2, 4) and fear.shape == (2,)
    # untrained: straight lines bent by the offsets
    straight = torch.arange(1, 6)[:, None] / 5 * torch.tensor([4.0, 0.0, 0.0])
    assert torch.allclose(cand[0], straight + hypothesis_offsets(4, 5), atol=1e-5)


def test_train_cli_with_candidates_and_init_from(iplanner_env_dir, tmp_path):
    """``dearllava train --head-hypotheses 3 --init-from ONE_PLAN_CKPT``: grown from a one-plan run, logs the
    cheapest candidate's loss and the choice's cross-entropy, and the saved planner plans with 3 candidates."""
    import csv

    from dearllava.cli.main import main
    from dearllava.models.registry import load_planner

    common = ["train", "--planner", "vlm", "--backbone", "tiny", "--data", str(iplanner_env_dir), "--epochs", "1",
              "--max-steps", "2", "--batch-size", "2", "--num-workers", "0", "--no-progress", "--image-size", "72",
              "128", "--goal-encoding", "embedding", "--head-keypoints", "straight_residual"]
    assert main(common + ["--out", str(tmp_path / "one")]) == 0
    assert main(common + ["--out", str(tmp_path / "three"), "--head-hypotheses", "3",
                          "--init-from", str(tmp_path / "one" / "last")]) == 0
    with open(tmp_path / "three" / "metrics.csv", encoding="utf-8") as f:
        row = next(csv.DictReader(f))
    assert float(row["train_best"]) <= float(row["train_total"]) + 1e-6 and float(row["train_choice"]) > 0
    planner = load_planner(f"vlm:{tmp_path / 'three' / 'last'}")
    assert planner.module.config.head_hypotheses == 3
    plan = planner.plan(torch.full((144, 256), 4.0).numpy(), torch.tensor([3.0, 0.5, 0.0]).numpy())
    assert plan.trajectory.shape == (1, 51, 3) and plan.is_finite
