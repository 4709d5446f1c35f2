"""The arms the simulated cell can carry, each with its hand: the Franka Panda with its own hand (the 0.3 m
cell's default) or a Universal Robots e-Series arm built from its published DH parameters
(`targo.drivers.ur_kinematics`) carrying any parallel-jaw hand of `targo.core.gripper` (a 2F-85, a 2F-140, an
RG2, an RG6, or a lab's own sizes). What the world needs of one is declared in `SimRobot`: the URDF it loads,
which joints are the arm's and which the fingers', where the TCP is, and kinematics that never move the
simulated arm. Links are primitives: reach, joint limits and collisions are what a rehearsal needs."""

from __future__ import annotations

import abc
import math
import os
import tempfile

import numpy as np

from targo.core.geometry import pose
from targo.core.gripper import GRIPPER_MODELS, GripperGeometry
from targo.drivers.sim import panda
from targo.drivers.sim.hand import fingers_xml, palm_xml
from targo.drivers.ur_kinematics import HOME_JOINTS, UR_MODELS, URModel, check_sequence, forward, solve_tcp
from targo.drivers.ur_kinematics import urdf as ur_urdf

ARM_MODELS = ("panda", *UR_MODELS)
# the UR e-Series' rated joint torques (N m): base, shoulder and elbow, then the three wrist joints
UR_TORQUES = {
    "ur3e": (56.0, 56.0, 28.0, 12.0, 12.0, 12.0),
    "ur5e": (150.0, 150.0, 150.0, 28.0, 28.0, 28.0),
    "ur10e": (330.0, 330.0, 150.0, 56.0, 56.0, 56.0),
    "ur16e": (330.0, 330.0, 150.0, 56.0, 56.0, 56.0),
}


class SimRobot(abc.ABC):
    """An arm and its hand as the world loads and drives it. Kinematics (fk, ik, why_unreachable) work on
    joint vectors only, never on the simulated arm's state."""

    name: str
    hand: GripperGeometry
    arm_joints: tuple[int, ...]
    finger_joints: tuple[int, int]
    tcp_link: int  # the link whose frame times T_link_tcp is the TCP
    T_link_tcp: np.ndarray
    forces: tuple[float, ...]  # each arm joint's motor force limit
    ready_joints: np.ndarray  # where a home search starts
    lower: np.ndarray
    upper: np.ndarray

    @abc.abstractmethod
    def urdf(self) -> str:
        """The path of the URDF to load (fixed base at the world's origin)."""

    @abc.abstractmethod
    def fk(self, q: np.ndarray) -> np.ndarray:
        """T_base_tcp at joint vector q."""

    @abc.abstractmethod
    def ik(self, T_base_tcp: np.ndarray, q_seed: np.ndarray, local_first: bool = False) -> np.ndarray | None:
        """A joint vector within the limits reaching the pose, near q_seed; None when there is none."""

    @abc.abstractmethod
    def why_unreachable(self, T_base_tcp: np.ndarray, q_seed: np.ndarray) -> str:
        """Why the pose cannot be reached from q_seed ("" when it can)."""

    def check_motions(self, q0: np.ndarray, motions: list, home: np.ndarray | None) -> str:
        """Why the sequence cannot be run from q0 ("stage: why"; "" when it can): each target on its own
        here; a model with analytic IK follows the joints through it."""
        for m in motions:
            if m.T is not None:
                why = self.why_unreachable(m.T, q0)
                if why:
                    return f"{m.stage}: {why}"
        return ""

    def grip_links(self) -> tuple[int, ...]:
        """The links whose friction is the fingers' (the fingers and the link they hang from)."""
        return (*self.finger_joints, self.tcp_link)


class PandaRobot(SimRobot):
    """The Franka Panda with its own hand: pybullet_data's model, IK on a physics-free client."""

    name = "panda"
    hand = GRIPPER_MODELS["panda"]  # the Panda carries only its own hand
    arm_joints = panda.ARM_JOINTS
    finger_joints = panda.FINGER_JOINTS
    tcp_link = panda.HAND_LINK
    T_link_tcp = panda.T_HAND_TCP
    forces = panda.ARM_FORCES
    ready_joints = panda.READY_JOINTS

    def __init__(self) -> None:
        self.kin = panda.shared_kinematics()
        self.lower, self.upper = self.kin.lower, self.kin.upper

    def urdf(self) -> str:
        return panda.panda_urdf()

    def fk(self, q: np.ndarray) -> np.ndarray:
        return self.kin.fk(np.asarray(q, float))

    def ik(self, T_base_tcp: np.ndarray, q_seed: np.ndarray, local_first: bool = False) -> np.ndarray | None:
        return self.kin.ik(T_base_tcp, q_seed, local_first=local_first)

    def why_unreachable(self, T_base_tcp: np.ndarray, q_seed: np.ndarray) -> str:
        if self.ik(T_base_tcp, q_seed) is None:
            return "out of the Panda's reach (no joint solution within its limits)"
        return ""


class URRobot(SimRobot):
    """A UR e-Series arm from its DH table with `hand` on its flange (the palm on the TCP link, the flange
    `hand.tcp_offset` behind it, the gap the coupling's). IK is the analytic solution nearest the seed."""

    def __init__(self, model: URModel, hand: GripperGeometry, wrist_margin: float = math.radians(5.0)):
        self.model, self.hand, self.name = model, hand, model.name
        self.T_flange_tcp = pose(translation=(0.0, 0.0, hand.tcp_offset))
        self.wrist_margin = wrist_margin
        # joints 0-5 the arm, 6 the flange, 7 the TCP (the palm), 8-9 the fingers
        self.arm_joints, self.tcp_link, self.finger_joints = tuple(range(6)), 7, (8, 9)
        self.T_link_tcp = np.eye(4)
        self.forces = UR_TORQUES[model.name]
        self.ready_joints = np.array(HOME_JOINTS)
        self.lower, self.upper = model.limits()
        self._path: str | None = None

    def urdf(self) -> str:
        if self._path and os.path.exists(self._path):
            return self._path
        h = self.hand
        palm_bottom = min(lo[2] for lo, _ in h.palm_boxes)
        coupling = ""
        if palm_bottom > -h.tcp_offset + 1e-4:  # the coupling between the flange and the palm
            z0, z1 = -h.tcp_offset, palm_bottom
            coupling = (
                f'<collision><origin xyz="0 0 {(z0 + z1) / 2:.4f}"/><geometry><cylinder radius="0.035" '
                f'length="{z1 - z0:.4f}"/></geometry></collision>'
            )
        text = ur_urdf(self.model, self.T_flange_tcp, tool=palm_xml(h) + coupling, extra=fingers_xml(h, "tcp"))
        folder = tempfile.mkdtemp(prefix="targo-ur-")
        self._path = os.path.join(folder, f"{self.model.name}.urdf")
        with open(self._path, "w") as f:
            f.write(text)
        return self._path

    def fk(self, q: np.ndarray) -> np.ndarray:
        return forward(self.model, q) @ self.T_flange_tcp

    def _solve(self, T_base_tcp: np.ndarray, q_seed: np.ndarray):
        return solve_tcp(self.model, self.T_flange_tcp, T_base_tcp, np.asarray(q_seed, float), self.wrist_margin)

    def ik(self, T_base_tcp: np.ndarray, q_seed: np.ndarray, local_first: bool = False) -> np.ndarray | None:
        return self._solve(T_base_tcp, q_seed).q

    def why_unreachable(self, T_base_tcp: np.ndarray, q_seed: np.ndarray) -> str:
        return self._solve(T_base_tcp, q_seed).why

    def check_motions(self, q0: np.ndarray, motions: list, home: np.ndarray | None) -> str:
        return check_sequence(self.model, self.T_flange_tcp, q0, motions, home, self.wrist_margin)


def sim_robot(arm: str, hand: GripperGeometry | None = None) -> SimRobot:
    """The sim's arm `arm` (panda or a UR) carrying `hand` (None: the Panda's own, a 2F-85 on a UR); ValueError
    for a pairing the sim cannot build."""
    if arm == "panda":
        if hand is not None and hand.key() != PandaRobot.hand.key():
            raise ValueError(
                f"the sim's Panda carries its own hand, not a {hand.name}: set [arm] model to a UR "
                f"({', '.join(UR_MODELS)}) to carry it"
            )
        return PandaRobot()
    if arm not in UR_MODELS:
        raise ValueError(f"no sim arm {arm!r}; known: {', '.join(ARM_MODELS)}")
    return URRobot(UR_MODELS[arm], GRIPPER_MODELS["robotiq-2f-85"] if hand is None else hand)
