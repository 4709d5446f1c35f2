"""Training samples for EdgeGraspNet and VN-EdgeGraspNet from a datagen root.

Each target's stored view (depth image, masks, camera pose) becomes the planner's cloud exactly as at run
time (`points_cloud`); its candidate edges are the planner's, and an edge takes the label of the labelled
grasp (grasps.csv) it matches: TCP within `position` metres, approach axis within `angle` and closing axis
within `angle` up to the jaws' half-turn symmetry. Edges that match no labelled grasp are not trained on.
The datagen's labels are tried hands, so the edge networks learn the same outcomes as the grid networks.

A target keeps at most `balls` of its approach points' balls, those with labelled edges (the authors
train on a subset of the balls per scene too), so that a CPU epoch stays bounded.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from targo.core.geometry import invert, transform_points
from targo.core.gripper import GRIPPER_MODELS, GripperGeometry
from targo.models.learning.dataset import DatasetError, extrinsic_to_matrix, load_scene, read_grasps, read_setup
from targo.models.networks.edge_grasp import Balls
from targo.models.perception.clouds import backproject
from targo.models.planning.edge import (
    EdgeCloud,
    EdgeConfig,
    Edges,
    approach_points,
    candidate_edges,
    edge_poses,
    points_cloud,
)


@dataclass(frozen=True)
class EdgeMatch:
    """How close an edge's grasp must be to a labelled grasp to take its label, and how much of a target
    is kept."""

    position: float = 0.008  # metres between the TCPs
    angle: float = 15.0  # degrees, approach axes and closing axes (up to the half-turn)
    approach_points: int = 64  # sampled on the target: more than a plan's 32, for more labelled edges
    balls: int = 4  # kept per target, those with the most labelled edges (a CPU step of 8 targets: ~3 s)


@dataclass
class EdgeTarget:
    """One target's training sample: its kept balls (points relative to the approach point and normals,
    padded with `valid`) and its labelled edges (ball, slot, approach, depth, label)."""

    pos: np.ndarray  # (S, P, 3) float16
    normals: np.ndarray  # (S, P, 3) float16
    valid: np.ndarray  # (S, P) bool
    ball: np.ndarray  # (E,) int
    slot: np.ndarray
    approach: np.ndarray  # (E, 3) float32
    depth: np.ndarray  # (E,) float32
    label: np.ndarray  # (E,) float32


def view_cloud(root: Path, scene_id: str, cfg: EdgeConfig) -> EdgeCloud:
    """The planner's cloud of a stored view: the target's and the other objects' depth pixels in the task
    frame, normals towards the stored camera."""
    setup = read_setup(root)
    c = load_scene(Path(root) / "scenes" / f"{scene_id}.npz")
    for key in ("depth_imgs", "extrinsics", "mask_targ"):
        if key not in c:
            raise DatasetError(f"{scene_id}: the scene file lacks {key!r} (edge training reads a full root)")
    depth = c["depth_imgs"][0]
    target = c["mask_targ"][0].astype(bool) & (depth > 0)
    scene = c["mask_scene"][0].astype(bool) if "mask_scene" in c else target
    others = scene & ~target & (depth > 0)
    T_task_cam = invert(extrinsic_to_matrix(c["extrinsics"][0]))
    pts = transform_points(T_task_cam, backproject(depth, setup.intrinsics).reshape(-1, 3)).reshape(*depth.shape, 3)
    return points_cloud(pts[target], pts[others], T_task_cam[:3, 3], cfg)


def match_labels(T_edges: np.ndarray, T_rows: np.ndarray, labels: np.ndarray, match: EdgeMatch) -> np.ndarray:
    """Each edge grasp's label: that of the nearest labelled grasp within the tolerances, -1 where none."""
    out = np.full(len(T_edges), -1.0, np.float32)
    if not len(T_rows) or not len(T_edges):
        return out
    d = np.linalg.norm(T_edges[:, None, :3, 3] - T_rows[None, :, :3, 3], axis=-1)
    cos = np.cos(np.radians(match.angle))
    z_ok = np.einsum("ei,ri->er", T_edges[:, :3, 2], T_rows[:, :3, 2]) >= cos
    y_ok = np.abs(np.einsum("ei,ri->er", T_edges[:, :3, 1], T_rows[:, :3, 1])) >= cos
    d = np.where(z_ok & y_ok & (d <= match.position), d, np.inf)
    best = d.argmin(axis=1)
    hit = np.isfinite(d[np.arange(len(d)), best])
    out[hit] = labels[best[hit]]
    return out


def edge_target(
    cloud: EdgeCloud, T_rows: np.ndarray, labels: np.ndarray, hand: GripperGeometry, cfg: EdgeConfig, match: EdgeMatch
) -> EdgeTarget | None:
    """A target's sample from its cloud and labelled grasps, or None when no edge matches a label."""
    uncapped = replace(cfg, max_edges=10**9)  # every candidate may match a label
    edges = candidate_edges(cloud, approach_points(cloud, match.approach_points), uncapped)
    T, _ = edge_poses(cloud, edges, hand, cfg)
    lab = match_labels(T, T_rows, labels, match)
    counts = np.bincount(edges.ball[lab >= 0], minlength=len(edges.balls))
    kept = [int(b) for b in np.argsort(-counts, kind="stable")[: match.balls] if counts[b] > 0]
    if not kept:
        return None
    return _compact(cloud, edges, lab, kept)


def _compact(cloud: EdgeCloud, edges: Edges, lab: np.ndarray, kept: list[int]) -> EdgeTarget:
    P = max(len(edges.balls[b]) for b in kept)
    pos, normals = np.zeros((len(kept), P, 3), np.float16), np.zeros((len(kept), P, 3), np.float16)
    valid = np.zeros((len(kept), P), bool)
    for i, b in enumerate(kept):
        members = edges.balls[b]
        pos[i, : len(members)] = cloud.points[members] - cloud.points[edges.approach_idx[b]]
        normals[i, : len(members)] = cloud.normals[members]
        valid[i, : len(members)] = True
    where = {b: i for i, b in enumerate(kept)}
    sel = np.flatnonzero((lab >= 0) & np.isin(edges.ball, kept))
    return EdgeTarget(
        pos,
        normals,
        valid,
        np.array([where[b] for b in edges.ball[sel]], int),
        edges.slot[sel],
        edges.approach[sel].astype(np.float32),
        edges.depth[sel].astype(np.float32),
        lab[sel],
    )


def edge_batch(samples: list[EdgeTarget], picks: list[np.ndarray]) -> tuple[Balls, np.ndarray]:
    """One padded `Balls` of several targets' balls and the picked edges of each, with their labels."""
    import torch

    S = sum(len(s.pos) for s in samples)
    P = max(s.pos.shape[1] for s in samples)
    pos, normals, valid = np.zeros((S, P, 3), np.float32), np.zeros((S, P, 3), np.float32), np.zeros((S, P), bool)
    ball, slot, approach, depth, label = [], [], [], [], []
    offset = 0
    for s, idx in zip(samples, picks):
        n, p = s.pos.shape[:2]
        pos[offset : offset + n, :p], normals[offset : offset + n, :p] = s.pos, s.normals
        valid[offset : offset + n, :p] = s.valid
        ball.append(s.ball[idx] + offset)
        slot.append(s.slot[idx])
        approach.append(s.approach[idx])
        depth.append(s.depth[idx])
        label.append(s.label[idx])
        offset += n
    t = torch.as_tensor
    balls = Balls(
        t(pos),
        t(normals),
        t(valid),
        t(np.concatenate(ball), dtype=torch.long),
        t(np.concatenate(slot), dtype=torch.long),
        t(np.concatenate(approach)),
        t(np.concatenate(depth)),
    )
    return balls, np.concatenate(label)


class EdgeSamples:
    """The edge samples of a datagen root's targets (cluttered and single scenes), each built from its
    stored view on first use and kept."""

    def __init__(self, root: Path, cfg: EdgeConfig = EdgeConfig(), match: EdgeMatch = EdgeMatch()):
        self.root, self.cfg, self.match = Path(root), cfg, match
        setup = read_setup(self.root)
        if setup.gripper not in GRIPPER_MODELS:
            raise DatasetError(f"{root}: setup.json names gripper {setup.gripper!r}, not a known model")
        self.hand = GRIPPER_MODELS[setup.gripper]
        rows: dict[str, list[dict]] = {}
        for r in read_grasps(self.root):
            rows.setdefault(r["scene_id"], []).append(r)
        self.rows = {sid: _poses(rs) for sid, rs in sorted(rows.items())}
        self._cache: dict[str, EdgeTarget | None] = {}

    def sample(self, scene_id: str) -> EdgeTarget | None:
        if scene_id not in self._cache:
            T, labels = self.rows[scene_id]
            cloud = view_cloud(self.root, scene_id, self.cfg)
            self._cache[scene_id] = edge_target(cloud, T, labels, self.hand, self.cfg, self.match)
        return self._cache[scene_id]


def _poses(rows: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """The rows' grasp poses (R, 4, 4) and labels (R,)."""
    T = np.tile(np.eye(4), (len(rows), 1, 1))
    T[:, :3, :3] = Rotation.from_quat([[float(r[k]) for k in ("qx", "qy", "qz", "qw")] for r in rows]).as_matrix()
    T[:, :3, 3] = [[float(r[k]) for k in ("x", "y", "z")] for r in rows]
    return T, np.array([float(r["label"]) for r in rows], np.float32)
