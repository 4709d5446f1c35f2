"""Plugin drivers that fail the ways a lab's code can: a gripper raising an arbitrary exception at a chosen
call, an arm whose constructor or connect raises, an entry point that is not a class."""

from targo.core.gripper import GRIPPER_MODELS
from targo.drivers.base import Arm, GraspState, Gripper

ERRORS = {"IndexError": IndexError, "ValueError": ValueError, "RuntimeError": RuntimeError, "KeyError": KeyError}


class RaisingGripper(Gripper):
    """Behaves as an 8 cm gripper until `raise_in` (a call name) is called the `at`-th time."""

    name = "raising"

    def __init__(self, options, context):
        super().__init__()
        self.raise_in, self.error = options.get("raise_in", ""), ERRORS[options.get("error", "IndexError")]
        self.at, self.calls, self.w = int(options.get("at", 1)), {}, 0.08
        self.geometry = GRIPPER_MODELS["panda"]

    def _maybe(self, call):
        self.calls[call] = self.calls.get(call, 0) + 1
        if call == self.raise_in and self.calls[call] == self.at:
            raise self.error("list index out of range" if self.error is IndexError else f"{call} went wrong")

    def connect(self):
        self._maybe("connect")
        super().connect()

    def activate(self):
        self._maybe("activate")

    def open(self, width=None):
        self._maybe("open")
        self.w = 0.08

    def grasp(self, force=20.0, speed=0.05):
        self._maybe("grasp")
        self.w = 0.04
        return GraspState(0.04, True)

    def width(self):
        self._maybe("width")
        return self.w


class BadConstructorArm(Arm):
    name = "bad-constructor"

    def __init__(self, options, context):
        super().__init__()
        raise ValueError("calibration table missing")

    tcp_pose = joint_positions = reachable = move_linear = move_joint = move_joint_to = home = stop = None


NOT_A_CLASS = 42
