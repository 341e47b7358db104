"""PlannerNet's configuration and its feature-map sizes (light: no torch).

Re-exported by :mod:`dearllava.models.plannernet`; kept apart so that the ``dearllava train``
options (``--goal-channels``, ``--num-keypoints``) read their defaults without importing torch.
"""

from __future__ import annotations

from dataclasses import dataclass

from dearllava.errors import ConfigError


@dataclass
class PlannerNetConfig:
    """PlannerNet hyper-parameters (defaults: iPlanner's ``training_config.json``).

    Attributes:
        image_size: ``(H, W)`` input size in pixels (360x640); both must be >= 129 so the decoder's
            unpadded 3x3 conv has a feature map to work on.
        goal_channels: width of the goal encoding ``fg`` (iPlanner's ``in-channel`` = 16).
        num_keypoints: K keypoints (5).
        spline_step: sampling step of the spline in keypoint-index units (0.1).
        max_depth: metres; ``ModulePlanner`` sets depth beyond it to 0 like the training data (10.0).
    """

    image_size: tuple[int, int] = (360, 640)
    goal_channels: int = 16
    num_keypoints: int = 5
    spline_step: float = 0.1
    max_depth: float = 10.0

    def __post_init__(self) -> None:
        self.image_size = (int(self.image_size[0]), int(self.image_size[1]))
        decoder_feature_size(self.image_size)  # validates


def _conv_out(n: int, k: int, s: int, p: int) -> int:
    return (n + 2 * p - k) // s + 1


def encoder_feature_size(image_size: tuple[int, int]) -> tuple[int, int]:
    """Spatial size of the encoder output for an ``(H, W)`` input (stem conv, max-pool, 3 strided stages)."""
    out = []
    for n in image_size:
        n = _conv_out(n, 7, 2, 3)  # stem
        n = _conv_out(n, 3, 2, 1)  # max-pool
        for _ in range(3):  # layer2..4, first conv stride 2
            n = _conv_out(n, 3, 2, 1)
        out.append(n)
    return out[0], out[1]


def decoder_feature_size(image_size: tuple[int, int]) -> tuple[int, int]:
    """Spatial size after the decoder's conv1 (5x5, pad 1) and conv2 (3x3, pad 0)."""
    h, w = encoder_feature_size(image_size)
    h, w = _conv_out(_conv_out(h, 5, 1, 1), 3, 1, 0), _conv_out(_conv_out(w, 5, 1, 1), 3, 1, 0)
    if h < 1 or w < 1:
        raise ConfigError(
            f"PlannerNet input {tuple(image_size)} is too small: the decoder needs an encoder map of at "
            "least 5x5, i.e. an image of at least 129x129 pixels"
        )
    return h, w
