"""`targo models list`: the checkpoints found and what they say about themselves."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from targo.core.errors import ConfigError
from targo.models.networks.checkpoints import find_checkpoints, targets_over_rounds
from targo.models.planning.registry import PLANNERS, REGISTRY, checkpoint_dirs, planner_names

app = typer.Typer(
    rich_markup_mode=None,
    help="Model checkpoints (targo format; official GIGA / VGN / EdgeGraspNet state dicts load too) and the planners.",
    no_args_is_help=True,
)


@app.command("list")
def list_cmd(
    dirs: Annotated[
        list[Path] | None,
        typer.Argument(help="Folders to search (default: checkpoints/ here and the repository's)."),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """Every .pt / .pth found: model, config, training data, metrics, sha256; unreadable files say why."""

    missing = [d for d in dirs or [] if not Path(d).is_dir()]
    if missing:
        raise ConfigError(f"{missing[0]} is not a folder")
    found = find_checkpoints(list(dirs or checkpoint_dirs()))
    if as_json:
        print(
            json.dumps(
                [{"path": str(p), "ok": m is not None, "note": note, **(m or {})} for p, m, note in found],
                indent=2,
                default=str,
            )
        )
        return
    console = Console()
    found = [f for f in found if not f[0].name.endswith(".resume.pt")]  # a training's resume state, not a model
    if not found:
        console.print(f"no checkpoints under {', '.join(str(d) for d in (dirs or checkpoint_dirs()))}")
        return
    t = Table(title="checkpoints", expand=False)
    for c, kw in (
        ("file", {"no_wrap": True}),
        ("model", {"no_wrap": True}),
        ("trained (rows/steps)", {"justify": "right", "no_wrap": True}),
        ("targets", {"justify": "right"}),
        ("val GSR", {"justify": "right"}),
    ):
        t.add_column(c, **kw)
    for p, m, note in found:
        if m is None:
            t.add_row(p.name, f"[red]{note}[/]", "", "", "")
            continue
        grasp = m.get("training", {}).get("grasp")
        targets = _k(targets_over_rounds(grasp)) if isinstance(grasp, dict) else "-"
        t.add_row(
            p.name,
            f"{m['model']} {m['config_name']}",
            _trained(m),
            targets,
            _val_gsr(m),
        )
    console.print(t)
    console.print(
        "targets: the training targets in the data of all its recorded rounds (a data root once; an epoch draws "
        "with replacement, and --max-steps ends it early, so not every one is drawn); "
        "--json shows everything (data, settings, metric history, date, sha256)"
    )


def _trained(meta: dict) -> str:
    """Samples (rows) and steps of each trained part, e.g. "grasp 91k/3.2k"."""
    parts = []
    for kind, tr in sorted(meta.get("training", {}).items()):
        if not isinstance(tr, dict):
            continue
        rows = tr.get("labels_seen") or tr.get("train_samples")
        steps = sum(int(h.get("steps", 0)) for h in meta.get("metrics", {}).get(kind, {}).get("history", []))
        parts.append(f"{kind[:5]} {_k(rows)}/{_k(steps)}")
    return "\n".join(parts) or "-"


def _val_gsr(meta: dict) -> str:
    best = meta.get("metrics", {}).get("grasp", {}).get("best") or {}
    g = best.get("val_gsr")
    return "-" if g is None else f"{100 * g:.0f}%"


def _k(n) -> str:
    if not n:
        return "0"
    n = int(n)
    return f"{n / 1e6:.1f}M" if n >= 1e6 else f"{n / 1e3:.1f}k" if n >= 1e3 else str(n)


@app.command("planners")
def planners_cmd(as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False) -> None:
    """The planners `--planner` takes: built in, or installed by a package (entry-point group targo.planners)."""
    rows = []
    for name in planner_names():
        entry = PLANNERS.get(name)
        weights = entry.files() if entry else "its own (--checkpoint)"
        rows.append({"name": name, "source": REGISTRY.source(name), "checkpoints": weights})
    if as_json:
        print(json.dumps(rows, indent=2))
        return
    t = Table(title="planners (--planner)", expand=False)
    for c in ("name", "source", "checkpoints"):
        t.add_column(c)
    for r in rows:
        t.add_row(r["name"], "built-in" if r["source"].startswith("built-in") else r["source"], r["checkpoints"])
    Console().print(t)
