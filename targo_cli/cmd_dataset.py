"""`targo dataset info | rebuild`: the published TARGO / VGN dataset layout."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.progress import Progress
from rich.table import Table

from targo.models.learning.dataset import info, rebuild
from targo.models.learning.train_cache import is_slim, slim_info, write_cache

app = typer.Typer(
    rich_markup_mode=None,
    help="Read TARGO / VGN datasets (setup.json, grasps.csv, scenes/, mesh_pose_dict/).",
    no_args_is_help=True,
)


@app.command("info")
def info_cmd(
    root: Annotated[Path, typer.Argument(help="Dataset root.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON instead of a table.")] = False,
) -> None:
    """Scenes, targets, the occlusion histogram, grasps and positives (of a full root or a slim one)."""

    d = slim_info(root) if is_slim(root) else info(root)
    if as_json:
        print(json.dumps(d, indent=2))
        return
    console = Console()
    console.print(f"[bold]{d['root']}[/]: workspace {d['size']:.3g} m, images {d['image'][0]}x{d['image'][1]}")
    files = "scene files" if d["format"] == "full" else "target files in cache/"
    console.print(
        f"{d['scenes']} scenes ({d['scene_files']['cluttered']} cluttered and {d['scene_files']['single']} "
        f"single {files}), {d['targets']} targets; {d['grasps']} grasps, {d['positives']} positive "
        f"({d['grasps_by_kind']['cluttered']} in cluttered scenes)"
    )
    if d["format"] == "slim":
        console.print(
            f"a slim training root ({d['cache_bytes'] / 1e6:.1f} MB) made from {', '.join(d['sources'] or [])}"
        )
    console.print(
        f"{d['occupancy_files']} occupancy sample files (occ/: GIGA's scene completion)"
        if d["occupancy_files"]
        else "no occupancy samples (occ/): GIGA trains as GIGA-Aff only"
    )
    if d["mesh_pose_dict_missing"]:
        console.print(f"[yellow]{d['mesh_pose_dict_missing']} scene(s) have no mesh_pose_dict file[/]")
    t = Table(title="occlusion of the cluttered targets")
    t.add_column("OL bin")
    t.add_column("targets", justify="right")
    for b, n in d["occlusion_histogram"].items():
        t.add_row(b, str(n))
    console.print(t)


@app.command("rebuild")
def rebuild_cmd(
    root: Annotated[Path, typer.Argument(help="Dataset root.")],
    out: Annotated[Path, typer.Option(help="New dataset root to write (must not exist or be empty).")],
) -> None:
    """Recompute every scene's grid_scene, grid_targ, pc_scene and pc_targ with this toolkit's perception
    and write the dataset in the same layout, to compare with the original."""

    with Progress(transient=True) as progress:
        task = progress.add_task("rebuilding scenes", total=None)
        report = rebuild(root, out, progress=lambda i, n: progress.update(task, completed=i, total=n))
    print(json.dumps({"out": str(out), **report.to_dict()}, indent=2))


@app.command("slim")
def slim_cmd(
    roots: Annotated[list[Path], typer.Argument(help="Dataset roots (`targo datagen`), joined.")],
    out: Annotated[Path, typer.Option(help="Slim training root to write (resumes one begun there).")],
) -> None:
    """A slim training root of one or more datagen roots: per target only the arrays `targo train` reads
    (scene TSDF, partial and complete target, occluder points), about 7x smaller than the scene files; train
    with --data OUT."""

    with Progress(transient=True) as progress:
        task = progress.add_task("caching targets", total=None)
        report = write_cache(roots, out, progress=lambda i, n: progress.update(task, completed=i, total=n))
    print(json.dumps({"out": str(out), **report}, indent=2))
