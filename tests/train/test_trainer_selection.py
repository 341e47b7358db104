"""Trainer model selection with a selector (``Trainer(..., selector=...)``): best/ follows the score.

The runs train ``GoalScaler`` (test_trainer.py) on the small synthetic environment; the selectors
here return scripted scores, so the expected best epoch is known. The real closed-loop selector is
tested in tests/eval/test_selection.py; ``dearllava train --select-suite`` at the end of this file.
"""

from __future__ import annotations

import json
import math

import pytest
import torch
from test_trainer import GoalScaler, cfg, rows, small_sets

from dearllava.errors import ConfigError
from dearllava.train.trainer import Trainer


class ScriptedSelector:
    """Returns ``scores[k]`` at its k-th call and records what the trainer handed it."""

    criterion = "scripted"
    metric_names = ("spl", "success_rate")

    def __init__(self, scores):
        self.scores = list(scores)
        self.snapshots: list[dict] = []
        self.grad_enabled: list[bool] = []
        self.modes: list[list[bool]] = []

    def __call__(self, model):
        self.grad_enabled.append(torch.is_grad_enabled())
        self.snapshots.append({k: v.detach().clone() for k, v in model.state_dict().items()})
        self.modes.append([m.training for m in model.modules()])
        model.train(not model.training)  # the trainer must put the modes back
        torch.rand(100)  # and the RNG state
        s = self.scores[len(self.snapshots) - 1]
        return {"score": s, "spl": s, "success_rate": s / 2, "note": "not a number: not logged"}

    def describe(self):
        return {"suite": "scripted"}


def selection(out):
    def no_nan(name):
        raise AssertionError(f"selection.json holds {name} (not strict JSON)")

    return json.loads((out / "best" / "selection.json").read_text(), parse_constant=no_nan)


def best_weights(out):
    return torch.load(out / "best" / "weights.pt")


def assert_same(a, b):
    assert a.keys() == b.keys()
    for k in a:
        torch.testing.assert_close(a[k], b[k])


def test_best_follows_the_selector_not_the_loss(iplanner_env_dir, tmp_path):
    train, val = small_sets(iplanner_env_dir)
    sel = ScriptedSelector([0.2, 0.6, 0.4])
    out = tmp_path / "run"
    torch.manual_seed(0)
    trainer = Trainer(GoalScaler(), train, val, out, cfg(epochs=3, lr=5e-2), selector=sel)
    res = trainer.fit()
    assert len(sel.snapshots) == 3 and not any(sel.grad_enabled)
    assert res.best_epoch == 2 and res.best_score == pytest.approx(0.6)
    assert_same(best_weights(out), sel.snapshots[1])
    rec = selection(out)
    assert rec["criterion"] == "scripted" and rec["epoch"] == 2 and rec["score"] == pytest.approx(0.6)
    assert rec["selector"] == {"suite": "scripted"} and rec["metrics"]["success_rate"] == pytest.approx(0.3)
    r = rows(out / "metrics.csv")
    assert [float(x["select_score"]) for x in r] == pytest.approx([0.2, 0.6, 0.4])
    assert [float(x["select_success_rate"]) for x in r] == pytest.approx([0.1, 0.3, 0.2])
    assert [int(float(x["select_best_epoch"])) for x in r] == [1, 2, 2]
    assert "select_note" not in r[0]
    # the val loss kept falling, so the loss criterion would have chosen epoch 3
    assert float(r[2]["val_total"]) < float(r[1]["val_total"])
    assert [m.training for m in trainer._unwrapped().modules()] == sel.modes[-1], "module modes restored"
    state = torch.load(out / "last" / "trainer_state.pt", weights_only=True)
    assert state["best_score"] == pytest.approx(0.6) and state["best_epoch"] == 2


def test_selector_does_not_change_training(iplanner_env_dir, tmp_path):
    """Same seed with and without a selector: same weights (RNG and module modes are restored)."""
    train, val = small_sets(iplanner_env_dir)
    torch.manual_seed(0)
    Trainer(GoalScaler(), train, val, tmp_path / "a", cfg(epochs=2)).fit()
    torch.manual_seed(0)
    Trainer(GoalScaler(), train, val, tmp_path / "b", cfg(epochs=2), selector=ScriptedSelector([0.1, 0.2])).fit()
    assert_same(torch.load(tmp_path / "a" / "last" / "weights.pt"), torch.load(tmp_path / "b" / "last" / "weights.pt"))


def test_ties_go_to_the_lower_validation_loss(iplanner_env_dir, tmp_path):
    train, val = small_sets(iplanner_env_dir)
    sel = ScriptedSelector([0.5, 0.5, 0.5])
    torch.manual_seed(0)
    res = Trainer(GoalScaler(), train, val, tmp_path / "run", cfg(epochs=3, lr=5e-2), selector=sel).fit()
    losses = [float(x["val_total"]) for x in rows(tmp_path / "run" / "metrics.csv")]
    assert res.best_epoch == 1 + losses.index(min(losses))
    assert selection(tmp_path / "run")["tie_break"] == "val_total"


def test_select_every_scores_the_last_epoch_too(iplanner_env_dir, tmp_path):
    train, val = small_sets(iplanner_env_dir)
    sel = ScriptedSelector([0.3, 0.1])
    res = Trainer(GoalScaler(), train, val, tmp_path / "run", cfg(epochs=3), selector=sel, select_every=2).fit()
    assert len(sel.snapshots) == 2  # epochs 2 and 3 (the last)
    r = rows(tmp_path / "run" / "metrics.csv")
    assert math.isnan(float(r[0]["select_score"])) and math.isnan(float(r[0]["select_spl"]))
    assert [float(x["select_score"]) for x in r[1:]] == pytest.approx([0.3, 0.1])
    assert res.best_epoch == 2 and selection(tmp_path / "run")["select_every"] == 2


def test_resume_keeps_the_best_score(iplanner_env_dir, tmp_path):
    train, val = small_sets(iplanner_env_dir)
    out = tmp_path / "run"
    torch.manual_seed(0)
    first = ScriptedSelector([0.2, 0.9, 0.1])
    Trainer(GoalScaler(), train, val, out, cfg(epochs=3), selector=first).fit()
    assert selection(out)["epoch"] == 2

    # A lower score after resuming must not replace best/ (the resumed trainer remembers 0.9).
    second = ScriptedSelector([0.5])
    trainer = Trainer(GoalScaler(), train, val, out, cfg(epochs=4, resume=True), selector=second)
    assert trainer.state["best_score"] == pytest.approx(0.9) and trainer.state["best_epoch"] == 2
    res = trainer.fit()
    assert res.best_epoch == 2 and res.best_score == pytest.approx(0.9)
    assert_same(best_weights(out), first.snapshots[1])

    third = ScriptedSelector([0.95])
    res = Trainer(GoalScaler(), train, val, out, cfg(epochs=5, resume=True), selector=third).fit()
    assert res.best_epoch == 5 and selection(out)["score"] == pytest.approx(0.95)
    assert_same(best_weights(out), third.snapshots[0])
    assert [int(float(x["select_best_epoch"])) for x in rows(out / "metrics.csv")] == [1, 2, 2, 2, 5]


class OtherSuiteSelector(ScriptedSelector):
    def describe(self):
        return {"suite": "scripted-large"}


def test_resume_with_another_selector_drops_the_old_best_score(iplanner_env_dir, tmp_path, caplog):
    train, val = small_sets(iplanner_env_dir)
    out = tmp_path / "run"
    torch.manual_seed(0)
    Trainer(GoalScaler(), train, val, out, cfg(epochs=2), selector=ScriptedSelector([0.9, 0.2])).fit()
    assert selection(out)["epoch"] == 1 and selection(out)["selector"] == {"suite": "scripted"}

    # Scores of another suite are not comparable with 0.9: the first new selection replaces best/
    # (best/selection.json records which selector chose it).
    other = OtherSuiteSelector([0.5, 0.4])
    with caplog.at_level("WARNING", logger="dearllava.train.trainer"):
        trainer = Trainer(GoalScaler(), train, val, out, cfg(epochs=4, resume=True), selector=other)
    assert trainer.state["best_score"] == -math.inf
    assert "chosen by another selector" in caplog.text
    res = trainer.fit()
    assert res.best_epoch == 3 and res.best_score == pytest.approx(0.5)
    assert selection(out)["selector"] == {"suite": "scripted-large"}
    assert_same(best_weights(out), other.snapshots[0])

    # The same selector again: the score is kept (0.3 < 0.5 does not replace best/).
    res = Trainer(GoalScaler(), train, val, out, cfg(epochs=5, resume=True),
                  selector=OtherSuiteSelector([0.3])).fit()
    assert res.best_epoch == 3


def test_without_selector_best_is_the_lowest_loss(iplanner_env_dir, tmp_path):
    train, val = small_sets(iplanner_env_dir)
    torch.manual_seed(0)
    res = Trainer(GoalScaler(), train, val, tmp_path / "run", cfg(epochs=3, lr=5e-2)).fit()
    r = rows(tmp_path / "run" / "metrics.csv")
    assert not any(k.startswith("select_") for k in r[0])
    losses = [float(x["val_total"]) for x in r]
    rec = selection(tmp_path / "run")
    assert rec["criterion"] == "val_loss" and rec["epoch"] == res.best_epoch == 1 + losses.index(min(losses))
    assert res.best_score is None


def test_bad_selectors_are_config_errors(iplanner_env_dir, tmp_path):
    train, val = small_sets(iplanner_env_dir)
    with pytest.raises(ConfigError, match="numeric 'score'"):
        Trainer(GoalScaler(), train, val, tmp_path / "a", cfg(), selector=lambda m: {"spl": 1.0}).fit()
    with pytest.raises(ConfigError, match="select_every"):
        Trainer(GoalScaler(), train, val, tmp_path / "b", cfg(), selector=lambda m: {"score": 1.0}, select_every=0)
    with pytest.raises(ConfigError, match="callable"):
        Trainer(GoalScaler(), train, val, tmp_path / "c", cfg(), selector=0.5)


def test_train_cli_selects_on_the_val_suite(iplanner_env_dir, tmp_path, monkeypatch, capsys):
    """``dearllava train --select-suite val --select-episodes 1``: the real closed-loop selector scores a
    small real planner after each epoch."""
    from dearllava.cli.main import main
    from dearllava.train.factory import MODEL_BUILDERS

    monkeypatch.setitem(MODEL_BUILDERS, "goal_scaler", lambda options, dataset: GoalScaler())
    torch.set_num_threads(1)
    out = tmp_path / "cli"
    rc = main(["train", "--planner", "goal_scaler", "--data", str(iplanner_env_dir), "--out", str(out),
               "--epochs", "2", "--batch-size", "8", "--num-workers", "0", "--no-progress", "--cpu",
               "--select-suite", "val", "--select-episodes", "1", "--select-image-scale", "0.25"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "model selection: mean SPL on 'val' (4 episodes" in text and "selection score (mean SPL)" in text
    r = rows(out / "metrics.csv")
    for key in ("select_score", "select_spl", "select_success_rate", "select_collision_rate", "select_episodes"):
        assert all(0.0 <= float(x[key]) for x in r), key
    assert [float(x["select_episodes"]) for x in r] == [4.0, 4.0]
    assert all(float(x["select_score"]) == float(x["select_spl"]) <= 1.0 for x in r)
    rec = selection(out)
    assert rec["criterion"] == "closed_loop_spl" and rec["selector"]["suite"] == "val"
    assert rec["selector"]["episodes"] == 4 and rec["selector"]["image_scale"] == 0.25
