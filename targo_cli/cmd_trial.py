"""`targo run-trial`: protocol trials on the configured cell (the simulated one by default)."""

from __future__ import annotations

import datetime as dt
import json
import shlex
import shutil
import signal
import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from targo import exit_codes
from targo.choices import complete
from targo.cmd_review import has_display, rerun_executable
from targo.core.errors import ConfigError, TargoError
from targo.core.interrupts import import_uninterrupted, request_stop
from targo.core.levels import LEVELS, level_range
from targo.core.options import parse_options
from targo.core.storage import check_writable
from targo.drivers.cell import Cell
from targo.drivers.sim.objects import catalog
from targo.models.perception.registry import SEGMENTERS, make_segmenter
from targo.models.perception.sam import CHECKPOINTS as SAM_MODELS
from targo.models.perception.segmentation import Segmenter
from targo.models.planning.interface import Planner
from targo.models.planning.registry import (
    DEFAULT_PLANNER,
    PLANNERS,
    default_planner,
    describe,
    make_planner,
    planner_class,
)
from targo.models.planning.validation import hand_mismatch
from targo.protocols.cell_config import CellConfig, OperatorSection, PerceptionSection, build_cell, load_config
from targo.protocols.console import ConsoleState, console_summary, new_token
from targo.protocols.console_server import ConsoleServer
from targo.protocols.motion_checks import check_protocol_name, trial_cell_warnings
from targo.protocols.protocol import ProtocolRun, protocol_dir, run_trials
from targo.protocols.selection import SelectionViewer
from targo.protocols.sim_operator import SimOperator
from targo.protocols.terminal_operator import TerminalOperator
from targo.protocols.trial import STOPPED, Operator, TrialOptions, TrialResult
from targo.protocols.web_operator import WebOperator

# the command's options, one alias each (the signature stays a line per option)
_Level = Annotated[
    str | None,
    typer.Option(
        autocompletion=complete(LEVELS),
        help="Occlusion level: easy [0, 0.3), medium [0.3, 0.6) or hard [0.6, 0.9).",
    ),
]
_Trials = Annotated[int, typer.Option(min=1, help="Number of trials to run.")]
_Planner = Annotated[
    str | None,
    typer.Option(
        autocompletion=complete(PLANNERS),
        help="Grasp planner: targo-net, giga, vgn, edge-grasp, vn-edge-grasp or antipodal (analytic, no weights). Default: targo-net "
        "with its newest checkpoint, else antipodal.",
    ),
]
_Checkpoint = Annotated[Path | None, typer.Option(help="Weights for a learned planner (a targo checkpoint).")]
_OfficialWeights = Annotated[
    bool,
    typer.Option(
        "--official-weights",
        help="--checkpoint is an official GIGA / VGN state dict, or the folder of the authors' EdgeGraspNet / VN-EdgeGraspNet files.",
    ),
]
_Protocol = Annotated[str, typer.Option(help="Protocol name: trials go to LOGS/PROTOCOL/trials.csv.")]
_Logs = Annotated[Path, typer.Option(help="Logs directory.")]
_Cell = Annotated[Path | None, typer.Option("--cell", help="Cell config (TOML). Default: the simulated cell.")]
_Seed = Annotated[int | None, typer.Option(min=0, help="Base seed; trial k uses SEED + k (recorded per trial).")]
_WorkspaceSize = Annotated[
    float | None,
    typer.Option(
        min=0.3,
        max=1.0,
        help="Sim: the workspace's side, m (default [workspace] size, else 0.3; the paper's real cell: 0.7).",
    ),
]
_Calibration = Annotated[
    Path | None, typer.Option(help="Hand-eye calibration file (targo calibrate) to use for the camera pose.")
]
_Record = Annotated[bool, typer.Option(help="Write a rerun recording per trial.")]
_MinFreeMb = Annotated[
    float,
    typer.Option(min=0.0, help="Refuse a trial, before anything moves, when LOGS has less free space (MB)."),
]
_Segmenter = Annotated[
    str | None,
    typer.Option(
        autocompletion=complete(SEGMENTERS),
        help="Target segmenter: region-grow or sam (default: [perception] segmenter, else region-grow).",
    ),
]
_SamCheckpoint = Annotated[str | None, typer.Option(help="Local SAM checkpoint (e.g. sam_vit_b_01ec64.pth).")]
_SamModel = Annotated[
    str | None, typer.Option(autocompletion=complete(SAM_MODELS), help="SAM model size: vit_b, vit_l or vit_h.")
]
_SamDevice = Annotated[
    str | None, typer.Option(autocompletion=complete(("auto", "cpu", "cuda")), help="cpu, cuda or auto.")
]
_AcceptLevelMismatch = Annotated[
    bool,
    typer.Option(
        "--accept-level-mismatch",
        help="Real cell: record a scene whose estimated OL is outside --level (flagged) instead of asking for "
        "a rearrangement.",
    ),
]
_DryRun = Annotated[
    bool,
    typer.Option(
        "--dry-run",
        help="Capture, select, plan and record every motion, checked against the "
        "limits, but send nothing to the arm or gripper. Rows go to "
        "PROTOCOL-dry-run.",
    ),
]
_Yes = Annotated[bool, typer.Option("--yes", help="Real cell: do not ask before the first motion.")]
_Operator = Annotated[
    str | None,
    typer.Option(
        "--operator",
        autocompletion=complete(("terminal", "web")),
        help="terminal, or web: a console in a browser (prompt on the frame, see the mask and the grasp, go / "
        "stop, judge). Default: [operator] type, else terminal.",
    ),
]
_Port = Annotated[
    int | None, typer.Option(min=0, max=65535, help="The web console's port (default: [operator] port, 8765).")
]
_Bind = Annotated[
    str | None,
    typer.Option(help="The web console's interface (default 127.0.0.1); another one exposes it to that network."),
]
_Threads = Annotated[
    int,
    typer.Option(
        min=1,
        help="torch CPU threads for planning (1: a camera driver and a viewer beside the planner cost it little).",
    ),
]
_Repeat = Annotated[
    bool,
    typer.Option(
        "--repeat",
        help="Sim: run (and count) a seed again whose trial of this level and "
        "planner the protocol already judged (default: skip it).",
    ),
]
_AsJson = Annotated[
    bool,
    typer.Option(
        "--json",
        help="Print the run as JSON on stdout (its rows, the trials "
        "CSV, skipped seeds); progress and prompts go to stderr.",
    ),
]


def run_trial(
    level: _Level = None,
    trials: _Trials = 1,
    planner: _Planner = None,
    checkpoint: _Checkpoint = None,
    official_weights: _OfficialWeights = False,
    protocol: _Protocol = "default",
    logs: _Logs = Path("logs"),
    cell: _Cell = None,
    seed: _Seed = None,
    workspace_size: _WorkspaceSize = None,
    calibration: _Calibration = None,
    record: _Record = True,
    min_free_mb: _MinFreeMb = 16.0,
    segmenter: _Segmenter = None,
    sam_checkpoint: _SamCheckpoint = None,
    sam_model: _SamModel = None,
    sam_device: _SamDevice = None,
    accept_level_mismatch: _AcceptLevelMismatch = False,
    dry_run: _DryRun = False,
    yes: _Yes = False,
    operator: _Operator = None,
    port: _Port = None,
    bind: _Bind = None,
    threads: _Threads = 1,
    repeat: _Repeat = False,
    as_json: _AsJson = False,
) -> None:
    """Run protocol trials: set up a scene at the level, capture, select the target, plan, grasp, place in the
    container, judge, and append one row per trial to the protocol's trials.csv."""
    _run_trial(RunTrialConfig(**locals()))


@dataclass(frozen=True)
class RunTrialConfig:
    """run-trial's parameters as one value (typer gives them one by one)."""

    level: str | None
    trials: int
    planner: str | None
    checkpoint: Path | None
    official_weights: bool
    protocol: str
    logs: Path
    cell: Path | None
    seed: int | None
    workspace_size: float | None
    calibration: Path | None
    record: bool
    min_free_mb: float
    segmenter: str | None
    sam_checkpoint: str | None
    sam_model: str | None
    sam_device: str | None
    accept_level_mismatch: bool
    dry_run: bool
    yes: bool
    operator: str | None
    port: int | None
    bind: str | None
    threads: int
    repeat: bool
    as_json: bool

    def operator_section(self, config: CellConfig) -> OperatorSection:
        """[operator] with --operator, --port and --bind over it."""
        o = config.operator
        kind = self.operator or o.type
        if kind not in ("terminal", "web"):
            raise ConfigError(f"--operator {kind!r}: terminal or web")
        port = o.port if self.port is None else self.port
        return parse_options(OperatorSection, {"type": kind, "port": port, "bind": self.bind or o.bind}, "run-trial")

    def perception_section(self, config: CellConfig) -> PerceptionSection:
        """[perception] with --segmenter and the --sam-* options over it."""
        return config.perception.overridden(self.segmenter, self.sam_checkpoint, self.sam_model, self.sam_device)


def _run_trial(args: RunTrialConfig) -> None:
    level = _checked_names(args.level, args.planner, args.protocol, args.dry_run)
    protocol = f"{args.protocol}-dry-run" if args.dry_run else args.protocol  # rehearsals never mix with judged trials
    args = replace(args, level=level, protocol=protocol)
    directory = protocol_dir(args.logs, protocol)
    check_writable(directory, keep=False)  # made when the first trial is written
    config = load_config(args.cell)  # a bad config is refused before seconds of native libraries load
    console = Console(stderr=args.as_json)
    web = _console(args.operator_section(config), console)
    try:
        planner, planner_obj, fallback = _planner(args.planner, args.checkpoint, args.official_weights, args.threads)
        the_cell = build_cell(
            config,
            seed=args.seed or 0,
            calibration=args.calibration,
            dry_run=args.dry_run,
            workspace_size=args.workspace_size,
        )
    except BaseException:
        if web is not None:
            web.stop()
        raise
    _say_planner(console, planner, planner_obj, the_cell, fallback)
    viewer = None
    try:
        for warning in trial_cell_warnings(the_cell, config.cell.max_calibration_age_days):  # raises if it may not move
            console.print(f"[yellow]warning:[/] {warning}", soft_wrap=True)
        perception = args.perception_section(config)
        segmenter_obj = make_segmenter(perception.segmenter, **perception.segmenter_options())
        refresh = None
        if web is not None:
            person, refresh = _web_operator(web, the_cell, config, console, args, planner)
        elif the_cell.sim is None:
            viewer = _live_viewer(directory)
            person = _terminal_operator(the_cell, console, viewer, args, directory / "prompts")
        else:
            person = SimOperator(catalog(config.sim.objects))
        opts = TrialOptions(
            level=level,
            planner=planner,
            record=args.record,
            min_free_mb=args.min_free_mb,
            motion=config.motion,
            perception=perception,
        )
        results, skipped = _run(the_cell, person, planner_obj, segmenter_obj, opts, console, args, refresh)
    finally:
        the_cell.disconnect()
        if viewer is not None:
            viewer.close(keep=True)  # the prompts of every trial, for review
        if web is not None:
            web.stop()
    _report(results, skipped, console, args, planner)


def _checked_names(level: str | None, planner: str | None, protocol: str, dry_run: bool) -> str | None:
    """An unknown level, planner or protocol name refused before anything loads; Ctrl-C and SIGTERM set to
    stop the arm (even if a library swallows the interrupt). The level, lower-cased."""
    if level is not None:
        level_range(level)
        level = level.lower()
    if planner is not None:
        planner_class(planner)
    check_protocol_name(protocol, dry_run)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, request_stop)
    return level


def _say_planner(console: Console, planner: str, planner_obj: Planner, cell: Cell, fallback: str | None) -> None:
    """The planner line (and whether its weights were trained for another hand than the cell's)."""
    mismatch = hand_mismatch(planner_obj, cell.gripper.geometry)
    console.print(
        f"planner: {describe(planner, planner_obj)}" + (f" - {mismatch}" if mismatch else ""),
        soft_wrap=True,
        highlight=False,
    )
    if fallback:
        console.print(f"[yellow]warning:[/] {fallback}", soft_wrap=True)


def _live_viewer(directory: Path) -> SelectionViewer | None:
    """The rerun viewer that shows a real cell's frames while prompting, where there is a display."""
    if not has_display():
        return None
    return SelectionViewer(directory / "prompts" / f"{dt.datetime.now():%Y%m%d-%H%M%S}.rrd", live=True)


def _planner(
    name: str | None, checkpoint: Path | None, official_weights: bool, threads: int
) -> tuple[str, Planner, str | None]:
    """The planner to run (the default one when nothing is named), with the native libraries loaded whole
    first: an interrupt while one initialises waits until it has."""
    import_uninterrupted(*(() if name == "antipodal" else ("torch",)), "open3d", "rerun")
    if name != "antipodal":
        import torch

        torch.set_num_threads(threads)
    if name is None and checkpoint is None and not official_weights:
        planner, default_name, fallback = default_planner()
        return default_name, planner, fallback
    name = name or DEFAULT_PLANNER
    return name, make_planner(name, checkpoint, official_weights), None


def _terminal_operator(
    cell: Cell, console: Console, viewer: SelectionViewer | None, args: RunTrialConfig, frames_dir: Path
) -> TerminalOperator:
    """The person at a real cell, asked to confirm before the arm's first motion unless --yes. A dry run
    asks the same question at the same point and answers it itself (nothing moves), so a rehearsed script of
    answers stays in step with the real run."""
    operator = TerminalOperator(
        viewer=viewer,
        accept_level_mismatch=args.accept_level_mismatch,
        say=lambda text: console.print(text, highlight=False, soft_wrap=True),
        frames_dir=None if viewer is not None else frames_dir,
    )
    _confirm_motion(cell, console, args, operator.ask)
    return operator


def _web_operator(
    web: ConsoleServer, cell: Cell, config: CellConfig, console: Console, args: RunTrialConfig, planner: str
):
    """(the console's operator, what refreshes its protocol figures after each trial). A real cell's motion
    question is still asked on the terminal; in the sim the simulator sets the scene and judges."""
    objects = catalog(config.sim.objects)
    sim = SimOperator(objects) if cell.sim is not None else None
    person = WebOperator(web.state, sorted(objects), sim)
    if sim is None:
        _confirm_motion(cell, console, args, TerminalOperator().ask)
    logs, protocol = args.logs, args.protocol

    def refresh() -> None:
        tracker = ProtocolRun(logs, protocol).tracker()
        rows = tracker.rows() if tracker.path.exists() else []
        web.state.summary = console_summary(rows, planner, protocol_dir(logs, protocol))

    refresh()
    return person, refresh


def _confirm_motion(cell: Cell, console: Console, args: RunTrialConfig, ask) -> None:
    """The question a real cell asks on the terminal before its first motion (a dry run answers it itself)."""
    question = f"The arm will move: {cell.limits.describe()}. Type yes to start {args.trials} trial(s): "
    if args.dry_run:
        console.print(question + "yes (answered by the dry run: nothing is sent to the arm)", highlight=False)
    elif not args.yes:
        answer = ask(question)
        if answer.lower() not in ("y", "yes"):
            raise TargoError("motion not confirmed: nothing moved")


def _console(o: OperatorSection, console: Console) -> ConsoleServer | None:
    """The web console started, its URL (with the token) on the run's first line; None for the terminal."""
    if o.type == "terminal":
        return None
    server = ConsoleServer(ConsoleState(), new_token(), o.bind, o.port, rerun=rerun_executable())
    url = server.start()
    console.print(f"operator console: {url}", soft_wrap=True, highlight=False)
    return server


def _run(
    cell: Cell,
    operator: Operator,
    planner: Planner,
    segmenter: Segmenter,
    opts: TrialOptions,
    console: Console,
    args: RunTrialConfig,
    refresh=None,
) -> tuple[list[TrialResult], list[int]]:
    """The trials with a progress bar in the sim and a line per trial; (results, seeds skipped). `refresh`
    is called after each trial (the web console's protocol figures)."""
    results: list[TrialResult] = []
    skipped: list[int] = []
    columns = (TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=console, transient=True, disable=cell.sim is None) as progress:
        task = progress.add_task(f"{opts.level or 'any'} trials", total=args.trials)

        def skip(s: int) -> None:
            skipped.append(s)
            progress.advance(task)

        for r in run_trials(
            cell,
            operator,
            planner,
            segmenter,
            opts,
            logs=args.logs,
            protocol=args.protocol,
            trials=args.trials,
            seed=args.seed,
            repeat=args.repeat,
            on_skip=skip,
        ):
            row = r.row
            ol = row.occlusion_level
            style = {"success": "green", "failure": "yellow", "aborted": "red", "dry-run": "cyan"}[row.outcome]
            why = f" ({row.failure_reason})" if row.failure_reason else ""
            progress.console.print(
                f"{row.trial_id}  target {row.target:<14} OL {ol:.3f}  [{style}]{row.outcome}[/]{why}"
                if ol is not None
                else f"{row.trial_id}  [{style}]{row.outcome}[/]{why}"
            )
            results.append(r)
            progress.advance(task)
            if refresh is not None:
                refresh()
    return results, skipped


def _report(
    results: list[TrialResult], skipped: list[int], console: Console, args: RunTrialConfig, planner: str
) -> None:
    """What the run did, where its rows and recordings are; exit 3 when a trial aborted (other than by the
    operator's stop) or lost its recording."""
    logs, protocol, as_json, dry_run, level = args.logs, args.protocol, args.as_json, args.dry_run, args.level
    run = ProtocolRun(logs, protocol)
    ok = sum(r.row.outcome == "success" for r in results)
    if as_json:
        doc = {
            "protocol": protocol,
            "trials_csv": str(run.tracker().path),
            "succeeded": ok,
            "trials": len(results),
            "skipped_seeds": skipped,
            "dry_run": dry_run,
            "rows": [r.row.to_dict() for r in results],
        }
        print(json.dumps(doc, indent=2, default=str))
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
    if recorded and not as_json:
        _how_to_review(console, run, recorded[-1], logs, protocol)
    missing = [r.row for r in results if r.row.recording.startswith("missing")]
    if missing:
        ids = ", ".join(r.trial_id for r in missing[:4]) + (", ..." if len(missing) > 4 else "")
        console.print(
            f"[yellow]warning:[/] {len(missing)} trial(s) have no recording ({ids}; {missing[0].recording}); "
            "their rows say so",
            soft_wrap=True,
        )
    # an operator's stop is a decision, not a fault: it alone does not fail the run
    faults = [r for r in results if r.row.outcome == "aborted" and r.row.failure_reason != STOPPED]
    if faults or missing:
        raise typer.Exit(code=exit_codes.DEVICE)


def _how_to_review(console: Console, run: ProtocolRun, last: TrialResult, logs: Path, protocol: str) -> None:
    exe = "targo" if shutil.which("targo") else str(Path(sys.executable).with_name("targo"))
    console.print(f"Recordings: {run.recordings()}/")
    q = shlex.quote  # a path with spaces still pastes as one argument
    console.print(
        f"Open one with:  {q(exe)} review {last.row.trial_id} --protocol {q(protocol)}"
        f"{'' if logs == Path('logs') else f' --logs {q(str(logs))}'}",
        soft_wrap=True,
        highlight=False,
        markup=False,
    )
    console.print(
        f"           or:  {q(rerun_executable())} {q(str(last.recording))}",
        soft_wrap=True,
        highlight=False,
        markup=False,
    )
