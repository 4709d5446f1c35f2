"""The analytic antipodal planner: grasps that close on opposite, parallel-ish faces of the target, found
from the target's cloud alone, and kept only if the open gripper and its approach stroke miss the scene
cloud and the table. Needs no trained model, so trials succeed from day one.

A single side view sees the top and the front of an object, not its back. Packed scenes stand objects
upright on the table, so the planner extrudes every visible target point down to the table: the footprint
the gripper must clear and the faces it closes on.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from targo.core.geometry import invert, pose, transform_points
from targo.core.gripper import GripperGeometry
from targo.core.timing import Timings
from targo.models.perception.clouds import Observation, voxel_downsample
from targo.models.planning.grasp import (
    APPROACH_DISTANCE,
    Grasp,
    box_corners,
    gripper_boxes,
    hand_collision,
)
from targo.models.planning.interface import Plan, Planner


@dataclass
class AntipodalConfig:
    tilts_deg: tuple = (0.0, 15.0, 30.0)  # approach angle from straight down
    azimuths: int = 8  # approach directions around the vertical for tilted grasps
    yaws: int = 12  # closing directions per approach, over [0, pi)
    clearance: float = 0.006  # opening left on each side of the object
    min_cos: float = 0.8  # contact normals vs the closing axis (friction cone, noisy normals)
    collision_margin: float = 0.004
    max_hits: int = 2  # scene points tolerated inside the gripper (flying pixels, noise)
    finger_band: float | None = None  # half-width of the fingers along x (None: the hand's)
    avoid_hidden_space: bool = True  # refuse fingers behind other objects, where the camera cannot see
    hidden_depth: float = 0.06  # how far behind another object's visible surface its body may reach
    shifts: tuple = (0.0, 0.012, -0.012)  # grasp centre offsets along the finger width (metres)
    top_k: int = 20


def extrude_to_table(points: np.ndarray, table_z: float, step: float = 0.005) -> np.ndarray:
    """Points filled in below every point down to the table: upright objects in packed scenes are solid
    underneath what the camera sees. Each column's heights are those of
    `np.arange(z - step, table_z + step / 2, -step)`, computed for all columns at once."""
    if len(points) == 0:
        return points
    cols = voxel_downsample(points, step)
    start = cols[:, 2] - step
    n = np.maximum(np.ceil((table_z + step / 2 - start) / -step), 0).astype(np.int64)
    # np.arange's own arithmetic: the first two values start and start + step, then start + i * delta with
    # delta their difference
    first = np.repeat(start, n)
    i = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
    delta = np.repeat((start - step) - start, n)
    zs = np.where(i == 1, first - step, first + i * delta)  # i = 0: first + 0 is first
    filled = np.column_stack([np.repeat(cols[:, 0], n), np.repeat(cols[:, 1], n), zs])
    return np.concatenate([points, filled])


_Q = np.array([0.01, 0.99])


def percentiles_1_99(x: np.ndarray) -> tuple[float, float]:
    """`np.percentile(x, (1, 99))`, bit for bit (NumPy's linear method: the two order statistics around
    (n - 1) q and its interpolation between them), without its general machinery: the planner asks for these
    twice per candidate, thousands of times a plan, on small arrays."""
    n = len(x)
    virtual = (n - 1) * _Q
    below = np.floor(virtual)
    gamma = virtual - below
    i = below.astype(np.intp)
    j = np.minimum(i + 1, n - 1)
    s = np.sort(x)
    a, b = s[i], s[j]
    diff = b - a
    out = np.where(gamma >= 0.5, b - diff * (1 - gamma), a + diff * gamma)
    return float(out[0]), float(out[1])


def footprint(target: np.ndarray):
    """Convex hull of the target's points on the table plane (scipy ConvexHull), or None if degenerate."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        return ConvexHull(target[:, :2])
    except (QhullError, ValueError):
        return None


def hull_walls(target: np.ndarray, hull, table_z: float, step: float = 0.004, radius: float = 0.015) -> np.ndarray:
    """Walls standing on the footprint hull, each as high as the target nearby: the parts of an upright
    object the camera cannot see reach at least out to the outline it can."""
    from scipy.spatial import cKDTree

    if hull is None:
        return np.zeros((0, 3))
    ring = target[hull.vertices, :2]
    ring_points: list[np.ndarray] = []
    for a, b in zip(ring, np.roll(ring, -1, axis=0)):
        n = max(1, int(np.linalg.norm(b - a) / step))
        ring_points.extend(a + (b - a) * t for t in np.arange(n) / n)
    pts = np.array(ring_points)
    tree = cKDTree(target[:, :2])
    walls = []
    for p, near in zip(pts, tree.query_ball_point(pts, radius)):
        top = target[near, 2].max() if near else target[:, 2].max()
        zs = np.arange(table_z + step / 2, top, step)
        walls.append(np.column_stack([np.full(len(zs), p[0]), np.full(len(zs), p[1]), zs]))
    return np.concatenate(walls) if walls else np.zeros((0, 3))


def footprint_normals(model: np.ndarray, hull) -> np.ndarray:
    """Side-wall normals of the modelled target: the outward normal of the nearest footprint hull edge
    (horizontal). Exact for prisms, boxes and cylinders standing up; PCA on a one-view cloud filled in below
    is too noisy to tell a face from a corner."""
    if hull is None:
        return np.zeros((len(model), 3))
    eq = hull.equations  # rows (nx, ny, offset): n outward, n . p + offset <= 0 inside
    nearest = np.argmax(model[:, :2] @ eq[:, :2].T + eq[:, 2], axis=1)  # the edge the point is closest to
    return np.column_stack([eq[nearest, 0], eq[nearest, 1], np.zeros(len(model))])


def face_normals(target: np.ndarray, hull, min_edge: float = 0.012) -> np.ndarray:
    """Normals of the footprint hull's long edges: the faces a gripper can close on squarely."""
    if hull is None:
        return np.zeros((0, 3))
    pts = target[hull.vertices, :2]
    edges = np.roll(pts, -1, axis=0) - pts
    long = np.linalg.norm(edges, axis=1) >= min_edge
    n = np.column_stack([edges[long, 1], -edges[long, 0]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return np.column_stack([n, np.zeros(len(n))])


def candidate_yaws(R_app: Rotation, faces: np.ndarray, n_uniform: int) -> np.ndarray:
    """Yaws about the approach axis: a uniform set over [0, pi), plus one closing squarely on each face."""
    found = list(np.linspace(0, np.pi, n_uniform, endpoint=False))
    for n in faces:
        local = R_app.inv().apply(n)  # closing axis y = Rz(yaw) e_y = (-sin, cos) must follow n's projection
        if np.hypot(local[0], local[1]) > 0.5:
            found.append(float(np.arctan2(-local[0], local[1]) % np.pi))
    yaws = np.array(found)
    keep = [0]
    for i in range(1, len(yaws)):
        if np.min(np.abs(((yaws[keep] - yaws[i]) + np.pi / 2) % np.pi - np.pi / 2)) > np.radians(2):
            keep.append(i)
    return yaws[keep]


def approach_rotations(cfg: AntipodalConfig):
    """(tilt, rotation whose z axis is the approach direction) for every approach, straight down first."""
    down = Rotation.from_euler("x", np.pi)  # z axis pointing down
    out = []
    for tilt in cfg.tilts_deg:
        n_az = 1 if tilt == 0 else cfg.azimuths
        for k in range(n_az):
            az = 2 * np.pi * k / n_az
            # tilt the approach axis away from vertical, towards azimuth az
            R = Rotation.from_euler("z", az) * Rotation.from_euler("y", -math.radians(tilt)) * down
            out.append((tilt, R))
    return out


@functools.cache
def finger_points(hand: GripperGeometry) -> tuple[np.ndarray, np.ndarray]:
    """The fingers' corners, and sample points filling both fingers and their approach stroke (grasp frame),
    computed once per hand."""
    corners = np.concatenate([box_corners(lo, hi) for lo, hi in gripper_boxes(hand)[:2]])
    samples = np.concatenate(
        [
            np.stack(np.meshgrid(*[np.linspace(lo[i], hi[i], n) for i, n in enumerate((3, 3, 8))]), -1).reshape(-1, 3)
            for lo, hi in gripper_boxes(hand, APPROACH_DISTANCE)[:2]
        ]
    )
    return corners, samples


@dataclass(frozen=True)
class HiddenSpace:
    """Per pixel, the depth of the nearest non-target surface: what the camera cannot see behind the other
    objects may hold more of them."""

    depth: np.ndarray
    intrinsics: Any
    T_cam_task: np.ndarray


@dataclass
class _Run:
    """One plan's hand, hidden space and refusals: returned in the Plan, never kept on the planner."""

    hand: GripperGeometry
    hidden: HiddenSpace | None
    rejections: dict[str, int] = field(default_factory=dict)

    def reject(self, why: str) -> None:
        self.rejections[why] = self.rejections.get(why, 0) + 1


def hidden_space(obs: Observation) -> HiddenSpace | None:
    """The hidden space behind the other objects of `obs` (None without an object mask of the frame's size)."""
    frame = obs.frame
    if frame.depth.shape != obs.object_mask.shape or not obs.object_mask.any():
        return None
    import cv2

    others = obs.object_mask & ~cv2.dilate(obs.target_mask.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    depth = np.where(others, frame.depth, np.inf).astype(np.float32)
    return HiddenSpace(depth, frame.intrinsics, invert(obs.T_task_cam))


class AntipodalPlanner(Planner):
    name = "antipodal"

    def __init__(self, config: AntipodalConfig | None = None):
        self.cfg = config or AntipodalConfig()

    def plan(self, obs: Observation) -> Plan:
        """Ranked, collision-free grasps on the target (best first); empty if there are none."""
        timings = Timings()
        run = _Run(obs.hand, hidden_space(obs))
        with timings.stage("plan"):
            grasps = self._grasps(obs, run)
        return Plan(grasps, run.rejections, timings.seconds)

    def _grasps(self, obs: Observation, run: _Run) -> list[Grasp]:
        cfg = self.cfg
        ws = obs.workspace
        target = obs.target_cloud
        if len(target) < 10:
            run.reject("target has fewer than 10 points")
            return []
        hull = footprint(target)
        model = voxel_downsample(
            np.concatenate([extrude_to_table(target, ws.table_z), hull_walls(target, hull, ws.table_z)]), 0.004
        )
        normals = footprint_normals(model, hull)
        # the neighbours stand on the table too: what is under their visible points is occupied as well
        near = obs.scene_cloud[np.linalg.norm(obs.scene_cloud[:, :2] - np.median(target[:, :2], axis=0), axis=1) < 0.16]
        obstacles = np.concatenate([voxel_downsample(extrude_to_table(near, ws.table_z), 0.004), model])
        centre = np.median(target, axis=0)
        found: list[Grasp] = []
        faces = face_normals(target, hull)
        for tilt, R_app in approach_rotations(cfg):
            for yaw in candidate_yaws(R_app, faces, cfg.yaws):
                R = R_app * Rotation.from_euler("z", yaw)
                x_ax = R.as_matrix()[:, 0]
                for shift in cfg.shifts:  # finger positions along the object, off its middle too
                    g = self._candidate(run, R, tilt, centre + shift * x_ax, model, normals, obstacles, ws)
                    if g is not None:
                        g.score -= 0.1 * abs(shift) / max(max(cfg.shifts), 1e-9)
                        found.append(g)
                        break
        found.sort(key=lambda g: -g.score)
        return found[: cfg.top_k]

    def _blocked(self, run: _Run, T: np.ndarray, obstacles: np.ndarray, ws) -> str | None:
        """Why the open gripper and its approach stroke may not go to `T` (None when they may): the scene and
        the extruded target, the space hidden behind other objects, the workspace."""
        cfg = self.cfg
        why = hand_collision(T, obstacles, ws.table_z, run.hand, cfg.collision_margin, cfg.max_hits)
        if why == "collides with the scene":
            return why
        if cfg.avoid_hidden_space and run.hidden is not None and self._enters_hidden_space(run, T):
            return "enters space hidden behind another object"
        if why:
            return why
        if not ws.contains(T[:3, 3][None], margin=0.0)[0]:
            return "outside the workspace"
        return None

    def _enters_hidden_space(self, run: _Run, T_task_grasp: np.ndarray, margin: float = 0.01) -> bool:
        hidden = run.hidden
        assert hidden is not None  # the caller checked
        intr = hidden.intrinsics
        pts = transform_points(hidden.T_cam_task @ T_task_grasp, finger_points(run.hand)[1])
        z = pts[:, 2]
        ok = z > 0.05
        u = np.round(pts[ok, 0] / z[ok] * intr.fx + intr.cx).astype(int)
        v = np.round(pts[ok, 1] / z[ok] * intr.fy + intr.cy).astype(int)
        inside = (u >= 0) & (u < intr.width) & (v >= 0) & (v < intr.height)
        gap = z[ok][inside] - hidden.depth[v[inside], u[inside]]
        # within an object's own thickness behind its visible surface: likely that object
        behind = (gap > margin) & (gap < self.cfg.hidden_depth)
        return int(behind.sum()) > self.cfg.max_hits

    def _candidate(self, run: _Run, R: Rotation, tilt: float, centre, model, normals, obstacles, ws) -> Grasp | None:
        """The grasp at `centre` with rotation `R`, or None with its refusal counted in `run`."""
        cfg, hand = self.cfg, run.hand
        M = R.as_matrix()
        x_ax, y_ax, z_ax = M[:, 0], M[:, 1], M[:, 2]
        rel = model - centre
        u, v, w = rel @ x_ax, rel @ y_ax, rel @ z_ax
        # the slab the fingers sweep through: around the centre line along x
        band = np.abs(u) <= (hand.finger_half_width if cfg.finger_band is None else cfg.finger_band)
        if band.sum() < 5:
            run.reject("no points under the fingers")
            return None
        v_lo, v_hi = percentiles_1_99(v[band])
        width = v_hi - v_lo
        if width + 2 * cfg.clearance > hand.max_opening or width < 0.005:
            run.reject("too wide" if width > 0.005 else "too thin")
            return None
        v_mid = (v_lo + v_hi) / 2
        # depth: fingertips go up to 15 mm short of the fingers' length (the Panda's 35 mm) past the first
        # surface met along the approach, within the object
        w_first, w_last = percentiles_1_99(w[band])
        reach = min(hand.finger_depth - 0.015, max(0.01, (w_last - w_first) - 0.005))
        tcp = centre + v_mid * y_ax + (w_first + reach - hand.finger_depth) * z_ax
        T = pose(M, tcp)
        # keep the fingertips off the table: raise the grasp along -z (back along the approach) if needed
        lowest = transform_points(T, finger_points(hand)[0])[:, 2].min()
        floor = ws.table_z + 0.004
        if lowest < floor:
            if z_ax[2] > -0.3:  # not pointing down enough for raising to help
                run.reject("fingers below the table")
                return None
            T = pose(M, tcp - z_ax * (floor - lowest) / max(-z_ax[2], 1e-6))
            reach -= (floor - lowest) / max(-z_ax[2], 1e-6)
            if reach < 0.008:  # the fingers would barely touch the object
                run.reject("too shallow")
                return None
        # antipodal: the surface normals where the fingers land face along the closing axis
        contacts = band & (np.abs(w - (w_first + reach)) < reach + 0.004)
        left = contacts & (v > v_hi - 0.006)
        right = contacts & (v < v_lo + 0.006)
        if left.sum() < 2 or right.sum() < 2:
            run.reject("no contact points")
            return None
        cos_l = float(np.mean(np.abs(normals[left] @ y_ax)))
        cos_r = float(np.mean(np.abs(normals[right] @ y_ax)))
        antipodal = min(cos_l, cos_r)
        if antipodal < cfg.min_cos:
            run.reject("not antipodal")
            return None
        why = self._blocked(run, T, obstacles, ws)
        if why:
            run.reject(why)
            return None
        score = 0.55 * antipodal + 0.3 * math.cos(math.radians(tilt)) + 0.15 * min(1.0, reach / 0.03)
        return Grasp(
            T,
            float(min(hand.max_opening, width)),
            float(score),
            {"antipodal": antipodal, "tilt_deg": tilt, "reach": float(reach)},
        )
