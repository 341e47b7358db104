"""Per-trial indicators of the paper's real-world table, computed against simulator ground truth.

* ``I`` (semantic grounding): the first grounding found the target — its box has IoU >= 0.5 with
  the true target's instance-mask box in that view — AND the projected goal lies within
  ``match_radius`` (1.0 m) of the true entity (its reference point: mesh bounding-box centre, 3D).
* ``R`` (goal reachability): the robot stopped with its base origin within ``success_radius``
  (0.8 m, xy) of the agent's goal (the world goal it was driving to).
* ``S`` (safety): no contact of the full footprint with static obstacles or people during the run
  (the episode did not end in ``collision``; a run without motion is safe).
* ``SR = I and R and S``.
"""

from __future__ import annotations

import math

import numpy as np

from dearllava.models.grounding.answer import Box, iou
from dearllava.sim.grounding_queries import EntityFacts, normalise_query, queries_for
from dearllava.sim.grounding_samples import mask_box


def resolve_target(world, query: str) -> list:
    """Entities of ``world`` that ``query`` names (normalised text equal to one of their generated
    queries). Empty when the query is not one the generator can write (indicators then unknown)."""
    q = normalise_query(query)
    out = []
    for e in world.entities:
        f = EntityFacts.from_entity(e)
        if any(normalise_query(spec.text) == q for spec in queries_for(f)):
            out.append(e)
    return out


def true_box(instance: np.ndarray, entity_id: int) -> Box | None:
    """Normalised box of the entity's visible pixels in an instance image (None if not visible)."""
    b = mask_box(np.asarray(instance) == entity_id)
    if b is None:
        return None
    h, w = instance.shape
    return Box.from_pixels(*b, w, h)


def trial_indicators(result, target, success_radius: float = 0.8, match_radius: float = 1.0,
                     iou_threshold: float = 0.5) -> dict:
    """``{"I", "R", "S", "SR", ...details}`` for an :class:`dearllava.agent.agent.AgentResult`.

    ``target`` is the true target entity (None when the query is unresolvable: ``I`` is then None).
    """
    first = result.groundings[0] if result.groundings else None
    det = {"iou": None, "goal_error_m": None, "final_goal_distance_m": None, "final_target_distance_m": None}
    I = None
    if target is not None and first is not None:
        tb = true_box(first.instance, target.id) if first.instance is not None else None
        if first.status == "found" and tb is not None:
            det["iou"] = iou(first.answer.box, tb)
            pos = target.position_at(first.time_s)
            det["goal_error_m"] = float(np.linalg.norm(first.goal.goal_world - pos))
            I = bool(det["iou"] >= iou_threshold and det["goal_error_m"] <= match_radius)
        else:
            I = False
    ep = result.episode
    if ep is None:
        R, S = False, True
    else:
        fx, fy, _ = ep.final_pose
        if result.goal_world is not None:
            det["final_goal_distance_m"] = math.hypot(fx - result.goal_world[0], fy - result.goal_world[1])
        R = bool(det["final_goal_distance_m"] is not None and det["final_goal_distance_m"] <= success_radius)
        S = ep.reason != "collision"
        if target is not None:
            p = target.position_at(ep.time_s)
            det["final_target_distance_m"] = math.hypot(fx - p[0], fy - p[1])
    SR = bool(I) and R and S if I is not None else None
    return {"I": I, "R": R, "S": S, "SR": SR, "status": result.status, **det}
