"""`targo calibrate`: hand-eye calibration of the camera with a ChArUco board; `targo calibrate board`."""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from targo import exit_codes
from targo.calibration.board import BoardSpec
from targo.calibration.calibrate import calibrate_cell, check_calibration, solve_from_samples
from targo.calibration.files import load_samples, read_calibration, save_samples, write_calibration, write_check
from targo.choices import complete
from targo.core.errors import ConfigError, StorageError, TargoError
from targo.core.storage import check_output_file, check_output_folder
from targo.progress import tracked
from targo.protocols.cell_config import build_cell, load_config

app = typer.Typer(
    rich_markup_mode=None,
    help="Hand-eye calibration of the camera (ChArUco board, every OpenCV method, best kept).",
    invoke_without_command=True,
)

DictOpt = Annotated[str, typer.Option(help="ArUco dictionary, e.g. DICT_4X4_50.")]
SquaresOpt = Annotated[str, typer.Option(help="Squares across x down, e.g. 5x7.")]
SquareOpt = Annotated[float, typer.Option(help="Square side, metres.")]
MarkerOpt = Annotated[float, typer.Option(help="Marker side, metres.")]


def _spec(dictionary: str, squares: str, square: float, marker: float):
    try:
        sx, sy = (int(v) for v in squares.lower().split("x"))
    except ValueError:
        raise ConfigError(f"--squares must look like 5x7, got {squares!r}") from None
    spec = BoardSpec(dictionary, sx, sy, square, marker)
    spec.check()
    return spec


# the command's options, one alias each (the signature stays a line per option)
_Mode = Annotated[
    str,
    typer.Option(
        autocompletion=complete(("eye-to-hand", "eye-in-hand")),
        help="eye-to-hand (fixed camera, board in the gripper) or eye-in-hand.",
    ),
]
_Poses = Annotated[int, typer.Option(min=3, help="Calibration poses to visit.")]
_Out = Annotated[Path | None, typer.Option(help="Calibration file to write (default: logs/calibration/<cell>.json).")]
_SamplesDir = Annotated[Path | None, typer.Option(help="Where to keep the raw samples (default: beside --out).")]
_FromSamples = Annotated[Path | None, typer.Option(help="Re-solve offline from a samples folder.")]
_Check = Annotated[Path | None, typer.Option(help="Re-verify this calibration file against fresh board views.")]
_Cell = Annotated[Path | None, typer.Option("--cell", help="Cell config (TOML). Default: the simulated cell.")]
_Seed = Annotated[int, typer.Option(min=0, help="Seed for the pose generator and the sim.")]
_Yes = Annotated[bool, typer.Option("--yes", help="On a real cell: do not ask before the arm moves.")]
_Dictionary = DictOpt
_Squares = SquaresOpt


_CellSquare = Annotated[
    float | None, typer.Option(help="Square side, metres (default: [calibration] board_square, else 0.030).")
]
_CellMarker = Annotated[
    float | None, typer.Option(help="Marker side, metres (default: [calibration] board_marker, else 0.022).")
]


@app.callback()
def calibrate(
    ctx: typer.Context,
    mode: _Mode = "eye-to-hand",
    poses: _Poses = 20,
    out: _Out = None,
    samples_dir: _SamplesDir = None,
    from_samples: _FromSamples = None,
    check: _Check = None,
    cell: _Cell = None,
    seed: _Seed = 0,
    yes: _Yes = False,
    dictionary: _Dictionary = "DICT_4X4_50",
    squares: _Squares = "5x7",
    square: _CellSquare = None,
    marker: _CellMarker = None,
) -> None:
    """Calibrate the camera to the arm: move the board through poses with rotation diversity, detect it, solve
    with Tsai, Park, Horaud, Andreff, Daniilidis, Shah and Li, keep the most consistent, write the file."""
    if ctx.invoked_subcommand is not None:
        return

    console = Console()
    confirm = _confirm(yes)
    if out is not None:
        check_output_file(out, "--out")  # before the board moves through its poses, not after
    if samples_dir is not None:
        check_output_folder(samples_dir, "--samples-dir")
    if check is not None:
        _check(check, cell, seed, confirm)
        return
    if from_samples is not None:
        done = _solve_saved(from_samples, out)
    else:
        config = load_config(cell)
        board = _cell_board(config, dictionary, squares, square, marker)
        done = _capture_and_solve(config, board, mode, poses, seed, confirm, out, samples_dir, console)
    write_calibration(
        done.out,
        mode=done.mode,
        solution=done.solution,
        intrinsics=done.intrinsics,
        board=done.board,
        samples=done.samples,
        cell=done.cell,
        rejected=done.rejected,
        ground_truth_error=done.ground_truth,
    )
    title = f"hand-eye ({done.mode}), {len(done.samples)} views"
    _print_solution(console, done.solution, title, done.ground_truth, done.rejected)
    console.print(f"best: {done.solution.best.method}; written {done.out}")


@dataclass
class _Solved:
    """A solved calibration, with what its file records."""

    mode: str
    intrinsics: dict
    board: dict
    cell: str
    solution: Any
    samples: list
    rejected: list
    ground_truth: dict | None
    out: Path


def _solve_saved(from_samples: Path, out: Path | None) -> _Solved:
    """`--from-samples DIR`: solved again from saved detections (offline: no cell, no ground truth)."""
    doc = load_samples(from_samples)
    solution, samples = solve_from_samples(doc)
    out = out or Path(from_samples).with_name(Path(from_samples).name + "_resolved.json")
    return _Solved(doc["mode"], doc["intrinsics"], doc["board"], "offline", solution, samples, [], None, out)


def _capture_and_solve(config, spec, mode, poses, seed, confirm, out, samples_dir, console) -> _Solved:
    """The board moved through its poses on the cell, detected and solved; the samples saved beside the file."""
    with build_cell(config, seed=seed) as the_cell, tracked("calibration poses", poses, console) as update:
        run = calibrate_cell(
            the_cell,
            spec,
            mode,
            poses,
            seed,
            guesses=config.calibration,
            confirm=confirm,
            progress=lambda i: update(i + 1),
        )
    intr, board, cell_name = the_cell.camera.intrinsics.to_dict(), spec.to_dict(), the_cell.name
    out = out or (
        Path(config.cell.calibration)
        if config.cell.calibration and mode == "eye-to-hand"
        else Path("logs") / "calibration" / f"{cell_name}.json"
    )
    save_samples(
        samples_dir or out.with_name(out.stem + "_samples"), run.samples, mode=mode, intrinsics=intr, board=board
    )
    return _Solved(mode, intr, board, cell_name, run.solution, run.samples, run.rejected, run.ground_truth_error, out)


def _cell_board(config, dictionary: str, squares: str, square: float | None, marker: float | None):
    """The board: --square and --marker over the cell's [calibration] board_square and board_marker."""
    square = square if square is not None else config.calibration.board_square
    marker = marker if marker is not None else config.calibration.board_marker
    return _spec(dictionary, squares, square, marker)


def _check(check: Path, cell: Path | None, seed: int, confirm) -> None:
    """`--check FILE`: fresh poses, the file's residuals on them, a check record beside it; exit 4 if failed."""
    doc = read_calibration(check)
    config = load_config(cell)
    with build_cell(config, seed=seed) as the_cell:
        result = check_calibration(the_cell, doc, seed=seed + 1000, guesses=config.calibration, confirm=confirm)
    written = write_check(check, result)
    print(json.dumps({"calibration": str(check), "written": str(written), **result}, indent=2))
    if not result["passed"]:
        raise typer.Exit(code=exit_codes.LIMIT)


def _print_solution(console: Console, solution, title: str, gt: dict | None, rejected: list[str]) -> None:
    """Every method's residuals, the best marked; the error against the sim's camera; the rejected views."""
    t = Table(title=title)
    for c in ("method", "reprojection px", "spread mm", "spread deg"):
        t.add_column(c, justify="left" if c == "method" else "right")
    for r in solution.results:
        mark = " *" if r is solution.best else ""
        t.add_row(
            r.method + mark, *(f"{v:.3f}" if r.ok else "-" for v in (r.reprojection_px, r.spread_mm, r.spread_deg))
        )
    console.print(t)
    if gt:
        console.print(
            f"error against the simulator's camera: {gt['translation_mm']:.2f} mm, {gt['rotation_deg']:.3f} deg"
        )
    for line in rejected:
        console.print(f"[yellow]rejected[/] {line}")


def _confirm(yes: bool):
    """Ask the operator on the terminal before a real cell moves; `--yes` answers for them."""
    if yes:
        return lambda message: True

    def ask(message: str) -> bool:
        if not sys.stdin.isatty():
            raise TargoError("the arm would move but there is no terminal to confirm on: pass --yes")
        return typer.confirm(message, default=False)

    return ask


@app.command("board")
def board_cmd(
    out: Annotated[Path, typer.Option(help="PNG file to write.")] = Path("board.png"),
    dpi: Annotated[int, typer.Option(min=72, help="Print resolution.")] = 300,
    dictionary: DictOpt = "DICT_4X4_50",
    squares: SquaresOpt = "5x7",
    square: SquareOpt = 0.030,
    marker: MarkerOpt = 0.022,
) -> None:
    """Render a printable ChArUco board; prints the size it must have on paper."""
    import cv2

    spec = _spec(dictionary, squares, square, marker)
    if out.suffix.lower() not in (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp"):
        raise ConfigError(f"--out {str(out)!r}: give an image file (.png, .jpg, .tif or .bmp)")
    check_output_file(out, "--out")
    img = spec.image(px_per_m=dpi / 0.0254)
    out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), img):
        raise StorageError(f"cannot write {out}")
    print(
        f"wrote {out}: {spec.squares_x}x{spec.squares_y} squares of {spec.square_length * 1000:.1f} mm, markers "
        f"{spec.marker_length * 1000:.1f} mm, {spec.dictionary}; print at {dpi} dpi so the page measures "
        f"{spec.width * 1000:.1f} x {spec.height * 1000:.1f} mm (check one square: {spec.square_length * 1000:.1f} mm)"
    )
