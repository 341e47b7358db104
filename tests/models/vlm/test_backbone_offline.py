"""A hub backbone name that is not cached fails at once when offline (HF_HUB_OFFLINE, or the hub
unreachable), naming the model and how to provide it locally; no test here touches the network."""

from __future__ import annotations

import socket
import time

import pytest

from dearllava.errors import CheckpointError
from dearllava.models.vlm import backbone as bb


def test_offline_flag_fails_at_once_naming_the_model(monkeypatch):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setattr(bb, "_hub_reachable", lambda *a: pytest.fail("no network probe when offline is set"))
    tic = time.perf_counter()
    with pytest.raises(CheckpointError) as err:
        bb.build_backbone("dearllava-tests/no-such-model")
    assert time.perf_counter() - tic < 5
    msg = str(err.value)
    assert "'dearllava-tests/no-such-model'" in msg and "HF_HUB_OFFLINE is set" in msg
    assert "--backbone DIR" in msg and "huggingface-cli download dearllava-tests/no-such-model" in msg
    assert "\n" not in msg


def test_unreachable_hub_fails_at_once_for_the_7b_alias(monkeypatch):
    monkeypatch.delenv("HF_HUB_OFFLINE", raising=False)
    monkeypatch.delenv("TRANSFORMERS_OFFLINE", raising=False)
    monkeypatch.setattr(bb, "_in_hub_cache", lambda repo: False)
    monkeypatch.setattr(bb, "_hub_reachable", lambda *a: False)
    with pytest.raises(CheckpointError) as err:
        bb.ensure_backbone_available("llava-v1.6-vicuna-7b")
    msg = str(err.value)
    assert "'llava-v1.6-vicuna-7b' (llava-hf/llava-v1.6-vicuna-7b-hf)" in msg and "cannot be reached" in msg


def test_local_and_cached_backbones_need_no_network(monkeypatch, tmp_path):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setattr(bb, "_hub_reachable", lambda *a: pytest.fail("no network probe"))
    assert bb.ensure_backbone_available("tiny") == bb.resolve_backbone("tiny")
    assert bb.ensure_backbone_available(str(tmp_path)) == str(tmp_path)
    monkeypatch.setattr(bb, "_in_hub_cache", lambda repo: True)
    assert bb.ensure_backbone_available("llava-v1.6-vicuna-7b") == "llava-hf/llava-v1.6-vicuna-7b-hf"


def test_reachability_probe_is_bounded(monkeypatch):
    """A closed local port: the probe answers False quickly (no external host involved)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # closed once the socket is released
    monkeypatch.setenv("HF_ENDPOINT", f"http://127.0.0.1:{port}")
    bb._hub_reachable.cache_clear()
    try:
        tic = time.perf_counter()
        assert bb._hub_reachable(1.0) is False
        assert time.perf_counter() - tic < 3
    finally:
        bb._hub_reachable.cache_clear()


def test_cli_eval_of_a_checkpoint_on_an_uncached_hub_backbone(monkeypatch, tmp_path, capsys):
    """A checkpoint whose config names a hub model (as a 7B one does) fails with one line at once."""
    import json
    import shutil

    from dearllava.agent.checkpoints import DEFAULT_CHECKPOINT_ROOT
    from dearllava.cli.main import main

    ckpt = tmp_path / "planning"
    shutil.copytree(DEFAULT_CHECKPOINT_ROOT / "planning", ckpt)
    cfg = json.loads((ckpt / "config.json").read_text())
    cfg["backbone"] = cfg["config"]["backbone"] = "dearllava-tests/no-such-model"
    (ckpt / "config.json").write_text(json.dumps(cfg))
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    rc = main(["eval", "--planner", f"vlm:{ckpt}", "--world", "indoor:1000", "--episodes", "1",
               "--out", str(tmp_path / "ev")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and "dearllava-tests/no-such-model" in err and "HF_HUB_OFFLINE" in err
