"""EdgeGraspNet and VN-EdgeGraspNet as target-driven planners, as TARGO evaluates them: approach points are
sampled on the selected target's points, each one's ball of neighbours comes from the whole scene cloud
(the context), and the edges scored are those from an approach point to a contact point on the target.

An edge (approach point a, contact point c with normal n) fixes a grasp: the fingers close along n, the
hand approaches in the plane of n and c - a, perpendicular to n, with its axis through a, and the
fingertips reach a little past the contact. Each stage is a plain function that returns what it computed.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from targo.core.gripper import GripperGeometry
from targo.core.timing import Timings
from targo.models.networks.edge_grasp import Balls
from targo.models.networks.point_ops import farthest_point_sample
from targo.models.perception.clouds import Observation, voxel_downsample
from targo.models.planning.grasp import Grasp, hand_collision
from targo.models.planning.interface import Plan
from targo.models.planning.learned import NetworkPlanner

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class EdgeConfig:
    """The authors' sampling (their cloud's 4.5 mm voxels, 4 cm normals, 5 cm balls, edges of 3-38 mm whose
    contact lies at most 4 cm deep, none from below) and how many of each a plan uses."""

    voxel: float = 0.0045
    normal_radius: float = 0.04
    normal_neighbours: int = 30
    approach_points: int = 32  # sampled on the target by farthest-point sampling
    ball_radius: float = 0.05
    ball_points: int = 1024  # the nearest kept where a ball holds more
    min_edge: float = 0.003
    max_edge: float = 0.038
    max_depth: float = 0.04
    min_up: float = -0.1  # the approach's z component: the hand never comes from below
    tip_margin: float = 0.007  # the fingertips reach this far past the contact
    width_margin: float = 0.016  # on each side of the contact's distance from the approach point
    max_edges: int = 1500  # scored per plan (a seeded draw where there are more)
    max_grasps: int = 50


@dataclass
class EdgeCloud:
    """The planner's cloud (task frame): points, unit normals facing the camera, which are the target's."""

    points: np.ndarray
    normals: np.ndarray
    is_target: np.ndarray


@dataclass
class Edges:
    """Candidate edges: approach points (indices into the cloud), each one's ball (cloud indices, nearest
    first), and per edge its ball, the contact's slot in the ball and cloud index, the approach direction
    (unit, from the surface towards the hand) and the contact's depth below the approach point."""

    approach_idx: np.ndarray
    balls: list[np.ndarray]
    ball: np.ndarray
    slot: np.ndarray
    contact: np.ndarray
    approach: np.ndarray
    depth: np.ndarray


def edge_cloud(obs: Observation, cfg: EdgeConfig = EdgeConfig()) -> EdgeCloud:
    """The planner's cloud of an Observation: its target and the other objects' points (`points_cloud`)."""
    others = obs.points_task[obs.object_mask & ~obs.target_mask]
    return points_cloud(obs.target_cloud, others, obs.T_task_cam[:3, 3], cfg)


def points_cloud(target: np.ndarray, others: np.ndarray, camera: np.ndarray, cfg: EdgeConfig) -> EdgeCloud:
    """The target's and the other objects' points (task frame) at the authors' voxel size, normals by
    Open3D (a local plane fit) turned towards the camera at `camera`: a single view sees only surfaces that
    face it."""
    import open3d as o3d

    target = voxel_downsample(target[np.isfinite(target).all(axis=1)], cfg.voxel)
    others = voxel_downsample(others[np.isfinite(others).all(axis=1)], cfg.voxel)
    points = np.concatenate([target, others]).astype(float)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=cfg.normal_radius, max_nn=cfg.normal_neighbours))
    pc.orient_normals_towards_camera_location(np.asarray(camera, float))
    is_target = np.zeros(len(points), bool)
    is_target[: len(target)] = True
    return EdgeCloud(points, np.asarray(pc.normals), is_target)


def approach_points(cloud: EdgeCloud, n: int) -> np.ndarray:
    """`n` target points spread by farthest-point sampling (from the first), as cloud indices."""
    import torch

    target = np.flatnonzero(cloud.is_target)
    if len(target) <= n:
        return target
    pts = torch.as_tensor(cloud.points[target], dtype=torch.float32)[None]
    return target[farthest_point_sample(pts, n)[0].numpy()]


def candidate_edges(cloud: EdgeCloud, approach_idx: np.ndarray, cfg: EdgeConfig, seed: int = 0) -> Edges:
    """Every edge from an approach point to a target point of its ball that makes a grasp the hand can
    take (the authors' geometric rules), at most `max_edges` of them (a seeded draw)."""
    if not len(approach_idx):
        empty = np.zeros(0, int)
        return Edges(empty, [], empty, empty, empty, np.zeros((0, 3)), np.zeros(0))
    tree = cKDTree(cloud.points)
    a = cloud.points[approach_idx]
    d, idx = tree.query(a, k=min(cfg.ball_points, len(cloud.points)), distance_upper_bound=cfg.ball_radius)
    idx = idx.reshape(len(a), -1)
    balls = [row[np.isfinite(dist)] for row, dist in zip(idx, d.reshape(len(a), -1))]
    ball = np.concatenate([np.full(len(b), i) for i, b in enumerate(balls)]).astype(int)
    slot = np.concatenate([np.arange(len(b)) for b in balls]).astype(int)
    contact = np.concatenate(balls).astype(int)
    rel = cloud.points[contact] - a[ball]
    n = cloud.normals[contact]
    length = np.linalg.norm(rel, axis=1)
    x = np.cross(n, rel / np.maximum(length, 1e-12)[:, None])
    x_len = np.linalg.norm(x, axis=1)
    u = -np.cross(x / np.maximum(x_len, 1e-12)[:, None], n)
    u /= np.maximum(np.linalg.norm(u, axis=1), 1e-12)[:, None]
    depth = -(rel * u).sum(axis=1)
    keep = (
        cloud.is_target[contact]
        & (x_len > 1e-6)
        & (length > cfg.min_edge)
        & (length < cfg.max_edge)
        & (u[:, 2] > cfg.min_up)
        & (depth > 0.0)
        & (depth < cfg.max_depth)
    )
    keep = np.flatnonzero(keep)
    if len(keep) > cfg.max_edges:
        keep = np.sort(np.random.default_rng(seed).choice(keep, cfg.max_edges, replace=False))
    return Edges(approach_idx, balls, ball[keep], slot[keep], contact[keep], u[keep], depth[keep])


def edge_balls(cloud: EdgeCloud, edges: Edges):
    """The network's input (`edge_grasp.Balls`): each ball's points relative to its approach point, padded."""
    import torch

    S, P = len(edges.balls), max((len(b) for b in edges.balls), default=1)
    pos, normals, valid = np.zeros((S, P, 3)), np.zeros((S, P, 3)), np.zeros((S, P), bool)
    for i, b in enumerate(edges.balls):
        pos[i, : len(b)] = cloud.points[b] - cloud.points[edges.approach_idx[i]]
        normals[i, : len(b)] = cloud.normals[b]
        valid[i, : len(b)] = True

    def f(x):
        return torch.as_tensor(x, dtype=torch.float32)

    return Balls(
        f(pos),
        f(normals),
        torch.as_tensor(valid),
        torch.as_tensor(edges.ball, dtype=torch.long),
        torch.as_tensor(edges.slot, dtype=torch.long),
        f(edges.approach),
        f(edges.depth),
    )


def edge_poses(cloud: EdgeCloud, edges: Edges, hand: GripperGeometry, cfg: EdgeConfig) -> tuple[np.ndarray, np.ndarray]:
    """Each edge's grasp (E, 4, 4) in the task frame and its opening: z along -approach, the fingers
    closing along the contact's normal (y), the TCP on the axis through the approach point where the
    fingertips (finger_depth ahead of it) reach `tip_margin` past the contact."""
    n = cloud.normals[edges.contact]
    z = -edges.approach
    x = np.cross(n, z)
    x /= np.maximum(np.linalg.norm(x, axis=1), 1e-12)[:, None]
    y = np.cross(z, x)
    a = cloud.points[edges.approach_idx[edges.ball]]
    tcp = a + (hand.finger_depth - edges.depth - cfg.tip_margin)[:, None] * edges.approach
    T = np.tile(np.eye(4), (len(z), 1, 1))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3] = x, y, z, tcp
    half = np.abs(((cloud.points[edges.contact] - a) * n).sum(axis=1))
    return T, np.minimum(2 * (half + cfg.width_margin), hand.max_opening)


class EdgePlanner(NetworkPlanner):
    """EdgeGraspNet (or, with a VN network, VN-EdgeGraspNet) on the trial's Observation."""

    model = "edge-grasp"

    def __init__(self, net, meta: dict, config: EdgeConfig = EdgeConfig()):
        super().__init__(net, meta)
        self.config = config
        self.name = self.model

    def plan(self, obs: Observation) -> Plan:
        cfg, timings = self.config, Timings()
        with timings.stage("edges"):
            cloud = edge_cloud(obs, cfg)
            edges = candidate_edges(cloud, approach_points(cloud, cfg.approach_points), cfg)
        if not len(edges.ball):
            return Plan([], {"no edge on the target meets the grasp geometry": 1}, timings.seconds)
        with timings.stage("network"):
            scores = edge_scores(self.net, edge_balls(cloud, edges))
        grasps: list[Grasp] = []
        rejections: dict[str, int] = {}
        with timings.stage("collision"):
            T, widths = edge_poses(cloud, edges, obs.hand, cfg)
            for i in np.argsort(-scores, kind="stable"):
                why = hand_collision(T[i], obs.scene_cloud, obs.workspace.table_z, obs.hand)
                if why is None and not obs.workspace.contains(T[i][None, :3, 3], margin=0.0)[0]:
                    why = "outside the workspace"
                if why:
                    rejections[why] = rejections.get(why, 0) + 1
                    continue
                grasps.append(Grasp(T[i], float(widths[i]), float(scores[i]), {"planner": self.model}))
                if len(grasps) >= cfg.max_grasps:
                    break
        return Plan(grasps, rejections, timings.seconds, queries=len(scores))


class VnEdgePlanner(EdgePlanner):
    model = "vn-edge-grasp"


def edge_scores(net, balls) -> np.ndarray:
    """The network's success probabilities for the edges of `balls`."""
    import torch

    with torch.inference_mode():
        return torch.sigmoid(net(balls)).numpy().astype(float)
