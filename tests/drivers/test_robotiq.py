"""The Robotiq 2F driver against a pymodbus server emulating the gripper's registers: Modbus TCP, RTU frames
over TCP, and the serial RTU client (pyserial) reaching the RTU server through a socket:// URL."""

import json
import subprocess
import time

import pytest
from conftest import TARGO, targo

from targo.core.errors import ConfigError, ConnectionLost, DriverError, GripperFault
from targo.drivers.context import DriverContext
from targo.drivers.emulators import ModbusEmulator, RobotiqModel, free_port
from targo.drivers.robotiq import (
    RobotiqGripper,
    Status,
    command_registers,
    decode_command,
    decode_status,
    encode_status,
)

TRANSPORTS = ["tcp", "rtu-over-tcp", "rtu-serial"]


def _options(transport, port):
    if transport == "rtu-serial":
        return {"transport": "rtu", "port": f"socket://127.0.0.1:{port}", "timeout": 0.3}
    return {"transport": transport, "host": "127.0.0.1", "port": port, "timeout": 0.3}


@pytest.fixture(params=TRANSPORTS)
def rig(request):
    model = RobotiqModel(activation_time=0.3, stroke_time=0.5, object_at=150)
    emu = ModbusEmulator("robotiq-2f", model, 9, framer="socket" if request.param == "tcp" else "rtu").start()
    g = RobotiqGripper(_options(request.param, emu.port), DriverContext())
    g.connect()
    yield g, model, emu
    g.disconnect()
    emu.stop()


def test_register_codec_matches_the_manuals_frames():
    from pymodbus.framer import FramerRTU
    from pymodbus.pdu import DecodePDU
    from pymodbus.pdu.register_message import WriteMultipleRegistersRequest

    close = command_registers(True, True, 255, 255, 255)
    assert close == [0x0900, 0x00FF, 0xFFFF]
    frame = FramerRTU(DecodePDU(False)).buildFrame(
        WriteMultipleRegistersRequest(address=1000, registers=close, dev_id=9)
    )
    assert frame.hex(" ") == "09 10 03 e8 00 03 06 09 00 00 ff ff ff 42 29"  # the manual's "close" request
    assert decode_command(close) == {
        "activate": True,
        "go": True,
        "auto_release": False,
        "position": 255,
        "speed": 255,
        "force": 255,
    }
    assert decode_status([0x3100, 0, 0]).ready  # 0x31: activation complete
    s = decode_status([0xB900, 0x00FF, 0xBD00])  # 0xB9: gOBJ 2, stopped on an object while closing
    assert (s.object, s.state, s.going, s.requested, s.position) == (2, 3, True, 255, 0xBD)
    st = Status(True, True, 3, 2, 0x0E, 0, 200, 187, 40)
    assert decode_status(encode_status(st)) == st
    with pytest.raises(ValueError):
        command_registers(True, True, 256, 0, 0)


def test_activation_takes_time_then_grasp_stops_on_the_object(rig):
    g, model, _ = rig
    assert not g.status().ready
    t = time.monotonic()
    g.activate()
    assert time.monotonic() - t >= 0.25 and g.status().ready
    g.open()
    assert g.width() == pytest.approx(0.085)
    t = time.monotonic()
    state = g.grasp(force=40, speed=0.15)
    took = time.monotonic() - t
    assert state.object_detected and state.width == pytest.approx(0.085 * (255 - 150) / 255, abs=1e-3)
    assert 0.15 < took < 2.0  # the fingers travel; nothing is instantaneous
    assert model.command["force"] == round(255 * (40 - 20) / (235 - 20))
    g.open()
    model.object_at = None  # nothing between the fingers: fully closed, no object
    state = g.grasp()
    assert not state.object_detected and state.width == pytest.approx(0.0, abs=1e-3)


def test_a_major_fault_is_an_error_until_reset(rig):
    g, model, _ = rig
    g.activate()
    g.open()
    model.fault_on_close = 0x0E
    with pytest.raises(GripperFault, match="fault 0x0E: overcurrent") as e:
        g.grasp()
    assert e.value.code == 0x0E
    with pytest.raises(GripperFault):  # it stays until rACT goes low and high again
        g.open()
    model.fault_on_close = None
    g.reset()
    assert g.status().ready and g.status().fault == 0
    assert g.grasp().object_detected


def test_commands_before_activation(rig):
    g, model, _ = rig
    with pytest.raises(DriverError, match="not activated"):
        g.open()
    assert not any(c["go"] for c in model.log)  # refused before anything was sent
    # the device's own answer to a motion request without rACT: gFLT 0x07
    g._command(False, True, 255)
    assert g.status().fault == 0x07


def test_a_dropped_connection_is_reported(rig):
    g, _, emu = rig
    g.activate()
    emu.drop()
    with pytest.raises(ConnectionLost, match="lost the Modbus link"):
        g.width()
    emu.start()  # the cable back in: a new connection works again
    g.disconnect()
    g.connect()
    assert g.status().ready  # the gripper kept its state


def test_an_emulator_does_not_share_a_taken_port():
    with ModbusEmulator("robotiq-2f", RobotiqModel(), 9) as first, pytest.raises(OSError):
        ModbusEmulator("robotiq-2f", RobotiqModel(), 9, port=first.port).start()


def test_config_errors():
    with pytest.raises(ConfigError, match=r'over RTU, port = "/dev/ttyUSB0"'):
        RobotiqGripper({"transport": "rtu"}, DriverContext()).connect()
    with pytest.raises(ConfigError, match=r"\[gripper\] transport: expected one of"):
        RobotiqGripper({"transport": "can", "host": "x"}, DriverContext()).connect()
    with pytest.raises(ConfigError, match="unknown option"):
        RobotiqGripper({"baud": 9600}, DriverContext())
    with pytest.raises(ConfigError, match=r"\[gripper\] model: expected one of"):
        RobotiqGripper({"model": "3f"}, DriverContext())
    with pytest.raises(DriverError, match="cannot connect to 127.0.0.1"):
        RobotiqGripper(
            {"transport": "tcp", "host": "127.0.0.1", "port": free_port(), "timeout": 0.2}, DriverContext()
        ).connect()


@pytest.mark.parametrize("framer, transport", [("socket", "tcp"), ("rtu", "rtu-over-tcp")])
def test_drivers_check_against_the_emulator_started_by_hand(tmp_path, framer, transport):
    port = free_port()
    emu = subprocess.Popen(
        [*TARGO, "drivers", "emulate", "robotiq-2f", "--port", str(port), "--framer", framer, "--object-at", "0.04"],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert "serving robotiq-2f" in emu.stdout.readline()
        cfg = tmp_path / "cell.toml"
        cfg.write_text(
            f'[cell]\nname = "bench"\n[gripper]\ntype = "robotiq-2f"\ntransport = "{transport}"\n'
            f'host = "127.0.0.1"\nport = {port}\n'
        )
        p = targo("drivers", "check", "--cell", cfg, "--json")
        assert p.returncode == 0, p.stdout + p.stderr
        gripper = [r for r in json.loads(p.stdout) if r["kind"] == "gripper"][0]
        assert gripper["ok"] and gripper["facts"]["object_detected"]
        assert gripper["facts"]["closed_width"] == pytest.approx(0.04, abs=0.001)
    finally:
        emu.terminate()
        emu.wait(10)
    p = targo("drivers", "check", "--cell", cfg, "--json")  # the emulator is gone
    assert p.returncode == 3 and "Traceback" not in p.stderr
    gripper = [r for r in json.loads(p.stdout) if r["kind"] == "gripper"][0]
    assert not gripper["ok"] and "cannot connect" in gripper["detail"]


def test_decoders_check_the_reply_length():
    from targo.drivers.robotiq import decode_status

    assert decode_status([0x3100, 0x0000, 0x0000]).activated  # a well-formed reply
    for regs in ([0x3100, 0x0000], [0x3100, 0, 0, 0], [0x3100, -1, 0], [0x3100, 0x10000, 0]):
        with pytest.raises(DriverError, match="robotiq-2f: the status reply"):
            decode_status(regs)
