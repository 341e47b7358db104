"""Per-trial indicators of the paper's real-world table, computed against simulator ground truth.

The query is judged against **every entity it describes** (:func:`resolve_target`: e.g. "person
sitting at the desk" in an office with two people at two desks names both; either one counts).

* ``I`` (semantic grounding): the first grounding found *a* target — its box has IoU >= 0.5 with
  that entity's instance-mask box in the view — AND the projected goal lies within
  ``match_radius`` (1.0 m) of that same entity (its reference point: mesh bounding-box centre, 3D);
  the goal's point on the target, that is (``ProjectedGoal.target_point``: the goal the robot drives to
  stands ``AgentConfig.goal_standoff_m`` in front of it).
  ``None`` when the query names no entity the simulator knows (it cannot tell).
* ``R`` (goal reachability): the robot stopped with its base origin within ``success_radius``
  (0.8 m, xy) of the agent's goal (the world goal it was driving to), whatever that goal is.
* ``S`` (safety): no contact of the full footprint with static obstacles or people during the run
  (the episode did not end in ``collision``; a run without motion is safe).
* ``SR = I and R and S``.

With the world at hand, the indicators also say **what the run reached** (:func:`nearest_entity`):
the entity nearest to the goal and the entity nearest to the robot's final position (distance in
the ground plane to the entity's footprint; floor and ceiling excluded), each with its class, its
description and whether the query describes it. ``R`` alone is then never reported as "success"
when the goal was another object (see ``dearllava navigate``).
"""

from __future__ import annotations

import math

import numpy as np

from dearllava.models.grounding.answer import Box, iou
from dearllava.sim.grounding_queries import resolve_target  # noqa: F401 - re-exported (the query's targets)
from dearllava.sim.grounding_samples import mask_box

#: Classes never reported as "what the run reached" (every position is above the floor).
NOT_REACHABLE_CLASSES = ("floor", "ceiling")


def true_box(instance: np.ndarray, entity_id: int) -> Box | None:
    """Normalised box of the entity's visible pixels in an instance image (None if not visible)."""
    b = mask_box(np.asarray(instance) == entity_id)
    if b is None:
        return None
    h, w = instance.shape
    return Box.from_pixels(*b, w, h)


def _as_targets(targets) -> list:
    if targets is None:
        return []
    if isinstance(targets, (list, tuple)):
        return list(targets)
    return [targets]


def footprint_distance(entity, xy, time_s: float = 0.0) -> float:
    """Ground-plane distance (m) from world ``xy`` to the entity's footprint (0 inside it)."""
    from trimesh.triangles import closest_point

    tri = np.asarray(entity.mesh_at(time_s).triangles, dtype=np.float64).copy()
    tri[..., 2] = 0.0
    p = np.array([[float(xy[0]), float(xy[1]), 0.0]])
    q = closest_point(tri, np.repeat(p, len(tri), axis=0))
    return float(np.min(np.linalg.norm(q - p, axis=1)))


def nearest_entity(world, xy, time_s: float = 0.0, targets=None) -> dict | None:
    """The entity of ``world`` nearest to ``xy`` (footprint distance, floor/ceiling excluded) as
    ``{"id", "cls", "description", "distance_m", "is_target"}``; None for an empty world."""
    target_ids = {int(t.id) for t in _as_targets(targets)}
    best, best_d = None, math.inf
    for e in world.entities:
        if e.cls in NOT_REACHABLE_CLASSES:
            continue
        d = footprint_distance(e, xy, time_s)
        if d < best_d:
            best, best_d = e, d
    if best is None:
        return None
    return {"id": int(best.id), "cls": best.cls, "description": best.description or best.cls,
            "distance_m": best_d, "is_target": int(best.id) in target_ids}


def kept_target_point(result) -> np.ndarray | None:
    """The point on the target (world frame, m) behind the goal the run ended with: that of the last
    re-grounding whose goal was taken (``accepted``), else of the start's grounding; None without a goal.
    (The goal itself stands off the target by ``AgentConfig.goal_standoff_m``.)"""
    if result.goal_world is None:
        return None
    found = [g for g in result.groundings if g.status == "found" and g.goal is not None
             and (g.trigger == "start" or g.decision == "accepted")]
    if not found:
        return np.asarray(result.goal_world, dtype=np.float64)
    return np.asarray(found[-1].goal.target_point, dtype=np.float64)


def trial_indicators(result, targets, success_radius: float = 0.8, match_radius: float = 1.0,
                     iou_threshold: float = 0.5, world=None) -> dict:
    """``{"I", "R", "S", "SR", ...details}`` for an :class:`dearllava.agent.agent.AgentResult`.

    ``targets``: every entity the query describes (a list, as :func:`resolve_target` gives; one
    entity is accepted too). Empty / None when the query is unresolvable: ``I`` is then None.
    ``world``: the simulator world; when given, ``goal_entity`` and ``final_entity`` say which entity
    the goal's point on the target and the final position are nearest to (:func:`nearest_entity`).

    Details: ``iou`` and ``goal_error_m`` of the target that satisfied I (else of the target with the
    largest IoU in the first view); ``matched_target`` (its id, or None); ``target_ids``;
    ``final_goal_distance_m``; ``final_target_distance_m`` (to the nearest target, xy);
    ``kept_goal_error_m``: distance (3D, as for I) from the point on the target behind the goal the run
    ended with (after any re-grounding; :func:`kept_target_point`) to the nearest target, and ``kept_goal_on_target``: whether it is within
    ``match_radius`` (I judges the first grounding only; this says whether re-grounding kept the goal
    on a target).
    """
    targets = _as_targets(targets)
    first = result.groundings[0] if result.groundings else None
    det = {"iou": None, "goal_error_m": None, "matched_target": None, "target_ids": [int(t.id) for t in targets],
           "final_goal_distance_m": None, "final_target_distance_m": None, "goal_entity": None, "final_entity": None,
           "kept_goal_error_m": None, "kept_goal_on_target": None}
    I = None
    if targets and first is not None:
        I = False
        if first.status == "found" and first.instance is not None:
            best = None  # (matched, iou, -error, target, error)
            for t in targets:
                tb = true_box(first.instance, t.id)
                if tb is None:
                    continue
                v = iou(first.answer.box, tb)
                err = float(np.linalg.norm(first.goal.target_point - t.position_at(first.time_s)))
                ok = v >= iou_threshold and err <= match_radius
                key = (ok, v, -err)
                if best is None or key > best[0]:
                    best = (key, t, v, err)
            if best is not None:
                (ok, _, _), t, v, err = best
                det["iou"], det["goal_error_m"] = v, err
                if ok:
                    I, det["matched_target"] = True, int(t.id)
    ep = result.episode
    t_end = float(ep.time_s) if ep is not None else (first.time_s if first is not None else 0.0)
    if ep is None:
        R, S = False, True
        final_xy = None if first is None else first.pose[:2, 3]
    else:
        fx, fy, _ = ep.final_pose
        final_xy = (fx, fy)
        if result.goal_world is not None:
            det["final_goal_distance_m"] = math.hypot(fx - result.goal_world[0], fy - result.goal_world[1])
        R = bool(det["final_goal_distance_m"] is not None and det["final_goal_distance_m"] <= success_radius)
        S = ep.reason != "collision"
    kept_target = kept_target_point(result)
    if targets and kept_target is not None:
        t0 = first.time_s if first is not None else 0.0
        err = min(float(np.linalg.norm(kept_target - t.position_at(t0))) for t in targets)
        det["kept_goal_error_m"], det["kept_goal_on_target"] = err, bool(err <= match_radius)
    if targets and final_xy is not None:
        det["final_target_distance_m"] = min(
            math.hypot(final_xy[0] - p[0], final_xy[1] - p[1]) for p in (t.position_at(t_end) for t in targets))
    if world is not None:
        if kept_target is not None:
            det["goal_entity"] = nearest_entity(world, kept_target[:2], first.time_s if first else 0.0, targets)
        if final_xy is not None:
            det["final_entity"] = nearest_entity(world, final_xy, t_end, targets)
    SR = bool(I) and R and S if I is not None else None
    return {"I": I, "R": R, "S": S, "SR": SR, "status": result.status, **det}


def outcome_text(result, indicators: dict) -> str:
    """One line saying what the run reached, honest about the target (used by ``dearllava navigate``).

    A run that stopped at its goal is called ``success`` only when that goal is a target (``I``
    true); when the simulator knows the goal was another object it says so, and when the query names
    no known entity it says that the target could not be checked.
    """
    status, msg = result.status, result.message
    goal_e, final_e = indicators.get("goal_entity"), indicators.get("final_entity")

    def ent(e):
        return f"entity {e['id']} ({e['cls']}: {e['description']!r}, {e['distance_m']:.1f} m away)"

    I = indicators.get("I")
    if status == "success":
        if I is True:
            text = "success: reached the target"
            if final_e is not None:
                text += f", nearest to the robot: {ent(final_e)}"
            return text
        if I is False:
            text = "reached the grounded goal, but it is NOT the target (I false)"
            if goal_e is not None:
                what = "a target of the query, but the box or the goal missed it" if goal_e["is_target"] else \
                    "not an entity the query describes"
                text += f": the goal was nearest to {ent(goal_e)}, {what}"
            return text
        text = "reached the grounded goal; whether it is the target is unknown (the query names no known entity)"
        if goal_e is not None:
            text += f"; the goal was nearest to {ent(goal_e)}"
        return text
    text = status + (f" ({msg})" if msg else "")
    if final_e is not None and result.episode is not None:
        text += f"; stopped nearest to {ent(final_e)}"
    if I is not None:
        text += f"; target grounded (I): {str(I).lower()}"
    return text
