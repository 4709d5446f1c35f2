"""GIGA and VGN as planners: the trial's Observation in, ranked task-frame grasps out (the same interface as
the antipodal planner). Both read the side view's scene TSDF (table included) and keep grasps near the
observed target voxels, as TARGO evaluates them (model_spec.md §3)."""

from __future__ import annotations

import time

import numpy as np

from targo.models.grasp_sampling import SamplingConfig, observed_target_shell, query_mask, select_grasps


def _grids(obs, resolution: int = 40) -> tuple[np.ndarray, np.ndarray]:
    from targo.geometry import invert
    from targo.models.tsdf import tsdf_grid

    T_cam_task = invert(obs.T_task_cam)
    f, ws = obs.frame, obs.workspace
    scene = tsdf_grid(f.depth, f.intrinsics, T_cam_task, ws.size, resolution)
    target = tsdf_grid(f.depth, f.intrinsics, T_cam_task, ws.size, resolution, obs.target_mask)
    return scene, target


def giga_volumes(net, tsdf: np.ndarray, mask: np.ndarray | None = None, fast: bool = True):
    """Quality, rotation (x, y, z, w) and width (/ workspace size) volumes of GIGA on one TSDF grid.

    fast: each plane is projected through the decoders' feature layers once and only the voxels in `mask`
    are queried (both exact; tested against the plain path). Otherwise every voxel is queried and the planes
    are sampled once for all three decoders.
    """
    import torch
    import torch.nn.functional as F

    from targo.models.convonet import query_grid, sample_planes

    R = tsdf.shape[0]
    pts = query_grid(R)
    sel = np.ones(R ** 3, bool) if (mask is None or not fast) else np.asarray(mask, bool).ravel()
    p = pts[torch.from_numpy(sel)][None]
    qual = np.zeros(R ** 3, np.float32)
    rot = np.tile(np.array([0, 0, 0, 1], np.float32), (R ** 3, 1))
    width = np.zeros(R ** 3, np.float32)
    with torch.inference_mode():
        planes = net.encoder(torch.from_numpy(np.asarray(tsdf, np.float32))[None])
        heads = net.grasp_heads()
        if p.shape[1]:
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


class _Learned:
    model = ""

    def __init__(self, net, meta: dict, sampling: SamplingConfig = SamplingConfig()):
        self.net, self.meta, self.sampling = net, meta, sampling
        self.timings: dict[str, float] = {}
        self.rejections: dict[str, int] = {}

    def plan(self, obs):
        t = time.perf_counter()
        scene, target = _grids(obs)
        self.timings = {"tsdf": time.perf_counter() - t}
        valid = observed_target_shell(target, self.sampling.dilation)
        if not valid.any():
            self.rejections = {"target not in the TSDF": 1}
            return []
        t = time.perf_counter()
        qual, rot, width = self.volumes(scene, valid)
        self.timings["network"] = time.perf_counter() - t
        t = time.perf_counter()
        grasps = select_grasps(qual, rot, width, obs.workspace.size, valid, self.sampling)
        self.timings["sampling"] = time.perf_counter() - t
        for g in grasps:
            g.info["planner"] = self.model
        self.rejections = {} if grasps else {"no voxel with quality near the target": 1}
        return grasps


class GigaPlanner(_Learned):
    model = "giga"

    def volumes(self, scene, valid):
        return giga_volumes(self.net, scene, query_mask(valid, self.sampling))


class VgnPlanner(_Learned):
    model = "vgn"

    def volumes(self, scene, valid):
        import torch

        with torch.inference_mode():
            q, r, w = self.net(torch.from_numpy(np.asarray(scene, np.float32))[None])
        R = scene.shape[0]
        # VGN's width is in voxels: in units of the workspace size it is w / R
        return q[0].numpy(), r[0].permute(1, 2, 3, 0).numpy(), w[0].numpy() / R
