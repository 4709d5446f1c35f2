"""The Modbus side of the gripper drivers: a pymodbus client from a driver's config table, and calls whose
failures become the toolkit's errors (a refused request a DriverError, a dead link ConnectionLost)."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any, Literal, cast

from targo.core.errors import ConnectionLost, DriverError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LinkSettings:
    """Where a Modbus device is: transport "rtu" (serial `port`, `baudrate`, 8N1), "rtu-over-tcp" (`host`,
    `port`; RTU frames in TCP) or "tcp" (`host`, `port`; Modbus TCP). `timeout`: seconds per request.
    Checked when built, so a link that is made can be opened."""

    transport: Literal["rtu", "rtu-over-tcp", "tcp"]
    port: str | int | None
    host: str | None
    baudrate: int
    timeout: float
    default_port: int = 502

    def __post_init__(self) -> None:
        if self.transport == "rtu":
            if not isinstance(self.port, str) or not self.port:
                raise ValueError('over RTU, port = "/dev/ttyUSB0" (the RS-485 adapter) is required')
        else:
            if not self.host:
                raise ValueError(f'over {self.transport}, host = "..." is required (and port)')
            if self.port is not None and (not isinstance(self.port, int) or not 1 <= self.port <= 65535):
                raise ValueError(f"over {self.transport}, port is a TCP port from 1 to 65535, got {self.port!r}")


def modbus_client(link: LinkSettings):
    """(client, where) for the link."""
    from pymodbus import FramerType
    from pymodbus.client import ModbusSerialClient, ModbusTcpClient

    if link.transport == "rtu":
        return (
            ModbusSerialClient(
                port=cast(str, link.port),  # the options require a device path for rtu
                framer=FramerType.RTU,
                baudrate=link.baudrate,
                bytesize=8,
                parity="N",
                stopbits=1,
                timeout=link.timeout,
                retries=1,
            ),
            f"{link.port} (RTU)",
        )
    port = link.default_port if link.port is None else link.port
    framer = FramerType.SOCKET if link.transport == "tcp" else FramerType.RTU
    return (
        ModbusTcpClient(cast(str, link.host), port=cast(int, port), framer=framer, timeout=link.timeout, retries=1),
        f"{link.host}:{port} ({link.transport})",
    )


class ModbusLink:
    """One device on one Modbus link."""

    def __init__(self, link: LinkSettings, name: str, device_id: int):
        self.link, self.name, self.device_id = link, name, device_id
        self.client: Any = None  # a pymodbus client once open
        self.where = ""

    def open(self) -> None:
        self.client, self.where = modbus_client(self.link)
        try:
            ok, why = self.client.connect(), "no answer"
        except Exception as e:  # pyserial's SerialException, OSError
            ok, why = False, str(e)
        if not ok:
            log.warning("%s: cannot connect to %s: %s", self.name, self.where, why)
            raise DriverError(f"{self.name}: cannot connect to {self.where}: {why}")
        log.info("%s: connected to %s (device %d)", self.name, self.where, self.device_id)

    def close(self) -> None:
        if self.client is not None:
            self.client.close()

    def call(self, what: str, method: str, *args, **kwargs):
        """client.<method>(*args, device_id=..., **kwargs), its errors as the toolkit's."""
        from pymodbus.exceptions import ModbusException

        try:
            r = getattr(self.client, method)(*args, device_id=self.device_id, **kwargs)
        except (ModbusException, OSError) as e:
            log.error("%s: lost the Modbus link to %s (%s): %s", self.name, self.where, what, e)
            raise ConnectionLost(f"{self.name}: lost the Modbus link to {self.where} ({what}): {e}") from None
        if r.isError():
            raise DriverError(f"{self.name}: {what} refused by device {self.device_id} at {self.where}: {r}")
        return r
