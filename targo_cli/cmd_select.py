"""`targo select`: capture one frame, take a prompt, show the mask, print its area, score and estimated
occlusion, so an operator can check a prompt before a trial."""

from __future__ import annotations

import datetime as dt
import json
import sys
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from targo import exit_codes
from targo.choices import complete
from targo.cmd_review import has_display
from targo.core.errors import ConfigError
from targo.core.levels import LEVELS, level_range
from targo.core.storage import check_output_file
from targo.drivers.cell import Cell
from targo.drivers.sim.objects import catalog
from targo.models.perception.registry import SEGMENTERS, make_segmenter
from targo.models.perception.sam import CHECKPOINTS as SAM_MODELS
from targo.models.perception.segmentation import Prompt, SegmentationError, Segmenter
from targo.protocols.cell_config import build_view, load_config
from targo.protocols.selection import SelectionViewer, parse_prompt, parse_typed, select_target
from targo.protocols.sim_operator import SimOperator

# the command's options, one alias each (the signature stays a line per option)
_Point = Annotated[str | None, typer.Option(help="Prompt point X,Y in pixels.")]
_Box = Annotated[str | None, typer.Option(help="Prompt box X0,Y0,X1,Y1 in pixels.")]
_Cell = Annotated[Path | None, typer.Option("--cell", help="Cell config (TOML). Default: the simulated cell.")]
_Level = Annotated[
    str | None,
    typer.Option(autocompletion=complete(LEVELS), help="Sim only: set up a scene with a target at this level first."),
]
_Seed = Annotated[int, typer.Option(min=0, help="Sim only: the scene's seed.")]
_Calibration = Annotated[Path | None, typer.Option(help="Calibration file for the camera pose.")]
_Segmenter = Annotated[
    str | None,
    typer.Option(autocompletion=complete(SEGMENTERS), help="region-grow or sam (default: [perception] segmenter)."),
]
_SamCheckpoint = Annotated[str | None, typer.Option(help="Local SAM checkpoint.")]
_SamModel = Annotated[
    str | None, typer.Option(autocompletion=complete(SAM_MODELS), help="SAM model size: vit_b, vit_l or vit_h.")
]
_SamDevice = Annotated[
    str | None, typer.Option(autocompletion=complete(("auto", "cpu", "cuda")), help="cpu, cuda or auto.")
]
_Out = Annotated[Path | None, typer.Option(help="Recording to write (default: logs/select/<time>.rrd).")]
_Viewer = Annotated[bool, typer.Option(help="Open the rerun viewer when there is a display.")]
_AsJson = Annotated[bool, typer.Option("--json", help="Print JSON.")]


def select(
    point: _Point = None,
    box: _Box = None,
    cell: _Cell = None,
    level: _Level = None,
    seed: _Seed = 0,
    calibration: _Calibration = None,
    segmenter: _Segmenter = None,
    sam_checkpoint: _SamCheckpoint = None,
    sam_model: _SamModel = None,
    sam_device: _SamDevice = None,
    out: _Out = None,
    viewer: _Viewer = True,
    as_json: _AsJson = False,
) -> None:
    """Check a target prompt on one frame: the mask, its score and the estimated occlusion. Without --point or
    --box the frame is shown in rerun and the prompt is typed here (X,Y or X0,Y0,X1,Y1)."""

    def say(text: str, end: str = "\n") -> None:  # to stderr, so --json output stays clean
        print(text, end=end, file=sys.stderr, flush=True)

    if point is not None and box is not None:
        raise ConfigError("give --point or --box, not both")
    prompt = parse_prompt(point=point) if point is not None else parse_prompt(box=box) if box is not None else None
    config = load_config(cell)
    seg_name, seg_options = config.segmenter_options(segmenter, sam_checkpoint, sam_model, sam_device)
    seg = make_segmenter(seg_name, **seg_options)
    out = out or Path("logs") / "select" / f"{dt.datetime.now():%Y%m%d-%H%M%S}.rrd"
    check_output_file(out, "--out")  # before the cell is built or a frame taken
    with build_view(config, seed=seed, calibration=calibration) as the_cell:
        _set_the_scene(the_cell, config, level, seed)
        frame = the_cell.camera.capture()
        rec = SelectionViewer(out, live=viewer and has_display() and not as_json)
        selected = False
        try:
            rec.frame(frame)
            if prompt is None:
                say(
                    f"The frame is in {'the rerun viewer' if rec.live else str(rec.partial)}; type a prompt "
                    "(X,Y or X0,Y0,X1,Y1), or q to quit."
                )
            sel, prompt = _select(the_cell, frame, prompt, seg, rec, point is not None or box is not None, say)
            d = sel.to_dict()
            rec.selection(sel, prompt, _note(d))
            selected = True
        finally:
            rec.close(keep=selected)  # a refused or abandoned prompt leaves no recording
    d["recording"] = str(out)
    if as_json:
        print(json.dumps(d, indent=2))
        return
    _print_selection(d, out)


def _set_the_scene(cell, config, level: str | None, seed: int) -> None:
    """In the sim camera's view, a packed scene drawn on `seed` (at `level`, if named); elsewhere the scene
    is whatever the camera sees, and --level is refused."""
    if isinstance(cell, Cell) and cell.sim is not None and cell.camera.ground_truth:
        operator = SimOperator(catalog(config.sim.objects))
        operator.begin(cell, seed)
        operator.set_up_scene(cell, level_range(level) if level else None, np.random.default_rng(seed))
    elif level is not None:  # a real cell, or recorded frames (a replay camera) in a sim cell
        raise ConfigError(
            "--level sets up a scene in the sim camera's view; here the camera's frames are not the sim's"
        )


def _note(d: dict) -> str:
    """The selection in one line: the mask, its score and the occlusion estimate where there is one."""
    note = f"mask {d['mask_area']} px, score {d['score']:.3f}"
    if d["occlusion_estimate"] is not None:
        note += f", estimated OL {d['occlusion_estimate']:.3f} ({d['level_estimate'] or 'above hard'})"
    return note


def _select(cell, frame, prompt: Prompt | None, seg: Segmenter, rec: SelectionViewer, given: bool, say):
    """The selection and the prompt that made it: a given prompt once (a refusal is the error), typed ones up
    to 5 times (each refusal said, and asked again)."""
    for _ in range(5):
        if prompt is None:
            say("prompt> ", end="")
            text = input().strip()
            if text.lower() in ("q", "quit"):
                raise typer.Exit(code=exit_codes.QUIT)
            try:
                prompt = parse_typed(text)
            except SegmentationError as e:
                say(f"  {e}")
                continue
        try:
            return select_target(cell, frame, prompt, seg), prompt
        except SegmentationError as e:
            rec.selection(None, prompt, str(e))
            if given:
                raise
            say(f"  {e}")
            prompt = None
    raise SegmentationError("no usable prompt after 5 tries")


def _print_selection(d: dict, out: Path) -> None:
    print(f"{d['segmenter']}: mask {d['mask_area']} px, score {d['score']:.3f}")
    if d["occlusion_estimate"] is not None:
        print(
            f"estimated occlusion level {d['occlusion_estimate']:.3f} ({d['level_estimate'] or 'above hard'}; "
            f"{d['visible_px']} px visible, {d['hidden_px']} hidden)"
        )
    else:
        print("no occlusion estimate: the camera pose is unknown (give a calibration)")
    if "occlusion_exact" in d:
        print(f"exact occlusion level (sim) {d['occlusion_exact']:.3f} ({d['level_exact'] or 'above hard'})")
    print(f"recording: {out}")
