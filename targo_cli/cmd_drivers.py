"""`targo drivers list`: the drivers a cell config can name."""

from __future__ import annotations

import typer

app = typer.Typer(help="Camera, arm and gripper drivers (built-in and plugins).", no_args_is_help=True)


@app.command("list")
def list_cmd() -> None:
    """Every driver `type` a cell config can use, by kind, with where it comes from."""
    from rich.console import Console
    from rich.table import Table

    from targo.drivers.registry import all_drivers

    t = Table(title="drivers (cell.toml: [camera|arm|gripper] type = ...)")
    for c in ("kind", "type", "source"):
        t.add_column(c)
    for kind, name, source in all_drivers():
        t.add_row(kind, name, source)
    Console().print(t)
