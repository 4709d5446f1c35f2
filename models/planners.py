"""Planners by name for `--planner`: the same Observation in, ranked grasps (task frame) out."""

from __future__ import annotations

from targo.errors import UnknownNameError

# name -> (module:attr, needs a trained checkpoint)
PLANNERS = {
    "antipodal": ("targo.models.antipodal:AntipodalPlanner", False),
}
LEARNED = ("targo-net", "giga", "vgn")  # come with the models issue; named here so the error says so


def planner_names() -> list[str]:
    return sorted(PLANNERS)


def make_planner(name: str):
    import importlib

    if name not in PLANNERS:
        if name in LEARNED:
            raise UnknownNameError("planner", name, planner_names() + [f"({n}: needs the models, not built yet)" for n in LEARNED])
        raise UnknownNameError("planner", name, planner_names())
    module, _, attr = PLANNERS[name][0].partition(":")
    return getattr(importlib.import_module(module), attr)()
