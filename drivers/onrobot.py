"""OnRobot RG2 / RG6 over Modbus TCP through the Compute Box or Quick Changer (ecosystem.md §3.2): device
id 65, holding registers. A move is one write of [force (1/10 N), width (1/10 mm), control] at 0 (control
1 = grip, 8 = stop, 16 = grip with the fingertip offset); 267 is the width, 268 the status bits (0 busy,
1 grip detected, 6 safety error). The gripper ignores new commands while busy.
"""

from __future__ import annotations

import time

from targo.drivers.base import GraspState, Gripper
from targo.drivers.modbus import ModbusLink
from targo.errors import ConfigError, DriverError, GripperFault

MODELS = {"rg2": (0.110, 40.0), "rg6": (0.160, 120.0)}  # max width (m), max force (N)
WIDTH, STATUS = 267, 268
BUSY, GRIP, SAFETY = 1 << 0, 1 << 1, 1 << 6


class OnRobotGripper(Gripper):
    """type = "onrobot-rg". Options: model ("rg2" | "rg6"), host (the Compute Box, required), port (502),
    device_id (65), timeout (s per request), motion_timeout (s)."""

    name = "onrobot-rg"
    KNOWN = {"model", "host", "port", "device_id", "timeout", "motion_timeout", "poll_interval"}

    def __init__(self, options: dict, shared: dict):
        super().__init__()
        unknown = set(options) - self.KNOWN
        if unknown:
            raise ConfigError(f"[gripper] onrobot-rg: unknown option(s) {', '.join(sorted(unknown))}")
        self.model = str(options.get("model", "rg2")).lower()
        if self.model not in MODELS:
            raise ConfigError(f"[gripper] onrobot-rg: unknown model {self.model!r} ({', '.join(MODELS)})")
        self.max_width, self.max_force = MODELS[self.model]
        self.options = {**options, "transport": "tcp"}
        if not isinstance(options.get("host"), str):
            raise ConfigError("[gripper] onrobot-rg needs host = \"...\" (the Compute Box, 192.168.1.1 by default)")
        self.device_id = int(options.get("device_id", 65))
        self.motion_timeout = float(options.get("motion_timeout", 5.0))
        self.poll_interval = float(options.get("poll_interval", 0.02))
        self.link = ModbusLink(self.options, self.name, self.device_id)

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
        width, status = self.link.call("status read", "read_holding_registers", WIDTH, count=2).registers
        if status & SAFETY:
            raise GripperFault(f"{self.name}: safety circuit triggered: power-cycle the gripper")
        return status, width

    def _move(self, width_m: float, force_n: float) -> tuple[int, int]:
        width = int(round(1e4 * min(max(width_m, 0.0), self.max_width)))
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
        self._move(self.max_width if width is None else width, self.max_force / 2)

    def grasp(self, force: float = 20.0, speed: float = 0.05) -> GraspState:
        status, width = self._move(0.0, force)
        return GraspState(width / 1e4, bool(status & GRIP))

    def width(self) -> float:
        return self._status()[1] / 1e4
