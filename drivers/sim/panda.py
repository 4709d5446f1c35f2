"""The simulated Franka Panda: its geometry (hand link, fingers, TCP, wrist-camera mount), pybullet_data's URDF
patched with flat finger pads, and IK/FK on a physics-free client of its own."""

from __future__ import annotations

import atexit
import functools
import math
import os
import tempfile
from xml.etree import ElementTree

import numpy as np
from scipy.spatial.transform import Rotation

from targo.core.geometry import invert, pose
from targo.drivers.sim.client import bullet_client

# Panda geometry (pybullet_data/franka_panda/panda.urdf): the hand link and its fingers.
HAND_LINK = 8
FINGER_JOINTS = (9, 10)
ARM_JOINTS = tuple(range(7))
# TCP between the finger bases, so the fingertips reach 0.05 m (VGN's finger depth) along +z.
T_HAND_TCP = pose(translation=(0.0, 0.0, 0.0656))
ARM_FORCES = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
# The wrist camera's mount (eye-in-hand): 6 cm beside the hand along x, 8 cm back, looking along the approach
# axis, turned 90 deg about it; the "unknown" an eye-in-hand calibration finds.
T_TCP_WRIST_CAM = pose(Rotation.from_euler("z", 90, degrees=True), (0.06, 0.0, -0.08))
READY_JOINTS = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])


# A flat pad on the inner face (y = 0 in the finger's frame) over the fingertip's last 34 mm, and the finger
# body behind it; the right finger's geometry is mirrored in y.
# A finger's collision: a thin pad where it touches an object and the finger's body behind it (xyz in the
# finger's frame, {s} the side's sign: "" left, "-" right).
FINGER_PADS = (("0 {s}0.003 0.037", "0.018 0.006 0.034"), ("0 {s}0.015 0.027", "0.02 0.018 0.054"))


def _child(element: ElementTree.Element, path: str) -> ElementTree.Element:
    """The one child at `path` of pybullet_data's Panda URDF (it has them all)."""
    found = element.find(path)
    if found is None:
        raise FileNotFoundError(f"pybullet_data's panda.urdf has no {path}")
    return found


def panda_urdf() -> str:
    """pybullet_data's Panda with flat finger pads: its finger collision meshes touch an object at a single
    point, a hinge a held object swings about. Patched as XML (each finger's collision mesh replaced by a pad
    and a body box, its contact stiffness and damping dropped), written once per process to a temporary file."""
    global _PANDA_URDF
    if _PANDA_URDF and os.path.exists(_PANDA_URDF):
        return _PANDA_URDF

    import pybullet_data

    root = os.path.join(pybullet_data.getDataPath(), "franka_panda")
    tree = ElementTree.parse(os.path.join(root, "panda.urdf"))
    for mesh in tree.getroot().iter("mesh"):
        name = mesh.get("filename", "")
        if name.startswith("package://meshes/"):
            mesh.set("filename", f"{root}/meshes/{name.removeprefix('package://meshes/')}")
    for side, sign in (("left", 1), ("right", -1)):
        link = _child(tree.getroot(), f"link[@name='panda_{side}finger']")
        old = link.findall("collision")
        at = list(link).index(old[0])
        for c in old:
            link.remove(c)
        for k, (xyz, size) in enumerate(FINGER_PADS):
            collision = ElementTree.Element("collision")
            ElementTree.SubElement(collision, "origin", xyz=xyz.format(s="" if sign > 0 else "-"))
            ElementTree.SubElement(ElementTree.SubElement(collision, "geometry"), "box", size=size)
            link.insert(at + k, collision)
        contact = _child(link, "contact")
        for tag in ("stiffness", "damping"):
            for e in contact.findall(tag):
                contact.remove(e)
    folder = tempfile.mkdtemp(prefix="targo-panda-")
    _PANDA_URDF = os.path.join(folder, "panda.urdf")
    tree.write(_PANDA_URDF)
    return _PANDA_URDF


_PANDA_URDF: str | None = None


@functools.cache
def shared_kinematics() -> Kinematics:
    """One Kinematics per process, for every world in it (each call sets the joints it reads, so the worlds
    never see each other's queries; a world is built per datagen scene, and its IK client cost a third).
    Released at exit while PyBullet is still loaded (its client's finaliser fails once it is not)."""
    atexit.register(shared_kinematics.cache_clear)
    return Kinematics()


class Kinematics:
    """IK and FK on a second, physics-free PyBullet client, so checking a pose never moves the real arm."""

    def __init__(self):
        self.p = bullet_client()
        self.robot = self.p.loadURDF("franka_panda/panda.urdf", useFixedBase=True)
        info = [self.p.getJointInfo(self.robot, j) for j in ARM_JOINTS]
        self.lower = np.array([i[8] for i in info])
        self.upper = np.array([i[9] for i in info])

    def _set(self, q: np.ndarray) -> None:
        for j, v in zip(ARM_JOINTS, q):
            self.p.resetJointState(self.robot, j, float(v))

    def fk(self, q: np.ndarray) -> np.ndarray:
        """T_base_tcp of joint vector q."""
        self._set(q)
        s = self.p.getLinkState(self.robot, HAND_LINK, computeForwardKinematics=True)
        return pose(Rotation.from_quat(s[5]), s[4]) @ T_HAND_TCP

    def ik(
        self,
        T_base_tcp: np.ndarray,
        q_seed: np.ndarray,
        tol_pos=1e-3,
        tol_rot=math.radians(0.5),
        local_first: bool = False,
    ):
        """A joint vector within the limits reaching T_base_tcp, starting near q_seed; None if there is none.

        PyBullet's null-space IK gives a first guess; joints are wrapped by 2 pi into their limits where that
        helps, then damped least squares on the exact Jacobian refines it within the limits.
        """
        T_hand = T_base_tcp @ invert(T_HAND_TCP)
        pos, quat = T_hand[:3, 3].tolist(), Rotation.from_matrix(T_hand[:3, :3]).as_quat().tolist()
        q_seed = np.asarray(q_seed, float)
        if local_first:  # a nearby pose (a path step): stay on the seed's branch
            q = self._refine(q_seed, T_base_tcp, tol_pos, tol_rot, iters=30)
            if q is not None:
                return q
        lower = list(self.lower) + [0.0, 0.0]
        upper = list(self.upper) + [0.04, 0.04]
        ranges = [u - lo for lo, u in zip(lower, upper)]
        for seed in (q_seed, READY_JOINTS):
            self._set(seed)
            sol = self.p.calculateInverseKinematics(
                self.robot,
                HAND_LINK,
                pos,
                quat,
                lowerLimits=lower,
                upperLimits=upper,
                jointRanges=ranges,
                restPoses=list(seed) + [0.04, 0.04],
                maxNumIterations=100,
                residualThreshold=1e-5,
            )
            q = np.array(sol[:7])
            for k in range(7):  # a revolute joint 2 pi away is the same pose
                for turn in (-2 * math.pi, 2 * math.pi):
                    if not (self.lower[k] <= q[k] <= self.upper[k]) and self.lower[k] <= q[k] + turn <= self.upper[k]:
                        q[k] += turn
            q = self._refine(np.clip(q, self.lower, self.upper), T_base_tcp, tol_pos, tol_rot)
            if q is not None:
                return q
        return None

    def _refine(self, q: np.ndarray, T_goal: np.ndarray, tol_pos: float, tol_rot: float, iters: int = 60):
        """Damped least squares towards T_goal (TCP), clipped to the joint limits every step."""
        zeros = [0.0] * 9
        for _ in range(iters):
            T = self.fk(q)
            dp = T_goal[:3, 3] - T[:3, 3]
            dr = (Rotation.from_matrix(T_goal[:3, :3]) * Rotation.from_matrix(T[:3, :3]).inv()).as_rotvec()
            if np.linalg.norm(dp) < tol_pos and np.linalg.norm(dr) < tol_rot:
                return q
            tcp_local = T_HAND_TCP[:3, 3].tolist()
            jl, ja = self.p.calculateJacobian(self.robot, HAND_LINK, tcp_local, list(q) + [0.04, 0.04], zeros, zeros)
            J = np.vstack([np.array(jl)[:, :7], np.array(ja)[:, :7]])
            err = np.concatenate([dp, dr])
            lam = 0.05
            dq = J.T @ np.linalg.solve(J @ J.T + lam**2 * np.eye(6), err)
            q = np.clip(q + np.clip(dq, -0.3, 0.3), self.lower, self.upper)
        return None
