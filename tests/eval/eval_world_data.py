"""Shared eval test data (a uniquely named module: several test folders have a conftest.py)."""

from dearllava.eval.scenario import EpisodeSpec
from dearllava.sim.world import boxes_world


def small_world():
    """12 x 8 m floor, a 1 x 3 m block in the middle and two small boxes."""
    return boxes_world([(6.0, 4.0, 1.0, 3.0, 1.0), (9.5, 2.0, 1.0, 1.0, 1.0), (3.0, 6.5, 0.8, 0.8, 1.0)],
                       bounds=((0.0, 0.0), (12.0, 8.0)), name="small")


EPISODES = [
    EpisodeSpec((1.5, 4.0, 0.0), (10.5, 4.0, 0.0)),  # around the block
    EpisodeSpec((2.0, 1.5, 1.5), (10.0, 6.5, 0.0)),
    EpisodeSpec((10.5, 6.5, 3.0), (1.5, 1.5, 0.0)),
    EpisodeSpec((4.0, 2.0, -2.0), (8.0, 6.0, 0.0)),
]
