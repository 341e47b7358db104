"""Batch-invariant inference on CPU: row ``i`` of a batched forward pass equals the pass on row ``i`` alone.

CPU kernels choose their algorithm by problem size, so a batch of 8 is not rounded like 8 calls of
one: MKL computes a one-row ``F.linear`` as a matrix-vector product and more rows as a matrix
product, and oneDNN switches small convolutions (a few feature-map cells, e.g. PlannerNet's decoder)
to another algorithm as the batch grows. The results differ by ~1e-7 relative, and a closed loop
amplifies that: an episode re-planned from slightly different trajectories sees slightly different
depth images, and after a few hundred steps drives elsewhere. The batched evaluation
(:mod:`dearllava.eval.batched`) therefore runs its CPU forward passes under :func:`batch_invariant`,
which computes exactly those operations row by row:

* ``F.linear`` on a 2-D input ``[B, k]`` (whose rows are samples: MLP heads, goal encoders; cheap), and on any input when
  the layer has at most ``SMALL_LINEAR_OUT`` outputs (matrix-vector shaped products such as an
  attention-pooling score ``[B, T, d] -> [B, T, 1]``, also rounded by row count);
* ``F.conv2d`` on ``[B, C, H, W]`` with ``H * W <= SMALL_CONV_CELLS`` (small feature maps).

Everything else (large convolutions, the transformer's ``[B, T, d]`` products, attention) runs
batched: on this package's CPU build (MKL, oneDNN) those kernels compute each row the same way
whatever the batch. That is a measured property, not a promise of the libraries: the tests check
PlannerNet and the tiny VLM bit for bit, and a `paper`-suite run compared every batched call with
its rows planned alone (none of the rows of 219 batched calls of the tiny VLM, 24 episodes, and of
117 calls of PlannerNet, 8 episodes, differed in a bit). Calls with one row are
untouched, so the sequential loop's numbers do not change. On a GPU no such guarantee exists
(cuBLAS/cuDNN pick kernels by shape), and this mode is not used there.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch.overrides import TorchFunctionMode

#: ``F.conv2d`` inputs with at most this many cells per feature map are convolved one image at a time.
SMALL_CONV_CELLS = 1024
#: ``F.linear`` layers with at most this many outputs are applied one batch row at a time.
SMALL_LINEAR_OUT = 64


class _RowByRow(TorchFunctionMode):
    def __torch_function__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        x = args[0] if args else None
        if isinstance(x, torch.Tensor) and x.dim() >= 2 and x.shape[0] > 1:
            split = (func is F.linear and (x.dim() == 2 or _out_features(args, kwargs) <= SMALL_LINEAR_OUT)) or (
                func is F.conv2d and x.dim() == 4 and x.shape[-1] * x.shape[-2] <= SMALL_CONV_CELLS
            )
            if split:
                return torch.cat([func(x[i : i + 1], *args[1:], **kwargs) for i in range(x.shape[0])])
        return func(*args, **kwargs)


def _out_features(args, kwargs) -> int:
    weight = args[1] if len(args) > 1 else kwargs.get("weight")
    return int(weight.shape[0]) if isinstance(weight, torch.Tensor) and weight.dim() == 2 else 1 << 30


def batch_invariant() -> TorchFunctionMode:
    """Context manager: within it, the batch-size-dependent CPU operations run row by row (module doc)."""
    return _RowByRow()
