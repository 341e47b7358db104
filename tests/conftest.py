"""Shared fixtures.

* ``iplanner_env_dir``: a freshly written, complete iPlanner environment folder (8 frames of
  144x256 synthetic depth on a known arc, odometry, intrinsics, extrinsics and a ``tsdf1`` cost
  map) made by :func:`dearllava.data.synthetic.write_synthetic_env`; the odometry is
  :func:`dearllava.data.synthetic.synthetic_odometry` (8).
* ``iplanner_env_factory(name, **kwargs)``: writes more such folders under the test's tmp dir.
"""

from __future__ import annotations

import pytest


@pytest.fixture
def iplanner_env_factory(tmp_path):
    from dearllava.data.synthetic import write_synthetic_env

    def make(name: str = "env0", **kwargs):
        return write_synthetic_env(tmp_path / name, **kwargs)

    return make


@pytest.fixture
def iplanner_env_dir(iplanner_env_factory):
    return iplanner_env_factory("env0")
