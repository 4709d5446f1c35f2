"""The simulated TARGO cell: one headless PyBullet world with a table, a 0.3 m workspace, a container beside
it, an arm with its parallel gripper (the Franka Panda by default, or a UR e-Series arm carrying the cell's
hand: `robots.py`), the TARGO side-view camera and packed object scenes.

The camera, arm and gripper drivers (devices.py) are thin views of this world; what only a simulator knows
(scene set-up, exact occlusion, judging) reaches the layers above through it and `truth.py`, never through
raw PyBullet calls.
"""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from targo.core.errors import UnreachableError
from targo.core.geometry import invert, pose, transform_points
from targo.core.gripper import GripperGeometry
from targo.core.workspace import Container, Workspace
from targo.drivers.base import Intrinsics
from targo.drivers.sim.camera import (
    TARGO_INTRINSICS,
    DepthNoise,
    add_depth_noise,
    opengl_matrices,
    side_view_T_task_cam,
    zbuffer_to_depth,
)
from targo.drivers.sim.client import TIME_STEP, bullet_client
from targo.drivers.sim.objects import ObjectSpec, prism_mesh
from targo.drivers.sim.robots import sim_robot


@dataclass
class Body:
    uid: int
    spec: ObjectSpec


@dataclass
class SimConfig:
    depth_noise: float | DepthNoise = 0.002  # a Gaussian sigma, m, or a camera's whole noise model
    seed: int = 0
    objects_dir: str | None = None
    workspace: Workspace = field(default_factory=Workspace)
    container: Container = field(default_factory=Container)
    camera_pose: np.ndarray | None = None  # T_base_cam; None: TARGO's side view, scaled with the workspace
    finger_friction: float = 1.2
    object_friction: float = 0.8
    arm: str = "panda"  # or a UR: ur3e, ur5e, ur10e, ur16e
    hand: GripperGeometry | None = None  # None: the arm's own (the Panda's hand; a UR carries a 2F-85)


class SimWorld:
    """The PyBullet cell. Base frame = world frame, robot base at the origin on the table top (z = 0)."""

    def __init__(self, config: SimConfig | None = None, seed: int | list | None = None):
        """The world built once, by `reset(seed)` (None: the config's seed)."""
        self.config = config or SimConfig()
        self.rng = np.random.default_rng(self.config.seed)
        self.p = bullet_client()
        self.workspace = self.config.workspace
        self.container = self.config.container
        self.kin = sim_robot(self.config.arm, self.config.hand)
        self.hand = self.kin.hand
        self.intrinsics = TARGO_INTRINSICS
        self.T_base_cam = (
            self.workspace.T_base_task @ side_view_T_task_cam(self.workspace.size)
            if self.config.camera_pose is None
            else np.asarray(self.config.camera_pose, float)
        )
        self.home_joints: np.ndarray | None = None
        self.reset(seed)

    def reset(self, seed: int | list | None = None) -> None:
        """Rebuild the world from nothing: the same seed then gives the same trial, whatever ran before."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self.p.resetSimulation()
        self.p.setGravity(0, 0, -9.81)
        self.p.setPhysicsEngineParameter(
            fixedTimeStep=TIME_STEP, numSolverIterations=150, deterministicOverlappingPairs=1
        )
        self.sim_time = 0.0
        self.bodies: dict[int, Body] = {}
        self._build_static()
        self.robot = self.p.loadURDF(self.kin.urdf(), useFixedBase=True)
        for link in self.kin.grip_links():
            self.p.changeDynamics(
                self.robot, link, lateralFriction=self.config.finger_friction, spinningFriction=0.1, frictionAnchor=True
            )
        if self.home_joints is None:
            self.home_joints = self._compute_home()
        self.set_joints(self.home_joints)
        for j in self.kin.finger_joints:
            self.p.resetJointState(self.robot, j, self.hand.max_opening / 2)
        self.hold_fingers(self.hand.max_opening, force=20.0)

    # ----------------------------------------------------------------------------------- construction
    def _box(self, half, pos, color, mass=0.0):
        col = self.p.createCollisionShape(self.p.GEOM_BOX, halfExtents=half)
        vis = self.p.createVisualShape(self.p.GEOM_BOX, halfExtents=half, rgbaColor=color)
        return self.p.createMultiBody(mass, col, vis, basePosition=pos)

    def _build_static(self) -> None:
        # Table: 1.2 x 1.2 m, top at z = 0, a plain light surface as in a lab.
        self.table = self._box([0.6, 0.6, 0.025], [0.35, 0.0, -0.025], [0.78, 0.74, 0.68, 1])
        self.p.changeDynamics(self.table, -1, lateralFriction=0.6)
        c, h = np.array(self.container.center), np.array(self.container.half_extents)
        t = 0.005
        color = [0.35, 0.35, 0.40, 1]
        self.container_parts = [
            self._box([h[0] + t, h[1] + t, t / 2], c + [0, 0, t / 2], color),
            self._box([t, h[1] + t, h[2]], c + [h[0] + t, 0, h[2]], color),
            self._box([t, h[1] + t, h[2]], c + [-h[0] - t, 0, h[2]], color),
            self._box([h[0], t, h[2]], c + [0, h[1] + t, h[2]], color),
            self._box([h[0], t, h[2]], c + [0, -h[1] - t, h[2]], color),
        ]

    def _compute_home(self) -> np.ndarray:
        """Home: hand pointing down, high over the near edge of the workspace, out of the camera's view."""
        ws = self.workspace
        ready = self.kin.ready_joints
        # the highest such pose the arm reaches, over the middle of the near edge, else over its far corner (a
        # UR cannot hold its wrist over its own base), behind the scene as the camera sees it
        for x, y in ((0.0, ws.size / 2), (0.0, ws.size)):
            for up in np.arange(ws.size + 0.25, ws.size - 0.05, -0.05):
                p_home = transform_points(ws.T_base_task, [[x, y, up]])[0]
                q = self.kin.ik(self.top_down(p_home), ready)
                if q is not None:
                    return q
        return ready.copy()

    @staticmethod
    def top_down(position, yaw: float = 0.0) -> np.ndarray:
        """T_base_tcp pointing straight down at `position`, fingers closing along the rotated y axis."""
        return pose(Rotation.from_euler("xz", [math.pi, -yaw]), position)

    # ----------------------------------------------------------------------------------- objects
    def spawn(self, spec: ObjectSpec, position, yaw: float = 0.0) -> int:
        """Create a body for `spec` centred at `position` (base frame), upright, rotated by yaw."""
        quat = Rotation.from_euler("z", yaw).as_quat().tolist()
        p = self.p
        if spec.shape == "urdf":
            uid = p.loadURDF(spec.urdf, position, quat, globalScaling=spec.scale)
            p.changeVisualShape(uid, -1, rgbaColor=list(spec.color))
            p.changeDynamics(uid, -1, mass=spec.mass)
        else:
            if spec.shape == "box":
                half = [d / 2 for d in spec.dims]
                col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half)
                vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=list(spec.color))
            elif spec.shape == "cylinder":
                r, h = spec.dims
                col = p.createCollisionShape(p.GEOM_CYLINDER, radius=r, height=h)
                vis = p.createVisualShape(p.GEOM_CYLINDER, radius=r, length=h, rgbaColor=list(spec.color))
            elif spec.shape == "prism":
                verts, idx, normals = prism_mesh(int(spec.dims[0]), spec.dims[1], spec.dims[2])
                col = p.createCollisionShape(p.GEOM_MESH, vertices=verts)
                vis = p.createVisualShape(
                    p.GEOM_MESH, vertices=verts, indices=idx, normals=normals, rgbaColor=list(spec.color)
                )
            else:
                raise ValueError(f"unknown shape {spec.shape!r}")
            uid = p.createMultiBody(spec.mass, col, vis, basePosition=position, baseOrientation=quat)
        # Bullet multiplies the two bodies' coefficients: 0.1 x 0.07 = 0.007 m, the torsional friction of a
        # ~1 cm finger pad, which stops a held object from pivoting about the closing axis
        p.changeDynamics(
            uid, -1, lateralFriction=self.config.object_friction, spinningFriction=0.07, rollingFriction=0.0005
        )
        self.bodies[uid] = Body(uid, spec)
        return uid

    def remove(self, uid: int) -> None:
        self.p.removeBody(uid)
        self.bodies.pop(uid, None)

    def clear(self) -> None:
        for uid in list(self.bodies):
            self.remove(uid)

    def object_pose(self, uid: int) -> np.ndarray:
        pos, quat = self.p.getBasePositionAndOrientation(uid)
        return pose(Rotation.from_quat(quat), pos)

    def _height(self, uid: int) -> float:
        lo, hi = self.p.getAABB(uid)
        return hi[2] - lo[2]

    def _touches_anything(self, uid: int) -> bool:
        others = [b for b in self.bodies if b != uid] + [self.robot, *self.container_parts]
        return any(self.p.getClosestPoints(uid, o, distance=0.0) for o in others)

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            self.p.stepSimulation()
        self.sim_time += n * TIME_STEP

    # --------------------------------------------------------------- the door for the labeller and benchmark
    def save_state(self) -> int:
        """A snapshot of the physics state (bodies, velocities, contacts) to return to."""
        return self.p.saveState()

    def restore_state(self, state: int) -> None:
        self.p.restoreState(state)

    def remove_state(self, state: int) -> None:
        self.p.removeState(state)

    def set_solver_iterations(self, n: int) -> None:
        """The constraint solver's iterations per step (reset() sets 150; not part of a saved state)."""
        self.p.setPhysicsEngineParameter(numSolverIterations=int(n))

    def remove_arm(self) -> None:
        """Take the arm out of the world, for the labeller's free-floating hand: an idle arm's joint motors
        cost about a third of every physics step. The arm's methods are unusable afterwards."""
        self.p.removeBody(self.robot)

    def remove_body(self, uid: int) -> None:
        self.p.removeBody(uid)

    def aabb(self, uid: int) -> tuple[np.ndarray, np.ndarray]:
        """Body `uid`'s axis-aligned bounds (world frame): (min xyz, max xyz)."""
        lo, hi = self.p.getAABB(uid)
        return np.array(lo), np.array(hi)

    def surface_samples(
        self, uid: int, centre: np.ndarray, radius: float, rng: np.random.Generator, n: int = 4000
    ) -> tuple[np.ndarray, np.ndarray]:
        """Points and outward normals on body `uid` (world frame): rays from a sphere around it towards random
        points inside it; only hits on `uid` count."""
        d = rng.normal(size=(n, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        start = centre + d * (radius + 0.05)
        end = centre + rng.uniform(-0.3, 0.3, (n, 3)) * radius
        hits = self.p.rayTestBatch(start.tolist(), end.tolist())
        pts = np.array([h[3] for h in hits if h[0] == uid], float).reshape(-1, 3)
        nrm = np.array([h[4] for h in hits if h[0] == uid], float).reshape(-1, 3)
        return pts, nrm

    def close(self) -> None:
        """Disconnect from the physics server; the world is unusable afterwards."""
        self.p.disconnect()

    def settle(self, max_time: float = 2.0) -> None:
        """Step until every object rests (VGN's wait-for-rest: 0.25 s chunks, velocities under 0.01)."""
        t = 0.0
        while t < max_time:
            self.step(60)
            t += 60 * TIME_STEP
            if all(np.linalg.norm(np.concatenate(self.p.getBaseVelocity(uid))) < 0.01 for uid in self.bodies):
                return

    def is_upright(self, uid: int, max_tilt_deg: float = 12.0) -> bool:
        R = self.object_pose(uid)[:3, :3]
        return math.degrees(math.acos(np.clip(R[2, 2], -1, 1))) <= max_tilt_deg

    def place_packed(self, specs: list[ObjectSpec], rng: np.random.Generator, max_attempts: int = 12) -> list[int]:
        """VGN/TARGO packed scene: each object upright at a random xy and yaw in the middle of the workspace,
        dropped from just above the table; one that interpenetrates or falls over is removed. In a workspace
        larger than the 0.3 m one the packed area keeps its 0.14 m (the same clutter), at a random place at
        least 0.15 m from the workspace's edges: scenes spread over the whole cell, as a lab sets them.

        Returns the uids placed (possibly fewer than asked after `max_attempts` per object).
        """
        ws = self.workspace
        lo: np.ndarray | float
        hi: np.ndarray | float
        if ws.size > 0.3 + 1e-9:
            centre = rng.uniform(0.15, ws.size - 0.15, 2)
            lo, hi = centre - 0.07, centre + 0.07
        else:
            lo, hi = 0.08 / 0.3 * ws.size, 0.22 / 0.3 * ws.size
        placed = []
        for spec in specs:
            for _ in range(max_attempts):
                xy = rng.uniform(lo, hi, 2)
                yaw = float(rng.uniform(0, 2 * math.pi))
                p_base = transform_points(ws.T_base_task, [[xy[0], xy[1], ws.table_z]])[0]
                uid = self.spawn(spec, p_base + [0, 0, 1.0], yaw)
                lo_aabb, hi_aabb = self.p.getAABB(uid)
                centre_above = (hi_aabb[2] - lo_aabb[2]) / 2 + 0.002
                # shift the AABB centre (not the COM) over the drawn point, just above the table
                pos, quat = self.p.getBasePositionAndOrientation(uid)
                offset = np.array(pos) - (np.array(lo_aabb) + np.array(hi_aabb)) / 2
                target = np.array([p_base[0], p_base[1], p_base[2] + centre_above]) + offset
                self.p.resetBasePositionAndOrientation(uid, target.tolist(), quat)
                self.p.performCollisionDetection()
                if self._touches_anything(uid):
                    self.remove(uid)
                    continue
                self.settle()
                if not self.is_upright(uid) or not self._inside_workspace(uid):
                    self.remove(uid)
                    self.settle()
                    continue
                placed.append(uid)
                break
        # an object knocked over by a later one does not count as upright
        for uid in list(placed):
            if not self.is_upright(uid) or not self._inside_workspace(uid):
                self.remove(uid)
                placed.remove(uid)
        self.settle()
        return placed

    def _inside_workspace(self, uid: int) -> bool:
        p_task = transform_points(invert(self.workspace.T_base_task), [self.object_pose(uid)[:3, 3]])
        return bool(self.workspace.contains(p_task)[0])

    def add_textured_plate(self, texture: np.ndarray, size: tuple[float, float], origin: tuple[float, float]) -> int:
        """A visual-only flat plate showing `texture` (an image, row 0 at the top) on its -z face.

        The plate's frame is the image's: x along the rows to the right, y down the image, z into the plate;
        `size` is the image's (width, height) in metres and `origin` where the frame's origin sits in the image,
        in metres from its top-left corner (a ChArUco board's first square corner, past its margin).
        """

        import cv2

        folder = tempfile.mkdtemp(prefix="targo-plate-")  # one file per plate: PyBullet caches textures by name
        png = os.path.join(folder, "texture.png")
        cv2.imwrite(png, texture)
        (w, h), (ox, oy) = size, origin
        corners = [(-ox, -oy), (w - ox, -oy), (w - ox, h - oy), (-ox, h - oy)]
        uvs = [((x + ox) / w, 1.0 - (y + oy) / h) for x, y in corners]  # OBJ's v runs up the image
        obj = os.path.join(folder, "plate.obj")
        with open(obj, "w") as f:
            f.writelines(f"v {x} {y} 0\n" for x, y in corners)
            f.writelines(f"vt {u} {v}\n" for u, v in uvs)
            f.write("vn 0 0 -1\n")
            f.write("f 1/1/1 3/3/1 2/2/1\nf 1/1/1 4/4/1 3/3/1\n")  # wound to face -z
        vis = self.p.createVisualShape(self.p.GEOM_MESH, fileName=obj, meshScale=[1, 1, 1])
        uid = self.p.createMultiBody(0.0, -1, vis)
        self.p.changeVisualShape(uid, -1, textureUniqueId=self.p.loadTexture(png), rgbaColor=[1, 1, 1, 1])
        return uid

    def set_pose(self, uid: int, T: np.ndarray) -> None:
        """Teleport a body (set-up, or a plate carried kinematically by the gripper)."""
        self.p.resetBasePositionAndOrientation(
            uid, T[:3, 3].tolist(), Rotation.from_matrix(T[:3, :3]).as_quat().tolist()
        )

    def render_rgb(self, T_base_cam: np.ndarray | None = None, supersample: int = 2, noise: float = 2.0) -> np.ndarray:
        """A camera-like colour image: rendered at `supersample` x and area-averaged down (a real sensor
        integrates light over each pixel), with Gaussian grey-level noise."""
        import cv2

        rgb, _, _ = self.render(T_base_cam, supersample=supersample)
        if supersample > 1:
            rgb = cv2.resize(rgb, (self.intrinsics.width, self.intrinsics.height), interpolation=cv2.INTER_AREA)
        if noise > 0:
            rgb = np.clip(rgb + self.rng.normal(0, noise, rgb.shape), 0, 255).astype(np.uint8)
        return rgb

    # ----------------------------------------------------------------------------------- rendering
    def render(self, T_base_cam: np.ndarray | None = None, intrinsics: Intrinsics | None = None, supersample: int = 1):
        """Noise-free RGB (H, W, 3) uint8, depth (H, W) float32 metres (0 where nothing is within FAR), and the
        segmentation (H, W) int32 of body uids (-1 background), from an OpenCV-convention camera."""
        T = self.T_base_cam if T_base_cam is None else T_base_cam
        intr = intrinsics or self.intrinsics
        view, proj, (W, H) = opengl_matrices(T, intr, supersample)
        _, _, rgba, zbuf, seg = self.p.getCameraImage(
            W,
            H,
            viewMatrix=view,
            projectionMatrix=proj,
            renderer=self.p.ER_TINY_RENDERER,
            lightDirection=[0.3, -0.6, 1.0],
            shadow=0,
        )
        rgba = np.asarray(rgba, np.uint8).reshape(H, W, 4)
        zbuf = np.asarray(zbuf, np.float32).reshape(H, W)
        seg = np.asarray(seg, np.int32).reshape(H, W)
        return np.ascontiguousarray(rgba[..., :3]), zbuffer_to_depth(zbuf), seg

    def noisy_depth(self, depth: np.ndarray) -> np.ndarray:
        """The camera's depth noise (SimConfig.depth_noise, TARGO's 0.002 m) on valid pixels, from the world's
        stream."""
        return add_depth_noise(depth, self.config.depth_noise, self.rng)

    def isolate(self, uid: int) -> None:
        """Move every other object far out of the scene (no re-settling): the target alone, where it stood."""
        for other in self.bodies:
            if other != uid:
                self.p.resetBasePositionAndOrientation(other, [10.0 + other, 10.0, -5.0], [0, 0, 0, 1])

    @contextlib.contextmanager
    def alone(self, uid: int):
        """The target alone inside the block; the whole state is restored exactly afterwards (saveState)."""
        state = self.p.saveState()
        try:
            self.isolate(uid)
            yield
        finally:
            self.p.restoreState(stateId=state)
            self.p.removeState(state)

    def render_alone(self, uid: int) -> np.ndarray:
        """Segmentation with every other object taken out of the scene: the target alone, same camera."""
        with self.alone(uid):
            return self.render()[2]

    # ----------------------------------------------------------------------------------- robot
    def joints(self) -> np.ndarray:
        return np.array([self.p.getJointState(self.robot, j)[0] for j in self.kin.arm_joints])

    def set_joints(self, q: np.ndarray) -> None:
        """Teleport the arm (set-up only) and hold it there."""
        for j, v in zip(self.kin.arm_joints, q):
            self.p.resetJointState(self.robot, j, float(v))
        self._command_joints(q)

    def _command_joints(self, q: np.ndarray) -> None:
        self.p.setJointMotorControlArray(
            self.robot,
            list(self.kin.arm_joints),
            self.p.POSITION_CONTROL,
            targetPositions=list(map(float, q)),
            forces=list(self.kin.forces),
            positionGains=[0.3] * len(self.kin.arm_joints),
        )

    def tcp_pose(self) -> np.ndarray:
        s = self.p.getLinkState(self.robot, self.kin.tcp_link, computeForwardKinematics=True)
        return pose(Rotation.from_quat(s[5]), s[4]) @ self.kin.T_link_tcp

    def hold_fingers(self, width: float, force: float) -> None:
        half = float(np.clip(width / 2, 0.0, self.hand.max_opening / 2))
        self.p.setJointMotorControlArray(
            self.robot,
            list(self.kin.finger_joints),
            self.p.POSITION_CONTROL,
            targetPositions=[half, half],
            forces=[force, force],
        )

    def finger_width(self) -> float:
        return float(sum(self.p.getJointState(self.robot, j)[0] for j in self.kin.finger_joints))

    def finger_contacts(self) -> set[int]:
        """Bodies touching either finger."""
        out = set()
        for j in self.kin.finger_joints:
            out |= {c[2] for c in self.p.getContactPoints(bodyA=self.robot, linkIndexA=j)}
        out.discard(self.robot)
        return out

    def track(self, q_path: list[np.ndarray], seconds_per_point: float, trace: list | None = None) -> None:
        """Drive the arm through joint waypoints with the motors (physics keeps running, so a held object is
        carried by friction, not teleported)."""
        steps = max(1, int(round(seconds_per_point / TIME_STEP)))
        for q in q_path:
            self._command_joints(q)
            self.step(steps)
            if trace is not None:
                trace.append(self.tcp_pose()[:3, 3].copy())
        # let the motors converge on the last point
        for _ in range(60):
            if np.max(np.abs(self.joints() - q_path[-1])) < 2e-3:
                break
            self.step(2)

    def linear_joint_path(self, T_target: np.ndarray, step: float = 0.005, step_rot: float = 0.05):
        """IK along the straight TCP line from here to T_target; raises UnreachableError before any motion."""
        T0 = self.tcp_pose()
        dist = np.linalg.norm(T_target[:3, 3] - T0[:3, 3])
        ang = Rotation.from_matrix(T0[:3, :3].T @ T_target[:3, :3]).magnitude()
        n = max(1, int(math.ceil(max(dist / step, ang / step_rot))))
        from scipy.spatial.transform import Slerp

        slerp = Slerp([0, 1], Rotation.from_matrix([T0[:3, :3], T_target[:3, :3]]))
        q = self.joints()
        path = []
        for s in np.linspace(0, 1, n + 1)[1:]:
            T = pose(slerp(s), (1 - s) * T0[:3, 3] + s * T_target[:3, 3])
            q_new = self.kin.ik(T, q, local_first=True)
            if q_new is None or np.max(np.abs(q_new - q)) > 0.5:  # unreachable, or a wrist flip mid-line
                raise UnreachableError(f"pose at {np.round(T[:3, 3], 3).tolist()} is out of the arm's reach")
            path.append(q_new)
            q = q_new
        return path, dist / n if n else 0.0
