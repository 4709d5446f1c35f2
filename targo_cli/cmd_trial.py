"""`targo run-trial`: protocol trials on the configured cell (the simulated one by default)."""

from __future__ import annotations

import datetime as dt
import json
import shlex
import shutil
import signal
import sys
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from targo import exit_codes
from targo.choices import complete
from targo.cmd_review import has_display, rerun_executable
from targo.core.errors import ConfigError, TargoError
from targo.core.interrupts import import_uninterrupted, request_stop
from targo.core.levels import LEVELS, level_range
from targo.core.storage import check_writable
from targo.drivers.sim.objects import catalog
from targo.models.planners import DEFAULT_PLANNER, PLANNERS, default_planner, describe, make_planner, planner_class
from targo.models.sam import CHECKPOINTS as SAM_MODELS
from targo.models.segmenters import SEGMENTERS, make_segmenter
from targo.protocols.cell_config import build_cell, load_config
from targo.protocols.motion_checks import ready_to_move
from targo.protocols.protocol import ProtocolRun, protocol_dir, run_trials
from targo.protocols.selection import SelectionViewer
from targo.protocols.terminal_operator import TerminalOperator
from targo.protocols.trial import SimOperator, TrialOptions


def run_trial(
    level: Annotated[
        Optional[str],
        typer.Option(
            autocompletion=complete(LEVELS),
            help="Occlusion level: easy [0, 0.3), medium [0.3, 0.6) or hard [0.6, 0.9).",
        ),
    ] = None,
    trials: Annotated[int, typer.Option(min=1, help="Number of trials to run.")] = 1,
    planner: Annotated[
        Optional[str],
        typer.Option(
            autocompletion=complete(PLANNERS),
            help="Grasp planner: targo-net, giga, vgn or antipodal (analytic, no weights). Default: targo-net "
            "with its newest checkpoint, else antipodal.",
        ),
    ] = None,
    checkpoint: Annotated[
        Optional[Path], typer.Option(help="Weights for a learned planner (a targo checkpoint).")
    ] = None,
    official_weights: Annotated[
        bool, typer.Option("--official-weights", help="--checkpoint is an official GIGA / VGN state dict.")
    ] = False,
    protocol: Annotated[str, typer.Option(help="Protocol name: trials go to LOGS/PROTOCOL/trials.csv.")] = "default",
    logs: Annotated[Path, typer.Option(help="Logs directory.")] = Path("logs"),
    cell: Annotated[
        Optional[Path], typer.Option("--cell", help="Cell config (TOML). Default: the simulated cell.")
    ] = None,
    seed: Annotated[
        Optional[int], typer.Option(min=0, help="Base seed; trial k uses SEED + k (recorded per trial).")
    ] = None,
    workspace_size: Annotated[
        Optional[float],
        typer.Option(
            min=0.3,
            max=1.0,
            help="Sim: the workspace's side, m (default [workspace] size, else 0.3; the paper's real cell: 0.7).",
        ),
    ] = None,
    calibration: Annotated[
        Optional[Path], typer.Option(help="Hand-eye calibration file (targo calibrate) to use for the camera pose.")
    ] = None,
    record: Annotated[bool, typer.Option(help="Write a rerun recording per trial.")] = True,
    min_free_mb: Annotated[
        float,
        typer.Option(min=0.0, help="Refuse a trial, before anything moves, when LOGS has less free space (MB)."),
    ] = 16.0,
    segmenter: Annotated[
        Optional[str],
        typer.Option(
            autocompletion=complete(SEGMENTERS),
            help="Target segmenter: region-grow or sam (default: [perception] segmenter, else region-grow).",
        ),
    ] = None,
    sam_checkpoint: Annotated[
        Optional[str], typer.Option(help="Local SAM checkpoint (e.g. sam_vit_b_01ec64.pth).")
    ] = None,
    sam_model: Annotated[
        Optional[str], typer.Option(autocompletion=complete(SAM_MODELS), help="SAM model size: vit_b, vit_l or vit_h.")
    ] = None,
    sam_device: Annotated[
        Optional[str], typer.Option(autocompletion=complete(("auto", "cpu", "cuda")), help="cpu, cuda or auto.")
    ] = None,
    accept_level_mismatch: Annotated[
        bool,
        typer.Option(
            "--accept-level-mismatch",
            help="Real cell: record a scene whose estimated OL is outside --level (flagged) instead of asking for "
            "a rearrangement.",
        ),
    ] = False,
    dry_run: Annotated[
        bool,
        typer.Option(
            "--dry-run",
            help="Capture, select, plan and record every motion, checked against the "
            "limits, but send nothing to the arm or gripper. Rows go to "
            "PROTOCOL-dry-run.",
        ),
    ] = False,
    yes: Annotated[bool, typer.Option("--yes", help="Real cell: do not ask before the first motion.")] = False,
    threads: Annotated[
        int,
        typer.Option(
            min=1,
            help="torch CPU threads for planning (1: a camera driver and a viewer beside the planner cost it little).",
        ),
    ] = 1,
    repeat: Annotated[
        bool,
        typer.Option(
            "--repeat",
            help="Sim: run (and count) a seed again whose trial of this level and "
            "planner the protocol already judged (default: skip it).",
        ),
    ] = False,
    as_json: Annotated[
        bool,
        typer.Option(
            "--json",
            help="Print the run as JSON on stdout (its rows, the trials "
            "CSV, skipped seeds); progress and prompts go to stderr.",
        ),
    ] = False,
) -> None:
    """Run protocol trials: set up a scene at the level, capture, select the target, plan, grasp, place in the
    container, judge, and append one row per trial to the protocol's trials.csv."""

    if level is not None:
        level_range(level)
        level = level.lower()
    if planner is not None:
        planner_class(planner)  # an unknown name is refused before the heavy libraries load
    if protocol.endswith("-dry-run") and not dry_run:
        raise ConfigError(
            f"protocol names ending in -dry-run hold the rehearsals of --dry-run; {protocol!r} would mix judged "
            f"trials into them (use --protocol {protocol[: -len('-dry-run')]!r} --dry-run, or another name)"
        )
    for sig in (signal.SIGINT, signal.SIGTERM):  # both stop the arm, even if a library swallows the interrupt
        signal.signal(sig, request_stop)
    # the native libraries load now, whole: an interrupt while one initialises waits until it has
    import_uninterrupted(*(() if planner == "antipodal" else ("torch",)), "open3d", "rerun")
    if planner != "antipodal":
        import torch

        torch.set_num_threads(threads)
    fallback = None
    if planner is None and checkpoint is None and not official_weights:
        planner_obj, planner, fallback = default_planner()
    else:
        planner = planner or DEFAULT_PLANNER
        planner_obj = make_planner(planner, checkpoint, official_weights)
    protocol = f"{protocol}-dry-run" if dry_run else protocol  # rehearsals never mix with judged trials
    directory = protocol_dir(logs, protocol)
    check_writable(directory, keep=False)  # made when the first trial is written
    config = load_config(cell)
    objects = catalog(config.objects_dir)
    console = Console(stderr=as_json)
    console.print(f"planner: {describe(planner, planner_obj)}", soft_wrap=True, highlight=False)
    if fallback:
        console.print(f"[yellow]warning:[/] {fallback}", soft_wrap=True)

    the_cell = build_cell(
        config, seed=seed or 0, calibration=calibration, dry_run=dry_run, workspace_size=workspace_size
    )
    viewer = None
    try:
        if the_cell.camera.mount != "fixed":
            raise ConfigError(
                "trials use the fixed side-view camera; a wrist camera is for `targo calibrate --mode eye-in-hand`"
            )
        if the_cell.calibration and the_cell.calibration.mode != "eye-to-hand":
            raise ConfigError(
                f"{the_cell.calibration_path} is an {the_cell.calibration.mode} calibration; "
                "the trial camera is fixed (eye-to-hand)"
            )
        if the_cell.sim is not None:
            SimOperator.check_cell(the_cell)
        for warning in ready_to_move(the_cell, config.max_calibration_age_days):  # raises if a real cell may not move
            console.print(f"[yellow]warning:[/] {warning}", soft_wrap=True)
        seg_name, seg_options = config.segmenter_options(segmenter, sam_checkpoint, sam_model, sam_device)
        segmenter_obj = make_segmenter(seg_name, **seg_options)
        if the_cell.sim is None:
            if has_display():
                viewer = SelectionViewer(directory / "prompts" / f"{dt.datetime.now():%Y%m%d-%H%M%S}.rrd", live=True)
            operator = TerminalOperator(
                viewer=viewer,
                accept_level_mismatch=accept_level_mismatch,
                say=lambda text: console.print(text, highlight=False, soft_wrap=True),
            )
            if not dry_run and not yes:
                answer = operator.ask(
                    f"The arm will move: {the_cell.limits.describe()}. Type yes to start {trials} trial(s): "
                )
                if answer.lower() not in ("y", "yes"):
                    raise TargoError("motion not confirmed: nothing moved")
        else:
            operator = SimOperator(objects)
        opts = TrialOptions(
            level=level,
            planner=planner,
            record=record,
            segmenter=seg_name,
            dry_run=dry_run,
            frames=config.frames,
            min_free_mb=min_free_mb,
            drop_isolated=config.drop_isolated,
        )
        results = []
        skipped: list[int] = []
        with Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            console=console,
            transient=True,
            disable=the_cell.sim is None,
        ) as progress:
            task = progress.add_task(f"{level or 'any'} trials", total=trials)

            def skip(s: int) -> None:
                skipped.append(s)
                progress.advance(task)

            for r in run_trials(
                the_cell,
                operator,
                planner_obj,
                segmenter_obj,
                opts,
                logs=logs,
                protocol=protocol,
                trials=trials,
                seed=seed,
                repeat=repeat,
                on_skip=skip,
            ):
                row = r.row
                ol = row["occlusion_level"]
                style = {"success": "green", "failure": "yellow", "aborted": "red", "dry-run": "cyan"}[row["outcome"]]
                why = f" ({row['failure_reason']})" if row["failure_reason"] else ""
                progress.console.print(
                    f"{row['trial_id']}  target {row['target']:<14} OL {ol:.3f}  [{style}]{row['outcome']}[/]{why}"
                    if ol != ""
                    else f"{row['trial_id']}  [{style}]{row['outcome']}[/]{why}"
                )
                results.append(r)
                progress.advance(task)
    finally:
        the_cell.disconnect()
        if viewer is not None:
            viewer.close(keep=True)  # the prompts of every trial, for review
    run = ProtocolRun(logs, protocol)
    ok = sum(r.row["outcome"] == "success" for r in results)
    if as_json:
        print(
            json.dumps(
                {
                    "protocol": protocol,
                    "trials_csv": str(run.tracker().path),
                    "succeeded": ok,
                    "trials": len(results),
                    "skipped_seeds": skipped,
                    "dry_run": dry_run,
                    "rows": [r.row for r in results],
                },
                indent=2,
                default=str,
            )
        )
    elif dry_run:
        console.print(
            f"\ndry run: {len(results)} trial(s) planned and recorded, nothing moved. Trials: {run.tracker().path}"
        )
    else:
        console.print(f"\n{ok}/{len(results)} succeeded. Trials: {run.tracker().path}")
    if skipped and not as_json:
        seeds = ", ".join(map(str, skipped[:8])) + (", ..." if len(skipped) > 8 else "")
        console.print(
            f"skipped {len(skipped)} trial(s), seeds {seeds}: protocol {protocol!r} has already judged "
            f"them ({level or 'any'} level, planner {planner}); --repeat runs them again",
            soft_wrap=True,
        )
    recorded = [r for r in results if r.recording]
    recs = [r.recording for r in recorded]
    if recs and not as_json:
        exe = "targo" if shutil.which("targo") else str(Path(sys.executable).with_name("targo"))
        console.print(f"Recordings: {run.recordings()}/")
        q = shlex.quote  # a path with spaces still pastes as one argument
        console.print(
            f"Open one with:  {q(exe)} review {recorded[-1].row['trial_id']} --protocol {q(protocol)}"
            f"{'' if logs == Path('logs') else f' --logs {q(str(logs))}'}",
            soft_wrap=True,
            highlight=False,
            markup=False,
        )
        console.print(
            f"           or:  {q(rerun_executable())} {q(str(recs[-1]))}", soft_wrap=True, highlight=False, markup=False
        )
    missing = [r.row for r in results if str(r.row["recording"]).startswith("missing")]
    if missing:
        ids = ", ".join(r["trial_id"] for r in missing[:4]) + (", ..." if len(missing) > 4 else "")
        console.print(
            f"[yellow]warning:[/] {len(missing)} trial(s) have no recording ({ids}; {missing[0]['recording']}); "
            "their rows say so",
            soft_wrap=True,
        )
    if any(r.row["outcome"] == "aborted" for r in results) or missing:
        raise typer.Exit(code=exit_codes.DEVICE)
