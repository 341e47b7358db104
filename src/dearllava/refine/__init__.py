"""Refine a planner's plan on the cost map of its own depth image (beyond the paper; the agent's default).

:class:`DepthRefinedPlanner` wraps any planner: it builds a local cost map from the depth image the
planner was given (:func:`dearllava.costmap.depth.costmap_from_depth`) and re-minimises the
imperative loss on it, starting from the planner's keypoints (:func:`dearllava.losses.optimum.optimise_keypoints`).
It reads nothing a robot does not have (the depth image, the camera mounting, its own footprint), so
it runs on a real base; ``AgentConfig.refine`` turns it on for the agent (None: off), and the
evaluator's spec is ``refine:INNER`` or ``refine[KEY=VALUE,...]:INNER``
(:func:`dearllava.eval.planners.make_planner`).
"""

from dearllava.refine.planner import DepthRefinedPlanner, RefineConfig

__all__ = ["DepthRefinedPlanner", "RefineConfig"]
