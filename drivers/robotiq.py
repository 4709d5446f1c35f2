"""Robotiq 2F-85 / 2F-140 over Modbus: RTU on RS-485 (serial, 115200 8N1), RTU
tunnelled over TCP (the RS-485 URCap, port 54321), or Modbus TCP; device id 9.

Registers: commands from 1000 (byte 0 action request rACT | rGTO << 3 | rATR << 4 | rARD << 5, bytes 1-2
reserved, byte 3 rPR position 0 open .. 255 closed, byte 4 rSP speed, byte 5 rFR force), status from 2000
(byte 0 gACT | gGTO << 3 | gSTA << 4 | gOBJ << 6, byte 1 reserved, byte 2 fault (gFLT low nibble, kFLT
high), byte 3 gPR, byte 4 gPO position, byte 5 gCU current). Two bytes per register, high byte first.

The codec (`command_registers`, `decode_status`) is plain functions, shared with the emulator
(`targo.drivers.emulators`), so the driver is tested against a real pymodbus server speaking the same frames.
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

COMMAND_ADDRESS = 1000
STATUS_ADDRESS = 2000
DEFAULT_DEVICE_ID = 9
STROKES = {"2f-85": 0.085, "2f-140": 0.140}
FORCE_RANGE = {"2f-85": (20.0, 235.0), "2f-140": (10.0, 125.0)}  # N at rFR 0 and 255 (datasheet ranges)
SPEED_RANGE = {"2f-85": (0.020, 0.150), "2f-140": (0.030, 0.250)}  # m/s at rSP 0 and 255

FAULTS = {
    0x05: "action delayed: the activation must finish first",
    0x07: "the activation bit must be set before any action",
    0x08: "over temperature: let it cool",
    0x09: "no communication for at least 1 s",
    0x0A: "under voltage: check the supply (needs a reset)",
    0x0B: "automatic release in progress (needs a reset)",
    0x0C: "internal fault (needs a reset)",
    0x0D: "activation fault: check for interference with the fingers (needs a reset)",
    0x0E: "overcurrent (needs a reset)",
    0x0F: "automatic release completed (needs a reset)",
}
MAJOR_FAULTS = frozenset(range(0x0A, 0x10))


@dataclass(frozen=True)
class Status:
    activated: bool  # gACT
    going: bool  # gGTO
    state: int  # gSTA: 0 reset, 1 activating, 3 activation done
    object: int  # gOBJ: 0 moving, 1 stopped opening on contact, 2 stopped closing on contact, 3 at the request
    fault: int  # gFLT
    controller_fault: int  # kFLT
    requested: int  # gPR
    position: int  # gPO
    current: int  # gCU

    @property
    def ready(self) -> bool:
        return self.activated and self.state == 3


def command_registers(activate: bool, go: bool, position: int, speed: int, force: int) -> list[int]:
    """The three command registers from 1000."""
    for name, v in (("position", position), ("speed", speed), ("force", force)):
        if not 0 <= int(v) <= 255:
            raise ValueError(f"{name} {v} is outside 0..255")
    action = (int(activate) | int(go) << 3) & 0x39
    return [action << 8, int(position) & 0xFF, (int(speed) & 0xFF) << 8 | (int(force) & 0xFF)]


def decode_command(regs: list[int]) -> dict:
    action = regs[0] >> 8
    return {
        "activate": bool(action & 0x01),
        "go": bool(action & 0x08),
        "auto_release": bool(action & 0x10),
        "position": regs[1] & 0xFF,
        "speed": regs[2] >> 8,
        "force": regs[2] & 0xFF,
    }


def encode_status(s: Status) -> list[int]:
    status = int(s.activated) | int(s.going) << 3 | (s.state & 0x3) << 4 | (s.object & 0x3) << 6
    return [
        status << 8,
        ((s.controller_fault & 0xF) << 4 | (s.fault & 0xF)) << 8 | (s.requested & 0xFF),
        (s.position & 0xFF) << 8 | (s.current & 0xFF),
    ]


def decode_status(regs: list[int]) -> Status:
    """The three status registers from 2000; a reply of another length or with a value that is no 16-bit
    register is a DriverError (a peer that is not a 2F gripper, or a damaged frame)."""
    regs = list(regs)
    if len(regs) != 3:
        raise DriverError(f"robotiq-2f: the status reply holds {len(regs)} register(s), not 3")
    if not all(isinstance(r, int) and 0 <= r <= 0xFFFF for r in regs):
        raise DriverError(f"robotiq-2f: the status reply holds a value that is no 16-bit register: {regs}")
    status, fault, pos = regs[0] >> 8, regs[1] >> 8, regs[2]
    return Status(
        bool(status & 0x01),
        bool(status & 0x08),
        (status >> 4) & 0x3,
        (status >> 6) & 0x3,
        fault & 0x0F,
        fault >> 4,
        regs[1] & 0xFF,
        pos >> 8,
        pos & 0xFF,
    )


def fault_message(code: int) -> str:
    return FAULTS.get(code, f"unknown fault 0x{code:02X}")


@dataclass(frozen=True, kw_only=True)
class RobotiqOptions:
    model: Literal["2f-85", "2f-140"] = option("2f-85", "the gripper: its stroke and geometry")
    geometry: GeometryOverrides | None = option(None, GEOMETRY_HELP)
    transport: Literal["rtu", "rtu-over-tcp", "tcp"] = option(
        "rtu", "RS-485 serial, RTU tunnelled in TCP (the URCap, port 54321), or Modbus TCP"
    )
    port: str | int | None = option(None, "serial device (rtu) or TCP port (default 502)")
    host: str | None = option(None, "address (rtu-over-tcp, tcp)")
    baudrate: int = option(115200, "serial speed (rtu)", min=1200, max=4_000_000)
    device_id: int = option(DEFAULT_DEVICE_ID, "Modbus device id", min=0, max=247)
    timeout: float = option(0.5, "seconds per request", min=0.01, max=60.0)
    open_count: int = option(0, "gPO at fully open (the width calibration)", min=0, max=255)
    closed_count: int = option(255, "gPO at fully closed", min=0, max=255)
    activation_timeout: float = option(5.0, "seconds for the activation", min=0.1, max=120.0)
    motion_timeout: float = option(5.0, "seconds for a move", min=0.1, max=120.0)
    poll_interval: float = option(0.02, "seconds between status reads while moving", min=0.001, max=1.0)

    def __post_init__(self) -> None:
        if not self.open_count < self.closed_count:
            raise ValueError("needs open_count < closed_count")
        _ = self.link  # a transport without its port or host is refused here, not at connect

    @property
    def link(self) -> LinkSettings:
        return LinkSettings(self.transport, self.port, self.host, self.baudrate, self.timeout)


class RobotiqGripper(Gripper):
    """type = "robotiq-2f". Options: model ("2f-85" | "2f-140"), transport ("rtu" | "rtu-over-tcp" | "tcp"),
    port (serial device, or TCP port), host, baudrate (115200), device_id (9), timeout (s per request),
    open_count / closed_count (gPO at fully open / closed: the width calibration), activation_timeout,
    motion_timeout (s)."""

    name = "robotiq-2f"
    Options = RobotiqOptions

    def __init__(self, options: dict | RobotiqOptions, context: DriverContext):
        super().__init__()
        o = self.options = self.parse(options)
        self.model = o.model
        self.stroke = STROKES[self.model]  # the counts' scale; the planners read `geometry`
        self.geometry = declared_geometry(f"robotiq-{self.model}", o.geometry)
        self.device_id = o.device_id
        self.open_count, self.closed_count = o.open_count, o.closed_count
        self.activation_timeout, self.motion_timeout, self.poll_interval = (
            o.activation_timeout,
            o.motion_timeout,
            o.poll_interval,
        )
        self.link = ModbusLink(o.link, self.name, self.device_id)
        self._speed, self._force = 255, 255

    # ------------------------------------------------------------------ connection and registers
    def connect(self) -> None:
        self.link.open()
        self._connected = True
        self.status()  # a port that opens is not yet a gripper that answers

    def disconnect(self) -> None:
        self.link.close()
        self._connected = False

    def status(self) -> Status:
        self._require_connected()
        r = self.link.call("status read", "read_input_registers", STATUS_ADDRESS, count=3)
        return decode_status(list(r.registers))

    def _command(self, activate: bool, go: bool, position: int) -> None:
        regs = command_registers(activate, go, position, self._speed, self._force)
        self._require_connected()
        self.link.call("command write", "write_registers", COMMAND_ADDRESS, regs)

    def _check(self, s: Status) -> None:
        if s.fault in MAJOR_FAULTS or s.fault in (0x08, 0x09):
            log.warning("%s: fault 0x%02X: %s", self.name, s.fault, fault_message(s.fault))
            raise GripperFault(f"{self.name}: fault 0x{s.fault:02X}: {fault_message(s.fault)}", s.fault)
        if s.controller_fault:
            raise GripperFault(f"{self.name}: controller fault kFLT {s.controller_fault}", s.fault)

    def _wait(self, done, timeout: float, what: str) -> Status:
        deadline = time.monotonic() + timeout
        while True:
            s = self.status()
            self._check(s)
            if done(s):
                return s
            if time.monotonic() > deadline:
                raise DriverError(
                    f"{self.name}: {what} did not finish within {timeout:g} s "
                    f"(gSTA {s.state}, gOBJ {s.object}, gFLT 0x{s.fault:02X})"
                )
            time.sleep(self.poll_interval)

    # ------------------------------------------------------------------ the Gripper interface
    def activate(self) -> None:
        """Clear rACT, set it, and wait for gSTA = 3. A rising edge on rACT is also the reset of a major fault."""
        s = self.status()
        if s.ready and not s.fault:
            return
        self._command(False, False, 0)
        self._command(True, False, 0)
        self._wait(lambda st: st.ready, self.activation_timeout, "activation")

    def reset(self) -> None:
        """Clear a fault: rACT low, then activate again."""
        self._command(False, False, 0)
        time.sleep(self.poll_interval)
        self.activate()

    def _require_ready(self) -> None:
        s = self.status()
        self._check(s)
        if not s.ready:
            raise DriverError(f"{self.name}: not activated (gSTA {s.state}); activate it first")

    def count_for_width(self, width: float) -> int:
        frac = min(max(width / self.stroke, 0.0), 1.0)
        return int(round(self.closed_count - frac * (self.closed_count - self.open_count)))

    def width_for_count(self, count: int) -> float:
        frac = (self.closed_count - count) / (self.closed_count - self.open_count)
        return float(min(max(frac, 0.0), 1.0) * self.stroke)

    def _move(self, position: int) -> Status:
        self._require_ready()
        self._command(True, True, position)
        # gOBJ reads 0 while moving; wait until the echo of the request shows the new one first
        return self._wait(lambda s: s.requested == position and s.object != 0, self.motion_timeout, "the motion")

    def open(self, width: float | None = None) -> None:
        self._speed, self._force = 255, 128
        self._move(self.open_count if width is None else self.count_for_width(width))

    def grasp(self, force: float = 20.0, speed: float = 0.05) -> GraspState:
        f_lo, f_hi = FORCE_RANGE[self.model]
        v_lo, v_hi = SPEED_RANGE[self.model]
        self._force = int(round(255 * min(max((force - f_lo) / (f_hi - f_lo), 0.0), 1.0)))
        self._speed = int(round(255 * min(max((speed - v_lo) / (v_hi - v_lo), 0.0), 1.0)))
        s = self._move(255)  # close all the way; the fingers stop on the object
        return GraspState(self.width_for_count(s.position), s.object == 2)

    def width(self) -> float:
        return self.width_for_count(self.status().position)
