"""`targo train completion | grasp`: train on a TARGO-layout dataset, a checkpoint after every epoch."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from targo.choices import complete
from targo.models.learning.dataset import read_setup
from targo.models.learning.training import GRASP_MODELS, PRECISIONS, TrainConfig, beats, model_grid, train
from targo.progress import tracked
from targo.protocols.planner_validation import planner_validation

app = typer.Typer(
    rich_markup_mode=None,
    help="Train the completion module or a grasp network (checkpoints in targo's format).",
    no_args_is_help=True,
)

DataOpt = Annotated[Path, typer.Option(help="Dataset root (`targo datagen`).")]
OutOpt = Annotated[Path, typer.Option(help="Checkpoint to write after every epoch.")]
EpochsOpt = Annotated[int, typer.Option(min=1, help="Epochs.")]
BatchOpt = Annotated[int, typer.Option(min=1, help="Batch size.")]
StepsOpt = Annotated[int | None, typer.Option(help="At most this many steps per epoch (short runs).")]
ResumeOpt = Annotated[bool, typer.Option(help="Continue from OUT's resume file (optimiser and epoch).")]
SeedOpt = Annotated[int, typer.Option(help="Seed.")]
ThreadsOpt = Annotated[int, typer.Option(help="torch CPU threads (0: torch's default).")]
DeviceOpt = Annotated[
    str,
    typer.Option(
        autocompletion=complete(("auto", "cpu", "cuda")), help="auto (CUDA when torch sees a GPU), cpu, cuda or cuda:N."
    ),
]


def _run(
    kind: str, data: Path, out: Path, model: str, config: str, cfg: TrainConfig, resume: bool, threads: int, **more
) -> None:
    """A training with a progress line (its step, loss and validation scene; a line per 30 s off a terminal)
    and an epoch's row of JSON each; `more`: validation_scenes, init."""
    import torch

    if threads:
        torch.set_num_threads(threads)
    console = Console()
    with tracked(f"{kind} training: step", None, console, every_s=30.0) as update:
        at: list = [None, 0]  # the epoch and step last reported (none yet: the start is being validated)

        def on_step(epoch: int, step: int, loss: float) -> None:
            at[:] = [epoch, step]
            update(step, note=f"epoch {epoch + 1}/{cfg.epochs} loss {loss:.4f}")

        def on_validation(done: int, scenes: int) -> None:
            of = "the start" if at[0] is None else f"epoch {at[0] + 1}/{cfg.epochs}"
            update(at[1], note=f"{of}: validation scene {done}/{scenes}")

        result = train(
            kind,
            data,
            out,
            model,
            config,
            cfg,
            resume,
            progress=on_step,
            log=lambda row: console.out(json.dumps(row), highlight=False),  # one line: no wrap, no markup
            evaluate=_evaluator(data, out, model, more.get("validation_scenes", 0), on_validation),
            init=more.get("init"),
        )
    _say_result(console, result)


def _evaluator(data: Path, out: Path, model: str, scenes: int, progress: Callable[[int, int], None]):
    """The planner in the loop on `scenes` fixed validation scenes (None: off), its finished scenes kept in
    OUT's `.validation.jsonl` so a run cut off mid-validation takes it up where it stopped."""
    if not scenes:
        return None
    # the grid the checkpoint will record (a root without setup.json is refused by the training itself)
    grid = model_grid(read_setup(data), model) if (Path(data) / "setup.json").is_file() else None
    cache = out.with_name(out.stem + ".validation.jsonl")
    return planner_validation(model, scenes, grid=grid, progress=progress, cache=cache)


def _say_result(console: Console, result: dict) -> None:
    """The file written, its epoch, and whether it beat the weights it started from."""
    best, mark = result["best"] or {}, result["start"] or {}
    console.print(f"written {result['checkpoint']} (epoch {best.get('epoch')} of {result['epochs']}, the best)")
    if not beats(result["best"], result["start"]):
        console.print(
            f"no epoch beat the starting weights (val GSR {mark.get('val_gsr')}, val loss {mark.get('val_loss')}; "
            f"the best epoch: {best.get('val_gsr')}, {best.get('val_loss')}): keep shipping the start"
        )
    elif mark and best.get("val_gsr") == mark.get("val_gsr"):
        console.print(f"epoch {best.get('epoch')} ties the starting weights' val GSR and has the lower val loss")


_Model = Annotated[
    str,
    typer.Option(
        autocompletion=complete(GRASP_MODELS),
        help="targo-net, giga (with its occupancy decoder), giga-hr (GIGA on a 60^3 grid), giga-aff, vgn, edge-grasp "
        "or vn-edge-grasp.",
    ),
]
_GraspOut = Annotated[
    Path | None,
    typer.Option(help="Checkpoint (default checkpoints/<model>.pt; for targo-net the completion's checkpoint)."),
]
_Targets = Annotated[int, typer.Option(min=1, help="Targets per step (each scene encoded once).")]
_Queries = Annotated[int, typer.Option(min=1, help="Labelled rows decoded per target per step.")]
_Lr = Annotated[float, typer.Option(help="Learning rate.")]
_ValidationScenes = Annotated[
    int,
    typer.Option(
        min=0,
        help="Planner in the loop after each epoch: offline GSR on this many fixed scenes of "
        "training objects (24: 114 targets); the best epoch by it is kept (0: off, the lowest val_loss "
        "is kept).",
    ),
]
_Init = Annotated[
    Path | None,
    typer.Option(
        help="Start from this checkpoint's weights: the same model (e.g. a shipped file) or any whose tensors "
        "cover the network's (GIGA's file for GIGA-HR, TARGO-Net lite's for lite-no-sc)."
    ),
]
_OcclusionBalance = Annotated[
    float,
    typer.Option(
        min=0.0,
        max=1.0,
        help="Draw targets with weight (targets in their 0.1 occlusion bin)^-this: 0 "
        "each target once per epoch, 1 each bin equally often.",
    ),
]
_Precision = Annotated[
    str,
    typer.Option(
        autocompletion=complete(PRECISIONS),
        help="fp32, or bf16: the networks under bfloat16 autocast, the loss and weights in float32 (faster "
        "where the CPU has AMX or on a GPU).",
    ),
]
_GraspConfig = Annotated[
    str,
    typer.Option(
        autocompletion=complete(("lite", "faithful", "lite-no-sc")),
        help="TARGO-Net: lite, faithful or lite-no-sc (w/o shape completion, the paper's ablation).",
    ),
]


@app.command("completion")
def completion_cmd(
    data: DataOpt,
    out: OutOpt = Path("checkpoints/targo-net-lite.pt"),
    config: Annotated[str, typer.Option(help="lite or faithful.")] = "lite",
    epochs: EpochsOpt = 10,
    batch: BatchOpt = 16,
    lr: _Lr = 1e-4,
    max_steps: StepsOpt = None,
    resume: ResumeOpt = False,
    seed: SeedOpt = 0,
    threads: ThreadsOpt = 0,
    device: DeviceOpt = "auto",
) -> None:
    """TARGO-Net's shape completion on (partial, complete) target pairs; CD-L1 loss."""
    cfg = TrainConfig(epochs=epochs, batch=batch, lr=lr, max_steps=max_steps, seed=seed, device=device)
    _run("completion", data, out, "targo-net", config, cfg, resume, threads)


@app.command("grasp")
def grasp_cmd(
    data: DataOpt,
    model: _Model = "targo-net",
    out: _GraspOut = None,
    config: _GraspConfig = "lite",
    epochs: EpochsOpt = 10,
    batch: _Targets = 8,
    queries: _Queries = 64,
    lr: _Lr = 2e-4,
    max_steps: StepsOpt = None,
    resume: ResumeOpt = False,
    seed: SeedOpt = 0,
    threads: ThreadsOpt = 0,
    device: DeviceOpt = "auto",
    validation_scenes: _ValidationScenes = 24,
    init: _Init = None,
    occlusion_balance: _OcclusionBalance = 0.5,
    precision: _Precision = "fp32",
) -> None:
    """A grasp network on the labelled grasps, every label of a target decoded from one encoding
    (class-balanced BCE + quaternion + width loss; GIGA adds occupancy BCE)."""
    out = out or Path("checkpoints") / (f"targo-net-{config}.pt" if model == "targo-net" else f"{model}.pt")
    cfg = TrainConfig(epochs=epochs, batch=batch, lr=lr, max_steps=max_steps, seed=seed, device=device)
    cfg = replace(cfg, queries=queries, occlusion_balance=occlusion_balance, precision=precision)
    _run("grasp", data, out, model, config, cfg, resume, threads, validation_scenes=validation_scenes, init=init)
