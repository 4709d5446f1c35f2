"""Drivers by name: the cell config says `type = "..."` per device and this module builds it.

Built-ins are listed here as import strings so nothing heavy loads until a driver is built. Third-party
packages add drivers through the entry-point group `targo.drivers`, named "<kind>.<type>", e.g.

    [project.entry-points."targo.drivers"]
    "gripper.my-gripper" = "my_pkg.gripper:MyGripper"

A driver class takes `(options: dict, context: DriverContext)`: its config table, and what the drivers of one
cell share (the config's folder; the simulated camera, arm and gripper share one PyBullet world through it).
"""

from __future__ import annotations

import dataclasses

from targo.core.errors import ConfigError, TargoError, UnknownNameError
from targo.core.gripper import GripperGeometry
from targo.core.options import describe
from targo.core.registry import Registry
from targo.drivers.context import DriverContext
from targo.drivers.guard import driver_failure, guard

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


def driver_options(kind: str, type_name: str) -> list[dict]:
    """The options a driver's config table takes (name, type, default, help, bounds), from its Options
    dataclass; a plugin without one says nothing (an empty list)."""
    cls = driver_class(kind, type_name)
    opts = getattr(cls, "Options", None)  # a plugin may declare none
    return describe(opts) if isinstance(opts, type) and dataclasses.is_dataclass(opts) else []


INTERFACES = {"camera": "Camera", "arm": "Arm", "gripper": "Gripper"}


def make_driver(kind: str, options: dict, context: DriverContext):
    """Build (not connect) the driver a config table names, its interface calls guarded (`guard`): whatever a
    driver raises is a DriverError naming it."""
    type_name = options.get("type")
    if not isinstance(type_name, str):
        raise ConfigError(f"[{kind}] needs a string 'type' (known: {', '.join(known_types(kind))})")
    cls = driver_class(kind, type_name)
    if not isinstance(cls, type):
        raise ConfigError(
            f"{kind} driver {type_name!r} is a {type(cls).__name__}, not a class (a targo.drivers.base."
            f"{INTERFACES[kind]})"
        )
    try:
        device = cls({k: v for k, v in options.items() if k != "type"}, context)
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
