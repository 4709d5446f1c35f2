"""Labelling grasps by executing them, VGN-style: a free-floating parallel-jaw hand in the simulated world. Its base frame is the grasp frame: origin at the TCP between the finger bases,
+z the approach, fingers closing along +-y, reaching `GripperGeometry.finger_depth` along +z; the fingers and
the palm are the boxes of the caller's gripper (`targo.core.gripper`: datagen and the benchmark pass the Panda
hand, the same one the planners' collision check reads).
It is moved by a fixed constraint, so it pushes what it touches. Part of the simulator's door: only drivers
call PyBullet."""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from targo.core.geometry import pose
from targo.core.gripper import GripperGeometry

_URDF: dict[tuple, str] = {}
_CLOSE_START_STEPS = 5  # the fingers are at rest when the close begins: no stall before they have moved


@dataclass(frozen=True)
class GraspMotion:
    """How `execute_grasp` drives the hand, in physics steps (240 a second). The defaults are the trial's and
    the offline benchmark's; the labeller's is its DatagenConfig's (`datagen.labeller_motion`)."""

    step: float = 0.002  # m per step on the approach and the retreat
    lift_step: float = 0.002  # m per step on the lift
    shake_step: float = 0.004  # m per step in the shake
    settle_steps: int = 10  # after each move
    close_steps: int = 120  # at most
    close_speed: float = 0.1  # m/s, each finger's
    # the close ends once both fingers have been slower than this (m/s) for `still_steps` steps (0: never):
    # stalled on an object or at the closed stop, further steps only hold them there
    still_speed: float = 0.0
    still_steps: int = 8
    # a decided outcome ends the simulation: a close on nothing (fingers shut) and a target no longer between
    # both fingers after the retreat fail without the lift
    early_end: bool = False


def _box_xml(lo, hi) -> str:
    c = (np.asarray(lo) + np.asarray(hi)) / 2
    s = np.asarray(hi) - np.asarray(lo)
    return (
        f'<collision><origin xyz="{c[0]:.4f} {c[1]:.4f} {c[2]:.4f}"/><geometry><box size="{s[0]:.4f} '
        f'{s[1]:.4f} {s[2]:.4f}"/></geometry></collision>'
    )


_INERTIAL = (
    '<inertial><mass value="{m}"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>'
)


def palm_xml(geometry: GripperGeometry) -> str:
    """The palm's collision boxes (grasp frame), for the link the fingers hang from."""
    return "".join(_box_xml(lo, hi) for lo, hi in geometry.palm_boxes)


def fingers_xml(geometry: GripperGeometry, parent: str) -> str:
    """Two finger links on prismatic joints from `parent` (whose frame is the grasp frame): each joint's
    position is half the opening, so the hand's width is the sum of the two."""
    out = ""
    for name, side in (("left", 1), ("right", -1)):
        out += (
            f'<link name="{name}">{_INERTIAL.format(m=0.05)}{_box_xml(*geometry.finger_box(side))}</link>'
            f'<joint name="{name}_joint" type="prismatic"><parent link="{parent}"/><child link="{name}"/>'
            f'<axis xyz="0 {side} 0"/><limit lower="0" upper="{geometry.max_opening / 2}" effort="100" '
            'velocity="0.2"/></joint>'
        )
    return out


def hand_urdf(geometry: GripperGeometry) -> str:
    """The hand's URDF, written once per process (and geometry) to a temporary file."""
    path = _URDF.get(geometry.key())
    if path and os.path.exists(path):
        return path
    palm = f'<link name="palm">{_INERTIAL.format(m=0.6)}{palm_xml(geometry)}</link>'
    text = f'<robot name="hand">{palm}{fingers_xml(geometry, "palm")}</robot>'
    folder = tempfile.mkdtemp(prefix="targo-hand-")
    path = _URDF[geometry.key()] = os.path.join(folder, "hand.urdf")
    with open(path, "w") as f:
        f.write(text)
    return path


class FloatingHand:
    """The hand in `world` (a SimWorld), with its geometry and the world's finger friction."""

    FINGERS = (0, 1)

    def __init__(self, world, geometry: GripperGeometry):
        p = self.p = world.p
        self.geometry = geometry
        friction = world.config.finger_friction
        self.uid = p.loadURDF(hand_urdf(geometry), [0, 0, 5.0], useFixedBase=False)
        for link in (-1, *self.FINGERS):
            p.changeDynamics(self.uid, link, lateralFriction=friction, spinningFriction=0.1, frictionAnchor=True)
        self.cid = p.createConstraint(self.uid, -1, -1, -1, p.JOINT_FIXED, [0, 0, 0], [0, 0, 0], [0, 0, 5.0])
        self.T = pose(translation=(0, 0, 5.0))

    def reset(self, T_world_tcp: np.ndarray, opening: float | None = None) -> None:
        """Teleport, fingers open to `opening` (default: fully)."""
        opening = self.geometry.max_opening if opening is None else opening
        pos, quat = T_world_tcp[:3, 3].tolist(), Rotation.from_matrix(T_world_tcp[:3, :3]).as_quat().tolist()
        self.p.resetBasePositionAndOrientation(self.uid, pos, quat)
        self.p.changeConstraint(self.cid, pos, quat, maxForce=300)
        for j in self.FINGERS:
            self.p.resetJointState(self.uid, j, opening / 2)
            self.p.setJointMotorControl2(self.uid, j, self.p.POSITION_CONTROL, targetPosition=opening / 2, force=20)
        self.T = T_world_tcp.copy()

    def contacts(self, exclude: tuple = ()) -> list:
        return [c for c in self.p.getContactPoints(bodyA=self.uid) if c[2] not in exclude]

    def move(
        self, T_goal: np.ndarray, step: float = 0.002, abort_on_contact: bool = False, settle_steps: int = 10
    ) -> bool:
        """Straight-line move (orientation kept); False if it touched something and `abort_on_contact`."""
        start = self.T[:3, 3].copy()
        n = max(1, int(np.ceil(np.linalg.norm(T_goal[:3, 3] - start) / step)))
        quat = Rotation.from_matrix(T_goal[:3, :3]).as_quat().tolist()
        for i in range(1, n + 1):
            pos = (start + (T_goal[:3, 3] - start) * i / n).tolist()
            self.p.changeConstraint(self.cid, pos, quat, maxForce=300)
            self.p.stepSimulation()
            if abort_on_contact and self.contacts():
                return False
        for _ in range(settle_steps):
            self.p.stepSimulation()
        self.T = T_goal.copy()
        return True

    def close(
        self,
        force: float = 20.0,
        steps: int = 120,
        still_speed: float = 0.0,
        still_steps: int = 8,
        speed: float = 0.1,
    ) -> None:
        """Close the fingers (each at most `speed` m/s) for `steps` physics steps, or (`still_speed` > 0) until
        both fingers have been slower than `still_speed` (m/s) for `still_steps` steps."""
        for j in self.FINGERS:
            self.p.setJointMotorControl2(
                self.uid, j, self.p.POSITION_CONTROL, targetPosition=0.0, force=force, maxVelocity=speed
            )
        still = 0
        for i in range(steps):
            self.p.stepSimulation()
            if still_speed > 0 and i >= _CLOSE_START_STEPS:
                speed = max(abs(s[1]) for s in self.p.getJointStates(self.uid, list(self.FINGERS)))
                still = still + 1 if speed < still_speed else 0
                if still >= still_steps:
                    return

    def width(self) -> float:
        return float(sum(self.p.getJointState(self.uid, j)[0] for j in self.FINGERS))

    def touching(self, uid: int) -> bool:
        """Both fingers in contact with body `uid`."""
        return all(self.p.getContactPoints(bodyA=self.uid, bodyB=uid, linkIndexA=j) for j in self.FINGERS)

    def park(self) -> None:
        self.reset(pose(translation=(0, 0, 5.0)))


def execute_grasp(
    world,
    hand: FloatingHand,
    T_world_grasp: np.ndarray,
    target_uid: int,
    allow_contact: bool = False,
    motion: GraspMotion = GraspMotion(),
) -> tuple[bool, float]:
    """One VGN-style trial from the current state: open at the pre-grasp (5 cm back), which must be free;
    approach (without touching anything, unless `allow_contact`: the offline evaluation's rule); close;
    retreat 5 cm back along the approach and lift 10 cm; then shake 2 cm along x and y.
    Success: both fingers still on the target and the fingers not closed (width above 10 % of the opening).
    A rim pinch that a lab would not accept tends to drop out in the shake. Returns (success, width).

    `motion` sets the steps of each stage; the labeller's also ends a close once the
    fingers are still and a grasp once it has failed. It changes a few marginal outcomes (another history of
    physics steps); `benchmarks/datagen_rate.py` counts them."""
    pre = T_world_grasp @ pose(translation=(0, 0, -0.05))
    opening = hand.geometry.max_opening
    min_width = 0.1 * opening  # fingers closed below this: nothing held (VGN's rule)
    hand.reset(pre)
    hand.p.stepSimulation()
    if hand.contacts():
        return False, opening
    m = motion
    if not hand.move(T_world_grasp, m.step, abort_on_contact=not allow_contact, settle_steps=m.settle_steps):
        hand.park()
        return False, opening
    hand.close(steps=m.close_steps, still_speed=m.still_speed, still_steps=m.still_steps, speed=m.close_speed)
    width = hand.width()

    def held() -> bool:
        return hand.touching(target_uid) and hand.width() > min_width

    if m.early_end and width <= min_width:  # closed on nothing: the width only shrinks from here
        hand.park()
        return False, width
    lifted = pre.copy()
    hand.move(lifted, m.step, settle_steps=m.settle_steps)
    if m.early_end and not held():
        hand.park()
        return False, width
    lifted[2, 3] += 0.10
    hand.move(lifted, m.lift_step, settle_steps=m.settle_steps)

    ok = held()
    if ok:
        for offset in ((0.02, 0, 0), (-0.02, 0, 0), (0, 0.02, 0), (0, -0.02, 0), (0, 0, 0)):
            T = lifted.copy()
            T[:3, 3] += offset
            hand.move(T, m.shake_step, settle_steps=m.settle_steps)
        ok = held()
    hand.park()
    return ok, width
