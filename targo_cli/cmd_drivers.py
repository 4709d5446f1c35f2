"""`targo drivers list | check | emulate`: the drivers a cell config can name, a bring-up check of a cell's
drivers, and gripper emulators to check against."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from targo import exit_codes
from targo.core.errors import ConfigError, TargoError
from targo.drivers.check import check_drivers
from targo.drivers.emulators import ModbusEmulator, OnRobotModel, RobotiqModel
from targo.drivers.registry import all_drivers, driver_options
from targo.drivers.robotiq import STROKES
from targo.models.planning.registry import DEFAULT_PLANNER, default_planner, make_planner
from targo.protocols.cell_config import build_cell, driver_context, load_config
from targo.protocols.preflight import Finding, preflight

app = typer.Typer(
    rich_markup_mode=None, help="Camera, arm and gripper drivers (built-in and plugins).", no_args_is_help=True
)


def option_row(cells: list[str], o: dict) -> str:
    """One option's row of the manual's tables (`cells`: the columns before it): name, type, default, help
    and bounds, as `targo.core.options.describe` gives them."""
    default = "required" if o["required"] else json.dumps(o["default"])
    bounds = [f"min {o['min']}" if o["min"] is not None else "", f"max {o['max']}" if o["max"] is not None else ""]
    what = "; ".join(x for x in [o["help"], ", ".join(b for b in bounds if b)] if x)
    return "| " + " | ".join([*cells, f"`{o['name']}`", o["type"], default, what]) + " |"


def options_markdown() -> str:
    """The manual's table of every built-in driver's options (`targo drivers list --markdown`)."""
    lines = ["| section | type | option | type of value | default | what |", "|---|---|---|---|---|---|"]
    for kind, type_name, source in all_drivers():
        if not source.startswith("built-in"):
            continue
        for o in driver_options(kind, type_name):
            lines.append(option_row([f"[{kind}]", type_name], o))
    return "\n".join(lines) + "\n"


@app.command("list")
def list_cmd(
    as_json: Annotated[
        bool, typer.Option("--json", help="Print JSON with each driver's options (type, default, bounds).")
    ] = False,
    markdown: Annotated[
        bool, typer.Option("--markdown", help="Print the manual's table of the built-in drivers' options.")
    ] = False,
) -> None:
    """Every driver `type` a cell config can use, by kind, with where it comes from."""
    if markdown:
        print(options_markdown(), end="")
        return
    if as_json:
        rows = []
        for k, t, s in all_drivers():
            try:  # one broken plugin is reported in its own entry, the others listed as usual
                rows.append({"kind": k, "type": t, "source": s, "options": driver_options(k, t)})
            except ConfigError as e:
                rows.append({"kind": k, "type": t, "source": s, "options": [], "error": str(e)})
        print(json.dumps(rows, indent=2))
        return

    t = Table(title="drivers (cell.toml: [camera|arm|gripper] type = ...)")
    for c in ("kind", "type", "source"):
        t.add_column(c)
    for kind, name, source in all_drivers():
        t.add_row(kind, name, source)
    Console().print(t)


@app.command("check")
def check_cmd(
    cell: Annotated[Path | None, typer.Option(help="Cell config (default: the built-in sim cell).")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON instead of a table.")] = False,
    no_gripper_motion: Annotated[
        bool, typer.Option("--no-gripper-motion", help="Do not activate, open or close the gripper.")
    ] = False,
    planner: Annotated[
        str | None,
        typer.Option(help="The planner whose checkpoint's hand is checked against the cell's (default: the default)."),
    ] = None,
    checkpoint: Annotated[Path | None, typer.Option(help="That planner's checkpoint.")] = None,
) -> None:
    """The pre-flight: connect each configured driver, read one frame or state, activate and open/close the
    gripper (the arm never moves); then what would stop a real run: the calibration file, the SAM weights,
    the workspace corners, the container and home inside [safety] and within the arm's reach, the planner's
    hand. Each failure is one line saying what to change. Exit 3 if any failed (warnings do not)."""

    config = load_config(cell)
    results = check_drivers(config.drivers, driver_context(config), move_gripper=not no_gripper_motion)
    planner_obj, name = None, ""
    if planner is not None or checkpoint is not None:
        name = planner or DEFAULT_PLANNER
        planner_obj = make_planner(name, checkpoint)
    else:
        planner_obj, name, _ = default_planner()
    findings = _preflight(config, planner_obj, name, all(r.ok for r in results))
    rows = [r.to_dict() for r in results] + [
        {"kind": "preflight", "type": f.check, "ok": f.ok, "detail": f.detail, "severity": "" if f.ok else f.severity}
        for f in findings
    ]
    if as_json:
        print(json.dumps(rows, indent=2))
    else:
        t = Table(title=f"drivers of {cell or 'the built-in sim cell'}")
        for c in ("kind", "type", "", "detail", "s"):
            t.add_column(c)
        for r in rows:
            mark = (
                "[green]ok[/]"
                if r["ok"]
                else ("[yellow]warning[/]" if r.get("severity") == "warn" else "[red]FAILED[/]")
            )
            seconds = f"{r['seconds']:.2f}" if "seconds" in r else ""
            t.add_row(r["kind"], escape(r["type"]), mark, escape(r["detail"]), seconds)
        Console().print(t)
    if not all(r["ok"] or r.get("severity") == "warn" for r in rows):
        raise typer.Exit(code=exit_codes.DEVICE)


def _preflight(config, planner, planner_name: str, connected: bool) -> list:
    """The pre-flight findings on the cell built again (its drivers connected; nothing moves)."""
    if not connected:
        return preflight(config, None)
    try:
        the_cell = build_cell(config)
    except TargoError as e:  # a calibration file that does not load, a limit that cannot be built
        return [*preflight(config, None)[:-1], Finding("calibration", False, str(e))]
    try:
        return preflight(config, the_cell, planner, planner_name)
    finally:
        the_cell.disconnect()


@app.command("emulate")
def emulate_cmd(
    device: Annotated[str, typer.Argument(help="robotiq-2f or onrobot-rg.")],
    port: Annotated[int, typer.Option(min=1, max=65535, help="TCP port to serve on (127.0.0.1).")] = 5020,
    framer: Annotated[
        str,
        typer.Option(
            help="socket (Modbus TCP) or rtu (RTU frames over TCP, as the Robotiq "
            "RS-485 URCap; a serial client reaches it at socket://HOST:PORT)."
        ),
    ] = "socket",
    device_id: Annotated[
        int | None, typer.Option(min=0, max=247, help="Modbus device id (default: 9 Robotiq, 65 OnRobot).")
    ] = None,
    object_at: Annotated[
        float | None,
        typer.Option(help="Width (m) at which closing meets an object (default: nothing between the fingers)."),
    ] = None,
) -> None:
    """Serve a gripper emulator (a real pymodbus server) until Ctrl-C, to bring a cell up without hardware."""

    if object_at is not None and not (math.isfinite(object_at) and 0.0 <= object_at <= 0.2):
        raise ConfigError(f"--object-at must be a width from 0 to 0.2 m, got {object_at}")
    if framer not in ("socket", "rtu"):
        raise ConfigError(f"unknown framer {framer!r} (socket, rtu)")
    model: RobotiqModel | OnRobotModel
    if device == "robotiq-2f":
        at = None if object_at is None else int(round(255 * (1 - min(max(object_at / STROKES["2f-85"], 0), 1))))
        model, dev_id = RobotiqModel(object_at=at), device_id or 9
    elif device == "onrobot-rg":
        model = OnRobotModel(object_width=None if object_at is None else int(round(object_at * 10000)))
        dev_id = device_id or 65
    else:
        raise ConfigError(f"no emulator for {device!r} (robotiq-2f, onrobot-rg)")
    emu = ModbusEmulator(device, model, dev_id, framer=framer, port=port)
    try:
        emu.start()
    except OSError as e:
        raise ConfigError(f"cannot serve on 127.0.0.1:{port}: {e}") from None
    print(
        f"serving {device} ({'Modbus TCP' if framer == 'socket' else 'RTU over TCP'}) on 127.0.0.1:{port}, "
        f"device id {dev_id}; Ctrl-C stops",
        flush=True,
    )
    try:
        while emu.running:
            time.sleep(0.5)
    finally:
        emu.stop()
