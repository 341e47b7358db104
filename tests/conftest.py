"""Shared fixtures.

* ``iplanner_env_dir``: a freshly written, complete iPlanner environment folder (8 frames of
  144x256 synthetic depth on a known arc, odometry, intrinsics, extrinsics and a ``tsdf1`` cost
  map) made by :func:`dearllava.data.synthetic.write_synthetic_env`; the odometry is
  :func:`dearllava.data.synthetic.synthetic_odometry` (8).
* ``iplanner_env_factory(name, **kwargs)``: writes more such folders under the test's tmp dir.
* ``tiny_backbone_dir`` / ``tiny_backbone``: the shipped tiny LLaVA-NeXT (built into a temp dir if
  the asset is absent) and a fresh :class:`~dearllava.models.vlm.backbone.VLMBackbone` on it.
* ``one_torch_thread`` (module scope): torch single-threaded for a test module's models: on the
  shared 2-core machine two spinning threads per process make these small models several times
  slower, not faster.
"""

from __future__ import annotations

import pytest


@pytest.fixture(scope="module")
def one_torch_thread():
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture
def iplanner_env_factory(tmp_path):
    from dearllava.data.synthetic import write_synthetic_env

    def make(name: str = "env0", **kwargs):
        return write_synthetic_env(tmp_path / name, **kwargs)

    return make


@pytest.fixture
def iplanner_env_dir(iplanner_env_factory):
    return iplanner_env_factory("env0")


@pytest.fixture(scope="session")
def tiny_backbone_dir(tmp_path_factory):
    from dearllava.models.vlm.tiny import build_tiny_backbone, tiny_asset_dir

    d = tiny_asset_dir()
    if (d / "config.json").is_file():
        return d
    return build_tiny_backbone(tmp_path_factory.mktemp("tiny-llava-next"))


@pytest.fixture
def tiny_backbone(tiny_backbone_dir):
    """A fresh VLMBackbone on the tiny LLaVA-NeXT (no adapters yet)."""
    from transformers import AutoProcessor, LlavaNextForConditionalGeneration

    from dearllava.models.vlm.backbone import VLMBackbone

    model = LlavaNextForConditionalGeneration.from_pretrained(tiny_backbone_dir).eval()
    processor = AutoProcessor.from_pretrained(tiny_backbone_dir)
    return VLMBackbone(model, processor, "tiny")
