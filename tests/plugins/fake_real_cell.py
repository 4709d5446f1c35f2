"""A 'real' cell for tests: drivers that are not simulated, registered the way a lab's package would be.

They stand in for hardware that cannot run here. The arm reaches everything and writes every command it is
given (and every gripper command) to the JSON-lines file named by its `log` option, so a test can see
whether anything moved. The camera sees an empty grey scene.
"""

import json
import time

import numpy as np

from targo.core.gripper import GRIPPER_MODELS
from targo.drivers.base import Arm, Camera, GraspState, Gripper, Intrinsics, RGBDFrame


def _log(options, *entry):
    with open(options["log"], "a") as f:
        f.write(json.dumps(entry) + "\n")


class FakeCamera(Camera):
    name = "fake camera"

    def __init__(self, options, context):
        super().__init__()
        self.mount = options.get("mount", "fixed")

    @property
    def intrinsics(self):
        return Intrinsics(640, 480, 540.0, 540.0, 320.0, 240.0)

    def capture(self):
        return RGBDFrame(
            np.full((480, 640, 3), 128, np.uint8), np.full((480, 640), 0.8, np.float32), self.intrinsics, time.time()
        )


class FakeArm(Arm):
    name = "fake arm"

    def __init__(self, options, context):
        super().__init__()
        self.options, self.T, self.trace = options, np.eye(4), []

    def tcp_pose(self):
        return self.T.copy()

    def joint_positions(self):
        return np.zeros(6)

    def reachable(self, T):
        return True

    def move_linear(self, T, speed=0.1):
        _log(self.options, "move_linear")
        self.T = np.asarray(T)

    def move_joint(self, q, speed=0.5):
        _log(self.options, "move_joint")

    def move_joint_to(self, T, speed=0.5):
        _log(self.options, "move_joint_to")
        self.T = np.asarray(T)

    def home(self, speed=0.5):
        _log(self.options, "home")

    def stop(self):
        _log(self.options, "stop")


class FakeGripper(Gripper):
    name = "fake gripper"

    def __init__(self, options, context):
        super().__init__()
        self.options = options
        self.geometry = GRIPPER_MODELS[options.get("model", "panda")]  # a lab's gripper of a known model

    def activate(self):
        _log(self.options, "activate")

    def open(self, width=None):
        _log(self.options, "open")

    def grasp(self, force=20.0, speed=0.05):
        _log(self.options, "grasp")
        return GraspState(0.0, False)

    def width(self):
        return 0.08
