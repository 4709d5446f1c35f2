"""`targo benchmark`: the offline target-driven evaluation of planners on scenes of the 18 test objects."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.console import Console
from rich.table import Table

from targo.choices import complete
from targo.core.cluster import check_address
from targo.core.errors import ConfigError
from targo.core.storage import check_output_folder
from targo.models.planning.registry import PLANNERS, NoCheckpointError, make_planner
from targo.progress import tracked
from targo.protocols.offline_benchmark import PlannerSpec, plot, run_benchmark, run_benchmark_ray

# the command's options, one alias each (the signature stays a line per option)
_Planner = Annotated[
    Optional[list[str]],
    typer.Option(
        autocompletion=complete(PLANNERS),
        help="Planner to evaluate (repeat); default antipodal and every learned planner with a checkpoint.",
    ),
]
_Checkpoint = Annotated[Optional[list[str]], typer.Option(help="PLANNER=FILE (repeat).")]
_OfficialWeights = Annotated[
    bool,
    typer.Option(
        "--official-weights",
        help="The --checkpoint files of GIGA / VGN are official state dicts (as run-trial's flag).",
    ),
]
_Scenes = Annotated[int, typer.Option(min=1, help="Test scenes (every visible target with OL < 0.9 counts).")]
_Seed = Annotated[int, typer.Option(min=0, help="Seed of the test scenes.")]
_Out = Annotated[Path, typer.Option(help="Folder for benchmark.json and gsr_vs_occlusion.png.")]
_AsJson = Annotated[bool, typer.Option("--json", help="Print JSON instead of a table.")]
_Threads = Annotated[int, typer.Option(min=1, help="torch CPU threads for planning.")]
_Ray = Annotated[
    Optional[str],
    typer.Option(
        help="One Ray task per scene: 'auto' starts a local instance of --workers CPUs; an address (HOST:PORT) "
        "joins a running cluster, whose nodes must all read the checkpoints at the same paths."
    ),
]
_Workers = Annotated[int, typer.Option(min=0, help="CPUs of the local Ray instance (--ray auto; 0: all).")]
_WorkspaceSize = Annotated[
    float,
    typer.Option(
        min=0.1,
        max=2.0,
        help="Side of the simulated workspace, m (the sim's 0.3; the paper's real cell 0.7), resized about its "
        "centre; the objects and the gripper keep their sizes.",
    ),
]


def benchmark(
    planner: _Planner = None,
    checkpoint: _Checkpoint = None,
    official_weights: _OfficialWeights = False,
    scenes: _Scenes = 50,
    seed: _Seed = 12345,
    out: _Out = Path("logs/benchmark"),
    as_json: _AsJson = False,
    threads: _Threads = 1,
    ray: _Ray = None,
    workers: _Workers = 0,
    workspace_size: _WorkspaceSize = 0.3,
) -> None:
    """GSR per planner per 0.1 OL bin and per level with 95% intervals, TARGO-Net's completion metrics, a
    JSON file and a plot."""
    import torch

    torch.set_num_threads(threads)
    check_output_folder(out, "--out")  # before any scene is run
    if ray:
        check_address(ray)  # before anything is written or loaded
    given = {}
    for item in checkpoint or []:
        name, sep, path = item.partition("=")
        if not sep:
            raise ConfigError(f"--checkpoint takes PLANNER=FILE, got {item!r}")
        given[name] = path
    names = planner or ["antipodal", "targo-net", "giga", "vgn"]
    planners, official = {}, {}
    for name in names:
        try:
            official[name] = official_weights and name in given and name in ("giga", "vgn")
            planners[name] = make_planner(name, given.get(name), official=official[name])
        except NoCheckpointError:
            if planner:  # asked for by name: say why not
                raise
    console = Console(stderr=as_json)
    with tracked(f"benchmark {', '.join(planners)}: scenes", scenes, console) as update:
        if ray:  # the planners were built here to check every file first; each worker builds its own
            specs = [
                PlannerSpec(name, p.provenance().get("path") or None, official[name]) for name, p in planners.items()
            ]
            result = run_benchmark_ray(
                specs,
                scenes,
                ray,
                seed,
                workers=workers or None,
                threads=threads,
                progress=lambda k, n: update(k, n),
                workspace_size=workspace_size,
            )
        else:
            result = run_benchmark(
                planners, scenes, seed, progress=lambda k, n: update(k, n), workspace_size=workspace_size
            )
    out.mkdir(parents=True, exist_ok=True)
    (out / "benchmark.json").write_text(json.dumps(result, indent=2))
    plot(result, out / "gsr_vs_occlusion.png")
    if as_json:
        print(json.dumps(result, indent=2))
        return
    t = Table(
        title=f"offline target-driven GSR: {result['cases']} targets in {scenes} scenes (seed {seed}, "
        f"{workspace_size:g} m workspace)"
    )
    t.add_column("planner")
    for lvl in ("easy", "medium", "hard", "all"):
        t.add_column(lvl, justify="right")
    for name, table in result["planners"].items():
        cells = []
        for lvl in ("easy", "medium", "hard", "all"):
            r = table["levels"][lvl] if lvl != "all" else table["all"]
            cells.append("-" if not r["trials"] else f"{100 * r['gsr']:.1f}% ({r['successes']}/{r['trials']})")
        t.add_row(name, *cells)
    console.print(t)
    for name, table in result["planners"].items():
        if "completion" in table:
            console.print(f"{name} completion: {json.dumps(table['completion'])}")
    console.print(f"written {out / 'benchmark.json'} and {out / 'gsr_vs_occlusion.png'}")
