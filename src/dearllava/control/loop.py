"""The closed-loop rules shared by the simulator's episodes (:func:`dearllava.eval.episode.run_episode`)
and the robot runtime (:class:`dearllava.robot.runtime.AgentRuntime`), so both re-plan on the same
schedule (paper: every 0.15 m driven) and reject the same unusable plans
(:func:`dearllava.planning.check_plan`).
"""

from __future__ import annotations

#: Paper's re-planning distance (m): a new plan after every 0.15 m driven.
REPLAN_DISTANCE_M = 0.15
#: Success radius (m) around the goal (paper: 0.8 m).
SUCCESS_RADIUS_M = 0.8
#: Collision probability above which the robot stops (paper: mu > 0.5).
FEAR_THRESHOLD = 0.5


def replan_due(since_plan_m: float, since_plan_s: float, follower_finished: bool, replan_distance: float,
               replan_interval_s: float) -> bool:
    """True when a new plan is due: ``replan_distance`` metres driven or ``replan_interval_s`` seconds
    passed since the last plan (the timer covers a robot that stands or turns in place), or the
    follower reached the end of its path."""
    return since_plan_m >= replan_distance or since_plan_s >= replan_interval_s or bool(follower_finished)
