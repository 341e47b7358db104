"""Run many episodes (optionally in worker processes), write results incrementally, resume.

Output folder layout:

* ``run.json``: what is being evaluated (planner, robot, episode config, scenario digests); a
  second run into the same folder must match it (then finished episodes are skipped).
* ``episodes.jsonl``: one JSON line per finished episode, appended as soon as it finishes, so an
  interrupted evaluation keeps everything already done.
* ``results.json``, ``results.md``, ``bev_<scenario>.png`` (and an optional GIF): written by
  :mod:`dearllava.eval.report` at the end.

Determinism: every episode gets its own seed (CRC32 of ``"<scenario>/<index>"``) and its own fresh
planner state, and workers share nothing, so results do not depend on ``workers``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import multiprocessing as mp
import os
import sys
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path

from dearllava.errors import ConfigError
from dearllava.eval.episode import EpisodeConfig, run_episode
from dearllava.eval.scenario import PreparedScenario, Scenario, prepare_scenario
from dearllava.sim.robot import RobotConfig, robot_config_by_name

log = logging.getLogger(__name__)

EPISODES_FILE = "episodes.jsonl"
RUN_FILE = "run.json"


@dataclass
class EvalOptions:
    """How to run an evaluation.

    Attributes:
        robot: ``"point"``, ``"point:RADIUS"`` or ``"hunter"`` (see :func:`robot_config_by_name`), or a config.
        workers: worker processes (1: run in this process).
        limit: evaluate only the first ``limit`` episodes of each scenario (None: all).
        episode: :class:`EpisodeConfig`.
        device: torch device for checkpoint planners.
        start_method: multiprocessing start method for workers (``spawn`` is safe with torch).
        fresh: discard results already in the output folder instead of resuming.
        progress: show a tqdm progress bar.
    """

    robot: str | RobotConfig = "point"
    workers: int = 1
    limit: int | None = None
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)
    device: str = "cpu"
    start_method: str = "spawn"
    fresh: bool = False
    progress: bool = False

    def robot_config(self) -> RobotConfig:
        return robot_config_by_name(self.robot) if isinstance(self.robot, str) else self.robot


def episode_key(scenario: str, index: int) -> str:
    return f"{scenario}/{index}"


def episode_seed(key: str) -> int:
    """Deterministic per-episode seed."""
    return zlib.crc32(key.encode("utf-8"))


def _planner_label(planner) -> str:
    return planner if isinstance(planner, str) else str(getattr(planner, "name", type(planner).__name__))


def _scenario_digest(s: Scenario) -> str:
    text = json.dumps({"world": s.world, "episodes": [e.to_json() for e in s.episodes]}, sort_keys=True)
    return hashlib.sha1(text.encode("utf-8")).hexdigest()[:16]


def run_description(planner, robot: RobotConfig, options: EvalOptions, scenarios: list[Scenario]) -> dict:
    """The identity of a run (``run.json``): results are only resumed into a matching run."""
    return {
        "planner": _planner_label(planner),
        "robot": {"kind": robot.kind, **{k: v for k, v in dataclasses.asdict(robot).items() if k != "kind"}},
        "episode_config": options.episode.to_dict(),
        "scenarios": {s.name: {"world": s.world, "episodes": len(s.episodes), "digest": _scenario_digest(s)}
                      for s in scenarios},
    }


def read_finished(path: Path) -> dict[str, dict]:
    """Finished episode records by key from ``episodes.jsonl``; a torn last line is dropped (and the file
    rewritten without it) so appending continues cleanly."""
    if not path.is_file():
        return {}
    records, good_lines, bad = {}, [], 0
    for line in path.read_text(encoding="utf-8").splitlines():
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
            records[rec["key"]] = rec
            good_lines.append(line)
        except (json.JSONDecodeError, KeyError, TypeError):
            bad += 1
    if bad:
        log.warning("%s: dropped %d unreadable line(s) (interrupted write)", path, bad)
        tmp = path.with_suffix(".tmp")
        tmp.write_text("".join(x + "\n" for x in good_lines), encoding="utf-8")
        os.replace(tmp, path)
    return records


# --------------------------------------------------------------------------------- workers
_WORKER: dict = {}


def _init_worker(envs, planner, robot, episode_config, device) -> None:
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)
    _WORKER.update(envs=envs, robot=robot, config=episode_config, planner=_make(planner, device), obs={})


def _make(planner, device):
    if isinstance(planner, str):
        from dearllava.eval.planners import make_planner

        return make_planner(planner, device)
    return planner


def _run_task(task) -> dict:
    name, index, start, goal, shortest = task
    w = _WORKER
    env = w["envs"][name]
    key = episode_key(name, index)
    obs = w["obs"].get(name)
    if obs is None and getattr(w["planner"], "needs_observations", True):
        from dearllava.eval.episode import ObservationSource

        obs = w["obs"][name] = ObservationSource(env, w["config"])
    tic = time.perf_counter()
    result = run_episode(env, start, goal, w["planner"], w["robot"], w["config"], shortest_m=shortest,
                         observations=obs, seed=episode_seed(key))
    rec = {"key": key, "scenario": name, "index": index, "start": list(start), "goal": list(goal)}
    rec.update(result.to_dict())
    rec["wall_s"] = time.perf_counter() - tic
    return rec


# ------------------------------------------------------------------------------------ main
@dataclass
class EvalRun:
    """What :func:`evaluate` returns: prepared scenarios and all episode records (ordered)."""

    out_dir: Path
    planner: str
    robot: RobotConfig
    prepared: list[PreparedScenario]
    records: dict[str, list[dict]]
    skipped: int
    ran: int
    wall_s: float


def evaluate(scenarios: list[Scenario], planner, out_dir: str | os.PathLike,
             options: EvalOptions | None = None) -> EvalRun:
    """Evaluate ``planner`` (a spec such as ``"oracle"`` / ``"iplanner:DIR"``, or a Planner object) on
    ``scenarios`` and write the results to ``out_dir`` (see module doc). Planner objects must be
    picklable when ``workers > 1``.

    Raises:
        ConfigError: ``out_dir`` holds results of a different run (use another folder or ``fresh``),
            or duplicate scenario names.
        UnreachableGoalError / DataFormatError: a scenario episode is invalid (before anything runs).
    """
    from dearllava.eval.report import write_report

    options = options or EvalOptions()
    robot = options.robot_config()
    names = [s.name for s in scenarios]
    if len(set(names)) != len(names):
        raise ConfigError(f"scenario names must be unique, got {names}")
    if options.workers < 1:
        raise ConfigError(f"workers must be >= 1, got {options.workers}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tic = time.perf_counter()

    desc = run_description(planner, robot, options, scenarios)
    run_file, ep_file = out / RUN_FILE, out / EPISODES_FILE
    if options.fresh:
        for p in (run_file, ep_file):
            p.unlink(missing_ok=True)
    if run_file.is_file():
        try:
            old = json.loads(run_file.read_text(encoding="utf-8"))
        except json.JSONDecodeError:
            old = None
        if old != json.loads(json.dumps(desc)):
            raise ConfigError(
                f"{out} holds results of a different evaluation ({run_file}); use another --out or --fresh"
            )
    run_file.write_text(json.dumps(desc, indent=1) + "\n", encoding="utf-8")
    finished = read_finished(ep_file)

    prepared = []
    for s in scenarios:
        if options.limit is not None:
            s = dataclasses.replace(s, episodes=s.episodes[: options.limit])
        prepared.append(prepare_scenario(s, robot))

    tasks = []
    for p in prepared:
        for i, (ep, d) in enumerate(zip(p.scenario.episodes, p.shortest)):
            if episode_key(p.scenario.name, i) not in finished:
                tasks.append((p.scenario.name, i, tuple(ep.start), tuple(ep.goal), d))
    skipped = sum(len(p.scenario.episodes) for p in prepared) - len(tasks)
    if skipped:
        log.info("resuming: %d episode(s) already finished in %s", skipped, ep_file)

    envs = {p.scenario.name: p.env for p in prepared}
    bar = None
    if options.progress:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), desc=f"eval {_planner_label(planner)}", unit="ep")
    with open(ep_file, "a", encoding="utf-8") as f:

        def write(rec: dict) -> None:
            finished[rec["key"]] = rec
            f.write(json.dumps(rec) + "\n")
            f.flush()
            if bar is not None:
                bar.update(1)

        if options.workers == 1 or len(tasks) <= 1:
            _init_worker(envs, planner, robot, options.episode, options.device)
            try:
                for t in tasks:
                    write(_run_task(t))
            finally:
                _WORKER.clear()
        else:
            ctx = mp.get_context(options.start_method)
            n = min(options.workers, len(tasks))
            with ctx.Pool(n, initializer=_init_worker,
                          initargs=(envs, planner, robot, options.episode, options.device)) as pool:
                for rec in pool.imap_unordered(_run_task, tasks, chunksize=1):
                    write(rec)
    if bar is not None:
        bar.close()

    records = {
        p.scenario.name: [finished[episode_key(p.scenario.name, i)] for i in range(len(p.scenario.episodes))]
        for p in prepared
    }
    run = EvalRun(out, _planner_label(planner), robot, prepared, records, skipped, len(tasks),
                  time.perf_counter() - tic)
    write_report(run)
    return run
