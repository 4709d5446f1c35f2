"""`targo datagen`: TARGO-Synthetic-style training data from the simulated cell, in the TARGO layout."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Annotated, Optional

import typer

from targo.core.cluster import check_address
from targo.models.learning.datagen import DatagenConfig, generate
from targo.progress import tracked


def datagen(
    out: Annotated[
        Path, typer.Option(help="Dataset root to write (resumes if it holds a run with the same settings).")
    ],
    scenes: Annotated[int, typer.Option(min=1, help="Number of scenes.")] = 10,
    seed: Annotated[int, typer.Option(min=0, help="Seed: scene k uses (seed, k).")] = 0,
    workers: Annotated[int, typer.Option(min=0, help="Worker processes (0: the CPU count).")] = 0,
    candidates: Annotated[int, typer.Option(min=1, help="Grasp candidates per target (6 yaws each).")] = 40,
    antipodal_candidates: Annotated[
        int,
        typer.Option(
            min=0,
            help="Per target, the antipodal planner's best grasps on the cluttered view, labelled by "
            "executing them too (rotation labels).",
        ),
    ] = 0,
    robust_depth: Annotated[
        float,
        typer.Option(min=0.0, max=0.03, help="A success must also hold with the TCP this much shallower (m; 0: off)."),
    ] = 0.0,
    screen: Annotated[
        bool,
        typer.Option(
            help="Reject candidates the simulation would certainly fail (hand in collision, nothing between the "
            "fingers) before simulating them. Folders from before this option: --no-screen."
        ),
    ] = True,
    solver_iterations: Annotated[
        int,
        typer.Option(
            min=10, max=500, help="Constraint-solver iterations while labelling (folders from before this option: 150)."
        ),
    ] = 50,
    ray: Annotated[
        Optional[str],
        typer.Option(
            help="Run the scenes as Ray tasks: 'auto' starts a local instance of --workers CPUs; an address "
            "(HOST:PORT) joins a running cluster, whose nodes must all see --out."
        ),
    ] = None,
) -> None:
    """Packed scenes of training objects; per target its single scene, OL, grasps labelled by executing them
    (single scene first, then the successes in clutter), and the shape-completion pair. Ctrl-C keeps every
    finished scene; the same command resumes."""

    workers = workers or os.cpu_count() or 1
    if ray:
        check_address(ray)  # before anything is written or loaded
    with tracked("scenes", scenes) as update:
        summary = generate(
            out,
            scenes,
            seed,
            workers,
            DatagenConfig(
                candidates=candidates,
                antipodal_candidates=antipodal_candidates,
                robust_depth=robust_depth,
                screen=screen,
                solver_iterations=solver_iterations,
            ),
            progress=lambda done, total: update(done, total),
            ray=ray,
        )
    print(json.dumps({"out": str(out), **summary}, indent=2))
