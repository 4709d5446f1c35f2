"""The paper's offline target-driven evaluation on scenes of the 18 test objects, and
the completion metrics.

Test cases are generated, seeded: packed scenes of 5-8 test objects, every object with at least 80 visible
pixels and an exact OL below 0.9 a target. Each planner sees the noisy side view and the true visible target
mask, plans, and its top grasp is executed with the free-floating hand, fingers fully open, contacts on the
way in allowed; on-target means both fingers on the target after the lift with the fingers not closed. No
grasp is a failure. GSR per 0.1 OL bin and per level, with 95% Wilson intervals.
"""

from __future__ import annotations

import copy
import logging
import time
from dataclasses import dataclass, field

import numpy as np

from targo.core.cell import Workspace
from targo.core.cluster import ray_map
from targo.core.errors import StorageError
from targo.core.geometry import invert
from targo.core.levels import BINS, bin_of, level_of
from targo.drivers.base import FrameTruth, RGBDFrame
from targo.drivers.sim.hand import FloatingHand, execute_grasp
from targo.drivers.sim.objects import catalog, training_objects
from targo.drivers.sim.truth import sim_occlusion_levels
from targo.drivers.sim.world import SimConfig, SimWorld
from targo.models.perception.clouds import observe
from targo.models.planning.grasp import HAND
from targo.models.planning.interface import Planner
from targo.models.planning.registry import make_planner, planner_class
from targo.protocols.report import wilson_interval

log = logging.getLogger(__name__)


@dataclass
class Case:
    scene: int
    target: str
    occlusion: float


@dataclass
class PlannerResult:
    name: str
    outcomes: list = field(default_factory=list)  # (occlusion, success)
    plan_s: list = field(default_factory=list)
    completion: list = field(default_factory=list)  # per-case completion metrics (TARGO-Net, GIGA)

    def table(self) -> dict:
        def rate(sel):
            n, k = len(sel), sum(sel)
            lo, hi = wilson_interval(k, n) if n else (None, None)
            return {
                "trials": n,
                "successes": k,
                "gsr": round(k / n, 4) if n else None,
                "ci95": [round(lo, 4), round(hi, 4)] if n else None,
            }

        out: dict = {"levels": {}, "bins": {}}
        for lvl in ("easy", "medium", "hard"):
            out["levels"][lvl] = rate([s for o, s in self.outcomes if level_of(o) == lvl])
        for lo, hi in BINS:
            b = f"[{lo:.1f}, {hi:.1f})"
            out["bins"][b] = rate([s for o, s in self.outcomes if bin_of(o) == b])
        out["all"] = rate([s for _, s in self.outcomes])
        out["plan_s_median"] = round(float(np.median(self.plan_s)), 4) if self.plan_s else None
        if self.completion:
            keys = max(self.completion, key=len)
            out["completion"] = {}
            for k in keys:
                v = [c[k] for c in self.completion if k in c and np.isfinite(c[k])]
                out["completion"][k] = round(float(np.mean(v)), 4) if v else None
            out["completion"]["cases"] = len(self.completion)
        return out


def completion_metrics(
    pred_task: np.ndarray,
    truth_task: np.ndarray,
    size: float,
    rng: np.random.Generator,
    n: int = 2048,
    iou_points: int = 100_000,
) -> dict:
    """CD-L1 x 1000 in metres and in normalised units (PoinTr's, Euclidean), 2048 points each side; IoU by
    Monte-Carlo over the truth's box padded by 0.02 normalised, inside = within the convex hull; and the
    sampling floor (two independent 2048-point draws of the truth)."""
    from scipy.spatial import Delaunay, cKDTree

    def cd(a, b):
        return 0.5 * (cKDTree(b).query(a)[0].mean() + cKDTree(a).query(b)[0].mean())

    def draw(p, k):
        return p[rng.choice(len(p), size=k, replace=len(p) < k)]

    pred, truth = draw(pred_task, n), draw(truth_task, n)
    floor = cd(draw(truth_task, n), draw(truth_task, n))
    lo, hi = truth_task.min(axis=0) - 0.02 * size, truth_task.max(axis=0) + 0.02 * size
    x = rng.uniform(lo, hi, (iou_points, 3))
    a = Delaunay(truth_task).find_simplex(x) >= 0
    try:
        b = Delaunay(pred_task).find_simplex(x) >= 0
    except Exception:  # a degenerate prediction (flat or too few points) has no volume
        b = np.zeros(len(x), bool)
    union = (a | b).sum()
    return {
        "cd_l1_x1000_m": 1000 * cd(pred, truth),
        "cd_l1_x1000_normalised": 1000 * cd(pred, truth) / size,
        "iou": float((a & b).sum() / union) if union else 0.0,
        "floor_cd_l1_x1000_m": 1000 * floor,
    }


def occupancy_target_points(logits: np.ndarray, truth_task: np.ndarray, size: float) -> np.ndarray | None:
    """GIGA's completed target for the completion table: the occupied voxels (logit > 0),
    split into 6-connected components, the one holding the most ground-truth target points kept (the nearest
    to them when none does), its boundary voxels as the surface (voxel i at i * voxel). None when nothing is
    occupied."""
    from scipy import ndimage

    R = logits.shape[0]
    voxel = size / R
    labels, n = ndimage.label(logits > 0)
    if n == 0:
        return None
    idx = np.clip(np.round(truth_task / voxel).astype(int), 0, R - 1)
    hits = np.bincount(labels[idx[:, 0], idx[:, 1], idx[:, 2]], minlength=n + 1)[1:]
    if hits.max() > 0:
        keep = int(np.argmax(hits)) + 1
    else:
        dist = ndimage.distance_transform_edt(labels == 0, return_indices=True)[1]
        near = labels[tuple(dist[:, idx[:, 0], idx[:, 1], idx[:, 2]])]
        keep = int(np.bincount(near).argmax())
    comp = labels == keep
    surface = comp & ~ndimage.binary_erosion(comp)
    return np.argwhere(surface).astype(float) * voxel


@dataclass
class SceneResult:
    """One scene's cases and, per planner, its outcomes, plan times and completion metrics (case order)."""

    cases: list[Case] = field(default_factory=list)
    outcomes: dict[str, list] = field(default_factory=dict)
    plan_s: dict[str, list] = field(default_factory=dict)
    completion: dict[str, list] = field(default_factory=dict)


def benchmark_scene(
    planners: dict[str, Planner], k: int, seed: int, objects: str = "test", workspace_size: float = 0.3
) -> SceneResult:
    """Scene `k` of the run seeded `seed`, in a world of its own: every planner on every target. A function
    of (k, seed, planners, workspace size) alone, so scenes can run in any order, in any process. The
    workspace is the sim's, resized about its centre (the camera's view scales with it)."""

    catalog_ = catalog(None)
    names = sorted(catalog_)
    world = SimWorld(SimConfig(seed=seed, workspace=Workspace().resized(workspace_size)))
    out = SceneResult(
        outcomes={n: [] for n in planners}, plan_s={n: [] for n in planners}, completion={n: [] for n in planners}
    )
    rng = np.random.default_rng([seed, k])
    world.reset(seed=[seed, k, 1])
    count = int(rng.integers(5, 9))
    chosen = (
        training_objects(rng, count)
        if objects == "train"
        else [catalog_[n] for n in rng.choice(names, size=count, replace=False)]
    )
    uids = world.place_packed(chosen, rng)
    levels = sim_occlusion_levels(world, uids, min_visible=80)
    rgb, depth_clean, seg = world.render()
    depth = world.noisy_depth(depth_clean)
    frame = RGBDFrame(rgb, depth, world.intrinsics, time.time(), truth=FrameTruth(seg, depth_clean))
    T_task_cam = invert(world.workspace.T_base_task) @ world.T_base_cam
    hand = FloatingHand(world, HAND)
    state = world.save_state()
    for uid, ol in sorted(levels.items()):
        if ol >= 0.9:
            continue
        out.cases.append(Case(k, world.bodies[uid].spec.name, ol))
        obs = observe(frame, T_task_cam, world.workspace, seg == uid, isolated=True)  # as a trial perceives
        truth = None
        for name, planner in planners.items():
            world.restore_state(state)
            t = time.perf_counter()
            plan = planner.plan(obs)
            grasps = plan.grasps
            out.plan_s[name].append(time.perf_counter() - t)
            ok = False
            if grasps:
                T_world = world.workspace.T_base_task @ grasps[0].T_task_grasp
                ok = execute_grasp(world, hand, T_world, uid, allow_contact=True)[0]
            out.outcomes[name].append((ol, bool(ok)))
            completed = plan.completed
            occupancy = planner.occupancy_volume()
            if completed is None and occupancy is None:
                continue
            if truth is None:
                world.restore_state(state)
                lo, hi = world.aabb(uid)
                with world.alone(uid):  # rays must not stop on a neighbour
                    pts, _ = world.surface_samples(uid, (lo + hi) / 2, float(np.linalg.norm(hi - lo) / 2), rng, n=8000)
                truth = (invert(world.workspace.T_base_task) @ np.c_[pts, np.ones(len(pts))].T).T[:, :3]
            # a learned planner's grid is its own cube around the target: the metrics in its units
            size = plan.grid_size or world.workspace.size
            if completed is None:
                offset = plan.T_task_grid[:3, 3] if plan.T_task_grid is not None else np.zeros(3)
                assert occupancy is not None  # one of the two is given (checked above)
                completed = occupancy_target_points(occupancy, truth - offset, size)
                completed = None if completed is None else completed + offset
            if completed is None:  # nothing occupied at all: no surface, no volume
                out.completion[name].append({"iou": 0.0})
                continue
            out.completion[name].append(completion_metrics(completed, truth, size, rng))
        world.restore_state(state)
    world.remove_state(state)
    world.close()
    return out


def summarise(names: list[str], scenes: list[SceneResult], seed: int, workspace_size: float = 0.3) -> dict:
    """The benchmark's result from its scenes' (in scene order): {planner: table} and the occlusion
    histogram."""
    results = {name: PlannerResult(name) for name in names}
    cases: list[Case] = []
    for sr in scenes:
        cases += sr.cases
        for name in names:
            results[name].outcomes += sr.outcomes[name]
            results[name].plan_s += sr.plan_s[name]
            results[name].completion += sr.completion[name]
    hist: dict[str, int] = {}
    for c in cases:
        b = bin_of(c.occlusion) or "outside the bins"
        hist[b] = hist.get(b, 0) + 1
    return {
        "scenes": len(scenes),
        "seed": seed,
        "workspace_size": workspace_size,
        "cases": len(cases),
        "occlusion_histogram": dict(sorted(hist.items())),
        "planners": {name: r.table() for name, r in results.items()},
    }


def run_benchmark(
    planners: dict[str, Planner],
    scenes: int,
    seed: int = 0,
    progress=None,
    objects: str = "test",
    workspace_size: float = 0.3,
) -> dict:
    """Every planner on every case; returns {planner: table} plus the cases' occlusion histogram.
    `objects="train"` packs random training objects instead of the test set (the training's validation)."""

    done = []
    for k in range(scenes):
        done.append(benchmark_scene(planners, k, seed, objects, workspace_size))
        log.info("benchmark scene %d/%d: %d targets so far", k + 1, scenes, sum(len(s.cases) for s in done))
        if progress:
            progress(k + 1, scenes)
    return summarise(list(planners), done, seed, workspace_size)


@dataclass(frozen=True)
class PlannerSpec:
    """How a worker builds a planner: its name, the checkpoint file (None: none, or the default) and whether
    it is an official state dict. The file must be where every node can read it."""

    name: str
    checkpoint: str | None = None
    official: bool = False


_PLANNERS: dict[tuple, dict[str, Planner]] = {}  # per worker process: planners built once, reused by its tasks


def _scene_task(args) -> SceneResult:
    specs, k, seed, objects, threads, workspace_size = args
    import torch

    torch.set_num_threads(threads)
    if specs not in _PLANNERS:
        _PLANNERS[specs] = {s.name: make_planner(s.name, s.checkpoint, official=s.official) for s in specs}
    return benchmark_scene(_PLANNERS[specs], k, seed, objects, workspace_size)


def run_benchmark_ray(
    specs: list[PlannerSpec],
    scenes: int,
    address: str,
    seed: int = 0,
    workers: int | None = None,
    threads: int = 1,
    progress=None,
    objects: str = "test",
    workspace_size: float = 0.3,
) -> dict:
    """`run_benchmark` with one Ray task per scene (`targo.core.cluster.ray_map`); the same result but for
    the plan times, which are each worker's own."""
    jobs = [(tuple(specs), k, seed, objects, threads, workspace_size) for k in range(scenes)]
    done = ray_map(
        _scene_task,
        jobs,
        address,
        num_cpus=workers,
        name="targo-benchmark-scene",
        progress=(lambda k: progress(k, scenes)) if progress else None,
        describe=lambda job: f"scene {job[1]}",
    )
    return summarise([s.name for s in specs], done, seed, workspace_size)


VALIDATION_SEED = 777  # scenes of training objects; the datagen runs documented in the README use other seeds


def planner_validation(model: str, scenes: int = 4, seed: int = VALIDATION_SEED):
    """The training's planner in the loop: `evaluate(net) -> {"val_gsr", "val_cases"}`, the offline GSR of a
    copy of `net` (CPU, eval mode) planning as at run time on `scenes` fixed packed scenes of training
    objects."""

    name = {"giga-aff": "giga"}.get(model, model)
    cls, _ = planner_class(name)

    def evaluate(net) -> dict:
        planner = cls(copy.deepcopy(net).cpu().eval(), {"model": model})
        table = run_benchmark({name: planner}, scenes, seed, objects="train")["planners"][name]
        return {"val_gsr": table["all"]["gsr"], "val_cases": table["all"]["trials"]}

    return evaluate


def plot(result: dict, path) -> None:
    """GSR against the OL bin, one line per planner with its 95% Wilson interval as a bar at each bin, each
    bin's number of cases under the axis; a line joins only neighbouring bins that both have cases. Drawn with
    OpenCV (PNG)."""
    import cv2

    W, H, m = 900, 580, 70
    img = np.full((H, W, 3), 255, np.uint8)
    x0, y0, x1, y1 = m, H - m - 20, W - 220, m
    cv2.rectangle(img, (x0, y1), (x1, y0), (0, 0, 0), 1)
    bins = [f"[{lo:.1f}, {hi:.1f})" for lo, hi in BINS]
    counts = result.get("occlusion_histogram", {})

    def bx(i):
        return int(x0 + (i + 0.5) * (x1 - x0) / len(bins))

    def gy(g):
        return int(y0 - g * (y0 - y1))

    for i, b in enumerate(bins):
        cv2.putText(img, f"{BINS[i][0]:.1f}", (bx(i) - 12, y0 + 20), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1)
        cv2.putText(img, f"n={counts.get(b, 0)}", (bx(i) - 18, y0 + 40), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (90, 90, 90), 1)
    for v in range(0, 101, 20):
        cv2.line(img, (x0, gy(v / 100)), (x1, gy(v / 100)), (225, 225, 225), 1)
        cv2.putText(img, f"{v}%", (x0 - 45, gy(v / 100) + 5), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1)
    cv2.putText(
        img, "occlusion level (bin start); n = cases", (x0 + 120, H - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1
    )
    cv2.putText(img, "grasp success rate (95% Wilson interval)", (10, 35), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1)
    colours = [(40, 40, 220), (40, 160, 40), (220, 120, 30), (140, 60, 160), (30, 160, 200)]
    names = list(result["planners"])
    for j, name in enumerate(names):
        table = result["planners"][name]
        c = colours[j % len(colours)]
        dx = int((j - (len(names) - 1) / 2) * 6)  # intervals side by side, not on top of each other
        pts = {}
        for i, b in enumerate(bins):
            r = table["bins"][b]
            if r["gsr"] is None:
                continue
            pts[i] = (bx(i) + dx, gy(r["gsr"]))
            lo, hi = r["ci95"]
            cv2.line(img, (bx(i) + dx, gy(lo)), (bx(i) + dx, gy(hi)), c, 1, cv2.LINE_AA)
        for i, p in pts.items():
            if i + 1 in pts:  # no line across an empty bin
                cv2.line(img, p, pts[i + 1], c, 2, cv2.LINE_AA)
            cv2.circle(img, p, 4, c, -1, cv2.LINE_AA)
        cv2.line(img, (x1 + 20, y1 + 20 + 25 * j), (x1 + 50, y1 + 20 + 25 * j), c, 2)
        cv2.putText(img, name, (x1 + 58, y1 + 25 + 25 * j), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1)
    if not cv2.imwrite(str(path), img):
        raise StorageError(f"cannot write {path}")
