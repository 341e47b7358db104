"""PlannerNet: iPlanner's baseline planner, re-written.

Architecture (as iPlanner's ``planner_net.py`` / ``percept_net.py``):

* ``encoder``: a ResNet-18-style stack (7x7/2 stem conv, 3x3/2 max-pool, four stages of two basic
  blocks with 64/128/256/512 channels, stride 2 from stage 2 on). Like the original, the basic
  blocks have **no** batch norm; only the 1x1 down-sampling shortcuts do. Output ``[B, 512, h, w]``
  with ``h ~ H/32``, ``w ~ W/32``.
* ``decoder``: the goal ``[B, 3]`` goes through ``fg`` (Linear 3 -> goal_channels), is tiled over
  the feature map and concatenated; ``conv1`` (5x5, pad 1, 512 ch), ``conv2`` (3x3, no pad,
  256 ch), flatten, ``fc1`` (-> 1024), then two heads: ``fc2``/``fc3`` -> K keypoints x 3 and
  ``frc1``/``frc2`` -> sigmoid fear mu.

Differences from the original, on purpose:

* The flatten size of ``fc1`` is derived from the input size (iPlanner hard-codes 256*8*16 for
  360x640), so CPU-scale inputs work. With the default 360x640 every parameter has the original's
  name and shape, so iPlanner weights load by ``load_state_dict`` (:func:`load_iplanner_state_dict`).
* ``forward`` takes the batch dict and returns :class:`~dearllava.models.outputs.PlannerOutput`
  with the spline trajectory (iPlanner builds it outside the network); fear is ``[B]`` not ``[B, 1]``.

Checkpoints: ``PlannerNet.from_pretrained(dir)`` / ``net.save_pretrained(dir)`` (``config.json`` with
``{"planner": "iplanner", "format_version": 1, "config": {...}}`` + ``model.safetensors``; the API
and the version key are described in :mod:`dearllava.models.pretrained`).

Input handling mirrors iPlanner: depth in **metres** (0 = no return; non-finite, negative and
beyond ``max_depth`` values already set to 0 and the image resized bilinearly to the network's size
where it entered, by :mod:`dearllava.data.processor`: the dataset or ``ModulePlanner``), not
normalised, and repeated to 3 channels here (the original's ``expand(3, -1, -1)``).
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict
from pathlib import Path

import torch
from torch import nn

from dearllava.errors import CheckpointError, ConfigError
from dearllava.models.outputs import PlannerOutput
from dearllava.models.plannernet_config import (  # noqa: F401 - re-exported: defined in the light config module
    PlannerNetConfig,
    decoder_feature_size,
    encoder_feature_size,
)
from dearllava.models.pretrained import FORMAT_KEY, format_version

PLANNER_NAME = "iplanner"
CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"
#: Layout version of a PlannerNet checkpoint folder (``config.json["format_version"]``; see
#: :mod:`dearllava.models.pretrained`).
FORMAT_VERSION = 1


class BasicBlock(nn.Module):
    """Two 3x3 convs with a residual shortcut (no batch norm inside, as iPlanner's PerceptNet)."""

    def __init__(self, inplanes: int, planes: int, stride: int = 1):
        super().__init__()
        self.conv1 = nn.Conv2d(inplanes, planes, 3, stride=stride, padding=1, bias=False)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(planes, planes, 3, stride=1, padding=1, bias=False)
        self.downsample = None
        if stride != 1 or inplanes != planes:
            self.downsample = nn.Sequential(
                nn.Conv2d(inplanes, planes, 1, stride=stride, bias=False), nn.BatchNorm2d(planes)
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        shortcut = x if self.downsample is None else self.downsample(x)
        out = self.conv2(self.relu(self.conv1(x)))
        return self.relu(out + shortcut)


class PerceptNet(nn.Module):
    """ResNet-18-style depth encoder: ``[B, 3, H, W]`` metres -> ``[B, 512, ~H/32, ~W/32]``."""

    def __init__(self, layers: tuple[int, ...] = (2, 2, 2, 2)):
        super().__init__()
        self.conv1 = nn.Conv2d(3, 64, kernel_size=7, stride=2, padding=3, bias=False)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        widths = (64, 128, 256, 512)
        inplanes = 64
        for idx, (planes, blocks) in enumerate(zip(widths, layers)):
            stride = 1 if idx == 0 else 2
            stage = [BasicBlock(inplanes, planes, stride)] + [BasicBlock(planes, planes) for _ in range(blocks - 1)]
            setattr(self, f"layer{idx + 1}", nn.Sequential(*stage))
            inplanes = planes
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.maxpool(self.relu(self.conv1(x)))
        return self.layer4(self.layer3(self.layer2(self.layer1(x))))


class Decoder(nn.Module):
    """Goal-conditioned head: features ``[B, 512, h, w]`` + goal ``[B, 3]`` -> keypoints ``[B, K, 3]``, mu ``[B, 1]``."""

    def __init__(self, in_channels: int, goal_channels: int, k: int, image_size: tuple[int, int]):
        super().__init__()
        self.k = k
        self.relu = nn.ReLU(inplace=True)
        self.sigmoid = nn.Sigmoid()
        self.fg = nn.Linear(3, goal_channels)
        self.conv1 = nn.Conv2d(in_channels + goal_channels, 512, kernel_size=5, stride=1, padding=1)
        self.conv2 = nn.Conv2d(512, 256, kernel_size=3, stride=1, padding=0)
        h, w = decoder_feature_size(image_size)
        self.flatten_size = 256 * h * w
        self.fc1 = nn.Linear(self.flatten_size, 1024)
        self.fc2 = nn.Linear(1024, 512)
        self.fc3 = nn.Linear(512, k * 3)
        self.frc1 = nn.Linear(1024, 128)
        self.frc2 = nn.Linear(128, 1)

    def forward(self, x: torch.Tensor, goal: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        g = self.fg(goal[:, :3])[:, :, None, None].expand(-1, -1, x.shape[2], x.shape[3])
        x = torch.cat((x, g), dim=1)
        x = self.relu(self.conv2(self.relu(self.conv1(x))))
        f = self.relu(self.fc1(torch.flatten(x, 1)))
        keypoints = self.fc3(self.relu(self.fc2(f))).reshape(-1, self.k, 3)
        fear = self.sigmoid(self.frc2(self.relu(self.frc1(f))))
        return keypoints, fear


class PlannerNet(nn.Module):
    """iPlanner's planner network; ``forward(batch) -> PlannerOutput`` (base frame, metres).

    ``batch["depth"]``: ``[B, 1, H, W]`` (or ``[B, 3, H, W]``) clean float metres at ``config.image_size``
    (:mod:`dearllava.data.processor`; the forward checks shapes only);
    ``batch["goal"]``: ``[B, 3]`` metres in the image's robot base frame. Other keys are ignored.
    """

    planner_name = PLANNER_NAME

    def __init__(self, config: PlannerNetConfig | None = None):
        super().__init__()
        self.config = config or PlannerNetConfig()
        self.encoder = PerceptNet()
        self.decoder = Decoder(512, self.config.goal_channels, self.config.num_keypoints, self.config.image_size)

    @property
    def image_size(self) -> tuple[int, int]:
        """``(H, W)`` the network expects (``ModulePlanner`` resizes to it)."""
        return self.config.image_size

    @property
    def input_keys(self) -> tuple[str, ...]:
        """Batch keys ``forward`` reads."""
        return ("depth", "goal")

    def forward(self, batch: dict[str, torch.Tensor]) -> PlannerOutput:
        from dearllava.geometry.spline import spline_trajectory

        depth, goal = batch["depth"], batch["goal"]
        if depth.dim() != 4 or depth.shape[1] not in (1, 3):
            raise ConfigError(f"PlannerNet expects depth [B, 1, H, W], got {tuple(depth.shape)}")
        if tuple(depth.shape[-2:]) != self.image_size:
            raise ConfigError(
                f"PlannerNet was built for {self.image_size[0]}x{self.image_size[1]} input but got "
                f"{depth.shape[-2]}x{depth.shape[-1]} (set the dataset's image_size to match)"
            )
        x = depth.expand(-1, 3, -1, -1) if depth.shape[1] == 1 else depth
        keypoints, fear = self.decoder(self.encoder(x), goal.to(x.dtype))
        trajectory = spline_trajectory(keypoints, step=self.config.spline_step)
        return PlannerOutput(keypoints=keypoints, trajectory=trajectory, fear=fear.reshape(-1))

    # ------------------------------------------------------------------ checkpoints
    def save_pretrained(self, directory: str | os.PathLike) -> Path:
        """Write ``config.json`` (``{"planner": "iplanner", "format_version": 1, "config": {...}}``) and
        ``model.safetensors`` into ``directory`` (created); returns it."""
        from safetensors.torch import save_file

        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        meta = {"planner": PLANNER_NAME, FORMAT_KEY: FORMAT_VERSION, "config": asdict(self.config)}
        with open(directory / CONFIG_FILE, "w", encoding="utf-8") as f:
            json.dump(meta, f, indent=2)
        state = {k: v.detach().contiguous().cpu() for k, v in self.state_dict().items()}
        save_file(state, str(directory / WEIGHTS_FILE), metadata={"planner": PLANNER_NAME})
        return directory

    @classmethod
    def from_pretrained(cls, directory: str | os.PathLike, device: str | torch.device = "cpu") -> PlannerNet:
        """Build a PlannerNet from a folder written by :meth:`save_pretrained`."""
        directory = Path(directory)
        cfg_path = directory / CONFIG_FILE
        if not cfg_path.is_file():
            raise CheckpointError(f"{cfg_path}: checkpoint config missing")
        try:
            with open(cfg_path, encoding="utf-8") as f:
                meta = json.load(f)
        except json.JSONDecodeError as exc:
            raise CheckpointError(f"{cfg_path}: invalid JSON ({exc})") from None
        if not isinstance(meta, dict) or meta.get("planner") != PLANNER_NAME:
            found = meta.get("planner") if isinstance(meta, dict) else None
            raise CheckpointError(f"{cfg_path}: planner is {found!r}, not {PLANNER_NAME!r}")
        format_version(meta, cfg_path, FORMAT_VERSION)
        try:
            config = PlannerNetConfig(**meta.get("config", {}))
        except TypeError as exc:
            raise CheckpointError(f"{cfg_path}: bad PlannerNet config ({exc})") from None
        model = cls(config)
        model.load_weights(directory)
        return model.to(device)

    def load_weights(self, directory: str | os.PathLike) -> None:
        """Load ``model.safetensors`` from a checkpoint folder into this instance (strict)."""
        from dearllava.safeio import load_safetensors

        path = Path(directory) / WEIGHTS_FILE
        if not path.is_file():
            raise CheckpointError(f"{path}: weights file missing")
        state = load_safetensors(path, what="PlannerNet weights")
        try:
            self.load_state_dict(state, strict=True)
        except RuntimeError as exc:
            raise CheckpointError(f"{path}: does not match this PlannerNet ({str(exc).splitlines()[0]})") from None

    def save_checkpoint(self, directory: str | os.PathLike) -> Path:
        """Alias of :meth:`save_pretrained` (the trainer's name)."""
        return self.save_pretrained(directory)

    @classmethod
    def load_checkpoint(cls, directory: str | os.PathLike, device: str | torch.device = "cpu") -> PlannerNet:
        """Alias of :meth:`from_pretrained`."""
        return cls.from_pretrained(directory, device)


def load_plannernet(directory: str | os.PathLike, device: str | torch.device = "cpu") -> PlannerNet:
    """Registry loader for ``iplanner:DIR`` checkpoints (see :mod:`dearllava.models.registry`)."""
    return PlannerNet.from_pretrained(directory, device)


def load_iplanner_state_dict(state_dict: dict[str, torch.Tensor], config: PlannerNetConfig | None = None) -> PlannerNet:
    """A PlannerNet holding weights of iPlanner's own PlannerNet (``net.state_dict()`` of ``plannernet.pt``).

    A ``module.`` prefix (DataParallel) is stripped. The default 360x640 config matches the original.
    """
    state = {k.removeprefix("module."): v for k, v in state_dict.items()}
    goal_channels = state["decoder.fg.weight"].shape[0] if "decoder.fg.weight" in state else 16
    k = state["decoder.fc3.weight"].shape[0] // 3 if "decoder.fc3.weight" in state else 5
    config = config or PlannerNetConfig(goal_channels=goal_channels, num_keypoints=k)
    model = PlannerNet(config)
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        raise CheckpointError(f"iPlanner state dict does not match PlannerNet({config}): {exc}") from None
    return model
