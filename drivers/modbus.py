"""The Modbus side of the gripper drivers: a pymodbus client from a driver's config table, and calls whose
failures become the toolkit's errors (a refused request a DriverError, a dead link ConnectionLost)."""

from __future__ import annotations

from targo.errors import ConfigError, ConnectionLost, DriverError


def modbus_client(options: dict, name: str, default_port: int):
    """(client, where) from a driver's config table: transport "rtu" (serial: port, baudrate, 8N1),
    "rtu-over-tcp" (host, port; RTU frames in TCP) or "tcp" (host, port; Modbus TCP)."""
    from pymodbus import FramerType
    from pymodbus.client import ModbusSerialClient, ModbusTcpClient

    transport = options.get("transport", "rtu")
    timeout = float(options.get("timeout", 0.5))
    if transport == "rtu":
        port = options.get("port")
        if not isinstance(port, str) or not port:
            raise ConfigError(f"[gripper] {name} over RTU needs port = \"/dev/ttyUSB0\" (the RS-485 adapter)")
        return ModbusSerialClient(port=port, framer=FramerType.RTU, baudrate=int(options.get("baudrate", 115200)),
                                  bytesize=8, parity="N", stopbits=1, timeout=timeout, retries=1), f"{port} (RTU)"
    if transport in ("tcp", "rtu-over-tcp"):
        host = options.get("host")
        if not isinstance(host, str) or not host:
            raise ConfigError(f"[gripper] {name} over {transport} needs host = \"...\" (and port)")
        port = int(options.get("port", default_port))
        framer = FramerType.SOCKET if transport == "tcp" else FramerType.RTU
        return ModbusTcpClient(host, port=port, framer=framer, timeout=timeout, retries=1), f"{host}:{port} ({transport})"
    raise ConfigError(f"[gripper] {name}: unknown transport {transport!r} (rtu, rtu-over-tcp, tcp)")


class ModbusLink:
    """One device on one Modbus link."""

    def __init__(self, options: dict, name: str, device_id: int, default_port: int = 502):
        self.options, self.name, self.device_id, self.default_port = options, name, device_id, default_port
        self.client, self.where = None, ""

    def open(self) -> None:
        self.client, self.where = modbus_client(self.options, self.name, self.default_port)
        try:
            ok, why = self.client.connect(), "no answer"
        except Exception as e:  # pyserial's SerialException, OSError
            ok, why = False, str(e)
        if not ok:
            raise DriverError(f"{self.name}: cannot connect to {self.where}: {why}")

    def close(self) -> None:
        if self.client is not None:
            self.client.close()

    def call(self, what: str, method: str, *args, **kwargs):
        """client.<method>(*args, device_id=..., **kwargs), its errors as the toolkit's."""
        from pymodbus.exceptions import ModbusException

        try:
            r = getattr(self.client, method)(*args, device_id=self.device_id, **kwargs)
        except (ModbusException, OSError) as e:
            raise ConnectionLost(f"{self.name}: lost the Modbus link to {self.where} ({what}): {e}") from None
        if r.isError():
            raise DriverError(f"{self.name}: {what} refused by device {self.device_id} at {self.where}: {r}")
        return r
