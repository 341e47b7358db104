"""The pure-pursuit follower moved to :mod:`dearllava.control.follower` (shared with the robot runtime);
this module re-exports it so existing imports keep working."""

from dearllava.control.follower import PurePursuit, PurePursuitConfig  # noqa: F401
from dearllava.control.vehicle import ackermann_steer_for_curvature  # noqa: F401
