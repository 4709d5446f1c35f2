"""`targo datagen`: TARGO-Synthetic-style training data from the simulated cell, in the TARGO layout."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Annotated

import typer

from targo.choices import complete
from targo.core.cluster import check_address
from targo.core.gripper import GRIPPER_MODELS
from targo.models.learning.datagen import DatagenConfig, generate
from targo.progress import tracked

_Out = Annotated[Path, typer.Option(help="Dataset root to write (resumes if it holds a run with the same settings).")]
_Scenes = Annotated[int, typer.Option(min=1, help="Number of scenes.")]
_Seed = Annotated[int, typer.Option(min=0, help="Seed: scene k uses (seed, k).")]
_Workers = Annotated[int, typer.Option(min=0, help="Worker processes (0: the CPU count).")]
_Candidates = Annotated[int, typer.Option(min=1, help="Grasp candidates per target (6 yaws each).")]
_AntipodalCandidates = Annotated[
    int,
    typer.Option(
        min=0,
        help="Per target, the antipodal planner's best grasps on the cluttered view, labelled by "
        "executing them too (rotation labels).",
    ),
]
_RobustDepth = Annotated[
    float,
    typer.Option(min=0.0, max=0.03, help="A success must also hold with the TCP this much shallower (m; 0: off)."),
]
_Screen = Annotated[
    bool,
    typer.Option(
        help="Reject candidates the simulation would certainly fail (hand in collision, nothing between the "
        "fingers) before simulating them. Folders from before this option: --no-screen."
    ),
]
_SolverIterations = Annotated[
    int,
    typer.Option(
        min=5, max=500, help="Constraint-solver iterations while labelling (folders from before this option: 150)."
    ),
]
_EarlyEnd = Annotated[
    bool,
    typer.Option(
        help="End each grasp's simulation once its outcome is decided (folders from before this option: "
        "--no-early-end)."
    ),
]
# The labelled grasp's motion; "before:" is what folders from before these options were labelled with.
_StillSpeed = Annotated[
    float,
    typer.Option(
        min=1e-4, max=0.05, help="With early end, a close ends once the fingers are slower (m/s; before: 0.001)."
    ),
]
_SettleSteps = Annotated[int, typer.Option(min=1, max=50, help="Physics steps after each move (before: 10).")]
_CloseSpeed = Annotated[float, typer.Option(min=0.01, max=0.5, help="Each finger's closing speed (m/s; before: 0.1).")]
_LiftStep = Annotated[
    float, typer.Option(min=5e-4, max=0.01, help="Metres per physics step on the lift (before: 0.002).")
]
_ShakeStep = Annotated[
    float, typer.Option(min=5e-4, max=0.02, help="Metres per physics step in the shake (before: 0.004).")
]
_ArmInWorld = Annotated[
    bool,
    typer.Option(
        "--arm-in-world",
        help="Keep the idle arm in the labelling world (folders from before this option were labelled so).",
    ),
]
_Gripper = Annotated[
    str,
    typer.Option(
        autocompletion=complete(GRIPPER_MODELS),
        help="The hand the grasps are labelled with (its geometry: docs/real-cell.md).",
    ),
]
_Ray = Annotated[
    str | None,
    typer.Option(
        help="Run the scenes as Ray tasks: 'auto' starts a local instance of --workers CPUs; an address "
        "(HOST:PORT) joins a running cluster, whose nodes must all see --out."
    ),
]


def datagen(
    out: _Out,
    scenes: _Scenes = 10,
    seed: _Seed = 0,
    workers: _Workers = 0,
    candidates: _Candidates = 40,
    antipodal_candidates: _AntipodalCandidates = 0,
    robust_depth: _RobustDepth = 0.0,
    screen: _Screen = True,
    solver_iterations: _SolverIterations = DatagenConfig.solver_iterations,
    early_end: _EarlyEnd = True,
    still_speed: _StillSpeed = DatagenConfig.still_speed,
    settle_steps: _SettleSteps = DatagenConfig.settle_steps,
    close_speed: _CloseSpeed = DatagenConfig.close_speed,
    lift_step: _LiftStep = DatagenConfig.lift_step,
    shake_step: _ShakeStep = DatagenConfig.shake_step,
    arm_in_world: _ArmInWorld = False,
    gripper: _Gripper = DatagenConfig.gripper,
    ray: _Ray = None,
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
                early_end=early_end,
                still_speed=still_speed,
                settle_steps=settle_steps,
                close_speed=close_speed,
                lift_step=lift_step,
                shake_step=shake_step,
                arm_in_world=arm_in_world,
                gripper=gripper,
            ),
            progress=lambda done, total: update(done, total),
            ray=ray,
        )
    print(json.dumps({"out": str(out), **summary}, indent=2))
