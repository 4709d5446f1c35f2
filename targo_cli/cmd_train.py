"""`targo train completion | grasp`: train on a TARGO-layout dataset, a checkpoint after every epoch."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from targo.choices import complete
from targo.models.learning.dataset import read_setup
from targo.models.learning.training import GRASP_MODELS, PRECISIONS, TrainConfig, beats, model_grid, train
from targo.protocols.offline_benchmark import planner_validation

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
    kind: str,
    data: Path,
    out: Path,
    model: str,
    config: str,
    epochs: int,
    batch: int,
    lr: float,
    max_steps: int | None,
    resume: bool,
    seed: int,
    threads: int,
    device: str,
    queries: int = 64,
    validation_scenes: int = 0,
    init: Path | None = None,
    occlusion_balance: float = 0.0,
    precision: str = "fp32",
) -> None:
    import torch

    if threads:
        torch.set_num_threads(threads)
    console = Console()
    cfg = TrainConfig(
        epochs=epochs,
        batch=batch,
        lr=lr,
        max_steps=max_steps,
        seed=seed,
        device=device,
        queries=queries,
        occlusion_balance=occlusion_balance,
        precision=precision,
    )
    evaluate = None
    if validation_scenes:
        # the grid the checkpoint will record (a root without setup.json is refused by the training itself)
        grid = model_grid(read_setup(data), model) if (Path(data) / "setup.json").is_file() else None
        evaluate = planner_validation(model, validation_scenes, grid=grid)
    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.fields[loss]}"),
        TimeElapsedColumn(),
        console=console,
        transient=True,
    ) as progress:
        task = progress.add_task(f"{kind} epoch 1", total=None, loss="")

        def on_step(epoch, step, loss):
            progress.update(task, description=f"{kind} epoch {epoch + 1}/{epochs} step {step}", loss=f"loss {loss:.4f}")

        def on_epoch(row):
            progress.console.print(json.dumps(row))

        result = train(
            kind, data, out, model, config, cfg, resume, progress=on_step, log=on_epoch, evaluate=evaluate, init=init
        )
    best, mark = result["best"] or {}, result["start"] or {}
    console.print(f"written {result['checkpoint']} (epoch {best.get('epoch')} of {result['epochs']}, the best)")
    if not beats(result["best"], result["start"]):
        console.print(
            f"no epoch beat the starting weights (val GSR {mark.get('val_gsr')}, val loss {mark.get('val_loss')}; "
            f"the best epoch: {best.get('val_gsr')}, {best.get('val_loss')}): keep shipping the start"
        )
    elif mark and best.get("val_gsr") == mark.get("val_gsr"):
        console.print(f"epoch {best.get('epoch')} ties the starting weights' val GSR and has the lower val loss")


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
    lr: Annotated[float, typer.Option(help="Learning rate.")] = 1e-4,
    max_steps: StepsOpt = None,
    resume: ResumeOpt = False,
    seed: SeedOpt = 0,
    threads: ThreadsOpt = 0,
    device: DeviceOpt = "auto",
) -> None:
    """TARGO-Net's shape completion on (partial, complete) target pairs; CD-L1 loss."""
    _run("completion", data, out, "targo-net", config, epochs, batch, lr, max_steps, resume, seed, threads, device)


@app.command("grasp")
def grasp_cmd(
    data: DataOpt,
    model: Annotated[
        str,
        typer.Option(
            autocompletion=complete(GRASP_MODELS),
            help="targo-net, giga (with its occupancy decoder), giga-hr (GIGA on a 60^3 grid), giga-aff, vgn, edge-grasp "
            "or vn-edge-grasp.",
        ),
    ] = "targo-net",
    out: Annotated[
        Path | None,
        typer.Option(help="Checkpoint (default checkpoints/<model>.pt; for targo-net the completion's checkpoint)."),
    ] = None,
    config: _GraspConfig = "lite",
    epochs: EpochsOpt = 10,
    batch: Annotated[int, typer.Option(min=1, help="Targets per step (each scene encoded once).")] = 8,
    queries: Annotated[int, typer.Option(min=1, help="Labelled rows decoded per target per step.")] = 64,
    lr: Annotated[float, typer.Option(help="Learning rate.")] = 2e-4,
    max_steps: StepsOpt = None,
    resume: ResumeOpt = False,
    seed: SeedOpt = 0,
    threads: ThreadsOpt = 0,
    device: DeviceOpt = "auto",
    validation_scenes: Annotated[
        int,
        typer.Option(
            min=0,
            help="Planner in the loop after each epoch: offline GSR on this many fixed scenes of "
            "training objects (24: 114 targets); the best epoch by it is kept (0: off, the lowest val_loss "
            "is kept).",
        ),
    ] = 24,
    init: Annotated[
        Path | None, typer.Option(help="Start from this checkpoint's weights (same model), e.g. a shipped one.")
    ] = None,
    occlusion_balance: Annotated[
        float,
        typer.Option(
            min=0.0,
            max=1.0,
            help="Draw targets with weight (targets in their 0.1 occlusion bin)^-this: 0 "
            "each target once per epoch, 1 each bin equally often.",
        ),
    ] = 0.5,
    precision: Annotated[
        str,
        typer.Option(
            autocompletion=complete(PRECISIONS),
            help="fp32, or bf16: the networks under bfloat16 autocast, the loss and weights in float32 (faster "
            "where the CPU has AMX or on a GPU).",
        ),
    ] = "fp32",
) -> None:
    """A grasp network on the labelled grasps, every label of a target decoded from one encoding
    (class-balanced BCE + quaternion + width loss; GIGA adds occupancy BCE)."""
    out = out or Path("checkpoints") / (f"targo-net-{config}.pt" if model == "targo-net" else f"{model}.pt")
    _run(
        "grasp",
        data,
        out,
        model,
        config,
        epochs,
        batch,
        lr,
        max_steps,
        resume,
        seed,
        threads,
        device,
        queries,
        validation_scenes,
        init,
        occlusion_balance,
        precision,
    )
