"""The planner boundary: every plan, from a built-in planner or a plugin, is checked here before anything
ranks, records or executes its grasps. A grasp with a pose that is not a finite rigid transform, a width
outside [0, the hand's stroke] or a score that is not finite is dropped with its reason in the plan's
rejections; a planner that raises or returns something that is not a `Plan` is one `PlannerError` line."""

from __future__ import annotations

import logging
import math
from dataclasses import replace

import numpy as np

from targo.core.errors import PlannerError
from targo.core.geometry import rigid_violation
from targo.core.gripper import GripperGeometry
from targo.models.planning.grasp import Grasp
from targo.models.planning.interface import Plan, Planner

log = logging.getLogger(__name__)

INVALID_POSE = "invalid pose from the planner"
BEYOND_STROKE = "width beyond the hand's stroke"
INVALID_WIDTH = "invalid width from the planner"
INVALID_SCORE = "invalid score from the planner"
NOT_A_GRASP = "not a Grasp from the planner"


def grasp_problem(g: object, hand: GripperGeometry) -> str | None:
    """Why grasp `g` must not reach the arm (one of the reasons above), or None."""
    if not isinstance(g, Grasp):
        return NOT_A_GRASP
    try:
        T = np.asarray(g.T_task_grasp, dtype=float)
    except (TypeError, ValueError):
        return INVALID_POSE
    if T.shape != (4, 4) or not np.all(np.isfinite(T)) or rigid_violation(T) is not None:
        return INVALID_POSE
    width, score = g.width, g.score
    if isinstance(width, bool) or not isinstance(width, (int, float, np.floating, np.integer)):
        return INVALID_WIDTH
    if not math.isfinite(float(width)) or width < 0.0:
        return INVALID_WIDTH
    if width > hand.max_opening + 1e-9:
        return BEYOND_STROKE
    if isinstance(score, bool) or not isinstance(score, (int, float, np.floating, np.integer)):
        return INVALID_SCORE
    if not math.isfinite(float(score)):
        return INVALID_SCORE
    return None


def checked_plan(planner: Planner, obs) -> Plan:
    """`planner.plan(obs)` with every grasp checked against the Observation's hand (`grasp_problem`); the bad
    ones dropped and counted in the rejections. Raises PlannerError, naming the planner, when it raises or
    returns something that is not a Plan (an interrupt is never caught)."""
    name = getattr(planner, "name", type(planner).__name__)
    try:
        plan = planner.plan(obs)
    except PlannerError:
        raise
    except Exception as e:  # a plugin's bug or a model that failed: this trial's plan, not the run
        log.debug("planner %s raised", name, exc_info=True)
        raise PlannerError(f"planner {name!r} failed: {type(e).__name__}: {_one_line(e)}") from None
    if not isinstance(plan, Plan):
        raise PlannerError(f"planner {name!r} returned {type(plan).__name__}, not a Plan")
    if not isinstance(plan.grasps, (list, tuple)):
        raise PlannerError(f"planner {name!r}: its plan's grasps are a {type(plan.grasps).__name__}, not a list")
    rejections: dict[str, int] = {}
    if isinstance(plan.rejections, dict):
        rejections = {str(k): int(v) for k, v in plan.rejections.items() if isinstance(v, (int, np.integer))}
    kept = []
    for g in plan.grasps:
        why = grasp_problem(g, obs.hand)
        if why is None:
            kept.append(g)
        else:
            rejections[why] = rejections.get(why, 0) + 1
    if len(kept) < len(plan.grasps):
        log.warning(
            "planner %s: %d of its %d grasps refused at the planner boundary",
            name,
            len(plan.grasps) - len(kept),
            len(plan.grasps),
        )
    completed = plan.completed
    if completed is not None:
        c = np.asarray(completed, dtype=float) if isinstance(completed, np.ndarray) else None
        completed = c if c is not None and c.ndim == 2 and c.shape[1] == 3 and np.isfinite(c).all() else None
    T_grid, size = plan.T_task_grid, plan.grid_size
    grid_ok = (
        isinstance(T_grid, np.ndarray)
        and T_grid.shape == (4, 4)
        and np.isfinite(T_grid).all()
        and isinstance(size, (int, float))
        and math.isfinite(size)
        and size > 0
    )
    timings = plan.timings if isinstance(plan.timings, dict) else {}
    timings = {str(k): float(v) for k, v in timings.items() if isinstance(v, (int, float)) and math.isfinite(v)}
    return replace(
        plan,
        grasps=kept,
        rejections=rejections,
        timings=timings,
        completed=completed,
        T_task_grid=T_grid if grid_ok else None,
        grid_size=float(size) if grid_ok and size is not None else None,
    )


def _one_line(e: BaseException, limit: int = 200) -> str:
    text = " ".join(str(e).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def hand_mismatch(planner: Planner, hand: GripperGeometry) -> str | None:
    """What to tell the operator when the planner's weights were trained for another hand than the cell's
    (None when they match, or the planner has no weights): the plans still pass the width gate above."""
    trained = planner.trained_hand()
    if trained is None or trained == base_model(hand):
        return None
    return (
        f"trained for the {trained} hand, this cell's is {hand.name}: its grasps are checked against this hand "
        f"and none wider than its {hand.max_opening:.3f} m stroke is sent"
    )


def base_model(hand: GripperGeometry) -> str:
    """The model a geometry was made from ("robotiq-2f-85 (custom)" -> "robotiq-2f-85")."""
    return hand.name.split(" (", 1)[0]
