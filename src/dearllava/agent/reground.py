"""When the agent grounds its target again on the way, and when it takes the new goal.

Light (no torch): the ``navigate`` command builds its ``--reground-*`` options from
:class:`RegroundConfig`'s defaults; :mod:`dearllava.agent.agent` uses it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dearllava.errors import ConfigError
from dearllava.models.grounding.projection import ProjectedGoal


@dataclass(frozen=True)
class RegroundConfig:
    """When the agent grounds its target again on the way, and when it takes the new goal (metres).

    Triggers (a re-grounding fires when one of them does; with neither, the agent grounds only at the start):

    Attributes:
        near_m: the near-target rule: remaining-distance thresholds (default ``(4.0, 2.5)``). The
            remaining distance is the ground-plane distance from the robot base to the kept goal. A
            re-grounding fires when it falls below a threshold that the last grounding was made
            beyond (so each threshold fires at most once, and one the start was already inside never
            fires), while the kept goal is in the camera's view (``view_margin``): nearer, the target's
            box is larger and its depth better resolved. ``()`` turns the rule off.
        min_remaining_m: no near-target re-grounding closer than this to the kept goal (1.5 m: nearer,
            the target leaves the image or is cut by its border). Default 1.5.
        view_margin: the kept goal must project into the image at least this fraction of the width
            from its left and right edges for a near-target re-grounding (otherwise it waits, e.g.
            while the robot turns). Default 0.1.
        every_m: the older periodic rule (``--reground-every``): also re-ground after this distance
            driven since the last grounding (None = off, the default).
        gate: jump rejection (default on): a re-grounded goal replaces the kept goal only when the
            ground-plane distance between them is at most the re-grounding's own uncertainty radius
            ``clip(gate_scale * ProjectedGoal.uncertainty_m, gate_min_m, gate_max_m)``, where the
            uncertainty is ``hypot(half box width at the goal depth, depth spread / 2)``
            (:attr:`dearllava.models.grounding.projection.ProjectedGoal.uncertainty_m`). A larger jump
            means the new box is most likely another object; the kept goal stays. Off: every
            re-grounded goal is taken (the older behaviour).
        gate_scale: factor on the uncertainty radius (1.0).
        gate_min_m / gate_max_m: bounds of the radius (0.5 m: a tight box still allows the target's
            own size; 2.0 m: a huge box never licenses a jump across the room).
    """

    near_m: tuple[float, ...] = (4.0, 2.5)
    min_remaining_m: float = 1.5
    view_margin: float = 0.1
    every_m: float | None = None
    gate: bool = True
    gate_scale: float = 1.0
    gate_min_m: float = 0.5
    gate_max_m: float = 2.0

    def __post_init__(self) -> None:
        near = tuple(sorted((float(v) for v in self.near_m), reverse=True))
        object.__setattr__(self, "near_m", near)
        if any(not (np.isfinite(v) and v > 0) for v in near):
            raise ConfigError(f"RegroundConfig.near_m must be positive distances, got {self.near_m}")
        if self.every_m is not None and not self.every_m > 0:
            raise ConfigError(f"RegroundConfig.every_m must be positive or None, got {self.every_m}")
        if not (self.min_remaining_m >= 0 and 0 <= self.view_margin < 0.5 and self.gate_scale > 0
                and 0 <= self.gate_min_m <= self.gate_max_m):
            raise ConfigError(f"invalid RegroundConfig: {self}")

    @property
    def enabled(self) -> bool:
        return bool(self.near_m) or self.every_m is not None

    @classmethod
    def off(cls) -> RegroundConfig:
        """Ground only at the start."""
        return cls(near_m=(), every_m=None)

    @classmethod
    def periodic(cls, every_m: float) -> RegroundConfig:
        """The older rule: every ``every_m`` metres driven, every re-grounded goal taken (no gate)."""
        return cls(near_m=(), every_m=every_m, gate=False)

    def gate_radius(self, goal: ProjectedGoal) -> float:
        """The largest jump (m) a re-grounded ``goal`` may make from the kept goal."""
        u = goal.uncertainty_m
        r = self.gate_min_m if u is None else self.gate_scale * u
        return float(min(max(r, self.gate_min_m), self.gate_max_m))
