"""``trainer_state.pt`` is read without running code: crafted pickles are refused, states written by
the earlier code (numpy RNG state as an ndarray) still resume, corrupt files and stale temp folders
of an interrupted checkpoint swap are handled. Uses ``GoalScaler`` from test_trainer.py."""

from __future__ import annotations

import os
import random

import numpy as np
import pytest
import torch
from test_trainer import GoalScaler, cfg, small_sets

from dearllava.errors import CheckpointError
from dearllava.train.checkpoint import load_trainer_state
from dearllava.train.trainer import Trainer


class MkdirPayload:
    """Unpickling this calls ``os.mkdir(target)``: what a crafted state file would do."""

    def __init__(self, target):
        self.target = str(target)

    def __reduce__(self):
        return (os.mkdir, (self.target,))


@pytest.fixture
def trained(iplanner_env_dir, tmp_path):
    """A 1-epoch run (``out/last`` with a trainer state) and its data sets."""
    train, val = small_sets(iplanner_env_dir)
    out = tmp_path / "run"
    torch.manual_seed(0)
    Trainer(GoalScaler(), train, val, out, cfg(epochs=1)).fit()
    return out, train, val


def test_state_is_plain_and_loads_weights_only(trained):
    out, _, _ = trained
    state = torch.load(out / "last" / "trainer_state.pt", weights_only=True)  # no allowlist needed
    assert state["epoch"] == 1 and torch.is_tensor(state["rng"]["numpy"]["key"])


def test_malicious_state_is_refused_and_does_not_run(trained, tmp_path):
    out, train, val = trained
    marker = tmp_path / "pwned"
    state_file = out / "last" / "trainer_state.pt"
    torch.save({"epoch": 1, "optimizer": {}, "scheduler": {}, "x": MkdirPayload(marker)}, state_file)
    with pytest.raises(CheckpointError) as err:
        Trainer(GoalScaler(), train, val, out, cfg(epochs=2, resume=True))
    msg = str(err.value)
    assert str(state_file) in msg and "refused" in msg and "\n" not in msg
    assert not marker.exists(), "the payload ran"
    # the payload is real: the loader the trainer used before would have run it
    torch.load(state_file, weights_only=False)
    assert marker.is_dir()


def test_state_written_the_old_way_still_resumes(trained):
    """The earlier trainer pickled ``np.random.get_state()`` (an ndarray) with ``weights_only=False``;
    such a state (e.g. a run started before the change) resumes, RNG states included."""
    out, train, val = trained
    state_file = out / "last" / "trainer_state.pt"
    state = torch.load(state_file, weights_only=True)
    random.seed(123)
    np.random.seed(123)
    torch.manual_seed(123)
    legacy_rng = {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state()}
    torch.save(dict(state, rng=legacy_rng), state_file)  # exactly the old writer's layout
    with pytest.raises(Exception):  # noqa: B017 - not loadable without the allowlist
        torch.load(state_file, weights_only=True)
    random.seed(0)
    np.random.seed(0)
    trainer = Trainer(GoalScaler(), train, val, out, cfg(epochs=2, resume=True))
    assert trainer.state["epoch"] == 1 and trainer.optimizer.state_dict()["state"]
    got = np.random.get_state()
    assert got[0] == legacy_rng["numpy"][0] and np.array_equal(got[1], legacy_rng["numpy"][1])
    assert got[2] == legacy_rng["numpy"][2] and random.getstate() == legacy_rng["python"]
    assert trainer.fit().epochs_done == 2
    # the resumed run writes the plain format
    assert torch.is_tensor(torch.load(state_file, weights_only=True)["rng"]["numpy"]["key"])


@pytest.mark.parametrize("damage", ["truncated", "garbage", "empty"])
def test_corrupt_state_is_one_line_checkpoint_error(trained, damage):
    out, train, val = trained
    state_file = out / "last" / "trainer_state.pt"
    data = state_file.read_bytes()
    state_file.write_bytes({"truncated": data[: len(data) // 2], "garbage": b"not a torch file" * 8,
                            "empty": b""}[damage])
    with pytest.raises(CheckpointError) as err:
        Trainer(GoalScaler(), train, val, out, cfg(epochs=2, resume=True))
    assert str(state_file) in str(err.value) and "\n" not in str(err.value)


def test_rng_round_trip_restores_numpy_state():
    np.random.seed(7)
    np.random.standard_normal()  # a cached gaussian in the state
    saved = Trainer._rng_state()
    expect = np.random.standard_normal(3)
    np.random.seed(99)
    Trainer._set_rng_state(saved)
    np.testing.assert_array_equal(np.random.standard_normal(3), expect)


def test_load_trainer_state_names_missing_file(tmp_path):
    with pytest.raises(CheckpointError, match="trainer_state.pt: trainer state missing"):
        load_trainer_state(tmp_path / "trainer_state.pt")


def test_stale_swap_temp_folders_are_removed_on_next_run(trained):
    out, train, val = trained
    stale = [out / ".last.tmp-abc123", out / ".best.tmp-zz"]
    for d in stale:
        d.mkdir()
        (d / "weights.pt").write_bytes(b"half written")
    keep = out / "notes.tmp-1"
    keep.mkdir()
    Trainer(GoalScaler(), train, val, out, cfg(epochs=2, resume=True))
    assert not any(d.exists() for d in stale) and keep.is_dir()
    assert (out / "last" / "trainer_state.pt").is_file()
