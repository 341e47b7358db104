"""Built-in scenarios for the console's picker: a world, a start pose and the query to type.

The table is the ``realworld`` suite's 35 trials (:func:`dearllava.eval.suites_realworld.realworld_trials`),
written out because computing them takes about 40 s (every start is searched for in its world);
``tests/console/test_scenarios.py`` checks that it still equals the suite. The first-aid trial in
``campus:1000`` is the demo's (``dearllava demo``), the default scenario.

Frames and units: world frame, start ``(x, y, yaw)`` in metres and radians.
"""

from __future__ import annotations

from dataclasses import dataclass

from dearllava.errors import ConfigError, echo


@dataclass(frozen=True)
class ConsoleScenario:
    """One entry of the picker: ``world`` (built-in ``NAME:SEED`` or a world folder), the robot's start
    ``(x, y, yaw)`` (world frame, m, rad), the query it suggests and the true target's entity id
    (None for a user's own world)."""

    name: str
    world: str
    start: tuple[float, float, float]
    query: str = ""
    target_id: int | None = None
    use_case: str = ""

    @property
    def label(self) -> str:
        """What the picker shows, e.g. ``first-aid campus:1000 #26``."""
        return self.name


# (use case, world, query, target entity id, start x, y, yaw) - realworld_trials(), in its order.
_REALWORLD = (
    ("Last-Mile Delivery", "office:1000", "person sitting at the desk", 37, (5.8096895342476405, 10.654547182687347, -2.6823815145358307)),
    ("Last-Mile Delivery", "office:1000", "person sitting at the desk", 44, (8.316483757494899, 9.160555406197922, 2.4073836711135095)),
    ("Last-Mile Delivery", "office:1001", "person sitting at the desk", 8, (7.7227800434671305, 1.000046091812172, -3.008054113560806)),
    ("Last-Mile Delivery", "office:1002", "person sitting at the desk", 17, (8.077961336351835, 0.8723135292021933, 2.01604616578074)),
    ("Last-Mile Delivery", "office:1002", "person sitting at the desk", 19, (4.85768562064009, 3.821387777627987, 2.9727772753677995)),
    ("Last-Mile Delivery", "office:1004", "person sitting at the desk", 52, (6.786765028900452, 13.353831759131822, 2.9990011170642132)),
    ("Last-Mile Delivery", "office:1004", "person sitting at the desk", 84, (14.781458677591313, 6.362733818143551, 2.6228572130331367)),
    ("Last-Mile Delivery", "office:1005", "person sitting at the desk", 30, (0.8297052781939573, 3.7360800837368107, 0.9384863158704171)),
    ("Last-Mile Delivery", "office:1006", "person sitting at the desk", 18, (7.842537642014276, 0.7997530924774274, 2.3269274754029783)),
    ("Last-Mile Delivery", "office:1007", "person sitting at the desk", 36, (6.581982622955403, 6.985704454057525, -2.6292801925642184)),
    ("Last-Mile Delivery", "office:1008", "person sitting at the desk", 26, (7.135429545192072, 3.9685933827369775, -3.117279301440622)),
    ("Last-Mile Delivery", "office:1008", "person sitting at the desk", 28, (1.5589015192044045, 3.984422213439326, -0.08341291428708777)),
    ("Last-Mile Delivery", "office:1009", "person sitting at the desk", 20, (8.24374430250003, 7.348104269172904, -2.429545862175698)),
    ("Last-Mile Delivery", "office:1010", "person sitting at the desk", 16, (8.222477119882077, 4.1533881641447294, -2.717883095596329)),
    ("Last-Mile Delivery", "office:1010", "person sitting at the desk", 23, (8.213176891370503, 3.4678763619361543, 2.5905435348122663)),
    ("Last-Mile Delivery", "office:1011", "person sitting at the desk", 33, (8.219329267575391, 8.389117129921043, -2.2458188430884296)),
    ("Last-Mile Delivery", "office:1011", "person sitting at the desk", 36, (7.473036767452569, 7.1782151376993415, 3.0185350443728516)),
    ("Last-Mile Delivery", "office:1012", "person sitting at the desk", 24, (8.069353486823811, 6.94766949171482, -2.0425250927676717)),
    ("Last-Mile Delivery", "office:1013", "person sitting at the desk", 32, (7.782601589655294, 2.1157436562568517, 1.6845285435551112)),
    ("Last-Mile Delivery", "office:1013", "person sitting at the desk", 57, (7.757943332132943, 11.187679813148154, 2.43530863857196)),
    ("First-Aid Response", "campus:1000", "injured person", 26, (33.53660058953134, 24.07103006177954, -2.727211025560374)),
    ("First-Aid Response", "campus:1001", "injured person", 33, (26.034071337162878, 14.369068246252223, 0.2646247265063379)),
    ("First-Aid Response", "campus:1002", "injured person", 32, (15.296446744328666, 13.976285378191244, -1.0801317791535427)),
    ("First-Aid Response", "campus:1003", "injured person", 32, (6.910994151686614, 23.984749218463328, 0.5414291038475071)),
    ("First-Aid Response", "campus:1004", "injured person", 31, (26.260458916279244, 26.889280585934802, -2.311145254976847)),
    ("First-Aid Response", "campus:1005", "injured person", 23, (8.3751909372526, 15.423592476082908, 0.9789750138983402)),
    ("First-Aid Response", "campus:1006", "injured person", 25, (18.058952448063977, 30.054892345437434, -2.197588448974932)),
    ("First-Aid Response", "campus:1007", "injured person", 23, (20.270272725780142, 22.097078834774816, -2.6058165276218923)),
    ("First-Aid Response", "campus:1008", "injured person", 24, (19.312103458956813, 22.002484374606983, -0.5780040808834365)),
    ("First-Aid Response", "campus:1009", "injured person", 30, (12.936572251724826, 25.719863349558246, -1.8443946667407494)),
    ("First-Aid Response", "campus:1010", "injured person", 31, (8.520656208173357, 24.559315455698638, 0.3014288069983101)),
    ("First-Aid Response", "campus:1011", "injured person", 32, (23.18594472933266, 12.028428510833233, 2.5452569579354725)),
    ("First-Aid Response", "campus:1012", "injured person", 25, (11.446997102835802, 10.557767301320649, 2.5452569579354734)),
    ("First-Aid Response", "campus:1013", "injured person", 32, (30.073935154347442, 23.629378808557778, 1.6845285435551112)),
    ("First-Aid Response", "campus:1014", "injured person", 32, (17.314996145212874, 16.011671155687388, 2.576325893383424)),
)

_SHORT = {"Last-Mile Delivery": "delivery", "First-Aid Response": "first-aid"}


def _name(use_case: str, world: str, target_id: int) -> str:
    return f"{_SHORT.get(use_case, use_case)} {world} #{target_id}"


#: Every built-in scenario, the demo's first.
BUILTIN_SCENARIOS: tuple[ConsoleScenario, ...] = tuple(
    sorted((ConsoleScenario(_name(u, w, t), w, tuple(float(v) for v in s), q, t, u) for u, w, q, t, s in _REALWORLD),
           key=lambda sc: sc.world != "campus:1000")  # the demo's world (cli.demo.DEMO_WORLD; tested equal)
)

DEFAULT_SCENARIO = BUILTIN_SCENARIOS[0]


def scenario_for(world: str, start=None, query: str = "") -> ConsoleScenario:
    """The scenario of ``--world`` / ``--start``: the built-in one of that world (its first trial) when
    ``start`` is None, else a custom entry at ``start``. ConfigError when a world has no built-in start."""
    if start is None:
        for sc in BUILTIN_SCENARIOS:
            if sc.world == world:
                return sc
        raise ConfigError(f"world {echo(world)} has no built-in scenario: pass --start X,Y,YAW "
                          f"(built-in worlds: {', '.join(dict.fromkeys(s.world for s in BUILTIN_SCENARIOS))})")
    x, y, yaw = (float(v) for v in start)
    return ConsoleScenario(f"custom {world} ({x:.1f}, {y:.1f})", world, (x, y, yaw), query)
