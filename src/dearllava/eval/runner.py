"""Run many episodes (optionally in worker processes), write results incrementally, resume.

Output folder layout:

* ``run.json``: what is being evaluated (planner, robot, episode config, scenario digests; for a
  checkpoint planner the SHA-256 of its folder's files, so replacing the weights at the same path is
  a different run); a second run into the same folder must match it (then finished episodes are
  skipped). Written only once the planner loaded and every scenario validated, so a run that fails
  validation leaves no ``run.json`` that would block the corrected rerun.
* ``episodes.jsonl``: one JSON line per finished episode, appended as soon as it finishes, so an
  interrupted evaluation keeps everything already done.
* ``results.json``, ``results.md``, ``bev_<scenario>.png`` (and an optional GIF): written by
  :mod:`dearllava.eval.report` at the end.

Determinism: every episode gets its own seed (CRC32 of ``"<scenario>/<index>"``) and its own fresh
planner state, and workers share nothing, so results do not depend on ``workers``.

Failures: the planner is loaded once in this process before any worker starts (a bad spec or
checkpoint is one error, at once). A worker that cannot load it, raises, or dies ends the run with
one :class:`~dearllava.errors.DearLlavaError` line; episodes finished before are kept.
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
from concurrent.futures import FIRST_EXCEPTION, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path

from dearllava.errors import ConfigError, DearLlavaError
from dearllava.eval.episode import EpisodeConfig, run_episode
from dearllava.eval.scenario import PreparedScenario, Scenario, prepare_scenario
from dearllava.safeio import prepare_output_dir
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
        batch_episodes: step this many episodes in lock step and plan them in one batched forward
            pass (:mod:`dearllava.eval.batched`; same results; planners without batched planning run
            one episode at a time). With ``workers > 1`` each worker batches its own share: the
            episodes go out in chunks of :data:`CHUNK_BATCHES` batches.
        limit: evaluate only the first ``limit`` episodes of each scenario (None: all).
        episode: :class:`EpisodeConfig`.
        device: torch device for checkpoint planners.
        start_method: multiprocessing start method for workers (``spawn`` is safe with torch).
        fresh: discard results already in the output folder instead of resuming.
        progress: show a tqdm progress bar.
    """

    robot: str | RobotConfig = "point"
    workers: int = 1
    batch_episodes: int = 1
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
    """The identity of a run (``run.json``): results are only resumed into a matching run. For a
    checkpoint planner it holds ``planner_sha256``, the content hash of the checkpoint's files
    (weights and config), not only its path."""
    from dearllava.eval.planners import planner_fingerprint

    fingerprint = planner_fingerprint(planner) if isinstance(planner, str) else None
    return {
        "planner": _planner_label(planner),
        **({"planner_sha256": fingerprint} if fingerprint else {}),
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


def _init_pool_worker(envs, planner, robot, episode_config, device) -> None:
    """Pool initializer: an exception here would only kill the worker (and a pool respawns it
    forever), so it is kept and raised by the worker's first task, which ends the run."""
    try:
        _init_worker(envs, planner, robot, episode_config, device)
    except BaseException as exc:  # noqa: BLE001 - reported through the task
        _WORKER.clear()
        _WORKER["error"] = _portable_error(exc, f"eval worker could not load planner {_planner_label(planner)!r}")


def _portable_error(exc: BaseException, context: str) -> DearLlavaError:
    """``exc`` as a picklable one-line DearLlavaError prefixed with ``context`` (library errors keep
    their type)."""
    if getattr(exc, "eval_context", False):  # already says where it came from
        return exc
    if isinstance(exc, DearLlavaError):
        try:
            err = type(exc)(f"{context}: {exc}")
        except TypeError:  # a subclass with another constructor: as it is
            return exc
    else:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        err = DearLlavaError(f"{context}: {type(exc).__name__}" + (f": {first}" if first else ""))
    err.eval_context = True  # kept through pickling (exception __dict__)
    return err


def _make(planner, device):
    if isinstance(planner, str):
        from dearllava.eval.planners import make_planner

        return make_planner(planner, device)
    return planner


def _observations(name: str):
    """The worker's renderer for scenario ``name`` (one per scenario, built on first need), or None."""
    w = _WORKER
    obs = w["obs"].get(name)
    if obs is None and getattr(w["planner"], "needs_observations", True):
        from dearllava.eval.episode import ObservationSource

        obs = w["obs"][name] = ObservationSource(w["envs"][name], w["config"])
    return obs


def _episode_record(task, result, wall_s: float) -> dict:
    """The ``episodes.jsonl`` line of ``task``'s :class:`~dearllava.eval.episode.EpisodeResult`."""
    name, index, start, goal, _ = task
    rec = {"key": episode_key(name, index), "scenario": name, "index": index, "start": list(start),
           "goal": list(goal)}
    rec.update(result.to_dict())
    rec["wall_s"] = wall_s
    return rec


def _run_task(task) -> dict:
    name, index, start, goal, shortest = task
    w = _WORKER
    if "error" in w:
        raise w["error"]
    obs = _observations(name)
    tic = time.perf_counter()
    result = run_episode(w["envs"][name], start, goal, w["planner"], w["robot"], w["config"], shortest_m=shortest,
                         observations=obs, seed=episode_seed(episode_key(name, index)))
    return _episode_record(task, result, time.perf_counter() - tic)


#: With workers and batching, a worker receives this many batches' worth of episodes at a time: enough
#: to refill its batch as episodes end, few enough that the workers' shares stay even.
CHUNK_BATCHES = 3


def _run_chunk(chunk: list, batch_size: int) -> list[dict]:
    """A worker's batched run of ``chunk`` (episode tasks); the records, in the order they ended."""
    if "error" in _WORKER:
        raise _WORKER["error"]
    records: list[dict] = []
    _run_tasks_batched(chunk, records.append, batch_size)
    return records


def _run_tasks_batched(tasks: list, write, batch_size: int) -> None:
    """Run ``tasks`` in this process, ``batch_size`` episodes in lock step with batched planning
    (:func:`dearllava.eval.batched.run_batched`); ``write`` each record as its episode ends."""
    from dearllava.eval.batched import run_batched
    from dearllava.eval.stepper import EpisodeStepper

    w = _WORKER

    def job(task):
        name, index, start, goal, shortest = task
        return task, lambda: EpisodeStepper(w["envs"][name], start, goal, w["planner"], w["robot"], w["config"],
                                            shortest_m=shortest, observations=_observations(name),
                                            seed=episode_seed(episode_key(name, index)))

    for task, result, wall_s in run_batched((job(t) for t in tasks), w["planner"], batch_size):
        write(_episode_record(task, result, wall_s))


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


def _check_same_run(run_file: Path, desc: dict, out: Path, ep_file: Path) -> None:
    """Refuse ``out`` if its ``run.json`` describes another run that has finished episodes. A
    ``run.json`` written before checkpoints were hashed (no ``planner_sha256``, otherwise equal) is
    adopted with a warning; one without any finished episode (a run that failed before its first
    episode) is simply replaced."""
    if not run_file.is_file():
        return
    if not ep_file.is_file() or ep_file.stat().st_size == 0:
        return
    try:
        old = json.loads(run_file.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        old = None
    want = json.loads(json.dumps(desc))
    if old == want:
        return
    if isinstance(old, dict) and "planner_sha256" in want and "planner_sha256" not in old \
            and old == {k: v for k, v in want.items() if k != "planner_sha256"}:
        log.warning("%s: written before checkpoints were hashed; assuming its episodes used the weights now at "
                    "%s (use --fresh if they were replaced)", run_file, want["planner"])
        return
    what = "different evaluation"
    if isinstance(old, dict) and old.get("planner") == want.get("planner") \
            and old.get("planner_sha256") != want.get("planner_sha256"):
        what = "different evaluation (same checkpoint path, but its weights or config changed)"
    raise ConfigError(f"{out} holds results of a {what} ({run_file}); use another --out or --fresh")


def _run_pool(tasks: list, write, options: EvalOptions, initargs: tuple) -> None:
    """Run ``tasks`` in worker processes, ``write`` each record as it finishes. The first failure
    (a worker that could not load the planner, raised or died) cancels what has not started, keeps
    what the other workers finish, and raises one DearLlavaError. With ``options.batch_episodes > 1``
    a job is a chunk of episodes that its worker runs batched (:func:`_run_chunk`); a failed chunk
    keeps none of its episodes (a rerun resumes them)."""
    ctx = mp.get_context(options.start_method)
    n = min(options.workers, len(tasks))
    batch = options.batch_episodes
    if batch > 1:
        size = batch * CHUNK_BATCHES
        jobs = [(tasks[i:i + size], _run_chunk, (tasks[i:i + size], batch)) for i in range(0, len(tasks), size)]
    else:
        jobs = [([t], _run_task, (t,)) for t in tasks]
    pool = ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=_init_pool_worker, initargs=initargs)
    failure: tuple[str | None, BaseException] | None = None
    futures: dict = {}

    def write_result(fut) -> None:
        result = fut.result()
        for rec in result if isinstance(result, list) else [result]:
            write(rec)

    try:
        try:
            for chunk, fn, args in jobs:
                futures[pool.submit(fn, *args)] = episode_key(chunk[0][0], chunk[0][1])
        except BrokenProcessPool as exc:  # a worker died while tasks were still being queued
            failure = (None, exc)
        pending = set(futures)
        while pending and failure is None:
            done, pending = wait(pending, return_when=FIRST_EXCEPTION)
            for fut in done:
                exc = fut.exception()
                if exc is None:
                    write_result(fut)
                elif failure is None:
                    failure = (futures[fut], exc)
        if failure is not None:
            for fut in pending:
                fut.cancel()
            for fut in pending:  # episodes already running in other workers: keep what finishes
                if not fut.cancelled() and fut.exception() is None:
                    write_result(fut)
    except BaseException:  # Ctrl-C, a write error: do not wait for the running episodes
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown(wait=True, cancel_futures=True)  # nothing is running any more
    if failure is not None:
        key, exc = failure
        if isinstance(exc, BrokenProcessPool):
            raise DearLlavaError(f"an eval worker process died ({exc}); episodes finished before are kept, "
                                 f"rerun to resume") from None
        raise _portable_error(exc, f"eval worker failed on episode {key}") from None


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
    if options.batch_episodes < 1:
        raise ConfigError(f"batch_episodes must be >= 1, got {options.batch_episodes}")
    out = prepare_output_dir(out_dir)  # a file in the way: one line, before any work
    tic = time.perf_counter()

    desc = run_description(planner, robot, options, scenarios)  # hashes a checkpoint planner's files
    run_file, ep_file = out / RUN_FILE, out / EPISODES_FILE
    if not options.fresh:
        _check_same_run(run_file, desc, out, ep_file)
    # Validation before anything is written: the planner loads (once, here, also for --workers N:
    # a failing pool initializer would respawn forever) and every episode is valid.
    loaded = _make(planner, options.device)
    prepared = []
    for s in scenarios:
        if options.limit is not None:
            s = dataclasses.replace(s, episodes=s.episodes[: options.limit])
        prepared.append(prepare_scenario(s, robot))
    if options.fresh:
        for p in (run_file, ep_file):
            p.unlink(missing_ok=True)
    run_file.write_text(json.dumps(desc, indent=1) + "\n", encoding="utf-8")
    finished = read_finished(ep_file)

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
            _init_worker(envs, loaded, robot, options.episode, options.device)
            try:
                if options.batch_episodes > 1:
                    _run_tasks_batched(tasks, write, options.batch_episodes)
                else:
                    for t in tasks:
                        write(_run_task(t))
            finally:
                _WORKER.clear()
        else:
            if isinstance(planner, str):
                del loaded  # workers load their own from the spec
            _run_pool(tasks, write, options, initargs=(envs, planner, robot, options.episode, options.device))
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


def episode_gif(run, key: str, planner, options, out_dir: str | Path) -> Path:
    """Re-run episode ``key`` (``"<scenario>/<index>"``) of an evaluation ``run`` (:func:`evaluate`'s
    result) with rendering, same seed, and write ``episode_<scenario>_<index>.gif`` into ``out_dir``
    (:func:`dearllava.eval.report.write_episode_gif`)."""
    from dearllava.eval.planners import make_planner
    from dearllava.eval.report import write_episode_gif

    name, _, idx = str(key).rpartition("/")
    prepared = {p.scenario.name: p for p in run.prepared}
    if name not in prepared or not idx.isdigit() or int(idx) >= len(prepared[name].scenario.episodes):
        raise ConfigError(f"--gif {key!r}: expected SCENARIO/INDEX with scenario in {sorted(prepared)}")
    p, i = prepared[name], int(idx)
    ep = p.scenario.episodes[i]
    plan = make_planner(planner, options.device) if isinstance(planner, str) else planner
    result = run_episode(p.env, ep.start, ep.goal, plan, run.robot, options.episode, shortest_m=p.shortest[i],
                         seed=episode_seed(f"{name}/{i}"), record_frames=True)
    safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name)
    return write_episode_gif(p.env, result, Path(out_dir) / f"episode_{safe}_{i}.gif")
