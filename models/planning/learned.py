"""GIGA and VGN as planners: the trial's Observation in, ranked task-frame grasps out (the same interface as
the antipodal planner). Both read the side view's scene TSDF (table included) and keep grasps near the
observed target voxels, as TARGO evaluates them."""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from targo.core.geometry import invert
from targo.core.timing import Timings
from targo.models.networks.convonet import query_grid, sample_planes
from targo.models.perception.tsdf import CROP_MARGIN, denormalize, normalize, resample, tsdf_grid
from targo.models.planning.grasp import hand_collision
from targo.models.planning.grasp_sampling import (
    SamplingConfig,
    hull_tsdf,
    observed_target_shell,
    query_mask,
    select_grasps,
    target_shell,
    voxel_steps,
    why_no_grasp,
)
from targo.models.planning.grid import PlanningGrid, TargetTooLarge, grasps_to_task, grid_observation, place_grid
from targo.models.planning.interface import Plan, Planner

log = logging.getLogger(__name__)


def collision_free(grasps: list, obs, rejections: dict, limit: int = 50, spacing: int = 4) -> list:
    """From grasps ranked best first (every voxel of the shell, not only the local maxima), the best ones
    whose open hand and approach stroke clear the observed scene cloud and the table (the antipodal
    planner's check), at least `spacing` voxels apart (the NMS, after the check, so a refused peak gives way
    to its best free neighbour); at most `limit`. Each refusal is counted in `rejections` by its reason."""
    kept: list = []
    taken: list[np.ndarray] = []
    for g in grasps:
        v = np.array(g.info["voxel"])
        if any(np.abs(v - t).max() < spacing for t in taken):
            continue
        why = hand_collision(g.T_task_grasp, obs.scene_cloud, obs.workspace.table_z, obs.hand)
        if why is None and not obs.workspace.contains(g.T_task_grasp[:3, 3][None], margin=0.0)[0]:
            why = "outside the workspace"
        if why:
            rejections[why] = rejections.get(why, 0) + 1
            continue
        kept.append(g)
        taken.append(v)
        if len(kept) >= limit:
            break
    return kept


def _ranked(cfg: SamplingConfig, hand, candidates: int = 400) -> SamplingConfig:
    """`cfg` with every voxel a candidate (no NMS yet: `collision_free` spaces them after the check), the best
    `candidates` of them, widths gated to what `hand` opens to less 1 cm of clearance (the Panda's 0.08 m:
    the 0.07 m of TARGO's gate)."""
    lo, hi = cfg.width_range
    return replace(cfg, nms_size=1, max_grasps=candidates, width_range=(lo, min(hi, hand.max_opening - 0.0101)))


def _grids(obs, resolution: int = 40) -> tuple[np.ndarray, np.ndarray]:
    T_cam_task = invert(obs.T_task_cam)
    f, ws = obs.frame, obs.workspace
    scene = tsdf_grid(f.depth, f.intrinsics, T_cam_task, ws.size, resolution)
    target = tsdf_grid(f.depth, f.intrinsics, T_cam_task, ws.size, resolution, obs.target_mask)
    return scene, target


def decode_volumes(heads, planes: dict, mask: np.ndarray | None, resolution: int = 40, fast: bool = True):
    """Quality, rotation (x, y, z, w) and width volumes from the three grasp decoders on feature planes.

    fast: each plane is projected through the decoders' feature layers once and only the voxels in `mask`
    are queried (both exact; tested against the plain path). Otherwise every voxel is queried and the planes
    are sampled once for all three decoders. Voxels not queried keep quality 0.
    """
    import torch
    import torch.nn.functional as F

    R = resolution
    sel = np.ones(R**3, bool) if (mask is None or not fast) else np.asarray(mask, bool).ravel()
    p = query_grid(R)[torch.from_numpy(sel)][None]
    qual = np.zeros(R**3, np.float32)
    rot = np.tile(np.array([0, 0, 0, 1], np.float32), (R**3, 1))
    width = np.zeros(R**3, np.float32)
    if p.shape[1]:
        with torch.inference_mode():
            if fast:
                q, r, w = (d.forward_projected(p, d.project_planes(planes)) for d in heads)
            else:
                c = sample_planes(p, planes)
                q, r, w = (d(p, planes, features=c) for d in heads)
        qual[sel] = torch.sigmoid(q)[0].numpy()
        rot[sel] = F.normalize(r, dim=2)[0].numpy()
        width[sel] = w[0].numpy()
    shape = (R, R, R)
    return qual.reshape(shape), rot.reshape(shape + (4,)), width.reshape(shape)


def giga_planes(net, tsdf: np.ndarray) -> dict:
    """GIGA's feature planes of one TSDF grid."""
    import torch

    with torch.inference_mode():
        return net.encoder(torch.from_numpy(np.asarray(tsdf, np.float32))[None])


def giga_volumes(net, tsdf: np.ndarray, mask: np.ndarray | None = None, fast: bool = True):
    """GIGA's volumes on one TSDF grid (see `decode_volumes` for `fast`)."""
    return decode_volumes(net.grasp_heads(), giga_planes(net, tsdf), mask, tsdf.shape[0], fast)


def table_points(size: float, table_z: float, resolution: int) -> np.ndarray:
    """One point per voxel column on the table top (task frame): TARGO-Net's table tokens."""
    g = (np.arange(resolution) + 0.5) * size / resolution
    xx, yy = np.meshgrid(g, g, indexing="ij")
    return np.stack([xx.ravel(), yy.ravel(), np.full(xx.size, table_z)], axis=1)


def complete_target(completion, partial: np.ndarray, size: float, table_z: float, n: int = 2048) -> np.ndarray:
    """TARGO-Net's completed target (task frame, `n` points) from its partial cloud: the completion's fine
    output, cropped to the workspace off its x/y borders and above the table (the partial cloud itself when
    fewer than 4 points are left). The planner and the training's completed-target inputs both use it."""
    import torch

    x = torch.from_numpy(normalize(resample(partial, completion.cfg.n_input), size)).float()[None]
    device = next(completion.parameters()).device
    with torch.inference_mode():
        fine = completion(x.to(device))[1][0].cpu().numpy()
    completed = denormalize(fine, size)
    m = CROP_MARGIN
    lo, hi = np.array([m, m, table_z + 0.005]), np.array([size - m, size - m, size])
    completed = completed[np.all((completed >= lo) & (completed <= hi), axis=1)]
    if len(completed) < 4:
        completed = partial
    return resample(completed, n)


def occupancy_logits(decoder, planes: dict, resolution: int = 40) -> np.ndarray:
    """GIGA's scene completion: the occupancy decoder's logits at every voxel query point (i * voxel)."""
    import torch

    with torch.inference_mode():
        logits = decoder(query_grid(resolution)[None], planes)
    return logits[0].numpy().reshape((resolution,) * 3)


class NetworkPlanner(Planner):
    """A planner that runs a trained network: the weights' provenance and the hand they were trained for."""

    def __init__(self, net, meta: dict):
        self.net, self.meta = net, meta

    def provenance(self) -> dict:
        """The weights behind the grasps: {"path", "weights_sha256", "file_sha256"} (the path `make_planner`
        loaded them from; an official folder of state dicts has no one file to hash)."""
        return {
            "path": str(self.meta.get("path", "")),
            "weights_sha256": str(self.meta.get("weights_sha256", "")),
            "file_sha256": str(self.meta.get("file_sha256", "")),
        }

    def trained_hand(self) -> str | None:
        """The hand of the data the weights were trained on: the newest training record's `gripper`, else the
        Panda hand (every file from before the key, and the authors' GIGA, VGN and EdgeGraspNet weights)."""
        records = self.meta.get("training") or {}
        hands = [r.get("gripper") for r in records.values() if isinstance(r, dict) and r.get("gripper")]
        return str(hands[-1]) if hands else "panda"


@dataclass
class _Run:
    """What one plan gathers as its stages run: returned in its Plan, never kept on the planner."""

    timings: Timings = field(default_factory=Timings)
    rejections: dict[str, int] = field(default_factory=dict)
    completed: np.ndarray | None = None
    queries: int = 0
    occupancy: Callable[[], np.ndarray] | None = None


class _Learned(NetworkPlanner):
    """A network planner: `plan` places the network's grid around the target (`planning_grid`) and runs
    `_grasps` on the Observation seen from that grid, which fills the plan's `_Run` stage by stage."""

    model = ""

    def __init__(self, net, meta: dict, sampling: SamplingConfig = SamplingConfig()):
        super().__init__(net, meta)
        self.sampling = sampling
        self.name = self.model
        self.grid = PlanningGrid.from_meta(meta)

    def plan(self, obs) -> Plan:
        run = _Run()
        try:
            T_task_grid = place_grid(obs.target_cloud, obs.workspace, self.grid)
        except TargetTooLarge as e:
            log.warning("%s: no grasp", e)
            return Plan([], {str(e): 1})
        grasps = grasps_to_task(self._grasps(grid_observation(obs, T_task_grid, self.grid), run), T_task_grid)
        inside = [obs.workspace.contains(g.T_task_grasp[:3, 3][None])[0] for g in grasps]
        if not all(inside):  # only where the cell is smaller than the grid
            outside = len(grasps) - sum(inside)
            run.rejections["outside the workspace"] = run.rejections.get("outside the workspace", 0) + outside
            grasps = [g for g, ok in zip(grasps, inside) if ok]
        completed = None if run.completed is None else run.completed + T_task_grid[:3, 3]
        timings = run.timings.seconds
        return Plan(grasps, run.rejections, timings, completed, T_task_grid, self.grid.size, run.queries, run.occupancy)

    def volumes(self, scene: np.ndarray, valid: np.ndarray, workspace, run: _Run):
        """(quality, rotation, width) volumes of the scene TSDF around the `valid` voxels."""
        raise NotImplementedError

    def _grasps(self, obs, run: _Run) -> list:
        stage = run.timings.stage
        with stage("tsdf"):
            scene, target = _grids(obs, self.grid.resolution)
        voxel = obs.workspace.size / target.shape[0]
        valid = observed_target_shell(target, voxel_steps(self.sampling.dilation, voxel))
        if not valid.any():
            run.rejections["target not in the TSDF"] = 1
            return []
        with stage("network"):
            qual, rot, width = self.volumes(scene, valid, obs.workspace, run)
        with stage("sampling"):
            grasps = select_grasps(qual, rot, width, obs.workspace, valid, _ranked(self.sampling, obs.hand))
        why = why_no_grasp(width, valid, self.sampling, obs.workspace, "no voxel with quality near the target")
        return self._checked(grasps, obs, why, run)

    def _checked(self, grasps: list, obs, none_why: str, run: _Run) -> list:
        """Label, collision-check (timed as `collision`) and record why grasps were refused."""
        with run.timings.stage("collision"):
            if not grasps:
                run.rejections[none_why] = 1
            grasps = collision_free(grasps, obs, run.rejections, self.sampling.max_grasps, self.sampling.nms_size)
        for g in grasps:
            g.info["planner"] = self.name
        return grasps


class GigaPlanner(_Learned):
    """GIGA or GIGA-Aff; with GIGA's occupancy decoder, the plan's `occupancy` completes the planned scene."""

    model = "giga"

    def volumes(self, scene, valid, workspace, run: _Run):
        mask = query_mask(valid, self.sampling, workspace, scene.shape[0])
        run.queries = int(mask.sum())
        planes = giga_planes(self.net, scene)
        decoder = self.net.decoder_tsdf
        if decoder is not None:  # GIGA (not GIGA-Aff): the scene's occupancy, decoded if a caller asks
            run.occupancy = functools.partial(occupancy_logits, decoder, planes, next(iter(planes.values())).shape[-1])
        return decode_volumes(self.net.grasp_heads(), planes, mask, scene.shape[0])


class GigaHrPlanner(GigaPlanner):
    """GIGA-HR: GIGA on a 60^3 scene TSDF (its checkpoint's grid), grasps decoded at every 60^3 voxel."""

    model = "giga-hr"


class VgnPlanner(_Learned):
    model = "vgn"

    def volumes(self, scene, valid, workspace, run: _Run):
        import torch

        with torch.inference_mode():
            q, r, w = self.net(torch.from_numpy(np.asarray(scene, np.float32))[None])
        R = scene.shape[0]
        run.queries = int(R**3)
        # VGN's width is in voxels: in units of the workspace size it is w / R
        return q[0].numpy(), r[0].permute(1, 2, 3, 0).numpy(), w[0].numpy() / R


# TARGO-Net's near-surface shell: 1.5 cm (hull TSDF truncation) + a 7.5 mm dilation beyond the completed
# hull. Wider (3 cm + 1.5 cm) put every argmax at the shell's outer edge, out of the fingers' reach of the
# target's top (on the offline benchmark's first 10 scenes: 2/42 -> 18/42 with the same weights).
TARGO_SAMPLING = SamplingConfig(dilation=0.0075, hull_trunc=0.015)


class TargoNetPlanner(_Learned):
    """Complete the target from its partial cloud, then run the grasp network on the scene and the target
    and keep grasps in the completed target's near-surface shell; the plan carries the completed target
    (task frame) for the recording."""

    model = "targo-net"

    def __init__(self, net, meta: dict, sampling: SamplingConfig = TARGO_SAMPLING):
        super().__init__(net, meta, sampling)

    def inputs(self, obs):
        """(scene points, target points, completed target) in the task frame, metres."""

        ws, cfg = obs.workspace, self.net.grasp.cfg
        pts = obs.points_task
        partial = pts[obs.target_mask & np.isfinite(pts).all(axis=-1)]
        occluders = pts[obs.object_mask & ~obs.target_mask]
        if self.net.completion is None:  # w/o SC: the observed target stands in for the completed one
            completed = resample(partial, 2048) if len(partial) else partial.reshape(0, 3)
        else:
            completed = complete_target(self.net.completion, partial, ws.size, ws.table_z)
        scene = [occluders, completed]
        if cfg.table_tokens:
            scene.append(table_points(ws.size, ws.table_z, cfg.resolution))
        target = completed if cfg.target_stream == "completed" else resample(partial, 2048)
        return np.concatenate(scene), target, completed

    def _grasps(self, obs, run: _Run) -> list:
        import torch

        ws, stage = obs.workspace, run.timings.stage
        with stage("completion"):
            scene, target, completed = self.inputs(obs)
        run.completed = completed if self.net.completion is not None else None  # w/o SC completes nothing
        R = self.net.grasp.cfg.resolution
        voxel = ws.size / R
        with stage("target_tsdf"):
            valid = target_shell(
                hull_tsdf(completed, ws.size, R, voxel_steps(self.sampling.hull_trunc, voxel)),
                self.sampling.target_out_th,
                voxel_steps(self.sampling.dilation, voxel),
            )
            mask = query_mask(valid, self.sampling, ws, R)
        run.queries = int(mask.sum())
        with stage("encoder"):
            s = torch.from_numpy(normalize(scene, ws.size)).float()[None]
            tg = torch.from_numpy(normalize(target, ws.size)).float()[None]
            with torch.inference_mode():
                planes = self.net.grasp.encode(
                    s, torch.ones(s.shape[:2], dtype=torch.bool), tg, torch.ones(tg.shape[:2], dtype=torch.bool)
                )
        with stage("decoders"):
            qual, rot, width = decode_volumes(self.net.grasp.grasp_heads(), planes, mask, R)
        with stage("sampling"):
            grasps = select_grasps(qual, rot, width, ws, valid, _ranked(self.sampling, obs.hand))
        why = why_no_grasp(width, valid, self.sampling, ws, "no voxel with quality in the target's shell")
        return self._checked(grasps, obs, why, run)


class TargoNetNoScPlanner(TargoNetPlanner):
    """TARGO-Net without shape completion (the paper's w/o SC ablation, a `lite-no-sc` file) under its own
    name, so a benchmark runs it beside TARGO-Net and the recording says which ran."""

    def __init__(self, net, meta: dict, sampling: SamplingConfig = TARGO_SAMPLING):
        super().__init__(net, meta, sampling)
        self.name = "targo-net-no-sc"
