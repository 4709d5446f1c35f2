"""The UR driver with ur-rtde behind its one seam (`interfaces`): pose conversions, the calls it makes, and
how the controller's answers become errors. A fake stands in for the controller, which cannot run here."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from targo.core.errors import ConfigError, ConnectionLost, DriverError, ProtectiveStop, UnreachableError
from targo.core.geometry import pose
from targo.drivers import ur_rtde
from targo.drivers.context import DriverContext
from targo.drivers.safety import MotionLimits, SafeArm


class FakeController:
    """RTDEControlInterface and RTDEReceiveInterface in one: the calls ur-rtde's Python API has."""

    def __init__(self):
        self.calls, self.tcp = [], [0.4, 0.0, 0.4, np.pi, 0.0, 0.0]
        self.q = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]
        self.protective_stop_on = None  # the name of the call that triggers one
        self.connected, self.stopped = True, False

    def _move(self, name, target, speed, acc):
        if not self.connected:
            raise RuntimeError("RTDE control script is not running")
        self.calls.append((name, list(target), speed, acc))
        if self.protective_stop_on == name:
            self.stopped = True
            return False
        if name != "moveJ":
            self.tcp = list(target)
        else:
            self.q = list(target)
        return True

    def moveL(self, pose, speed, acc):
        return self._move("moveL", pose, speed, acc)

    def moveJ(self, q, speed, acc):
        return self._move("moveJ", q, speed, acc)

    def moveJ_IK(self, pose, speed, acc):
        return self._move("moveJ_IK", pose, speed, acc)

    def getInverseKinematicsHasSolution(self, pose):
        return float(np.linalg.norm(pose[:3])) < 0.85

    def isPoseWithinSafetyLimits(self, pose):
        return pose[2] > -0.05

    def isJointsWithinSafetyLimits(self, q):
        return all(abs(x) < 6.3 for x in q)

    def getForwardKinematics(self, q, tcp_offset):
        return [0.3, 0.1, 0.5, np.pi, 0.0, 0.0]

    def getActualTCPPose(self):
        if not self.connected:
            raise RuntimeError("receive interface lost")
        return list(self.tcp)

    def getActualQ(self):
        return list(self.q)

    def isProtectiveStopped(self):
        return self.stopped

    def isEmergencyStopped(self):
        return False

    def isConnected(self):
        return self.connected

    def getRobotMode(self):
        return 7

    def getSafetyMode(self):
        return 1

    def stopJ(self, a):
        self.calls.append(("stopJ", [], 0, a))

    def disconnect(self):
        pass


@pytest.fixture
def ur(monkeypatch):
    fake = FakeController()
    seen = {}

    def interfaces(host, frequency):
        seen.update(host=host, frequency=frequency)
        return fake, fake

    monkeypatch.setattr(ur_rtde, "interfaces", interfaces)
    arm = ur_rtde.URArm({"host": "192.168.1.10", "home_joints": [0, -1.57, 1.57, -1.57, -1.57, 0]}, DriverContext())
    arm.connect()
    return arm, fake, seen


def test_pose_conversions_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(200):
        T = pose(Rotation.random(random_state=int(rng.integers(2**31))), rng.uniform(-1, 1, 3))
        p = ur_rtde.matrix_to_pose(T)
        assert np.linalg.norm(p[3:]) <= np.pi + 1e-9
        assert np.allclose(ur_rtde.pose_to_matrix(p), T, atol=1e-9)
    # the pendant's "tool pointing down": rotvec (pi, 0, 0)
    assert np.allclose(ur_rtde.pose_to_matrix([0.1, 0.2, 0.3, np.pi, 0, 0])[:3, 2], [0, 0, -1])
    with pytest.raises(ValueError):
        ur_rtde.pose_to_matrix([1, 2, 3])


def test_commands_it_sends(ur):
    arm, fake, seen = ur
    assert seen == {"host": "192.168.1.10", "frequency": -1.0}
    T = pose(Rotation.from_rotvec([np.pi, 0, 0]), (0.45, 0.05, 0.3))
    arm.move_linear(T, speed=0.1)
    name, target, speed, acc = fake.calls[-1]
    assert name == "moveL" and np.allclose(target, ur_rtde.matrix_to_pose(T)) and (speed, acc) == (0.1, 1.2)
    assert np.allclose(arm.tcp_pose(), T)
    arm.move_joint_to(T, speed=0.5)
    assert fake.calls[-1][0] == "moveJ_IK" and fake.calls[-1][3] == 1.4
    arm.home(0.3)
    assert fake.calls[-1][:3] == ("moveJ", [0, -1.57, 1.57, -1.57, -1.57, 0], 0.3)
    with pytest.raises(UnreachableError):
        arm.move_linear(pose(translation=(1.0, 0.5, 0.3)))
    arm.stop()
    assert fake.calls[-1][0] == "stopJ"


def test_protective_stop_and_lost_link(ur):
    arm, fake, _ = ur
    fake.protective_stop_on = "moveL"
    with pytest.raises(ProtectiveStop, match="protective or emergency stop"):
        arm.move_linear(pose(Rotation.from_rotvec([np.pi, 0, 0]), (0.45, 0.05, 0.3)))
    with pytest.raises(ProtectiveStop, match="refused"):  # nothing more is sent while it is active
        arm.home()
    assert fake.calls[-1][0] == "moveL"
    fake.stopped, fake.connected = False, False
    with pytest.raises(ConnectionLost, match="lost the RTDE link"):
        arm.tcp_pose()


def test_acceleration_is_capped_by_the_limits(ur):
    arm, fake, _ = ur
    safe = SafeArm(arm, MotionLimits((0, -1, 0), (1, 1, 1), 0.0, max_acceleration=0.5))
    safe.move_linear(pose(Rotation.from_rotvec([np.pi, 0, 0]), (0.45, 0.05, 0.3)), speed=1.0)
    assert fake.calls[-1][2:] == (0.25, 0.5)


def test_config_and_missing_package(monkeypatch):
    with pytest.raises(ConfigError, match=r"\[arm\] host: required"):
        ur_rtde.URArm({}, DriverContext())
    with pytest.raises(ConfigError, match="home_joints must be 6"):
        ur_rtde.URArm({"host": "h", "home_joints": [0, 1]}, DriverContext())
    with pytest.raises(ConfigError, match="unknown option"):
        ur_rtde.URArm({"host": "h", "speed": 1}, DriverContext())
    import builtins

    real_import = builtins.__import__

    def no_rtde(name, *a, **k):
        if name.startswith("rtde_"):
            raise ImportError(f"No module named '{name}'")
        return real_import(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_rtde)
    with pytest.raises(DriverError, match=r"pip install 'targo\[ur\]'"):
        ur_rtde.URArm({"host": "h"}, DriverContext()).connect()


def test_with_its_model_the_driver_refuses_what_the_ur_would_before_sending_anything(monkeypatch):
    """`model = "ur5e"`: the same kinematic model as the rehearsal arm checks each target and each straight
    line first, naming the joint and the limit; the fake controller here would have accepted them."""
    fake = FakeController()
    monkeypatch.setattr(ur_rtde, "interfaces", lambda host, frequency: (fake, fake))
    arm = ur_rtde.URArm({"host": "10.0.0.2", "model": "ur5e"}, DriverContext())
    arm.connect()
    arm.set_tool(pose(translation=(0.0, 0.0, 0.132)))
    fake.q = [np.pi, -1.5708, 1.5708, -1.5708, -1.5708, 0.0]
    down = Rotation.from_rotvec([np.pi, 0, 0])
    over_base = pose(down, (0.02, 0.0, 0.4))
    assert "ur5e" in arm.why_unreachable(over_base) and "shoulder offset" in arm.why_unreachable(over_base)
    with pytest.raises(UnreachableError, match="shoulder offset"):
        arm.move_linear(over_base)
    with pytest.raises(UnreachableError, match="elbow .* beyond its limits"):
        arm.move_joint([np.pi, -1.5, 3.6, -1.5, -1.5, 0.0])
    assert not [c for c in fake.calls if c[0].startswith("move")]  # nothing was sent
    assert arm.why_unreachable(pose(down, (0.45, 0.1, 0.2))) == ""  # a pose it reaches goes on to the controller
    with pytest.raises(ConfigError, match="model"):
        ur_rtde.URArm({"host": "10.0.0.2", "model": "ur7"}, DriverContext())
