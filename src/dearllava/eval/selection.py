"""Closed-loop model selection: score an in-training planner by driving a fixed validation suite.

The validation imperative loss is a poor stand-in for how well a planner drives; this module gives
the trainer a *selector*: a callable ``selector(model) -> dict`` that wraps the trainer's
``nn.Module`` as a planner (:class:`~dearllava.models.inference.ModulePlanner`), runs every episode of
a scenario suite in this process (the ``val`` suite by default, see :mod:`dearllava.eval.suites`) and
returns

* ``score``: the selection criterion, **higher is better** = the mean SPL over all episodes
  (Success weighted by Path Length, :mod:`dearllava.eval.metrics`; 0 for every failed episode);
* metrics of :func:`dearllava.eval.metrics.summarize`: ``spl``, ``success_rate``, ``collision_rate``,
  ``fear_stop_rate``, ``timeout_rate``, ``invalid_plan_rate``, ``planner_error_rate``,
  ``path_ratio``; plus ``episodes`` and ``time_s`` (wall time of the call).

The episodes are the same as ``dearllava eval --scenario val --image-scale S --robot point`` runs
(same per-episode seeds, same :class:`~dearllava.eval.episode.EpisodeConfig`), so the selection score
equals that command's SPL for the same weights. The run is deterministic (noise-free renders, the
model in eval mode). The model's train/eval mode of every sub-module is restored afterwards, and the
forward passes run under ``torch.no_grad``.

The trainer does not import this module (``train`` must not depend on ``eval``); ``dearllava train
--select-suite`` builds a :class:`ClosedLoopSelector` and passes it in.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch
from torch import nn

from dearllava.errors import ConfigError
from dearllava.eval.episode import EpisodeConfig, ObservationSource, run_episode
from dearllava.eval.metrics import summarize
from dearllava.eval.runner import episode_key, episode_seed
from dearllava.eval.scenario import PreparedScenario, Scenario, prepare_scenario

log = logging.getLogger(__name__)

SUMMARY_METRICS = ("spl", "success_rate", "collision_rate", "fear_stop_rate", "timeout_rate",
                   "invalid_plan_rate", "planner_error_rate", "path_ratio")
"""Keys of :func:`summarize` reported by the selector (next to ``score``, ``episodes``, ``time_s``)."""


@dataclass
class SelectionConfig:
    """What the selector drives.

    Attributes:
        suite: a registered suite name (``"val"``, the model-selection suite; ``"paper"`` would select on
            the test set) or a scenario file (``dearllava-scenario/1``).
        episodes: only the first ``episodes`` episodes of each scenario (None: all; ``val`` has 6 each).
        robot: ``"point"`` (default, radius 0.3 m), ``"point:R"`` or ``"hunter"``.
        image_scale: render at this fraction of iPlanner's 640x360 camera; use the scale the training
            data was collected at (``dearllava train`` derives it from the data's image width).
        episode: further episode rules (:class:`EpisodeConfig`; its ``image_scale`` is replaced by
            ``image_scale`` above).
    """

    suite: str = "val"
    episodes: int | None = None
    robot: str = "point"
    image_scale: float = 0.5
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)

    def __post_init__(self) -> None:
        if not isinstance(self.suite, str) or not self.suite:
            raise ConfigError("selection suite must be a suite name or a scenario file")
        if self.episodes is not None and self.episodes < 1:
            raise ConfigError(f"selection episodes must be >= 1 or None, got {self.episodes}")
        if not (math.isfinite(self.image_scale) and self.image_scale > 0):
            raise ConfigError(f"selection image_scale must be positive, got {self.image_scale!r}")
        self.episode = dataclasses.replace(self.episode, image_scale=float(self.image_scale))


def resolve_suite(name: str) -> list[Scenario]:
    """Scenarios of a suite name, else of a scenario file ``name``.

    Raises:
        ConfigError: neither a registered suite nor an existing file.
    """
    from dearllava.eval.scenario import load_scenario
    from dearllava.eval.suites import get_suite, suite_names

    if name in suite_names() and not Path(name).exists():
        return get_suite(name)
    if Path(name).is_file():
        return [load_scenario(name)]
    raise ConfigError(f"selection suite {name!r} is neither a suite ({', '.join(suite_names())}) nor a scenario file")


def _module_device(model: nn.Module) -> torch.device:
    p = next(model.parameters(), None)
    return p.device if p is not None else torch.device("cpu")


class ClosedLoopSelector:
    """``selector(model) -> dict``: drive ``config.suite`` with ``model`` and score it (see module doc).

    Args:
        config: :class:`SelectionConfig`.
        scenarios: use these scenarios instead of resolving ``config.suite`` (tests, user code).

    The suite is resolved at construction (a bad name fails before training starts); the worlds and
    the shortest paths are built on the first call (or :meth:`prepare`) and reused for every call.
    """

    criterion = "closed_loop_spl"
    metric_names = (*SUMMARY_METRICS, "episodes", "time_s")
    """Keys returned next to ``score`` (the trainer logs them as ``select_<key>``)."""

    def __init__(self, config: SelectionConfig | None = None, scenarios: list[Scenario] | None = None):
        from dearllava.sim.robot import robot_config_by_name

        self.config = config or SelectionConfig()
        self.robot = robot_config_by_name(self.config.robot)
        scenarios = list(scenarios) if scenarios is not None else resolve_suite(self.config.suite)
        if not scenarios:
            raise ConfigError(f"selection suite {self.config.suite!r} has no scenarios")
        names = [s.name for s in scenarios]
        if len(set(names)) != len(names):
            raise ConfigError(f"selection scenario names must be unique, got {names}")
        if self.config.episodes is not None:
            scenarios = [dataclasses.replace(s, episodes=s.episodes[: self.config.episodes]) for s in scenarios]
        self.scenarios = scenarios
        self._prepared: list[PreparedScenario] | None = None
        self._observations: dict[str, ObservationSource] = {}

    @property
    def num_episodes(self) -> int:
        return sum(len(s.episodes) for s in self.scenarios)

    def prepare(self) -> list[PreparedScenario]:
        """Build the worlds, check the starts and compute the shortest paths (once)."""
        if self._prepared is None:
            self._prepared = [prepare_scenario(s, self.robot) for s in self.scenarios]
        return self._prepared

    def describe(self) -> dict:
        """What is selected on (written next to the chosen checkpoint, ``best/selection.json``)."""
        return {
            "criterion": self.criterion,
            "score": "mean SPL over all episodes (higher is better)",
            "suite": self.config.suite,
            "scenarios": {s.name: {"world": s.world, "episodes": len(s.episodes)} for s in self.scenarios},
            "episodes": self.num_episodes,
            "robot": self.config.robot,
            "image_scale": self.config.image_scale,
        }

    def run(self, planner) -> list[dict]:
        """Episode records (``EpisodeResult.to_dict`` plus ``key``) of ``planner`` over the suite."""
        records = []
        for p in self.prepare():
            name = p.scenario.name
            obs = None
            if getattr(planner, "needs_observations", True):
                obs = self._observations.get(name)
                if obs is None:
                    obs = self._observations[name] = ObservationSource(p.env, self.config.episode)
            for i, (ep, shortest) in enumerate(zip(p.scenario.episodes, p.shortest)):
                key = episode_key(name, i)
                result = run_episode(p.env, ep.start, ep.goal, planner, self.robot, self.config.episode,
                                     shortest_m=shortest, observations=obs, seed=episode_seed(key))
                rec = result.to_dict()
                rec["key"] = key
                records.append(rec)
        return records

    def __call__(self, model: nn.Module) -> dict[str, float]:
        """Score ``model`` (a trainable planner, ``forward(batch) -> PlannerOutput``); see module doc."""
        from dearllava.models.inference import ModulePlanner

        tic = time.perf_counter()
        modes = [(m, m.training) for m in model.modules()]
        try:
            planner = ModulePlanner(model, name=str(getattr(model, "planner_name", type(model).__name__)),
                                    device=_module_device(model))
            with torch.no_grad():
                records = self.run(planner)
        finally:
            for m, training in modes:
                m.training = training
        summary = summarize(records)
        out = {"score": float(summary["spl"])}
        out |= {k: float(summary[k]) for k in SUMMARY_METRICS}
        out |= {"episodes": float(summary["episodes"]), "time_s": time.perf_counter() - tic}
        if summary["planner_error_rate"] > 0:
            first = next(r for r in records if r["reason"] == "planner_error")
            log.warning("selection: %d of %d episodes ended in a planner error (first: %s)",
                        round(summary["planner_error_rate"] * len(records)), len(records), first["message"])
        return out
