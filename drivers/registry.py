"""Drivers by name: the cell config says `type = "..."` per device and this module builds it.

Built-ins are listed here as import strings so nothing heavy loads until a driver is built. Third-party
packages add drivers through the entry-point group `targo.drivers`, named "<kind>.<type>", e.g.

    [project.entry-points."targo.drivers"]
    "gripper.my-gripper" = "my_pkg.gripper:MyGripper"

A driver class takes `(options, context: DriverContext)`: its config table as its `Options` dataclass (read
and checked when the cell config is loaded; a plugin that declares no Options gets the table as a dict), and
what the drivers of one cell share (the config's folder; the simulated camera, arm and gripper share one
PyBullet world through it).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from targo.core.errors import ConfigError, TargoError, UnknownNameError
from targo.core.gripper import GripperGeometry
from targo.core.options import describe, parse_options
from targo.core.registry import Registry
from targo.drivers.base import NoOptions
from targo.drivers.context import DriverContext
from targo.drivers.driver_errors import driver_failure, guard

KINDS = ("camera", "arm", "gripper")
ENTRY_POINT_GROUP = "targo.drivers"

BUILTIN: dict[tuple[str, str], str] = {
    ("camera", "sim"): "targo.drivers.sim.devices:SimCamera",
    ("camera", "sim-wrist"): "targo.drivers.sim.devices:SimWristCamera",
    ("camera", "replay"): "targo.drivers.replay_camera:ReplayCamera",
    ("camera", "realsense"): "targo.drivers.realsense:RealSenseCamera",
    ("camera", "realsense-bag"): "targo.drivers.realsense:RealSenseBagCamera",
    ("arm", "sim"): "targo.drivers.sim.devices:SimArm",
    ("arm", "ur-rtde"): "targo.drivers.ur_rtde:URArm",
    ("arm", "kinematic"): "targo.drivers.kinematic_arm:KinematicArm",
    ("gripper", "sim"): "targo.drivers.sim.devices:SimGripper",
    ("gripper", "robotiq-2f"): "targo.drivers.robotiq:RobotiqGripper",
    ("gripper", "onrobot-rg"): "targo.drivers.onrobot:OnRobotGripper",
}


REGISTRIES = {
    kind: Registry(
        f"{kind} driver",
        {t: target for (k, t), target in BUILTIN.items() if k == kind},
        group=ENTRY_POINT_GROUP,
        prefix=f"{kind}.",
    )
    for kind in KINDS
}


def known_types(kind: str) -> list[str]:
    return REGISTRIES[kind].names()


def all_drivers() -> list[tuple[str, str, str]]:
    """(kind, type, where it comes from) for `targo drivers list`."""
    return sorted((kind, t, reg.source(t)) for kind, reg in REGISTRIES.items() for t in reg.names())


def driver_class(kind: str, type_name: str):
    if kind not in KINDS:
        raise UnknownNameError("driver kind", kind, KINDS)
    return REGISTRIES[kind].load(type_name)


def options_class(cls: Any) -> type | None:
    """A driver class's Options dataclass, or None for a plugin that declares none (or only NoOptions'
    empty one, when it does not derive from the bases)."""
    opts = getattr(cls, "Options", None)  # a plugin need not derive from the bases that declare it
    declared = isinstance(opts, type) and dataclasses.is_dataclass(opts) and opts is not NoOptions
    return opts if declared else None


def driver_options(kind: str, type_name: str) -> list[dict]:
    """The options a driver's config table takes (name, type, default, help, bounds), from its Options
    dataclass; a plugin without one says nothing (an empty list)."""
    opts = options_class(driver_class(kind, type_name))
    return describe(opts) if opts is not None else []


@dataclass(frozen=True)
class DriverSection:
    """A [camera], [arm] or [gripper] table, checked: the driver's kind and type, and its options as the
    driver's Options dataclass (a dict for a plugin that declares none)."""

    kind: str
    type: str
    options: Any


def driver_section(kind: str, table: dict) -> DriverSection:
    """A driver table checked against its driver (built-in or plugin): a one-line ConfigError for an unknown
    type or a bad option."""
    if kind not in KINDS:
        raise UnknownNameError("driver kind", kind, KINDS)
    if not isinstance(table, dict):
        raise ConfigError(f"[{kind}] must be a table")
    if "type" not in table:
        raise ConfigError(f"[{kind}] needs a 'type' (known: {', '.join(known_types(kind))})")
    type_name = table["type"]
    if not isinstance(type_name, str):
        raise ConfigError(f"[{kind}] type: expected a string, got {type_name!r}")
    cls = driver_class(kind, type_name)
    if not isinstance(cls, type):
        raise ConfigError(
            f"{kind} driver {type_name!r} is a {type(cls).__name__}, not a class (a targo.drivers.base."
            f"{INTERFACES[kind]})"
        )
    rest = {k: v for k, v in table.items() if k != "type"}
    opts = options_class(cls)
    return DriverSection(kind, type_name, parse_options(opts, rest, f"[{kind}]") if opts is not None else rest)


INTERFACES = {"camera": "Camera", "arm": "Arm", "gripper": "Gripper"}


def make_driver(section: DriverSection, context: DriverContext):
    """Build (not connect) the driver a checked section names, its interface calls guarded (`guard`):
    whatever a driver raises is a DriverError naming it."""
    kind, type_name = section.kind, section.type
    cls = driver_class(kind, type_name)
    try:
        device = cls(section.options, context)
    except TargoError:
        raise
    except Exception as e:
        raise driver_failure(kind, type_name, "constructor", e) from e
    if kind == "gripper" and not isinstance(getattr(device, "geometry", None), GripperGeometry):
        raise ConfigError(
            f"gripper driver {type_name!r} declares no geometry: its constructor sets `geometry` (a "
            "targo.core.gripper.GripperGeometry, e.g. GRIPPER_MODELS['robotiq-2f-85']), the hand the planners plan for"
        )
    return guard(device, kind, type_name)
