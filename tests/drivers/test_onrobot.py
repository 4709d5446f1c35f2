"""The OnRobot RG driver against the pymodbus emulator over Modbus TCP."""

import time

import pytest

from targo.core.errors import ConfigError, ConnectionLost, GripperFault
from targo.drivers.context import DriverContext
from targo.drivers.emulators import ModbusEmulator, OnRobotModel
from targo.drivers.onrobot import OnRobotGripper


@pytest.fixture
def rig():
    model = OnRobotModel(travel_time=0.4, object_width=520)
    emu = ModbusEmulator("onrobot-rg", model, 65).start()
    g = OnRobotGripper({"host": "127.0.0.1", "port": emu.port, "timeout": 0.3}, DriverContext())
    g.connect()
    yield g, model, emu
    g.disconnect()
    emu.stop()


def test_grip_stops_on_the_object_and_opens(rig):
    g, model, _ = rig
    g.activate()
    assert g.width() == pytest.approx(0.110)
    t = time.monotonic()
    state = g.grasp(force=25)
    assert state.object_detected and state.width == pytest.approx(0.052)
    assert time.monotonic() - t > 0.1  # it travelled
    assert model.log[-1] == {0: 250, 1: 0, 2: 16}  # [force 1/10 N, width 1/10 mm, grip with offset]
    g.open()
    assert g.width() == pytest.approx(0.110)
    model.object_width = None
    state = g.grasp()
    assert not state.object_detected and state.width == 0.0


def test_safety_error_and_lost_link(rig):
    g, model, emu = rig
    model.safety_error = True
    with pytest.raises(GripperFault, match="power-cycle"):
        g.grasp()
    model.safety_error = False
    emu.drop()
    with pytest.raises(ConnectionLost):
        g.width()


def test_config():
    with pytest.raises(ConfigError, match=r"\[gripper\] host: required"):
        OnRobotGripper({}, DriverContext())
    with pytest.raises(ConfigError, match=r"\[gripper\] model: expected one of"):
        OnRobotGripper({"host": "h", "model": "rg9"}, DriverContext())
    assert OnRobotGripper({"host": "h", "model": "RG6"}, DriverContext()).max_width == 0.160
