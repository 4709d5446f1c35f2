"""`targo benchmark`: the offline target-driven evaluation of planners on scenes of the 18 test objects."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from targo.choices import complete
from targo.comparison import comparison_table
from targo.core.cluster import check_address
from targo.core.errors import ConfigError, StorageError
from targo.core.storage import check_output_file, check_output_folder
from targo.models.planning.registry import OFFICIAL_PLANNERS, PLANNERS, NoCheckpointError, make_planner
from targo.progress import tracked
from targo.protocols.benchmark_sets import BenchmarkSet, load_set, save_set
from targo.protocols.offline_benchmark import (
    DEPTH_NOISE,
    PlannerSpec,
    draw_benchmark_set,
    plot,
    run_benchmark,
    run_benchmark_ray,
)
from targo.protocols.statistics import Comparisons

# the command's options, one alias each (the signature stays a line per option)
_Planner = Annotated[
    list[str] | None,
    typer.Option(
        autocompletion=complete(PLANNERS),
        help="Planner to evaluate (repeat); default antipodal and every learned planner with a checkpoint.",
    ),
]
_Checkpoint = Annotated[list[str] | None, typer.Option(help="PLANNER=FILE (repeat).")]
_OfficialWeights = Annotated[
    bool,
    typer.Option(
        "--official-weights",
        help="The --checkpoint files of GIGA / VGN / EdgeGraspNet are official state dicts (as run-trial's flag).",
    ),
]
_Scenes = Annotated[
    int | None, typer.Option(min=1, help="Test scenes, every visible target with OL < 0.9 a case [default: 50].")
]
_PerBin = Annotated[
    int | None,
    typer.Option(
        min=1,
        max=1000,
        help="A balanced set instead: draw scenes until every 0.1 bin from [0, 0.1) to [0.8, 0.9) holds this "
        "many targets; saved to --set (default OUT/set.json) for every later run.",
    ),
]
_Set = Annotated[
    Path | None,
    typer.Option(
        "--set",
        help="A balanced set's file: run its cases if it exists; with --per-bin and no such file, draw it there.",
    ),
]
_Reference = Annotated[
    str | None,
    typer.Option(help="The planner the others are compared with, case by case [default: targo-net, else the first]."),
]
_Seed = Annotated[int | None, typer.Option(min=0, help="Seed of the test scenes [default: 12345].")]
_Out = Annotated[Path, typer.Option(help="Folder for benchmark.json and gsr_vs_occlusion.png / .pdf / .svg.")]
_AsJson = Annotated[bool, typer.Option("--json", help="Print JSON instead of a table.")]
_Threads = Annotated[int, typer.Option(min=1, help="torch CPU threads for planning.")]
_Ray = Annotated[
    str | None,
    typer.Option(
        help="One Ray task per scene: 'auto' starts a local instance of --workers CPUs; an address (HOST:PORT) "
        "joins a running cluster, whose nodes must all read the checkpoints at the same paths."
    ),
]
_Workers = Annotated[int, typer.Option(min=0, help="CPUs of the local Ray instance (--ray auto; 0: all).")]
_WorkspaceSize = Annotated[
    float | None,
    typer.Option(
        min=0.1,
        max=2.0,
        help="Side of the simulated workspace, m (the sim's 0.3; the paper's real cell 0.7), resized about its "
        "centre; the objects and the gripper keep their sizes [default: 0.3].",
    ),
]
_DepthNoise = Annotated[
    float,
    typer.Option(
        min=0.0,
        max=0.02,
        help="The sim camera's Gaussian depth noise, sigma in m (TARGO's 0.002; the paper also 0.005).",
    ),
]


def benchmark(
    planner: _Planner = None,
    checkpoint: _Checkpoint = None,
    official_weights: _OfficialWeights = False,
    scenes: _Scenes = None,
    per_bin: _PerBin = None,
    set_file: _Set = None,
    reference: _Reference = None,
    seed: _Seed = None,
    out: _Out = Path("logs/benchmark"),
    as_json: _AsJson = False,
    threads: _Threads = 1,
    ray: _Ray = None,
    workers: _Workers = 0,
    workspace_size: _WorkspaceSize = None,
    depth_noise: _DepthNoise = DEPTH_NOISE,
) -> None:
    """GSR per planner per 0.1 OL bin and per level with 95% intervals, each planner against the reference
    case by case (difference, interval, McNemar p), TARGO-Net's completion metrics, a JSON file and plots."""
    import torch

    torch.set_num_threads(threads)
    check_output_folder(out, "--out")  # before any scene is run
    if ray:
        check_address(ray)  # before anything is written or loaded
    planners, official = _planners(planner, checkpoint, official_weights)
    if reference is not None and reference not in planners:
        raise ConfigError(f"--reference {reference} is not one of the planners run ({', '.join(planners)})")
    console = Console(stderr=as_json)
    run = _cases(scenes, per_bin, set_file, seed, workspace_size, out, ray, workers, console)
    with tracked(f"benchmark {', '.join(planners)}: scenes", run.scenes, console) as update:
        settings: dict[str, Any] = dict(workspace_size=run.workspace_size, benchmark_set=run.cases, reference=reference)
        settings |= dict(depth_noise=depth_noise, progress=lambda k, n: update(k, n))
        if ray:  # the planners were built here to check every file first; each worker builds its own
            specs = [
                PlannerSpec(name, p.provenance().get("path") or None, official[name]) for name, p in planners.items()
            ]
            result = run_benchmark_ray(
                specs, run.scenes, ray, run.seed, workers=workers or None, threads=threads, **settings
            )
        else:
            result = run_benchmark(planners, run.scenes, run.seed, **settings)
    if run.set_path is not None:
        result["set"]["file"] = str(run.set_path)
    out.mkdir(parents=True, exist_ok=True)
    (out / "benchmark.json").write_text(json.dumps(result, indent=2))
    plots = plot(result, out / "gsr_vs_occlusion")
    _warn_planner_errors(result)
    if as_json:
        print(json.dumps(result, indent=2))
        return
    _print_tables(console, result, run.scenes)
    console.print(f"written {out / 'benchmark.json'} and {', '.join(p.name for p in plots)}")


def _warn_planner_errors(result: dict) -> None:
    """Cases a planner failed on are counted as failures; said on stderr, JSON or not."""
    for name, table in result["planners"].items():
        if "planner_errors" in table:
            errors = table["planner_errors"]
            Console(stderr=True).print(
                f"[yellow]warning:[/] {name}: {errors['cases']} case(s) failed in the planner, counted as "
                f"failures (first: {errors['first']})",
                soft_wrap=True,
                highlight=False,
            )


def _planners(names: list[str] | None, checkpoint: list[str] | None, official_weights: bool) -> tuple[dict, dict]:
    """The planners asked for (default: antipodal and every learned planner with a checkpoint) and whether
    each one's file is an official state dict."""
    given = {}
    for item in checkpoint or []:
        name, sep, path = item.partition("=")
        if not sep:
            raise ConfigError(f"--checkpoint takes PLANNER=FILE, got {item!r}")
        given[name] = path
    planners, official = {}, {}
    for name in names or list(PLANNERS):
        try:
            official[name] = official_weights and name in given and name in OFFICIAL_PLANNERS
            planners[name] = make_planner(name, given.get(name), official=official[name])
        except NoCheckpointError:
            if names:  # asked for by name: say why not
                raise
    return planners, official


@dataclass(frozen=True)
class _Run:
    """What a benchmark meets: its first `scenes` scenes, or a balanced set's cases (read from `set_path`)."""

    scenes: int
    seed: int
    workspace_size: float
    cases: BenchmarkSet | None = None
    set_path: Path | None = None

    @classmethod
    def of_set(cls, bset: BenchmarkSet, path: Path) -> _Run:
        return cls(len(bset.by_scene()), bset.seed, bset.workspace_size, bset, path)


def _cases(scenes, per_bin, set_file, seed, workspace_size, out: Path, ray, workers, console) -> _Run:
    """The run's cases: plain scenes, or a balanced set, loaded or drawn and saved."""
    if per_bin is None and set_file is None:
        return _Run(scenes or 50, 12345 if seed is None else seed, 0.3 if workspace_size is None else workspace_size)
    if scenes is not None:
        raise ConfigError("--scenes counts scenes of a plain run; a balanced set (--per-bin, --set) has its own")
    path = set_file or out / "set.json"
    if path.exists():
        bset = load_set(path)
        for flag, asked, has in (
            ("--per-bin", per_bin, bset.per_bin),
            ("--seed", seed, bset.seed),
            ("--workspace-size", workspace_size, bset.workspace_size),
        ):
            if asked is not None and asked != has:
                raise ConfigError(f"{path} holds a set with {flag} {has}, not {asked}; use another --set file")
        return _Run.of_set(bset, path)
    if per_bin is None:
        raise StorageError(f"no benchmark set at {path}; --per-bin N draws one there")
    check_output_file(path, "--set")
    seed_ = 12345 if seed is None else seed
    size = 0.3 if workspace_size is None else workspace_size
    with tracked(f"drawing a set of {per_bin} targets per bin: targets", 9 * per_bin, console) as update:
        bset = draw_benchmark_set(per_bin, seed_, "test", size, ray, workers or None, progress=update)
    save_set(bset, path)
    return _Run.of_set(bset, path)


def _print_tables(console: Console, result: dict, scenes: int) -> None:
    size = result["workspace_size"]
    where = f"balanced set {result['set']['sha256'][:12]}, " if result.get("set") else ""
    t = Table(
        title=f"offline target-driven GSR: {result['cases']} targets in {scenes} scenes ({where}seed "
        f"{result['seed']}, {size:g} m workspace)"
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
    if "comparisons" in result:
        console.print(comparison_table(Comparisons.from_dict(result["comparisons"])))
    for name, table in result["planners"].items():
        if "completion" in table:
            console.print(f"{name} completion: {json.dumps(table['completion'])}")
