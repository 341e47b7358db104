"""Named evaluation suites: a registry ``name -> factory() -> list[Scenario]``.

Built-in suite ``paper`` (the paper's protocol, Sec. "Simulation"): 4 scenarios, 2 in ``indoor`` and 2
in ``forest`` worlds, 42 goals each (168 in total), sampled deterministically from traversable floor
with a geodesic start-goal distance of 4-15 m (see :func:`dearllava.eval.scenario.sample_episodes`).

Seed convention: **world seeds >= 1000 are reserved for evaluation**; training data collection uses
seeds < 1000, so no evaluation world is ever seen in training. The ``paper`` suite uses world seeds
1000 and 1001 of each family and the same number as the episode-sampling seed. Its worlds are
evaluated without walking people (the paper's test worlds hold static furniture and trees only).

Built-in suite ``paper-check``: the same protocol on 8 other evaluation worlds (indoor and forest
1002-1005, 336 episodes), a second draw of the test for a candidate chosen with ``paper`` in view.

Built-in suite ``val`` (closed-loop **model selection** during training, ``dearllava train
--select-suite val``; see :mod:`dearllava.eval.selection`): 4 scenarios, indoor:950, indoor:951,
forest:950, forest:951, 6 episodes each (24 in total), 4-15 m geodesic like ``paper``, without walking
people, point robot in selection. Its world seeds come from :data:`SELECTION_SEEDS` (950-999): below
:data:`EVAL_SEED_MIN`, so disjoint from every evaluation suite (``paper`` uses 1000/1001, ``realworld``
office/campus seeds from 1000 on), and above the seeds the training recipes collect from
(``scripts/reproduce_cpu.sh``: 1-3; grounding validation: 900). **Do not collect training data from
seeds 950-999**, or the selection is no longer made on unseen worlds.

Built-in suite ``val-large``: the same for selection between close runs, 8 worlds (indoor and forest
950-953) x 12 episodes = 96 (``--select-suite val-large``). Built-in suite ``val-check``: 8 more such
worlds (954-957) x 24 episodes = 192, to choose between a finished run's candidates (``best/``, ``last/``)
on worlds its selection never saw.

Suite ``realworld`` (:mod:`dearllava.eval.suites_realworld`, registered here by name and imported on
first use): the paper's real-world trials as scenarios; the agent runs them with
:func:`dearllava.agent.realworld.run_realworld`.

Add a suite with :func:`register_suite` (a factory, or a lazy ``"module:function"`` string).
"""

from __future__ import annotations

from collections.abc import Callable

from dearllava.eval.scenario import Scenario
from dearllava.eval.seeds import EVAL_SEED_MIN, SELECTION_SEEDS  # noqa: F401 - re-exported
from dearllava.lazy import resolve_registered

SuiteFactory = Callable[[], list[Scenario]]

#: name -> factory, or a lazy ``"module:function"`` string imported on first use (so that a suite
#: module may import this one's neighbours without a cycle, and importing this module stays cheap).
SUITES: dict[str, SuiteFactory | str] = {
    "realworld": "dearllava.eval.suites_realworld:realworld_suite",
}


def register_suite(name: str, factory: SuiteFactory | str) -> None:
    """Make ``--scenario NAME`` resolve to ``factory()`` (a list of :class:`Scenario`); ``factory`` may
    be a ``"module:function"`` string."""
    SUITES[name] = factory


def suite_names() -> list[str]:
    """Names of all registered suites."""
    return sorted(SUITES)


def get_suite(name: str) -> list[Scenario]:
    """Scenarios of a registered suite."""
    return resolve_registered(SUITES, name, what="evaluation suite")()


PAPER_WORLDS: tuple[tuple[str, int], ...] = (("indoor", 1000), ("indoor", 1001), ("forest", 1000), ("forest", 1001))
PAPER_EPISODES_PER_SCENARIO = 42
PAPER_DISTANCE_RANGE_M = (4.0, 15.0)


def sampled_scenario(world: str, num_episodes: int, seed: int, min_distance: float = 4.0,
                     max_distance: float = 15.0, name: str | None = None, world_config=None,
                     pedestrians: bool = True) -> Scenario:
    """A scenario of ``num_episodes`` episodes sampled in ``world`` (``"<family>:<seed>"`` or folder);
    ``pedestrians=False`` removes the world's walking people.

    The built :class:`~dearllava.eval.evalworld.EvalWorld` is kept on the scenario (``scenario.env``)
    so that preparing it does not rebuild the world.
    """
    from dearllava.eval.evalworld import EvalWorld, open_world
    from dearllava.eval.scenario import sample_episodes, static_world

    w = open_world(world)
    if not pedestrians:
        w = static_world(w)
    env = EvalWorld(w, spec=world, config=world_config)
    episodes = sample_episodes(env, num_episodes, seed, min_distance, max_distance)
    scenario = Scenario(
        name=name or world.replace(":", "-"),
        world=world,
        episodes=episodes,
        meta={"sampling": {"seed": seed, "min_distance_m": min_distance, "max_distance_m": max_distance}},
        pedestrians=pedestrians,
    )
    scenario.world_object = env.world
    scenario.env = env
    return scenario


def paper_suite() -> list[Scenario]:
    """The ``paper`` suite (see module doc): indoor:1000, indoor:1001, forest:1000, forest:1001."""
    lo, hi = PAPER_DISTANCE_RANGE_M
    return [
        sampled_scenario(f"{family}:{seed}", PAPER_EPISODES_PER_SCENARIO, seed, lo, hi, name=f"{family}-{seed}",
                         pedestrians=False)
        for family, seed in PAPER_WORLDS
    ]


register_suite("paper", paper_suite)


PAPER_CHECK_WORLDS: tuple[tuple[str, int], ...] = tuple(
    (family, seed) for family in ("indoor", "forest") for seed in (1002, 1003, 1004, 1005))


def paper_check_suite() -> list[Scenario]:
    """The ``paper-check`` suite: the ``paper`` protocol (42 episodes a world, 4-15 m geodesic, no walking
    people, the world seed as the episode seed) on 8 other evaluation worlds, indoor and forest 1002-1005:
    336 episodes. A second, independent draw of the test for a candidate that was chosen with ``paper``'s
    figures in view (docs/vlm-planner.md, session 27); never a selection suite."""
    lo, hi = PAPER_DISTANCE_RANGE_M
    return [
        sampled_scenario(f"{family}:{seed}", PAPER_EPISODES_PER_SCENARIO, seed, lo, hi,
                         name=f"paper-check-{family}-{seed}", pedestrians=False)
        for family, seed in PAPER_CHECK_WORLDS
    ]


register_suite("paper-check", paper_check_suite)


VAL_WORLDS: tuple[tuple[str, int], ...] = (("indoor", 950), ("indoor", 951), ("forest", 950), ("forest", 951))
VAL_EPISODES_PER_SCENARIO = 6
VAL_DISTANCE_RANGE_M = PAPER_DISTANCE_RANGE_M


def _selection_scenarios(worlds, episodes_per_scenario: int, prefix: str) -> list[Scenario]:
    """``episodes_per_scenario`` episodes in each unseen ``(family, seed)`` world, 4-15 m geodesic, no
    walking people; each world's seed is also its episode-sampling seed (deterministic)."""
    lo, hi = VAL_DISTANCE_RANGE_M
    return [
        sampled_scenario(f"{family}:{seed}", episodes_per_scenario, seed, lo, hi, name=f"{prefix}-{family}-{seed}",
                         pedestrians=False)
        for family, seed in worlds
    ]


def val_suite() -> list[Scenario]:
    """The ``val`` model-selection suite (see module doc): 4 unseen worlds x 6 episodes."""
    return _selection_scenarios(VAL_WORLDS, VAL_EPISODES_PER_SCENARIO, "val")


register_suite("val", val_suite)


VAL_LARGE_WORLDS: tuple[tuple[str, int], ...] = tuple(
    (family, seed) for family in ("indoor", "forest") for seed in (950, 951, 952, 953))
VAL_LARGE_EPISODES_PER_SCENARIO = 12


def val_large_suite() -> list[Scenario]:
    """The ``val-large`` model-selection suite: 8 unseen worlds (indoor and forest 950-953) x 12
    episodes = 96, drawn as ``val`` is. A 24-episode mean SPL has a standard error of about 0.1, too
    much to choose between epochs whose ``paper`` SPLs differ by a few hundredths (docs/RESULTS.md,
    session 5); 96 episodes halve it, at four times the selection time."""
    return _selection_scenarios(VAL_LARGE_WORLDS, VAL_LARGE_EPISODES_PER_SCENARIO, "val-large")


register_suite("val-large", val_large_suite)


VAL_CHECK_WORLDS: tuple[tuple[str, int], ...] = tuple(
    (family, seed) for family in ("indoor", "forest") for seed in (954, 955, 956, 957))
VAL_CHECK_EPISODES_PER_SCENARIO = 24


def val_check_suite() -> list[Scenario]:
    """The ``val-check`` suite: 8 more unseen worlds (indoor and forest 954-957) x 24 episodes = 192,
    drawn as ``val`` is, on worlds no other suite uses. For a choice made after training between the
    candidates a run leaves (``best/`` chosen on ``val-large``, ``last/``, weight averages): an
    independent draw, never the ``paper`` suite the results are reported on. Its standard error is
    about 0.03 of SPL (``val-large``'s divided by 1.4)."""
    return _selection_scenarios(VAL_CHECK_WORLDS, VAL_CHECK_EPISODES_PER_SCENARIO, "val-check")


register_suite("val-check", val_check_suite)
