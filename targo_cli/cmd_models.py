"""`targo models list`: the checkpoints found and what they say about themselves."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Optional

import typer

app = typer.Typer(help="Model checkpoints (targo format; official GIGA / VGN state dicts load too).",
                  no_args_is_help=True)


@app.command("list")
def list_cmd(
    dirs: Annotated[Optional[list[Path]], typer.Argument(help="Folders to search (default: checkpoints/ here and the repository's).")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """Every .pt / .pth found: model, config, training data, metrics, sha256; unreadable files say why."""
    from rich.console import Console
    from rich.table import Table

    from targo.models.checkpoints import find_checkpoints
    from targo.models.planners import checkpoint_dirs

    found = find_checkpoints(list(dirs or checkpoint_dirs()))
    if as_json:
        print(json.dumps([{"path": str(p), "ok": m is not None, "note": note, **(m or {})} for p, m, note in found],
                         indent=2, default=str))
        return
    console = Console()
    if not found:
        console.print(f"no checkpoints under {', '.join(str(d) for d in (dirs or checkpoint_dirs()))}")
        return
    t = Table(title="checkpoints")
    for c in ("file", "model", "config", "training", "metrics", "sha256", "created"):
        t.add_column(c)
    for p, m, note in found:
        if m is None:
            t.add_row(str(p), f"[red]{note}[/]", "", "", "", "", "")
            continue
        t.add_row(str(p), m["model"], m["config_name"], json.dumps(m.get("training", {}))[:60],
                  json.dumps(m.get("metrics", {}))[:40], m["sha256"][:12], m.get("created_at", ""))
    console.print(t)
