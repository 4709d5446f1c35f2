"""The paper's offline target-driven evaluation on scenes of the 18 test objects, and
the completion metrics.

Test cases are generated, seeded: packed scenes of 5-8 test objects, every object with at least 80 visible
pixels and an exact OL below 0.9 a target. Each planner sees the noisy side view and the true visible target
mask, plans, and its top grasp is executed with the free-floating hand, fingers fully open, contacts on the
way in allowed; on-target means both fingers on the target after the lift with the fingers not closed. No
grasp is a failure. GSR per 0.1 OL bin and per level, with 95% Wilson intervals.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from targo.core.cluster import ray_map
from targo.core.errors import PlannerError, StorageError
from targo.core.geometry import invert
from targo.core.gripper import GripperGeometry
from targo.core.levels import BINS, bin_of, level_of
from targo.core.workspace import Workspace
from targo.drivers.base import FrameTruth, RGBDFrame
from targo.drivers.sim.hand import FloatingHand, execute_grasp
from targo.drivers.sim.objects import catalog, training_objects
from targo.drivers.sim.truth import sim_occlusion_levels
from targo.drivers.sim.world import SimConfig, SimWorld
from targo.models.perception.clouds import observe
from targo.models.planning.interface import Planner
from targo.models.planning.registry import make_planner
from targo.models.planning.validation import checked_plan
from targo.protocols.benchmark_sets import BenchmarkSet, SetCase, draw_set
from targo.protocols.statistics import Comparisons, PairedComparison, paired_comparison, wilson_interval

DEPTH_NOISE = 0.002  # the camera's Gaussian sigma, m: TARGO's
log = logging.getLogger(__name__)


@dataclass
class Case:
    scene: int
    target: str
    occlusion: float
    uid: int = -1


@dataclass
class PlannerResult:
    name: str
    outcomes: list = field(default_factory=list)  # (occlusion, success)
    plan_s: list = field(default_factory=list)
    completion: list = field(default_factory=list)  # per-case completion metrics (TARGO-Net, GIGA)
    errors: list = field(default_factory=list)  # the PlannerError lines of the cases where the planner failed

    def table(self) -> dict:
        def rate(sel):
            n, k = len(sel), sum(sel)
            if not n:
                return {"trials": 0, "successes": 0, "gsr": None, "ci95": None}
            lo, hi = wilson_interval(k, n)
            return {"trials": n, "successes": k, "gsr": round(k / n, 4), "ci95": [round(lo, 4), round(hi, 4)]}

        out: dict = {"levels": {}, "bins": {}}
        for lvl in ("easy", "medium", "hard"):
            out["levels"][lvl] = rate([s for o, s in self.outcomes if level_of(o) == lvl])
        for lo, hi in BINS:
            b = f"[{lo:.1f}, {hi:.1f})"
            out["bins"][b] = rate([s for o, s in self.outcomes if bin_of(o) == b])
        out["all"] = rate([s for _, s in self.outcomes])
        out["plan_s_median"] = round(float(np.median(self.plan_s)), 4) if self.plan_s else None
        if self.errors:  # each such case counts as a failure above
            out["planner_errors"] = {"cases": len(self.errors), "first": self.errors[0]}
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
    from scipy.spatial import cKDTree

    def cd(a, b):
        return 0.5 * (cKDTree(b).query(a)[0].mean() + cKDTree(a).query(b)[0].mean())

    def draw(p, k):
        return p[rng.choice(len(p), size=k, replace=len(p) < k)]

    pred, truth = draw(pred_task, n), draw(truth_task, n)
    floor = cd(draw(truth_task, n), draw(truth_task, n))
    lo, hi = truth_task.min(axis=0) - 0.02 * size, truth_task.max(axis=0) + 0.02 * size
    x = rng.uniform(lo, hi, (iou_points, 3))
    a = inside_hull(truth_task, x)
    try:
        b = inside_hull(pred_task, x)
    except Exception:  # a degenerate prediction (flat or too few points) has no volume
        b = np.zeros(len(x), bool)
    union = (a | b).sum()
    return {
        "cd_l1_x1000_m": 1000 * cd(pred, truth),
        "cd_l1_x1000_normalised": 1000 * cd(pred, truth) / size,
        "iou": float((a & b).sum() / union) if union else 0.0,
        "floor_cd_l1_x1000_m": 1000 * floor,
    }


def inside_hull(points: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Which of `x` lie in the convex hull of `points`. The hull's vertices are triangulated, not every point:
    the same hull, but a surface cloud's own triangulation is full of slivers that make point location 20-60
    times slower. Raises scipy's QhullError for a flat or too small cloud."""
    from scipy.spatial import ConvexHull, Delaunay

    points = np.asarray(points, float)
    return Delaunay(points[ConvexHull(points).vertices]).find_simplex(x) >= 0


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
    errors: dict[str, list] = field(default_factory=dict)  # per planner, the PlannerError lines


def _scene(
    k: int, seed: int, objects: str, workspace_size: float, depth_noise: float = DEPTH_NOISE
) -> tuple[SimWorld, dict[int, float], np.random.Generator]:
    """Scene `k` of the run seeded `seed`, packed in a world of its own, the exact OL of every object showing
    at least 80 pixels, and the scene's random stream where the packing left it (the completion metrics draw
    from it). A function of its arguments alone: the same scene in any process; `depth_noise` (the camera's
    Gaussian sigma, m) changes the views, never the scene or its OLs."""
    catalog_ = catalog(None)
    names = sorted(catalog_)
    world = SimWorld(SimConfig(seed=seed, workspace=Workspace().resized(workspace_size), depth_noise=depth_noise))
    rng = np.random.default_rng([seed, k])
    world.reset(seed=[seed, k, 1])
    count = int(rng.integers(5, 9))
    chosen = (
        training_objects(rng, count)
        if objects == "train"
        else [catalog_[n] for n in rng.choice(names, size=count, replace=False)]
    )
    uids = world.place_packed(chosen, rng)
    return world, sim_occlusion_levels(world, uids, min_visible=80), rng


def scene_targets(
    k: int, seed: int, objects: str = "test", workspace_size: float = 0.3
) -> list[tuple[int, str, float]]:
    """(uid, name, OL) of every target of scene `k` (OL below 0.9), in uid order: what a balanced set draws
    from."""
    world, levels, _ = _scene(k, seed, objects, workspace_size)
    out = [(uid, world.bodies[uid].spec.name, ol) for uid, ol in sorted(levels.items()) if ol < 0.9]
    world.close()
    return out


def benchmark_scene(
    planners: dict[str, Planner],
    k: int,
    seed: int,
    objects: str = "test",
    workspace_size: float = 0.3,
    only: dict[int, SetCase] | None = None,
    completion: bool = True,
    gripper: GripperGeometry | None = None,
    depth_noise: float = DEPTH_NOISE,
) -> SceneResult:
    """Scene `k` of the run seeded `seed`, in a world of its own: every planner on every target (or on the
    targets `only` names, a balanced set's, whose recorded OL must be the scene's), with the completion
    metrics unless `completion` is False (outcomes only, as the training's validation reads), each grasp
    executed with the free-floating `gripper` (default: the hand of the benchmark's simulated cell). A function of
    (k, seed, planners, workspace size) alone, so scenes can run in any order, in any process. The workspace
    is the sim's, resized about its centre (the camera's view scales with it)."""

    world, levels, rng = _scene(k, seed, objects, workspace_size, depth_noise)
    gripper = world.hand if gripper is None else gripper
    out = SceneResult(
        outcomes={n: [] for n in planners},
        plan_s={n: [] for n in planners},
        completion={n: [] for n in planners},
        errors={n: [] for n in planners},
    )
    if only is not None:
        try:
            _check_set_cases(world, levels, k, only)
        except StorageError:
            world.close()
            raise
        levels = {uid: levels[uid] for uid in only}
    frame, seg = _view(world)
    T_task_cam = invert(world.workspace.T_base_task) @ world.T_base_cam
    hand = FloatingHand(world, gripper)
    state = world.save_state()
    for uid, ol in sorted(levels.items()):
        if ol >= 0.9:
            continue
        out.cases.append(Case(k, world.bodies[uid].spec.name, ol, uid))
        obs = observe(frame, T_task_cam, world.workspace, seg == uid, isolated=True, hand=gripper)  # as a trial
        # perceives
        truth = None
        for name, planner in planners.items():
            world.restore_state(state)
            plan = _plan_and_grasp(out, name, planner, obs, world, hand, uid, ol)
            if plan is None:
                continue
            occupancy = plan.occupancy() if plan.occupancy is not None else None
            if not completion or (plan.completed is None and occupancy is None):
                continue
            if truth is None:
                world.restore_state(state)
                truth = _true_surface(world, uid, rng)
            out.completion[name].append(_completion(plan, occupancy, truth, world.workspace.size, rng))
        world.restore_state(state)
    world.remove_state(state)
    world.close()
    return out


def _view(world: SimWorld) -> tuple[RGBDFrame, np.ndarray]:
    """The scene as the trial's camera sees it (the noisy depth, the truth beside it), and its segmentation."""
    rgb, depth_clean, seg = world.render()
    depth = world.noisy_depth(depth_clean)
    return RGBDFrame(rgb, depth, world.intrinsics, time.time(), truth=FrameTruth(seg, depth_clean)), seg


def _plan_and_grasp(out: SceneResult, name: str, planner: Planner, obs, world, hand, uid: int, ol: float):
    """One planner on one case: its plan, timed, and its best grasp executed (both recorded in `out`); None
    where the planner failed (recorded as the case's failure: the run goes on)."""
    t = time.perf_counter()
    try:
        plan = checked_plan(planner, obs)
    except PlannerError as e:
        out.plan_s[name].append(time.perf_counter() - t)
        out.outcomes[name].append((ol, False))
        out.errors[name].append(str(e))
        log.warning("scene %s, %s: %s", out.cases[-1].scene, out.cases[-1].target, e)
        return None
    out.plan_s[name].append(time.perf_counter() - t)
    ok = False
    if plan.grasps:
        T_world = world.workspace.T_base_task @ plan.grasps[0].T_task_grasp
        ok = execute_grasp(world, hand, T_world, uid, allow_contact=True)[0]
    out.outcomes[name].append((ol, bool(ok)))
    return plan


def _true_surface(world: SimWorld, uid: int, rng: np.random.Generator) -> np.ndarray:
    """8000 points on the target's whole surface (task frame), rays cast with its neighbours away."""
    lo, hi = world.aabb(uid)
    with world.alone(uid):  # rays must not stop on a neighbour
        pts, _ = world.surface_samples(uid, (lo + hi) / 2, float(np.linalg.norm(hi - lo) / 2), rng, n=8000)
    return (invert(world.workspace.T_base_task) @ np.c_[pts, np.ones(len(pts))].T).T[:, :3]


def _completion(plan, occupancy, truth: np.ndarray, workspace_size: float, rng: np.random.Generator) -> dict:
    """The completion metrics of one plan's completed target (TARGO-Net) or scene occupancy (GIGA)."""
    # a learned planner's grid is its own cube around the target: the metrics in its units
    size = plan.grid_size or workspace_size
    completed = plan.completed
    if completed is None:
        offset = plan.T_task_grid[:3, 3] if plan.T_task_grid is not None else np.zeros(3)
        completed = occupancy_target_points(occupancy, truth - offset, size)
        completed = None if completed is None else completed + offset
    if completed is None:  # nothing occupied at all: no surface, no volume
        return {"iou": 0.0}
    return completion_metrics(completed, truth, size, rng)


def _check_set_cases(world: SimWorld, levels: dict[int, float], k: int, only: dict[int, SetCase]) -> None:
    """Every case a set names in scene `k` is the target this version draws there, with the OL recorded."""
    for uid, case in only.items():
        name = world.bodies[uid].spec.name if uid in world.bodies else "nothing"
        if uid in levels and name == case.target and abs(levels[uid] - case.occlusion) <= 1e-6:
            continue
        raise StorageError(
            f"the set's scene {k} target {case.target} (OL {case.occlusion:.4f}) is not what this targo draws "
            f"there ({name}, OL {levels.get(uid, float('nan')):.4f}): the set was drawn by another version; "
            "draw it again"
        )


def summarise(
    names: list[str],
    scenes: list[SceneResult],
    seed: int,
    workspace_size: float = 0.3,
    benchmark_set: dict | None = None,
    reference: str | None = None,
    depth_noise: float = DEPTH_NOISE,
) -> dict:
    """The benchmark's result from its scenes' (in scene order): {planner: table}, the occlusion histogram,
    every case's outcomes, and with two or more planners their paired comparison with `reference` (default:
    targo-net when it ran, else the first planner)."""
    results = {name: PlannerResult(name) for name in names}
    cases: list[Case] = []
    for sr in scenes:
        cases += sr.cases
        for name in names:
            results[name].outcomes += sr.outcomes[name]
            results[name].plan_s += sr.plan_s[name]
            results[name].completion += sr.completion[name]
            results[name].errors += sr.errors.get(name, [])
    hist: dict[str, int] = {}
    for c in cases:
        b = bin_of(c.occlusion) or "outside the bins"
        hist[b] = hist.get(b, 0) + 1
    out = {
        "scenes": len(scenes),
        "seed": seed,
        "workspace_size": workspace_size,
        "depth_noise": depth_noise,
        "cases": len(cases),
        "set": benchmark_set,
        "occlusion_histogram": dict(sorted(hist.items())),
        "planners": {name: r.table() for name, r in results.items()},
        "case_outcomes": [
            {
                "scene": c.scene,
                "uid": c.uid,
                "target": c.target,
                "occlusion": round(c.occlusion, 6),
                "success": {name: results[name].outcomes[i][1] for name in names},
            }
            for i, c in enumerate(cases)
        ],
    }
    if len(names) > 1:
        ref = reference or ("targo-net" if "targo-net" in names else names[0])
        occlusion = [c.occlusion for c in cases]
        success = {name: [ok for _, ok in results[name].outcomes] for name in names}
        out["comparisons"] = compare(occlusion, success, ref).to_dict()
    return out


def merge_results(results: list[dict], reference: str | None = None) -> dict:
    """One result from runs of different planners on the same cases (each a `run_benchmark` result, e.g. a
    planner re-measured with new weights beside the others' earlier run): each planner's table from the
    last run that has it, every case's outcomes, and the paired comparison over all of them. Raises
    StorageError when the runs did not meet the same cases (scene, target, uid and OL, in order)."""

    def key(r: dict) -> list:
        return [(c["scene"], c["uid"], c["target"], c["occlusion"]) for c in r["case_outcomes"]]

    if not results:
        raise StorageError("no benchmark results to merge")
    first = results[0]
    for r in results[1:]:
        if key(r) != key(first) or r.get("workspace_size") != first.get("workspace_size"):
            raise StorageError("the benchmark results to merge did not run the same cases")
    planners: dict[str, dict] = {}
    owner: dict[str, int] = {}
    for i, r in enumerate(results):
        for name, table in r["planners"].items():
            planners[name], owner[name] = table, i
    out = {k: v for k, v in first.items() if k not in ("planners", "case_outcomes", "comparisons")}
    out["planners"] = planners
    out["case_outcomes"] = [
        {**c, "success": {n: results[owner[n]]["case_outcomes"][i]["success"][n] for n in planners}}
        for i, c in enumerate(first["case_outcomes"])
    ]
    if len(planners) > 1:
        ref = reference or ("targo-net" if "targo-net" in planners else next(iter(planners)))
        occlusion = [c["occlusion"] for c in out["case_outcomes"]]
        success = {n: [c["success"][n] for c in out["case_outcomes"]] for n in planners}
        out["comparisons"] = compare(occlusion, success, ref).to_dict()
    return out


def compare(occlusion: list[float], success: dict[str, list[bool]], reference: str) -> Comparisons:
    """Each planner against `reference` on the same cases (`success[name][i]` is case i's outcome): per level
    and overall, the difference reference - planner with its 95% interval and the exact McNemar p-value."""
    if reference not in success:
        raise ValueError(f"the reference planner {reference!r} did not run")
    levels = [level_of(o) for o in occlusion]
    against: dict[str, dict[str, PairedComparison]] = {}
    for name, outcomes in success.items():
        if name == reference:
            continue
        ref = success[reference]
        row = {
            lvl: paired_comparison(
                [x for x, lv in zip(ref, levels) if lv == lvl], [y for y, lv in zip(outcomes, levels) if lv == lvl]
            )
            for lvl in ("easy", "medium", "hard")
        }
        row["all"] = paired_comparison(ref, outcomes)
        against[name] = row
    return Comparisons(reference, against, f"{reference} - planner")


def _scenes_to_run(
    scenes: int, seed: int, objects: str, workspace_size: float, benchmark_set: BenchmarkSet | None
) -> tuple[int, str, float, list[tuple[int, dict[int, SetCase] | None]]]:
    """(seed, objects, workspace size, [(scene, the set's cases in it or None: every target)]): a set's own
    scenes and settings, or the first `scenes` scenes."""
    if benchmark_set is None:
        return seed, objects, workspace_size, [(k, None) for k in range(scenes)]
    s = benchmark_set
    return s.seed, s.objects, s.workspace_size, list(s.by_scene().items())


def run_benchmark(
    planners: dict[str, Planner],
    scenes: int,
    seed: int = 0,
    progress=None,
    objects: str = "test",
    workspace_size: float = 0.3,
    benchmark_set: BenchmarkSet | None = None,
    reference: str | None = None,
    completion: bool = True,
    depth_noise: float = DEPTH_NOISE,
) -> dict:
    """Every planner on every case; returns {planner: table} plus the cases' occlusion histogram.
    `objects="train"` packs random training objects instead of the test set (the training's validation).
    With `benchmark_set`, its cases instead (its seed, objects and workspace size; `scenes` is ignored).
    `completion=False` skips the completion metrics (the tables' completion entries stay empty)."""

    seed, objects, workspace_size, todo = _scenes_to_run(scenes, seed, objects, workspace_size, benchmark_set)
    done = []
    for i, (k, only) in enumerate(todo):
        done.append(
            benchmark_scene(planners, k, seed, objects, workspace_size, only, completion, depth_noise=depth_noise)
        )
        log.info("benchmark scene %d (%d/%d): %d targets so far", k, i + 1, len(todo), sum(len(s.cases) for s in done))
        if progress:
            progress(i + 1, len(todo))
    summary = benchmark_set.summary() if benchmark_set is not None else None
    return summarise(list(planners), done, seed, workspace_size, summary, reference, depth_noise)


@dataclass(frozen=True)
class PlannerSpec:
    """How a worker builds a planner: its name, the checkpoint file (None: none, or the default) and whether
    it is an official state dict. The file must be where every node can read it."""

    name: str
    checkpoint: str | None = None
    official: bool = False


_PLANNERS: dict[tuple, dict[str, Planner]] = {}  # per worker process: planners built once, reused by its tasks


def _scene_task(args) -> SceneResult:
    specs, k, seed, objects, threads, workspace_size, only, depth_noise = args
    import torch

    torch.set_num_threads(threads)
    if specs not in _PLANNERS:
        _PLANNERS[specs] = {s.name: make_planner(s.name, s.checkpoint, official=s.official) for s in specs}
    return benchmark_scene(_PLANNERS[specs], k, seed, objects, workspace_size, only, depth_noise=depth_noise)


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
    benchmark_set: BenchmarkSet | None = None,
    reference: str | None = None,
    depth_noise: float = DEPTH_NOISE,
) -> dict:
    """`run_benchmark` with one Ray task per scene (`targo.core.cluster.ray_map`); the same result but for
    the plan times, which are each worker's own."""
    seed, objects, workspace_size, todo = _scenes_to_run(scenes, seed, objects, workspace_size, benchmark_set)
    jobs = [(tuple(specs), k, seed, objects, threads, workspace_size, only, depth_noise) for k, only in todo]
    done = ray_map(
        _scene_task,
        jobs,
        address,
        num_cpus=workers,
        name="targo-benchmark-scene",
        progress=(lambda k: progress(k, len(jobs))) if progress else None,
        describe=lambda job: f"scene {job[1]}",
    )
    summary = benchmark_set.summary() if benchmark_set is not None else None
    return summarise([s.name for s in specs], done, seed, workspace_size, summary, reference, depth_noise)


def _targets_task(args) -> list[tuple[int, str, float]]:
    k, seed, objects, workspace_size = args
    return scene_targets(k, seed, objects, workspace_size)


def draw_benchmark_set(
    per_bin: int,
    seed: int,
    objects: str = "test",
    workspace_size: float = 0.3,
    ray: str | None = None,
    workers: int | None = None,
    progress=None,
) -> BenchmarkSet:
    """A balanced set of the benchmark's scenes (`targo.protocols.benchmark_sets.draw_set`): scene by scene
    here, or batches of Ray tasks (the same set)."""

    def batch(indices: list[int]) -> list[list[tuple[int, str, float]]]:
        jobs = [(k, seed, objects, workspace_size) for k in indices]
        if ray:
            return ray_map(_targets_task, jobs, ray, num_cpus=workers, name="targo-set-scene")
        return [_targets_task(j) for j in jobs]

    size = max(1, 8 * (workers or 2)) if ray else 1
    return draw_set(per_bin, seed, workspace_size, objects, batch, batch=size, progress=progress)


PLOT_FORMATS = ("png", "pdf", "svg")


def draw_gsr(ax, result: dict, labels: dict[str, str] | None = None) -> None:
    """GSR against the OL bin on `ax`, one line per planner with its 95% Wilson interval at each bin (the
    planners side by side), each bin's number of cases under the axis; a line joins only neighbouring bins
    that both have cases; `labels` names the planners in the legend (default: their names)."""
    bins = [f"[{lo:.1f}, {hi:.1f})" for lo, hi in BINS]
    counts = result.get("occlusion_histogram", {})
    names = list(result["planners"])
    for j, name in enumerate(names):
        table = result["planners"][name]
        dx = (j - (len(names) - 1) / 2) * min(0.08, 0.6 / len(names))  # intervals side by side, not on top
        rows = [table["bins"][b] for b in bins]
        # an empty bin is a gap in the line (NaN), not a zero
        xs = [i + dx if r["gsr"] is not None else np.nan for i, r in enumerate(rows)]
        ys = [100 * r["gsr"] if r["gsr"] is not None else np.nan for r in rows]
        lo = [100 * (r["gsr"] - r["ci95"][0]) if r["gsr"] is not None else 0.0 for r in rows]
        hi = [100 * (r["ci95"][1] - r["gsr"]) if r["gsr"] is not None else 0.0 for r in rows]
        label = (labels or {}).get(name, name)
        ax.errorbar(xs, ys, yerr=[lo, hi], marker="o", capsize=3, linewidth=1.8, markersize=5, label=label)
    ax.set_xticks(range(len(bins)), [f"{b}\nn={counts.get(b, 0)}" for b in bins], fontsize=8)
    ax.set_xlim(-0.5, len(bins) - 0.5)
    ax.set_ylim(0, 100)
    ax.set_xlabel("occlusion level bin (n = targets)")
    ax.set_ylabel("grasp success rate, % (95% Wilson interval)")
    ax.grid(axis="y", color="0.9")
    ax.legend(loc="lower left", fontsize=8)


def save_figure(fig, stem: Path, formats: tuple[str, ...] = PLOT_FORMATS) -> list[Path]:
    """`fig` as `stem`.png (and .pdf, .svg for a paper), then closed; returns the files."""
    import matplotlib.pyplot as plt

    written = []
    try:
        for fmt in formats:
            path = Path(f"{stem}.{fmt}")
            fig.savefig(path, dpi=150)
            written.append(path)
    except OSError as e:
        raise StorageError(f"cannot write {stem}.{fmt}: {e.strerror or e}") from None
    finally:
        plt.close(fig)
    return written


def plot(result: dict, stem: Path, formats: tuple[str, ...] = PLOT_FORMATS) -> list[Path]:
    """The benchmark's GSR-per-bin plot (`draw_gsr`) as `stem`.png, .pdf and .svg; returns the files."""
    import matplotlib

    matplotlib.use("Agg")  # files only, no display
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.8), layout="constrained")
    draw_gsr(ax, result)
    title = f"offline target-driven GSR, {result.get('cases', '?')} targets"
    if result.get("set"):
        title += f", balanced set {result['set']['sha256'][:12]}"
    ax.set_title(title, fontsize=10)
    return save_figure(fig, stem, formats)
