"""Modbus peers that behave like the grippers, for tests and for bringing a cell up without hardware:
a real pymodbus server (Modbus TCP or RTU framing over TCP) whose registers follow a model of the device
over time. `targo drivers emulate robotiq-2f|onrobot-rg` serves one by hand.

Robotiq 2F: activation takes `activation_time`; the fingers travel at a speed set by rSP;
closing stops on an object at `object_at` (a gPO count) with gOBJ 2, else at the request with gOBJ 3; a
command before activation sets gFLT 0x07; an injected fault stops the motion (a major one until rACT is
cleared and set again). OnRobot RG: holding registers, a grip command makes it busy for the travel
time, stopping on an object at `object_width`.
"""

from __future__ import annotations

import asyncio
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from targo.core.teardown import best_effort
from targo.drivers.robotiq import COMMAND_ADDRESS, MAJOR_FAULTS, STATUS_ADDRESS, Status, decode_command, encode_status


@dataclass
class RobotiqModel:
    """The register behaviour of a Robotiq 2F over time (positions in gPO counts, 0 open .. 255 closed)."""

    activation_time: float = 0.3
    stroke_time: float = 0.6  # s for the full stroke at rSP 255
    object_at: int | None = None  # closing stops here with gOBJ 2 (None: nothing between the fingers)
    fault_on_close: int | None = None  # raise this gFLT when a closing motion is commanded (fault drills)
    clock: Callable[[], float] = time.monotonic
    command: dict = field(default_factory=lambda: decode_command([0, 0, 0]))
    activated: bool = False
    state: int = 0
    object: int = 0
    fault: int = 0
    position: float = 0.0
    requested: int = 0
    _activating_since: float | None = None
    _last: float | None = None
    log: list = field(default_factory=list)  # every command written, for tests

    def inject_fault(self, code: int) -> None:
        self.update()
        self.fault = code

    def write(self, values: list[int]) -> None:
        self.update()
        new = decode_command(list(values) + [0] * (3 - len(values)))
        self.log.append(new)
        was_active = self.command["activate"]
        self.command = new
        if not new["activate"]:
            self.activated, self.state, self.object, self._activating_since = False, 0, 0, None
            if self.fault in MAJOR_FAULTS or self.fault == 0x07:
                self.fault = 0  # rACT low: the first half of a reset
            if new["go"]:
                self.fault = 0x07  # a motion request without the activation bit
            return
        if not was_active:  # rising edge: (re)activate, which also clears a major fault
            self.fault = 0 if self.fault in MAJOR_FAULTS or self.fault == 0x07 else self.fault
            self.state, self._activating_since = 1, self.clock()
        if new["go"]:
            if not self.activated:
                self.fault = 0x07 if self.state != 1 else 0x05
                return
            self.requested, self.object = new["position"], 0
            if self.fault_on_close is not None and new["position"] > self.position:
                self.fault = self.fault_on_close

    def update(self) -> None:
        now = self.clock()
        dt = 0.0 if self._last is None else now - self._last
        self._last = now
        if (
            self.state == 1
            and self._activating_since is not None
            and now - self._activating_since >= self.activation_time
        ):
            self.state, self.activated, self._activating_since = 3, True, None
            self.position, self.requested, self.object = 0.0, 0, 3
        if not (self.activated and self.command["go"]) or self.fault in MAJOR_FAULTS or self.object != 0:
            return
        rate = 255.0 / self.stroke_time * (0.3 + 0.7 * self.command["speed"] / 255.0)
        target = float(self.requested)
        step = rate * dt
        closing = target > self.position
        if (
            closing
            and self.object_at is not None
            and self.position <= self.object_at <= target
            and self.position + step >= self.object_at
        ):
            self.position, self.object = float(self.object_at), 2
        elif abs(target - self.position) <= step:
            self.position, self.object = target, 3
        else:
            self.position += step if closing else -step

    def registers(self) -> list[int]:
        self.update()
        return encode_status(
            Status(
                self.activated,
                bool(self.command["go"]),
                self.state,
                self.object,
                self.fault,
                0,
                self.requested,
                int(round(self.position)),
                40 if self.object == 2 else 0,
            )
        )


@dataclass
class OnRobotModel:
    """OnRobot RG2 / RG6 over Modbus TCP: widths and forces in 1/10 mm and 1/10 N."""

    max_width: int = 1100  # RG2 (RG6: 1600)
    travel_time: float = 0.5  # s for the full stroke
    object_width: int | None = None  # a grip stops here (1/10 mm) with grip detected
    clock: Callable[[], float] = time.monotonic
    width: float = 1100.0
    target: float = 1100.0
    busy_until: float = 0.0
    grip: bool = False
    safety_error: bool = False
    log: list = field(default_factory=list)

    def write(self, address: int, values: list[int]) -> None:
        regs = dict(zip(range(address, address + len(values)), values))
        self.log.append(regs)
        if regs.get(2) in (1, 16) and not self.safety_error and self.clock() >= self.busy_until:
            target = min(max(int(regs.get(1, self.target)), 0), self.max_width)
            stop = target
            self.grip = False
            if self.object_width is not None and target < self.object_width <= self.width:
                stop, self.grip = self.object_width, True
            self.busy_until = self.clock() + self.travel_time * abs(self.width - stop) / self.max_width
            self.target = stop
        elif regs.get(2) == 8:
            self.busy_until = 0.0
            self.target = self.width

    def read(self) -> dict[int, int]:
        now = self.clock()
        if now >= self.busy_until:
            self.width = self.target
        status = (
            int(now < self.busy_until) | int(self.grip and now >= self.busy_until) << 1 | int(self.safety_error) << 6
        )
        return {258: 0, 267: int(round(self.width)), 268: status, 275: int(round(self.width))}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ModbusEmulator:
    """A pymodbus server in a thread of its own, serving `model` as device `device_id`.

    framer "socket" is Modbus TCP; "rtu" is RTU frames (CRC, no MBAP header) over TCP, what the Robotiq RS-485
    URCap tunnels and what a serial client reaches through pyserial's socket:// URL. `drop()` closes the server
    and every connection (a pulled cable); `start()` again serves on the same port.
    """

    def __init__(
        self,
        kind: str,
        model,
        device_id: int,
        framer: str = "socket",
        host: str = "127.0.0.1",
        port: int | None = None,
        drop_on_close: bool = False,
    ):
        if kind not in ("robotiq-2f", "onrobot-rg"):
            raise ValueError(f"no emulator for {kind!r}")
        self.kind, self.model, self.device_id, self.framer = kind, model, device_id, framer
        self.host, self.port = host, port or free_port()
        self.drop_on_close = drop_on_close  # pull the cable when a closing command arrives (fault drills)
        self._lock = threading.Lock()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._server: Any = None  # pymodbus's ModbusTcpServer, built on the server's loop
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------------ the device's memory
    def _device(self):
        from pymodbus.simulator import DataType, SimData, SimDevice

        if self.kind == "robotiq-2f":
            blocks = [
                SimData(COMMAND_ADDRESS, count=3, values=0, datatype=DataType.REGISTERS),
                SimData(STATUS_ADDRESS, count=3, values=0, datatype=DataType.REGISTERS),
            ]
        else:
            blocks = [
                SimData(0, count=3, values=0, datatype=DataType.REGISTERS),
                SimData(258, count=18, values=0, datatype=DataType.REGISTERS),
            ]
        return SimDevice(id=self.device_id, simdata=blocks, action=self._action)

    async def _action(self, function_code, start_address, address, count, registers, set_values):
        dropping = False
        with self._lock:
            if self.kind == "robotiq-2f":
                if set_values is not None and address == COMMAND_ADDRESS:
                    command = decode_command(list(set_values))
                    if self.drop_on_close and command["go"] and command["position"] > self.model.position:
                        threading.Thread(target=self.drop, daemon=True).start()
                        dropping = True
                    self.model.write(list(set_values))
                status = self.model.registers()
                for i, v in enumerate(status):
                    registers[STATUS_ADDRESS - start_address + i] = v
            else:
                if set_values is not None and address < 3:
                    self.model.write(address, list(set_values))
                for a, v in self.model.read().items():
                    registers[a - start_address] = v
        if dropping:  # no answer: the request dies with the connection
            await asyncio.sleep(30)
        return None

    # ------------------------------------------------------------------ serving
    def start(self) -> ModbusEmulator:
        from pymodbus import FramerType
        from pymodbus.server import ModbusTcpServer

        with socket.socket() as probe:  # pymodbus reuses the port: a taken one would be shared silently
            probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # old connections may linger (TIME_WAIT)
            probe.bind((self.host, self.port))
        ready = threading.Event()
        self._error: Exception | None = None
        framer = FramerType.SOCKET if self.framer == "socket" else FramerType.RTU

        async def serve():
            server = self._server = ModbusTcpServer(self._device(), framer=framer, address=(self.host, self.port))
            self._loop = asyncio.get_running_loop()
            task = asyncio.create_task(server.serve_forever())
            for _ in range(200):  # until the port is open
                try:
                    with socket.create_connection((self.host, self.port), timeout=0.05):
                        break
                except OSError:
                    await asyncio.sleep(0.01)
            ready.set()
            await task

        def run():
            try:
                asyncio.run(serve())
            except asyncio.CancelledError:  # shut down
                pass
            except Exception as e:  # it could not serve (the port is taken): start() raises it
                self._error = e
            finally:
                ready.set()

        self._thread = threading.Thread(target=run, daemon=True, name=f"{self.kind}-emulator")
        self._thread.start()
        ready.wait(5)
        if self._error is not None or not self.running:
            self._thread.join(1)
            raise OSError(f"cannot serve {self.kind} on {self.host}:{self.port}: {self._error or 'not listening'}")
        return self

    @property
    def running(self) -> bool:
        if self._thread is None or not self._thread.is_alive():
            return False
        try:
            with socket.create_connection((self.host, self.port), timeout=0.2):
                return True
        except OSError:
            return False

    def drop(self) -> None:
        """Shut the server and its connections down, as if the cable were pulled."""
        if self._loop is not None and self._server is not None and self._loop.is_running():
            server, loop = self._server, self._loop
            best_effort(
                lambda: asyncio.run_coroutine_threadsafe(server.shutdown(), loop).result(5), "emulator shutdown"
            )
        if self._thread is not None:
            self._thread.join(5)
        self._loop = self._server = self._thread = None

    stop = drop

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()
