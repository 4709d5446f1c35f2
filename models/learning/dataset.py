"""The published TARGO / VGN dataset layout: reading, summarising, writing, and
rebuilding each scene's grids and clouds with this toolkit's perception.

    ROOT/setup.json                    size, intrinsic {width, height, K}, max_opening_width, finger_depth
    ROOT/grasps.csv                    scene_id, qx, qy, qz, qw, x, y, z, width, label (task frame, metres)
    ROOT/scenes/<scene>_c_<t>.npz      cluttered scene, target t: depth_imgs, extrinsics, mask_targ, mask_scene,
                                       grid_scene, grid_targ, pc_scene, pc_targ, occ_targ, ...
    ROOT/scenes/<scene>_s_<t>.npz      the target alone (no mask_scene)
    ROOT/mesh_pose_dict/<scene>_c.npz  {uid: (mesh path, scale, pose)}, pickled: read with safe_pickle
    ROOT/occ/<scene>_c.npz             GIGA's occupancy samples: points float16 (N, 3), occ bool (N,), task frame;
    ROOT/occ/<scene>_s_<t>.npz         the same for the target alone (written by `targo datagen`)
"""

from __future__ import annotations

import csv
import json
import os
import re
import shutil
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from targo.core.errors import TargoError
from targo.core.geometry import from_pos_quat, invert, pose, to_pos_quat
from targo.core.levels import bin_of
from targo.core.storage import check_output_folder, check_regular_file
from targo.drivers.base import Intrinsics
from targo.drivers.sim.truth import sim_occlusion_levels
from targo.models.learning.safe_pickle import load_mesh_pose_dict
from targo.models.perception.tsdf import model_inputs
from targo.models.planning.grasp_sampling import hull_tsdf

SCENE_NAME = re.compile(r"^(?P<scene>.+)_(?P<kind>[cs])_(?P<target>\d+)$")
GRASP_COLUMNS = ("scene_id", "qx", "qy", "qz", "qw", "x", "y", "z", "width", "label")
REBUILT_KEYS = ("grid_scene", "grid_targ", "pc_scene", "pc_targ")


def scene_name(name: str) -> re.Match[str]:
    """A target's file name parsed (`<scene>_<c|s>_<target>`), or a DatasetError."""
    m = SCENE_NAME.match(name)
    if m is None:
        raise DatasetError(f"{name!r} is not a scene file name (<scene>_<c|s>_<target>)")
    return m


class DatasetError(TargoError):
    """A dataset root that is missing a file, or holds one that does not fit the layout."""


@dataclass
class Setup:
    size: float
    width: int
    height: int
    K: np.ndarray
    max_opening_width: float = 0.08
    finger_depth: float = 0.05
    table_z: float = 0.05  # the table top in the task frame
    gripper: str = "panda"  # the hand the grasps were labelled with (targo.core.gripper.GRIPPER_MODELS)

    @property
    def intrinsics(self):
        return Intrinsics(
            self.width, self.height, float(self.K[0, 0]), float(self.K[1, 1]), float(self.K[0, 2]), float(self.K[1, 2])
        )

    def to_dict(self) -> dict:
        return {
            "size": self.size,
            "intrinsic": {"width": self.width, "height": self.height, "K": self.K.ravel().tolist()},
            "max_opening_width": self.max_opening_width,
            "finger_depth": self.finger_depth,
            "table_z": self.table_z,
            "gripper": self.gripper,
        }


def read_setup(root: Path) -> Setup:
    path = Path(root) / "setup.json"
    check_regular_file(path, "the data set's setup.json")
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
        intr = d["intrinsic"]
        setup = Setup(
            float(d["size"]),
            int(intr["width"]),
            int(intr["height"]),
            np.asarray(intr["K"], float).reshape(3, 3),
            float(d.get("max_opening_width", 0.08)),
            float(d.get("finger_depth", 0.05)),
        )
        # The published layout has no table_z: VGN's simulator puts the table at the finger depth.
        setup.table_z = float(d.get("table_z", setup.finger_depth))
        gripper = d.get("gripper", "panda")  # folders from before the key: the Panda hand
        if not isinstance(gripper, str) or not 0 < len(gripper) <= 64:
            raise ValueError(f"gripper must be a name of at most 64 characters, got {gripper!r:.80}")
        setup.gripper = gripper
    except FileNotFoundError:
        raise DatasetError(f"{root} is not a dataset root: setup.json is missing") from None
    except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError, AttributeError) as e:
        raise DatasetError(f"{path} is not a valid setup file: {e}") from None
    lengths = (setup.size, setup.max_opening_width, setup.finger_depth)
    if not all(np.isfinite(v) and v > 0 for v in lengths) or setup.width <= 0 or setup.height <= 0:
        raise DatasetError(f"{path}: size, image size, max_opening_width and finger_depth must be positive and finite")
    if not (np.isfinite(setup.table_z) and 0 <= setup.table_z < setup.size):
        raise DatasetError(f"{path}: table_z must be finite, at least 0 and below the size")
    if not np.all(np.isfinite(setup.K)) or setup.K[0, 0] <= 0 or setup.K[1, 1] <= 0:
        raise DatasetError(f"{path}: the intrinsic K must be finite with positive focal lengths")
    return setup


def extrinsic_to_matrix(e: np.ndarray) -> np.ndarray:
    """[qx, qy, qz, qw, tx, ty, tz] (SciPy quaternion order) -> 4x4 T_cam_task."""

    e = np.asarray(e, float).ravel()
    return from_pos_quat(e[4:7], e[0:4])


def matrix_to_extrinsic(T: np.ndarray) -> np.ndarray:
    t, q = to_pos_quat(T)
    return np.concatenate([q, t]).astype(np.float32)


def scene_files(root: Path) -> list[Path]:
    d = Path(root) / "scenes"
    if not d.is_dir():
        raise DatasetError(f"{root} is not a dataset root: scenes/ is missing")
    return sorted(p for p in d.glob("*.npz") if SCENE_NAME.match(p.stem))


def read_grasps(root: Path) -> list[dict]:
    """The rows of grasps.csv, validated: UTF-8, the columns, a scene id, finite numbers, a unit-normable
    quaternion and a 0/1 label in every row (the line is named when one is not)."""
    path = Path(root) / "grasps.csv"
    try:
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            missing = set(GRASP_COLUMNS) - set(reader.fieldnames or ())
            if missing:
                raise DatasetError(f"{path} lacks the column(s) {', '.join(sorted(missing))}")
            rows = list(reader)
    except FileNotFoundError:
        raise DatasetError(f"{root} is not a dataset root: grasps.csv is missing") from None
    except UnicodeDecodeError:
        raise DatasetError(f"{path} is not UTF-8 text") from None
    except csv.Error as e:
        raise DatasetError(f"{path} is not a readable CSV file: {e}") from None
    for i, r in enumerate(rows, start=2):
        _check_grasp_row(r, f"{path} line {i}")
    return rows


def _check_grasp_row(r: dict, where: str) -> None:
    if not r.get("scene_id"):
        raise DatasetError(f"{where}: no scene_id")
    try:
        v = {k: float(r[k]) for k in GRASP_COLUMNS[1:]}
    except (TypeError, ValueError):
        bad = next(k for k in GRASP_COLUMNS[1:] if not _is_float(r.get(k)))
        raise DatasetError(f"{where}: {bad} {r.get(bad)!r} is not a number") from None
    if not all(np.isfinite(x) for x in v.values()):
        raise DatasetError(f"{where}: a value is not finite")
    if v["label"] not in (0.0, 1.0):
        raise DatasetError(f"{where}: label {r['label']!r} is not 0 or 1")
    if np.hypot.reduce([v["qx"], v["qy"], v["qz"], v["qw"]]) < 1e-6:
        raise DatasetError(f"{where}: the quaternion is zero")


def _is_float(text) -> bool:
    try:
        float(text)
        return True
    except (TypeError, ValueError):
        return False


def load_scene(path: Path) -> dict[str, np.ndarray]:
    """Every array of a scene file (none of them pickled: a pickled array is refused)."""
    check_regular_file(Path(path), "scene file")
    try:
        with np.load(path, allow_pickle=False) as z:
            if not hasattr(z, "files"):
                raise DatasetError(f"{path} is a single array, not a scene's .npz archive")
            arrays = {k: z[k] for k in z.files}
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as e:
        raise _npz_error(path, e) from None
    for key, shape in SCENE_SHAPES.items():
        if key in arrays:
            a = arrays[key]
            if a.ndim != len(shape) or any(n is not None and a.shape[i] != n for i, n in enumerate(shape)):
                raise DatasetError(
                    f"{path}: {key} has shape {list(a.shape)}, expected {['N' if n is None else n for n in shape]}"
                )
            if a.dtype.kind not in "fiub" or (key in FINITE_KEYS and not np.all(np.isfinite(a))):
                raise DatasetError(f"{path}: {key} is not all finite numbers")
    return arrays


# the arrays the toolkit reads, their shapes (None: any length) and that they are finite numbers
SCENE_SHAPES = {
    "extrinsics": (1, 7),
    "grid_scene": (1, 40, 40, 40),
    "grid_targ": (1, 40, 40, 40),
    "pc_depth_targ": (None, 3),
    "complete_target_pc": (None, 3),
    "depth_imgs": (1, None, None),
    "mask_targ": (1, None, None),
    "occ_targ": (),
}
FINITE_KEYS = ("extrinsics", "grid_scene", "grid_targ", "pc_depth_targ", "complete_target_pc", "occ_targ")


def _npz_error(path: Path, e: Exception) -> DatasetError:
    """The one-line reason an .npz file could not be read (numpy reads a file that is not a zip archive as a
    pickle, and refuses it)."""
    if isinstance(e, ValueError):
        if "pickled" in str(e):
            return DatasetError(f"{path} is not a readable .npz file: it holds pickled data, which is refused")
        return DatasetError(f"{path}: {e}")
    return DatasetError(f"{path} is not a readable .npz file: {e or type(e).__name__}")


def scene_occlusion(path: Path) -> float:
    """A scene file's target occlusion level (`occ_targ`), without reading its images."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if not hasattr(z, "files") or "occ_targ" not in z.files:
                raise DatasetError(f"{path}: no occ_targ")
            occ = z["occ_targ"]
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as e:
        raise _npz_error(path, e) from None
    if occ.shape != () or occ.dtype.kind not in "fiu" or not np.isfinite(occ) or not 0 <= float(occ) <= 1:
        raise DatasetError(f"{path}: occ_targ is not an occlusion level in [0, 1]")
    return float(occ)


def occlusion_bins(values: list[float]) -> dict[str, int]:
    out: dict[str, int] = {}
    for v in values:
        b = bin_of(v) or "[0.9, 1.0]"
        out[b] = out.get(b, 0) + 1
    return dict(sorted(out.items()))


def info(root: Path) -> dict:
    """Scenes, targets, the occlusion histogram of the cluttered scenes, grasps and positives; every file
    grasps.csv names must exist."""
    root = Path(root)
    setup = read_setup(root)
    files = scene_files(root)
    grasps = read_grasps(root)
    names = {p.stem for p in files}
    missing = sorted({g["scene_id"] for g in grasps} - names)
    if missing:
        raise DatasetError(
            f"{root}: grasps.csv names {len(missing)} scene(s) with no file in scenes/, e.g. {missing[0]}.npz"
        )
    clutter = [p for p in files if scene_name(p.stem)["kind"] == "c"]
    occ = [scene_occlusion(p) for p in clutter]
    scenes = {scene_name(p.stem)["scene"] for p in files}
    mpd = root / "mesh_pose_dict"
    missing_mpd = sorted(s for s in scenes if not (mpd / f"{s}_c.npz").exists())
    labels = [int(float(g["label"])) for g in grasps]
    kinds = [m["kind"] if (m := SCENE_NAME.match(g["scene_id"])) else "?" for g in grasps]
    return {
        "root": str(root),
        "format": "full",
        "size": setup.size,
        "image": [setup.width, setup.height],
        "scenes": len(scenes),
        "scene_files": {"cluttered": len(clutter), "single": len(files) - len(clutter)},
        "targets": len({(m["scene"], m["target"]) for m in map(scene_name, names)}),
        "occlusion_histogram": occlusion_bins(occ),
        "grasps": len(grasps),
        "positives": int(sum(labels)),
        "grasps_by_kind": {"cluttered": kinds.count("c"), "single": kinds.count("s")},
        "mesh_pose_dict_missing": len(missing_mpd),
        "occupancy_files": len(list((root / "occ").glob("*.npz"))) if (root / "occ").is_dir() else 0,
    }


def write_scene(path: Path, arrays: dict[str, np.ndarray]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    for k, v in arrays.items():
        if np.asarray(v).dtype.hasobject:
            raise DatasetError(f"{path}: {k!r} would be pickled; scene arrays are plain numbers")
    save_npz(path, arrays)


def save_npz(path: Path, arrays: dict[str, np.ndarray], level: int = 1) -> None:
    """`np.savez_compressed` at zlib level `level`: the same files for `np.load`, written about twice as fast
    as its level 6 for 3% more bytes (a scene's files cost the labeller more than that otherwise)."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=level) as zf:
        for k, v in arrays.items():
            with zf.open(f"{k}.npy", "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.asanyarray(v), allow_pickle=False)


def write_mesh_pose_dict(path: Path, poses: dict[int, tuple[str, float, np.ndarray]]) -> None:
    """The TARGO format: a 0-d object array wrapping the dict, under key 'pc'."""
    path.parent.mkdir(parents=True, exist_ok=True)
    obj = np.empty((), dtype=object)
    obj[()] = {int(k): (str(m), float(s), np.asarray(T, float)) for k, (m, s, T) in poses.items()}
    np.savez(path, pc=obj)


def write_occupancy(path: Path, points: np.ndarray, occ: np.ndarray) -> None:
    """GIGA's occupancy file: `points` float16 (N, 3) in the task frame (metres) and `occ` bool (N,)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    save_npz(path, {"points": np.asarray(points, np.float16), "occ": np.asarray(occ, bool)})


def read_occupancy(root: Path, scene_id: str) -> tuple[np.ndarray, np.ndarray] | None:
    """(points, occ) for a scene id (`<scene>_c_<t>` reads the cluttered scene's file), or None."""
    m = SCENE_NAME.match(scene_id)
    name = f"{m['scene']}_c" if m and m["kind"] == "c" else scene_id
    path = Path(root) / "occ" / f"{name}.npz"
    if not path.exists():
        return None
    z = load_scene(path)
    if "points" not in z or "occ" not in z or z["points"].shape != (len(z["occ"]), 3):
        raise DatasetError(f"{path} is not an occupancy file (points (N, 3) and occ (N,))")
    return z["points"].astype(np.float32), z["occ"].astype(bool)


def write_grasps(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=GRASP_COLUMNS, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)


def perceive_scene(arrays: dict[str, np.ndarray], setup: Setup) -> dict[str, np.ndarray]:
    """grid_scene, grid_targ, pc_scene, pc_targ of one scene file, recomputed from its depth image,
    extrinsic and masks with this toolkit's TSDF (a single scene's scene mask is its target mask)."""

    for key in ("depth_imgs", "extrinsics", "mask_targ"):
        if key not in arrays:
            raise DatasetError(f"scene lacks {key!r}")
    depth = np.asarray(arrays["depth_imgs"])[0]
    if depth.shape != (setup.height, setup.width):
        raise DatasetError(
            f"depth image is {depth.shape[1]}x{depth.shape[0]}, setup.json says {setup.width}x{setup.height}"
        )
    target = np.asarray(arrays["mask_targ"])[0].astype(bool)
    scene = np.asarray(arrays["mask_scene"])[0].astype(bool) if "mask_scene" in arrays else target
    got = model_inputs(
        depth,
        setup.intrinsics,
        extrinsic_to_matrix(arrays["extrinsics"][0]),
        setup.size,
        target,
        scene,
        table_z=setup.table_z,
    )
    return {
        "grid_scene": got["grid_scene"][None],
        "grid_targ": got["grid_targ"][None],
        "pc_scene": got["pc_scene"],
        "pc_targ": got["pc_targ"],
    }


@dataclass
class RebuildReport:
    scenes: int = 0
    grid_scene_mae: list = field(default_factory=list)
    grid_targ_mae: list = field(default_factory=list)
    points: list = field(default_factory=list)  # (ours, theirs) pc_targ sizes

    def to_dict(self) -> dict:
        def mean(v):
            return round(float(np.mean(v)), 6) if v else None

        return {
            "scenes": self.scenes,
            "grid_scene_mean_abs_diff": mean(self.grid_scene_mae),
            "grid_targ_mean_abs_diff": mean(self.grid_targ_mae),
            "pc_targ_points_ours_vs_theirs": [int(sum(a for a, _ in self.points)), int(sum(b for _, b in self.points))],
        }


def rebuild(root: Path, out: Path, progress=None) -> RebuildReport:
    """Recompute every scene's grids and clouds and write the whole dataset, same layout, to `out`.

    Everything is written to `out`.partial and renamed at the end, so `out` is complete or absent. The
    mesh_pose_dict files are checked with the restricted unpickler and copied byte for byte.
    """

    root, out = Path(root), Path(out)
    check_output_folder(out, "the rebuilt dataset's folder")  # before any scene is read
    if out.exists() and any(out.iterdir()):
        raise DatasetError(f"{out} exists and is not empty")
    setup = read_setup(root)
    files = scene_files(root)
    read_grasps(root)
    if not files:
        raise DatasetError(f"{root}/scenes holds no scene files")
    mpd = sorted((root / "mesh_pose_dict").glob("*.npz")) if (root / "mesh_pose_dict").is_dir() else []
    for p in mpd:
        load_mesh_pose_dict(p)  # refuse the whole dataset before writing anything
    tmp = out.with_name(out.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    report = RebuildReport()
    try:
        (tmp / "scenes").mkdir(parents=True)
        shutil.copy2(root / "setup.json", tmp / "setup.json")
        shutil.copy2(root / "grasps.csv", tmp / "grasps.csv")
        for p in mpd:
            (tmp / "mesh_pose_dict").mkdir(exist_ok=True)
            shutil.copy2(p, tmp / "mesh_pose_dict" / p.name)
        for i, p in enumerate(files):
            arrays = load_scene(p)
            try:
                new = perceive_scene(arrays, setup)
            except DatasetError as e:
                raise DatasetError(f"{p}: {e}") from None
            for key, mae in (("grid_scene", report.grid_scene_mae), ("grid_targ", report.grid_targ_mae)):
                if key in arrays and np.shape(arrays[key]) == new[key].shape:
                    mae.append(float(np.abs(arrays[key] - new[key]).mean()))
            report.points.append((len(new["pc_targ"]), len(arrays.get("pc_targ", ()))))
            write_scene(tmp / "scenes" / p.name, {**arrays, **new})
            report.scenes += 1
            if progress:
                progress(i + 1, len(files))
        out.parent.mkdir(parents=True, exist_ok=True)
        if out.exists():
            out.rmdir()
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return report


def scene_arrays(
    depth: np.ndarray,
    seg: np.ndarray,
    target_uid: int,
    intr,
    T_cam_task: np.ndarray,
    workspace,
    occlusion: float,
    scene_mask: np.ndarray | None = None,
    complete: np.ndarray | None = None,
    scene: dict | None = None,
) -> dict:
    """One view's arrays in the TARGO layout for `target_uid`: a cluttered scene when `scene_mask` is given
    (mask_scene, segmentation_map, pc_scene), a single scene with its `complete` target when that is.
    `scene`: the view's `scene_inputs`, computed once for all its targets."""

    target_mask = seg == target_uid
    inputs = model_inputs(
        depth, intr, T_cam_task, workspace.size, target_mask, scene_mask, workspace.table_z, scene=scene
    )
    a = {
        "depth_imgs": depth[None].astype(np.float32),
        "extrinsics": matrix_to_extrinsic(T_cam_task)[None],
        "mask_targ": target_mask[None].astype(np.int64),
        "grid_scene": inputs["grid_scene"][None],
        "grid_targ": inputs["grid_targ"][None],
        "pc_targ": inputs["pc_targ"],
        "pc_depth_targ": inputs["pc_depth_targ"],
        "occ_targ": np.float64(occlusion),
    }
    if scene_mask is not None:
        a.update(
            mask_scene=scene_mask[None].astype(np.int64),
            segmentation_map=seg[None].astype(np.float32),
            pc_scene=inputs["pc_scene"],
        )
    if complete is not None:
        a.update(
            complete_target_pc=complete.astype(np.float32),
            complete_target_tsdf=hull_tsdf(complete, workspace.size)[None],
        )
    return a


def scene_from_sim(cell, target_uid: int, frame=None) -> tuple[dict[str, np.ndarray], dict]:
    """One cluttered scene of the simulated cell in the TARGO layout: the side view's arrays for `target_uid`,
    and the mesh_pose_dict (task-frame poses; uid 0 is the table plane, as in TARGO)."""

    world, ws = cell.sim, cell.workspace
    frame = frame or cell.camera.capture()
    seg = frame.truth.segmentation
    arrays = scene_arrays(
        frame.depth,
        seg,
        target_uid,
        frame.intrinsics,
        invert(cell.T_task_cam),
        ws,
        sim_occlusion_levels(world, [target_uid])[target_uid],
        np.isin(seg, list(world.bodies)),
    )
    T_task_base = invert(ws.T_base_task)
    poses = {0: ("setup/plane", 1.0, pose(translation=(ws.size / 2, ws.size / 2, ws.table_z)))}
    for uid, body in world.bodies.items():
        poses[uid] = (
            body.spec.urdf or f"targo-sim/{body.spec.name}",
            float(body.spec.scale),
            T_task_base @ world.object_pose(uid),
        )
    return arrays, poses


def setup_from_cell(cell) -> Setup:
    intr = cell.camera.intrinsics
    hand = cell.gripper.geometry
    return Setup(
        cell.workspace.size,
        intr.width,
        intr.height,
        intr.K,
        hand.max_opening,
        hand.finger_depth,
        cell.workspace.table_z,
        hand.name,
    )
