"""TARGO-Synthetic-style training data from the simulated cell.

Per scene (seeded by its index): 4-10 *training* objects packed and settled; the noisy side view; then every
object seen in it in turn as the target:
- its exact OL (target alone, same camera); targets above 0.95 are skipped;
- the single scene (the others moved out, no re-settling) and its side view;
- grasp candidates on the target's surface (ray-cast points with normals facing up to sideways, the TCP set
  back along the normal by a random depth), each tried at 6 yaws in the single scene with the free-floating
  hand (candidates the geometric filter of `label_filter` knows to fail are not simulated); label 1 if any
  yaw succeeds, keeping the middle of the longest run of successful yaws;
- the single-scene successes tried again in the clutter scene; single-scene failures are clutter failures
  without a trial (clutter can only remove successes);
- the shape-completion pair: the partial target cloud and 2048 points on the complete target surface;
- GIGA's occupancy samples: points uniform in the objects' tight box padded by 2 cm, labelled inside / outside
  by each primitive's exact solid (`occ/<scene>_c.npz`, and `occ/<scene>_s_<t>.npz` for the target alone).

Each scene is written whole to a scratch folder of its own attempt and moved into place under the scene's
lock, with its grasp rows in `done/<scene>.csv` last; a run resumes by skipping scenes that have one, and a
retried or duplicated task (Ray, `--ray`) finds its scene committed and writes nothing. `grasps_raw.csv` holds every row and
`grasps.csv` the cleaned set with every negative kept (the trainer weighs the classes; `balance` is
the paper's drop-negatives alternative). Besides the simulated candidates each target gets negatives from
which the fingers cannot reach it (`unreachable_grasps`): the column above its top and far along its normals,
where a planner queries at run time.
"""

from __future__ import annotations

import csv
import json
import logging
import multiprocessing as mp
import os
import shutil
import uuid
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from filelock import FileLock, Timeout
from scipy.spatial.transform import Rotation

from targo.core.cluster import ray_map
from targo.core.errors import StorageError, TargoError, UnknownNameError
from targo.core.geometry import invert, pose, transform_points
from targo.core.gripper import GRIPPER_MODELS, GripperGeometry
from targo.core.levels import occlusion_level
from targo.core.storage import check_output_folder
from targo.core.workspace import Workspace
from targo.drivers.base import RGBDFrame
from targo.drivers.sim.camera import TARGO_INTRINSICS
from targo.drivers.sim.hand import FloatingHand, GraspMotion, execute_grasp
from targo.drivers.sim.objects import contains, is_test_object, training_objects
from targo.drivers.sim.world import SimConfig, SimWorld
from targo.models.learning.dataset import (
    Setup,
    scene_arrays,
    write_grasps,
    write_mesh_pose_dict,
    write_occupancy,
    write_scene,
)
from targo.models.learning.label_filter import CandidateFilter, Scene, scene_solids
from targo.models.perception.clouds import Observation, observe, with_target
from targo.models.perception.tsdf import CROP_MARGIN, resample, scene_inputs
from targo.models.planning.antipodal import AntipodalPlanner

log = logging.getLogger(__name__)

YAWS = np.linspace(0.0, np.pi, 6)


@dataclass(frozen=True)
class DatagenConfig:
    objects: tuple[int, int] = (4, 10)
    candidates: int = 40  # per target (the paper: about 120)
    min_visible: int = 25  # pixels
    max_occlusion: float = 0.95
    complete_points: int = 2048
    depth_noise: float = 0.002
    occupancy_points: int = 16384  # per scene file (GIGA: 100k)
    column_negatives: int = 8  # per target: TCPs straight above its top, out of the fingers' reach
    far_negatives: int = 4  # per target: TCPs backed off along a surface normal, out of the fingers' reach
    # per target: the antipodal planner's best grasps on the cluttered view, executed like the others (mostly
    # positives with good closing directions: the cheapest rotation labels)
    antipodal_candidates: int = 0
    # a success must also hold with the TCP this far shallower (metres; 0: off): rim grasps become negatives
    robust_depth: float = 0.0
    # reject the candidates the simulation would certainly fail before simulating them (label_filter). It
    # rejects no success, yet a few marginal labels change: skipping simulations changes the physics' history,
    # and PyBullet's restoreState is not fully free of it
    screen: bool = True
    # the constraint solver's iterations while labelling (the scene settles with the world's 150)
    solver_iterations: int = 6
    # stop simulating a grasp once its outcome is decided (`execute_grasp`'s early_end): the close once both
    # fingers have been slower than `still_speed` (m/s) for 8 steps, a close on nothing and a target lost in
    # the retreat at once
    early_end: bool = True
    still_speed: float = 1e-2
    # the labelled grasp's motion (`GraspMotion`; the trial's: 10 settling steps after each move, fingers
    # closing at 0.1 m/s, 2 mm per step on the lift, 4 mm in the shake)
    settle_steps: int = 3
    close_speed: float = 0.2
    lift_step: float = 0.006
    shake_step: float = 0.008
    # keep the arm in the labelling world (it never moves there; without it every step is cheaper)
    arm_in_world: bool = False
    # the hand the grasps are labelled with (targo.core.gripper.GRIPPER_MODELS): a lab's data for its own hand
    gripper: str = "panda"

    def __post_init__(self) -> None:
        if self.gripper not in GRIPPER_MODELS:
            raise UnknownNameError("gripper", self.gripper, list(GRIPPER_MODELS))

    @property
    def hand(self) -> GripperGeometry:
        return GRIPPER_MODELS[self.gripper]


# What a folder written before an option existed was generated with, where that differs from the default.
LEGACY = {
    "screen": False,
    "solver_iterations": 150,
    "early_end": False,
    "arm_in_world": True,
    "still_speed": 1e-3,
    "settle_steps": 10,
    "close_speed": 0.1,
    "lift_step": 0.002,
    "shake_step": 0.004,
}


def occupancy_samples(
    world, uids: list[int], T_task_base: np.ndarray, rng: np.random.Generator, n: int, pad: float = 0.02
) -> tuple[np.ndarray, np.ndarray]:
    """GIGA's occupancy data for the bodies `uids`: `n` points (task frame, float16 as GIGA stores them) drawn
    uniformly in their joint bounding box padded by `pad` and clipped to the workspace, and whether each lies
    inside any of them (decided on the stored float16 values)."""

    corners = []
    for uid in uids:
        lo, hi = world.aabb(uid)
        corners.append(np.array(np.meshgrid(*zip(lo, hi), indexing="ij")).reshape(3, -1).T)
    box = transform_points(T_task_base, np.concatenate(corners))
    size = world.workspace.size
    lo, hi = np.clip(box.min(axis=0) - pad, 0, size), np.clip(box.max(axis=0) + pad, 0, size)
    pts = rng.uniform(lo, hi, (n, 3)).astype(np.float16)
    base = transform_points(invert(T_task_base), pts.astype(float))
    occ = np.zeros(n, bool)
    for uid in uids:
        occ |= contains(world.bodies[uid].spec, transform_points(invert(world.object_pose(uid)), base))
    return pts, occ


def grasp_frame(normal: np.ndarray) -> np.ndarray:
    """z = -normal; x from the frame's x axis (its y when z is parallel to x); y = z cross x."""
    z = -normal / np.linalg.norm(normal)
    x = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.99 else np.array([0.0, 1.0, 0.0])
    y = np.cross(z, x)
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=1)


def longest_run_middle(successes: list[bool]) -> int | None:
    """Index of the middle of the longest run of consecutive successes (None if there is none)."""
    best: tuple[int, int | None] = (0, None)
    run_start: int | None = None
    for i, s in enumerate(list(successes) + [False]):
        if s and run_start is None:
            run_start = i
        if not s and run_start is not None:
            if i - run_start > best[0]:
                best = (i - run_start, run_start)
            run_start = None
    if best[1] is None:
        return None
    start = best[1]
    return start + (best[0] - 1) // 2


def unreachable_grasps(
    pts: np.ndarray,
    nrm: np.ndarray,
    top: float,
    rng: np.random.Generator,
    column: int,
    far: int,
    finger_depth: float,
) -> list[np.ndarray]:
    """Grasp poses (world frame) from which the fingers (`finger_depth` long) cannot reach the object, so they
    are negatives without a simulation: `column` pointing straight down over the target's top-facing points
    with the TCP 5.5-10 cm above its top (where a planner that only ever saw near-surface labels puts its
    argmax), and `far` backed off 6-10 cm along surface normals. Drawn for every target (one stream)."""

    up = np.flatnonzero(nrm[:, 2] > 0.7)
    src = up if len(up) else np.arange(len(pts))
    out = []
    down = grasp_frame(np.array([0.0, 0.0, 1.0]))
    for k in rng.choice(src, size=column):
        h = rng.uniform(finger_depth + 0.005, max(0.10, finger_depth + 0.05))
        yaw = rng.uniform(0, np.pi)
        out.append(pose(down @ Rotation.from_euler("z", yaw).as_matrix(), (pts[k, 0], pts[k, 1], top + h)))
    for k in rng.choice(len(pts), size=far):
        d = rng.uniform(finger_depth + 0.01, max(0.10, finger_depth + 0.05))
        yaw = rng.uniform(0, np.pi)
        out.append(pose(grasp_frame(nrm[k]) @ Rotation.from_euler("z", yaw).as_matrix(), pts[k] + nrm[k] * d))
    return out


def grasp_row(T_task: np.ndarray, width: float, label: int) -> dict:
    """A grasps.csv row (without its scene_id) of a task-frame grasp pose."""
    q = Rotation.from_matrix(T_task[:3, :3]).as_quat()
    return {
        "qx": q[0],
        "qy": q[1],
        "qz": q[2],
        "qw": q[3],
        "x": T_task[0, 3],
        "y": T_task[1, 3],
        "z": T_task[2, 3],
        "width": width,
        "label": label,
    }


def clean(rows: list[dict], size: float = 0.3) -> list[dict]:
    """Drop grasps within 2 cm (CROP_MARGIN) of the workspace's faces, sorted by scene and position."""
    m = CROP_MARGIN
    out = [r for r in rows if all(m <= float(r[k]) <= size - m for k in ("x", "y", "z"))]
    return sorted(out, key=lambda r: (r["scene_id"], float(r["x"]), float(r["y"]), float(r["z"])))


def balance(rows: list[dict], rng: np.random.Generator, size: float = 0.3) -> list[dict]:
    """Clean (drop grasps within 2 cm, CROP_MARGIN, of the workspace's faces) and balance (drop random
    negatives until there are as many as positives), per kind of scene (cluttered, single)."""
    m = CROP_MARGIN

    def inside(r):
        return all(m <= float(r[k]) <= size - m for k in ("x", "y", "z"))

    out = []
    for kind in ("_c_", "_s_"):
        rs = [r for r in rows if kind in r["scene_id"] and inside(r)]
        pos = [r for r in rs if int(r["label"]) == 1]
        neg = [r for r in rs if int(r["label"]) == 0]
        keep = rng.permutation(len(neg))[: len(pos)]
        out += pos + [neg[i] for i in sorted(keep)]
    return sorted(out, key=lambda r: (r["scene_id"], float(r["x"]), float(r["y"]), float(r["z"])))


def labeller_motion(cfg: DatagenConfig) -> GraspMotion:
    """The hand motion of `cfg`'s labeller (the approach and retreat at the trial's 2 mm per step)."""
    return GraspMotion(
        lift_step=cfg.lift_step,
        shake_step=cfg.shake_step,
        settle_steps=cfg.settle_steps,
        close_speed=cfg.close_speed,
        still_speed=cfg.still_speed if cfg.early_end else 0.0,
        early_end=cfg.early_end,
    )


def robust_success(world, hand, T_world: np.ndarray, uid: int, depth: float, motion: GraspMotion) -> bool:
    """The grasp `T_world` (already a success) also holds with the TCP `depth` shallower, from the state the
    caller restored."""

    return bool(execute_grasp(world, hand, T_world @ pose(translation=(0.0, 0.0, -depth)), uid, motion=motion)[0])


def antipodal_proposals(view: Observation, mask: np.ndarray, world, n: int) -> list[np.ndarray]:
    """World-frame poses of the antipodal planner's `n` best grasps on the target of `mask` (its true visible
    pixels) in the cluttered view (the trial's perception: noisy depth). Deterministic: no random draw."""
    obs = with_target(view, mask)
    return [world.workspace.T_base_task @ g.T_task_grasp for g in AntipodalPlanner().plan(obs).grasps[:n]]


def _label(
    world,
    hand,
    state: int,
    T_world: np.ndarray,
    uid: int,
    screen: CandidateFilter | None,
    solids: Scene | None,
    motion: GraspMotion,
) -> tuple[bool, float]:
    """Execute one grasp from `state`, unless the geometric filter knows it fails: then (False, opening), what
    the simulation returns for a blocked hand (a failure's width is never written). An auditing filter has
    every candidate simulated and counts the rejected ones that succeed."""
    if screen is None or solids is None:
        world.restore_state(state)
        return execute_grasp(world, hand, T_world, uid, motion=motion)
    why = screen.reject(solids, T_world)
    if why and not screen.audit:
        return False, hand.geometry.max_opening
    world.restore_state(state)
    result = execute_grasp(world, hand, T_world, uid, motion=motion)
    if why and result[0]:
        screen.counts["rejected_but_succeeded"] += 1
    return result


@dataclass
class _Scene:
    """One cluttered scene being labelled: its world and hand, the saved clutter state, the view, and where
    its files go (an attempt's own scratch folder)."""

    name: str
    cfg: DatagenConfig
    world: SimWorld
    hand: FloatingHand
    uids: list[int]
    clutter_state: int
    depth: np.ndarray
    seg: np.ndarray
    scene_mask: np.ndarray
    T_task_base: np.ndarray
    T_cam_task: np.ndarray
    screen: CandidateFilter | None
    clutter_poses: list
    poses: dict
    scratch: Path
    rng: np.random.Generator
    occ_rng: np.random.Generator
    motion: GraspMotion
    view: Observation  # the cluttered view back-projected once, for the antipodal proposals
    view_inputs: dict  # its grid_scene and pc_scene, the same for every target
    shells: dict = field(default_factory=dict)


def generate_scene(
    index: int,
    out: Path,
    seed: int,
    cfg: DatagenConfig = DatagenConfig(),
    counts: dict | None = None,
    audit: bool = False,
) -> list[dict]:
    """One scene and all its targets into `out`; returns its grasp rows (also written to done/). With
    `cfg.screen`, the candidates the geometric filter rejects are not simulated; `counts` (if given) gains
    its verdicts; `audit` simulates them anyway and counts the rejected ones that succeed."""

    name = f"{seed:04d}{index:06d}"
    rng = np.random.default_rng([seed, index])
    world, uids, hand, clutter_state, (rgb, depth, seg) = _packed_scene(seed, index, cfg, rng)
    ws = world.workspace
    T_task_base = invert(ws.T_base_task)
    poses = {0: ("setup/plane", 1.0, pose(translation=(ws.size / 2, ws.size / 2, ws.table_z)))}
    for uid in uids:
        poses[uid] = (f"targo-train/{world.bodies[uid].spec.name}", 1.0, T_task_base @ world.object_pose(uid))
    T_task_cam, scene_mask = T_task_base @ world.T_base_cam, np.isin(seg, uids)
    T_cam_task = invert(T_task_cam)
    scene = _Scene(
        name,
        cfg,
        world,
        hand,
        uids,
        clutter_state,
        depth,
        seg,
        scene_mask,
        T_task_base,
        T_cam_task,
        CandidateFilter(cfg.hand, audit=audit) if cfg.screen else None,
        [(world.bodies[u].spec, world.object_pose(u)) for u in uids],
        poses,
        # an attempt's own scratch: a retried or duplicated task (Ray) never writes into another's
        out / ".partial" / f"{name}.{os.getpid()}.{uuid.uuid4().hex[:8]}",
        rng,
        np.random.default_rng([seed, index, 2]),  # the occupancy's own stream: the grasps do not depend on it
        labeller_motion(cfg),
        observe(RGBDFrame(rgb, depth, world.intrinsics, 0.0), T_task_cam, ws, hand=cfg.hand),
        scene_inputs(depth, world.intrinsics, T_cam_task, ws.size, scene_mask, ws.table_z),
    )
    write_mesh_pose_dict(scene.scratch / "mesh_pose_dict" / f"{name}_c.npz", poses)
    write_occupancy(
        scene.scratch / "occ" / f"{name}_c.npz",
        *occupancy_samples(world, uids, T_task_base, scene.occ_rng, cfg.occupancy_points),
    )
    rows: list[dict] = []
    for uid in uids:
        rows += _target(scene, uid)
    world.close()
    if counts is not None and scene.screen is not None:
        for k, v in scene.screen.counts.items():
            counts[k] = counts.get(k, 0) + v
    _commit_scene(out, scene.scratch, name, rows)
    return rows


def _packed_scene(seed: int, index: int, cfg: DatagenConfig, rng: np.random.Generator):
    """(world, object uids, the free hand, the clutter's saved state, (rgb, noisy depth, segmentation)): the
    scene's training objects packed in a world of its own, seen once by the side camera."""
    world = SimWorld(SimConfig(depth_noise=cfg.depth_noise, seed=seed), seed=[seed, index, 1])
    specs = training_objects(rng, int(rng.integers(cfg.objects[0], cfg.objects[1] + 1)))
    assert not any(is_test_object(s) for s in specs)
    uids = world.place_packed(specs, rng)
    hand = FloatingHand(world, cfg.hand)
    if not cfg.arm_in_world:
        world.remove_arm()  # out of the camera's view at home: the view is the same without it
    clutter_state = world.save_state()
    rgb, depth_clean, seg = world.render()
    depth = world.noisy_depth(depth_clean)
    world.set_solver_iterations(cfg.solver_iterations)
    return world, uids, hand, clutter_state, (rgb, depth, seg)


def _target(scene: _Scene, uid: int) -> list[dict]:
    """Object `uid` as the target, if it is one (visible enough, not too occluded): its single scene, its
    labelled rows (single scene, then clutter) and its files."""
    world, cfg, name = scene.world, scene.cfg, scene.name
    visible = int((scene.seg == uid).sum())
    if visible < cfg.min_visible:
        return []
    world.restore_state(scene.clutter_state)
    world.isolate(uid)
    single_state = world.save_state()
    # drawn here for every candidate target (the stream does not depend on which are kept), written with
    # the target's scene files
    single_occ = occupancy_samples(world, [uid], scene.T_task_base, scene.occ_rng, cfg.occupancy_points)
    _, single_clean, single_seg = world.render()
    alone = int((single_seg == uid).sum())
    if alone == 0:
        return []
    occ = occlusion_level(visible, alone)
    if occ > cfg.max_occlusion:
        return []
    lo, hi = world.aabb(uid)
    centre, radius = (lo + hi) / 2, float(np.linalg.norm(hi - lo) / 2)
    pts, nrm = world.surface_samples(uid, centre, radius, scene.rng)
    if len(pts) < 10:
        return []
    T_task_base = scene.T_task_base
    complete = resample((T_task_base @ np.c_[pts, np.ones(len(pts))].T).T[:, :3], cfg.complete_points)
    i = scene.uids.index(uid)
    single_solids = scene_solids([scene.clutter_poses[i]], 0, shells=scene.shells) if scene.screen else None
    clutter_solids = scene_solids(scene.clutter_poses, i, shells=scene.shells) if scene.screen else None
    tried = _single_scene_labels(scene, uid, single_state, pts, nrm, float(hi[2]), single_solids)
    rows = [{"scene_id": f"{name}_s_{uid}", **row} for row, _ in tried]
    for row, T_world in tried:
        label = 0
        if row["label"]:
            label = int(
                _label(
                    world, scene.hand, scene.clutter_state, T_world, uid, scene.screen, clutter_solids, scene.motion
                )[0]
            )
        rows.append({"scene_id": f"{name}_c_{uid}", **row, "label": label})
    world.restore_state(scene.clutter_state)
    _write_target(scene, uid, occ, (single_clean, single_seg), complete, single_occ)
    return rows


def _write_target(scene: _Scene, uid: int, occ: float, single_view, complete: np.ndarray, single_occ) -> None:
    """The target's files: its cluttered and single scenes (the single one's depth noise drawn here, after
    its labels), the single scene's occupancy samples and its mesh-pose dict."""
    world, name = scene.world, scene.name
    single_clean, single_seg = single_view
    folder, intr = scene.scratch, world.intrinsics
    write_scene(
        folder / "scenes" / f"{name}_c_{uid}.npz",
        scene_arrays(
            scene.depth,
            scene.seg,
            uid,
            intr,
            scene.T_cam_task,
            world.workspace,
            occ,
            scene.scene_mask,
            scene=scene.view_inputs,
        ),
    )
    single = scene_arrays(
        world.noisy_depth(single_clean),
        single_seg,
        uid,
        intr,
        scene.T_cam_task,
        world.workspace,
        0.0,
        complete=complete,
    )
    write_scene(folder / "scenes" / f"{name}_s_{uid}.npz", single)
    write_occupancy(folder / "occ" / f"{name}_s_{uid}.npz", *single_occ)
    write_mesh_pose_dict(folder / "mesh_pose_dict" / f"{name}_s_{uid}.npz", {0: scene.poses[0], uid: scene.poses[uid]})


def _single_scene_labels(
    scene: _Scene, uid: int, single_state: int, pts: np.ndarray, nrm: np.ndarray, top_z: float, solids
) -> list[tuple[dict, np.ndarray]]:
    """The target's candidates labelled in its single scene, each with its world pose: surface candidates
    at 6 yaws, the antipodal planner's proposals, and the geometric negatives the fingers cannot reach."""
    world, hand, cfg, rng, screen = scene.world, scene.hand, scene.cfg, scene.rng, scene.screen
    T_task_base = scene.T_task_base
    opening, finger_depth = cfg.hand.max_opening, cfg.hand.finger_depth
    tried = []
    ok_normals = np.flatnonzero(nrm[:, 2] > -0.1)
    for k in rng.choice(ok_normals, size=min(cfg.candidates, len(ok_normals)), replace=False):
        depth_in = rng.uniform(-0.1 * finger_depth, 1.1 * finger_depth)  # VGN's: the TCP within the fingers' reach
        R0 = grasp_frame(nrm[k])
        tcp = pts[k] + nrm[k] * (finger_depth - depth_in)
        results = []
        for yaw in YAWS:
            T = pose(R0 @ Rotation.from_euler("z", yaw).as_matrix(), tcp)
            results.append(_label(world, hand, single_state, T, uid, screen, solids, scene.motion))
        best = longest_run_middle([ok for ok, _ in results])
        yaw_i = best if best is not None else len(YAWS) - 1
        T_world = pose(R0 @ Rotation.from_euler("z", YAWS[yaw_i]).as_matrix(), tcp)
        width = results[yaw_i][1] if best is not None else opening
        ok = best is not None
        if ok and cfg.robust_depth > 0:
            world.restore_state(single_state)
            ok = robust_success(world, hand, T_world, uid, cfg.robust_depth, scene.motion)
        tried.append((grasp_row(T_task_base @ T_world, width, int(ok)), T_world))
    if cfg.antipodal_candidates:
        proposals = antipodal_proposals(scene.view, scene.seg == uid, world, cfg.antipodal_candidates)
        for T_world in proposals:
            ok, width = _label(world, hand, single_state, T_world, uid, screen, solids, scene.motion)
            if ok and cfg.robust_depth > 0:
                world.restore_state(single_state)
                ok = robust_success(world, hand, T_world, uid, cfg.robust_depth, scene.motion)
            tried.append((grasp_row(T_task_base @ T_world, width if ok else opening, int(ok)), T_world))
    for T_world in unreachable_grasps(pts, nrm, top_z, rng, cfg.column_negatives, cfg.far_negatives, finger_depth):
        tried.append((grasp_row(T_task_base @ T_world, opening, 0), T_world))
    return tried


def _commit_scene(out: Path, scratch: Path, name: str, rows: list[dict]) -> None:
    """Move a finished scene's files into place, then write its done/ record (the resume marker) last. Under
    the scene's lock: a second attempt at a scene already committed only removes its scratch."""
    (out / ".locks").mkdir(exist_ok=True)
    with FileLock(out / ".locks" / f"{name}.lock"):
        if not (out / "done" / f"{name}.csv").exists():
            _move_scene(out, scratch, name, rows)
    shutil.rmtree(scratch, ignore_errors=True)


def _move_scene(out: Path, scratch: Path, name: str, rows: list[dict]) -> None:
    for sub in ("scenes", "mesh_pose_dict", "occ"):
        (out / sub).mkdir(parents=True, exist_ok=True)
        for f in sorted((scratch / sub).glob("*.npz")) if (scratch / sub).is_dir() else []:
            os.replace(f, out / sub / f.name)
    (out / "done").mkdir(exist_ok=True)
    tmp = out / "done" / f"{name}.csv.tmp"
    write_grasps(tmp, [{k: (f"{v:.6f}" if isinstance(v, float) else v) for k, v in r.items()} for r in rows])
    os.replace(tmp, out / "done" / f"{name}.csv")


def datagen_scene(args) -> tuple[int, int]:
    """One scene (a pool's or a Ray task's unit): (index, its number of rows); a scene already committed is
    not generated again."""
    index, out, seed, cfg = args
    done = Path(out) / "done" / f"{seed:04d}{index:06d}.csv"
    if done.exists():
        with open(done, newline="") as fh:
            return index, sum(1 for _ in csv.DictReader(fh))
    return index, len(generate_scene(index, Path(out), seed, cfg))


def generate(
    out: Path,
    scenes: int,
    seed: int = 0,
    workers: int = 1,
    cfg: DatagenConfig = DatagenConfig(),
    progress=None,
    ray: str | None = None,
) -> dict:
    """Generate (or resume) `scenes` scenes in `out` over `workers` processes, or as Ray tasks when `ray` is
    "auto" (a local instance of `workers` CPUs) or a cluster's address (`out` must then be storage every node
    sees); then write setup.json, grasps_raw.csv and the cleaned grasps.csv."""

    out = Path(out)
    check_output_folder(out, "the dataset folder")
    out.mkdir(parents=True, exist_ok=True)
    lock = FileLock(out / ".datagen.lock")
    try:
        lock.acquire(timeout=0)
    except Timeout:
        raise TargoError(f"another targo datagen is writing {out}; wait for it or use another folder") from None
    try:
        return _generate(out, scenes, seed, workers, cfg, progress, ray)
    finally:
        lock.release()


def _generate(out: Path, scenes: int, seed: int, workers: int, cfg: DatagenConfig, progress, ray: str | None) -> dict:
    _check_settings(out, seed, cfg)
    shutil.rmtree(out / ".partial", ignore_errors=True)  # scratch of interrupted attempts (this run holds the lock)
    _write_setup(out, cfg)
    todo = [i for i in range(scenes) if not (out / "done" / f"{seed:04d}{i:06d}.csv").exists()]
    done = scenes - len(todo)
    log.info(
        "datagen %s: %d of %d scenes done, %d to generate with %d worker(s)", out, done, scenes, len(todo), workers
    )
    if progress:
        progress(done, scenes)
    _run_scenes([(i, str(out), seed, cfg) for i in todo], done, scenes, workers, progress, ray)
    shutil.rmtree(out / ".partial", ignore_errors=True)  # a killed worker's scratch; every task has ended
    return finalize(out, seed)


def _check_settings(out: Path, seed: int, cfg: DatagenConfig) -> None:
    """A folder resumes only with the settings it was started with (datagen.json, written on the first run)."""
    meta = json.loads(json.dumps({"seed": seed, "config": asdict(cfg)}))
    meta_path = out / "datagen.json"
    if meta_path.exists():
        try:
            old = json.loads(meta_path.read_text())
            if not isinstance(old, dict) or not isinstance(old.get("config", {}), dict):
                raise ValueError("not a table with a config table")
        except (ValueError, UnicodeDecodeError) as e:
            raise StorageError(f"{meta_path} is damaged ({e}); move it away to start this folder afresh") from None
        # a folder from before an option existed was generated with its default
        old["config"] = {**json.loads(json.dumps(asdict(DatagenConfig()))), **LEGACY, **old.get("config", {})}
        if old != meta:
            diff = ", ".join(
                f"{k} {old['config'].get(k)} (asked {v})"
                for k, v in meta["config"].items()
                if old["config"].get(k) != v
            )
            if old.get("seed") != seed:
                diff = f"seed {old.get('seed')} (asked {seed})" + (f", {diff}" if diff else "")
            raise TargoError(
                f"{out} was generated with other settings: {diff}; resume with those or use another folder"
            )
    else:
        meta_path.write_text(json.dumps(meta, indent=2))


def _write_setup(out: Path, cfg: DatagenConfig) -> None:
    """setup.json: the workspace, the camera and the hand the data describes."""
    ws = Workspace()
    (out / "setup.json").write_text(
        json.dumps(
            Setup(
                ws.size,
                TARGO_INTRINSICS.width,
                TARGO_INTRINSICS.height,
                TARGO_INTRINSICS.K,
                cfg.hand.max_opening,
                cfg.hand.finger_depth,
                ws.table_z,
                cfg.gripper,
            ).to_dict()
        )
    )


def _run_scenes(jobs: list, done: int, scenes: int, workers: int, progress, ray: str | None) -> None:
    """Every job's scene: on Ray, in a pool of `workers` processes, or here; `progress(done, scenes)` after each."""
    if ray:
        first = done
        ray_map(
            datagen_scene,
            jobs,
            ray,
            num_cpus=workers,
            name="targo-datagen-scene",
            progress=(lambda k: progress(first + k, scenes)) if progress else None,
            describe=lambda job: f"scene {job[0]}",
        )
    elif workers > 1 and len(jobs) > 1:
        with mp.get_context("spawn").Pool(workers) as pool:
            for _ in pool.imap_unordered(datagen_scene, jobs):
                done += 1
                if progress:
                    progress(done, scenes)
    else:
        for job in jobs:
            datagen_scene(job)
            done += 1
            if progress:
                progress(done, scenes)


def finalize(out: Path, seed: int = 0) -> dict:
    rows = []
    for f in sorted((Path(out) / "done").glob("*.csv")):
        with open(f, newline="") as fh:
            rows += list(csv.DictReader(fh))
    write_grasps(Path(out) / "grasps_raw.csv", rows)
    kept = clean(rows)  # every negative kept: the trainer weighs the classes instead of dropping the far ones
    write_grasps(Path(out) / "grasps.csv", kept)
    positives = sum(int(r["label"]) for r in rows)
    return {
        "scenes": len(list((Path(out) / "done").glob("*.csv"))),
        "grasps_raw": len(rows),
        "positives_raw": positives,
        "grasps": len(kept),
        "positives": sum(int(r["label"]) for r in kept),
    }
