"""`targo protocol status | report`: where a protocol stands and its success rates."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from targo.comparison import comparison_table
from targo.core.errors import ConfigError, StorageError
from targo.protocols.protocol import ProtocolRun
from targo.protocols.report import compare_trials, report, status
from targo.protocols.statistics import Comparisons
from targo.protocols.tracker import TrialRow

app = typer.Typer(
    rich_markup_mode=None, help="Protocol progress and results from LOGS/PROTOCOL/trials.csv.", no_args_is_help=True
)

ProtocolOpt = Annotated[str, typer.Option(help="Protocol name.")]
LogsOpt = Annotated[Path, typer.Option(help="Logs directory.")]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print JSON instead of a table.")]


def _rows(logs: Path, protocol: str) -> list[TrialRow]:
    tracker = ProtocolRun(logs, protocol).tracker()
    if not tracker.path.exists():
        raise StorageError(f"no trials recorded for protocol {protocol!r} ({tracker.path} does not exist)")
    return tracker.rows()


@app.command("status")
def status_cmd(protocol: ProtocolOpt = "default", logs: LogsOpt = Path("logs"), as_json: JsonOpt = False) -> None:
    """Trials per level and planner against the paper's target of 10 rounds each."""

    rows = status(_rows(logs, protocol))
    if as_json:
        print(json.dumps({"protocol": protocol, "status": rows}, indent=2))
        return
    t = Table(title=f"protocol {protocol}: trials against {rows[0]['target'] if rows else 10} per level")
    for c in ("planner", "level", "trials", "aborted", "remaining"):
        t.add_column(c, justify="right" if c in ("trials", "aborted", "remaining") else "left")
    for r in rows:
        t.add_row(
            r["planner"],
            r["level"],
            str(r["trials"]),
            str(r["aborted"]),
            "[green]done[/]" if r["remaining"] == 0 else str(r["remaining"]),
        )
    Console().print(t)


ProtocolsOpt = Annotated[
    list[str] | None, typer.Option("--protocol", help="Protocol name (repeat to report several together).")
]
CompareOpt = Annotated[
    bool,
    typer.Option(
        "--compare",
        help="Also compare the planners on the trials they share (same level and seed): difference, 95% CI, "
        "exact McNemar p.",
    ),
]
ReferenceOpt = Annotated[
    str | None, typer.Option(help="The planner --compare compares with [default: targo-net, else the first].")
]


@app.command("report")
def report_cmd(
    protocol: ProtocolsOpt = None,
    logs: LogsOpt = Path("logs"),
    as_json: JsonOpt = False,
    compare: CompareOpt = False,
    reference: ReferenceOpt = None,
) -> None:
    """Success rate per level and planner with 95% Wilson intervals (and per 0.1 occlusion bin)."""

    names = protocol or ["default"]
    rows = [row for name in names for row in _rows(logs, name)]
    rep = report(rows)
    if compare:
        try:
            comparisons = compare_trials(rows, reference)
            rep["comparisons"] = comparisons.to_dict()
        except ValueError as e:
            raise ConfigError(f"--reference: {e}") from None
    if as_json:
        print(json.dumps({"protocol": names[0] if len(names) == 1 else names, **rep}, indent=2))
        return
    console = Console()
    t = Table(title=f"protocol {', '.join(names)}: grasp success rate (95% Wilson interval)")
    for c in ("planner", "level", "trials", "successes", "rate", "95% CI"):
        t.add_column(c, justify="left" if c in ("planner", "level") else "right")
    for r in rep["levels"]:
        rate = "-" if r["success_rate"] is None else f"{100 * r['success_rate']:.1f}%"
        t.add_row(
            r["planner"],
            r["level"],
            str(r["trials"]),
            str(r["successes"]),
            rate,
            f"{100 * r['ci95'][0]:.1f}-{100 * r['ci95'][1]:.1f}%",
        )
    console.print(t)
    for planner, reasons in rep["failure_reasons"].items():
        console.print(
            f"{planner} failures: " + ", ".join(f"{k} {v}" for k, v in sorted(reasons.items(), key=lambda kv: -kv[1]))
        )
    if rep["aborted"]:
        console.print("aborted (not counted): " + ", ".join(f"{k} {v}" for k, v in rep["aborted"].items()))
    if compare:
        console.print(comparison_table(Comparisons.from_dict(rep["comparisons"]), "trials of the same level and seed"))
