"""OnRobot RG2 / RG6 over Modbus TCP through the Compute Box or Quick Changer: device
id 65, holding registers. A move is one write of [force (1/10 N), width (1/10 mm), control] at 0 (control
1 = grip, 8 = stop, 16 = grip with the fingertip offset); 267 is the width, 268 the status bits (0 busy,
1 grip detected, 6 safety error). The gripper ignores new commands while busy.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Literal

from targo.core.errors import DriverError, GripperFault
from targo.core.gripper import GeometryOverrides
from targo.core.options import option
from targo.drivers.base import GEOMETRY_HELP, GraspState, Gripper, declared_geometry
from targo.drivers.context import DriverContext
from targo.drivers.modbus import LinkSettings, ModbusLink

log = logging.getLogger(__name__)

MODELS = {"rg2": (0.110, 40.0), "rg6": (0.160, 120.0)}  # max width (m), max force (N)
WIDTH, STATUS = 267, 268
BUSY, GRIP, SAFETY = 1 << 0, 1 << 1, 1 << 6


@dataclass(frozen=True, kw_only=True)
class OnRobotOptions:
    model: Literal["rg2", "rg6"] = option("rg2", "the gripper: its stroke and geometry")
    geometry: GeometryOverrides | None = option(None, GEOMETRY_HELP)
    host: str = option(help="the Compute Box (192.168.1.1 by default)", required=True)
    port: int = option(502, "Modbus TCP port", min=1, max=65535)
    device_id: int = option(65, "Modbus device id", min=0, max=247)
    timeout: float = option(0.5, "seconds per request", min=0.01, max=60.0)
    motion_timeout: float = option(5.0, "seconds for a move", min=0.1, max=120.0)
    poll_interval: float = option(0.02, "seconds between status reads while moving", min=0.001, max=1.0)


class OnRobotGripper(Gripper):
    """type = "onrobot-rg". Options: model ("rg2" | "rg6"), host (the Compute Box, required), port (502),
    device_id (65), timeout (s per request), motion_timeout (s)."""

    name = "onrobot-rg"
    Options = OnRobotOptions

    def __init__(self, options: dict | OnRobotOptions, context: DriverContext):
        super().__init__()
        if isinstance(options, dict) and isinstance(options.get("model"), str):  # "RG6" as printed on it
            options = {**options, "model": options["model"].lower()}
        o = self.options = self.parse(options)
        self.model = o.model
        self.stroke, self.max_force = MODELS[self.model]
        self.geometry = declared_geometry(f"onrobot-{self.model}", o.geometry)
        self.device_id, self.motion_timeout, self.poll_interval = o.device_id, o.motion_timeout, o.poll_interval
        self.link = ModbusLink(LinkSettings("tcp", o.port, o.host, 115200, o.timeout), self.name, self.device_id)

    def connect(self) -> None:
        self.link.open()
        self._connected = True
        self._status()

    def disconnect(self) -> None:
        self.link.close()
        self._connected = False

    def _status(self) -> tuple[int, int]:
        """(status bits, width in 1/10 mm)."""
        self._require_connected()
        regs = list(self.link.call("status read", "read_holding_registers", WIDTH, count=2).registers)
        if len(regs) != 2 or not all(isinstance(r, int) and 0 <= r <= 0xFFFF for r in regs):
            raise DriverError(f"{self.name}: the status reply is {regs}, not 2 registers (width, status)")
        width, status = regs
        if status & SAFETY:
            log.warning("%s: safety circuit triggered", self.name)
            raise GripperFault(f"{self.name}: safety circuit triggered: power-cycle the gripper")
        return status, width

    def _move(self, width_m: float, force_n: float) -> tuple[int, int]:
        width = int(round(1e4 * min(max(width_m, 0.0), self.stroke)))
        force = int(round(10 * min(max(force_n, 0.0), self.max_force)))
        deadline = time.monotonic() + self.motion_timeout
        while self._status()[0] & BUSY:  # a command while busy would be ignored
            if time.monotonic() > deadline:
                raise DriverError(f"{self.name}: still busy after {self.motion_timeout:g} s")
            time.sleep(self.poll_interval)
        self.link.call("command write", "write_registers", 0, [force, width, 16])
        time.sleep(self.poll_interval)
        while True:
            status, now = self._status()
            if not status & BUSY:
                return status, now
            if time.monotonic() > deadline:
                raise DriverError(f"{self.name}: the motion did not finish within {self.motion_timeout:g} s")
            time.sleep(self.poll_interval)

    def activate(self) -> None:
        self._status()  # nothing to activate: an answer without a safety error is ready

    def open(self, width: float | None = None) -> None:
        self._move(self.stroke if width is None else width, self.max_force / 2)

    def grasp(self, force: float = 20.0, speed: float = 0.05) -> GraspState:
        status, width = self._move(0.0, force)
        return GraspState(width / 1e4, bool(status & GRIP))

    def width(self) -> float:
        return self._status()[1] / 1e4
