"""`targo datagen`: TARGO-Synthetic-style training data from the simulated cell, in the TARGO layout."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Annotated

import typer

from targo.models.datagen import DatagenConfig, generate
from targo.progress import tracked


def datagen(
    out: Annotated[Path, typer.Option(help="Dataset root to write (resumes if it holds a run with the same settings).")],
    scenes: Annotated[int, typer.Option(min=1, help="Number of scenes.")] = 10,
    seed: Annotated[int, typer.Option(help="Seed: scene k uses (seed, k).")] = 0,
    workers: Annotated[int, typer.Option(min=0, help="Worker processes (0: the CPU count).")] = 0,
    candidates: Annotated[int, typer.Option(min=1, help="Grasp candidates per target (6 yaws each).")] = 40,
    antipodal_candidates: Annotated[int, typer.Option(
        min=0, help="Per target, the antipodal planner's best grasps on the cluttered view, labelled by "
        "executing them too (rotation labels).")] = 0,
    robust_depth: Annotated[float, typer.Option(
        min=0.0, max=0.03, help="A success must also hold with the TCP this much shallower (m; 0: off).")] = 0.0,
) -> None:
    """Packed scenes of training objects; per target its single scene, OL, grasps labelled by executing them
    (single scene first, then the successes in clutter), and the shape-completion pair. Ctrl-C keeps every
    finished scene; the same command resumes."""

    workers = workers or os.cpu_count() or 1
    with tracked("scenes", scenes) as update:
        summary = generate(out, scenes, seed, workers, DatagenConfig(candidates=candidates,
                           antipodal_candidates=antipodal_candidates, robust_depth=robust_depth),
                           progress=lambda done, total: update(done, total))
    print(json.dumps({"out": str(out), **summary}, indent=2))
