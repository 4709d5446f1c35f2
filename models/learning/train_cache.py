"""A slim training root: per target only what the trainers read, exactly as they read it.

A datagen scene file carries the depth image, int64 masks and the segmentation map (about 0.8 MB each,
8 MB a scene) because it follows the published TARGO layout; the trainers need the scene TSDF, the target's
partial cloud, the occluders' points and the complete target (about 0.11 MB, compressed). `write_cache`
writes those per target under `cache/`, with setup.json, grasps.csv and the occupancy samples beside them;
`targo train` reads a slim root as it reads a full one, and gives the same inputs (tested). The arrays are
not converted: the inputs are bit-identical.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np

from targo.core.geometry import invert, transform_points
from targo.core.storage import check_output_folder
from targo.models.learning.dataset import (
    SCENE_NAME,
    DatasetError,
    extrinsic_to_matrix,
    load_scene,
    occlusion_bins,
    read_grasps,
    read_setup,
    scene_name,
    scene_occlusion,
    write_grasps,
)
from targo.models.perception.clouds import backproject
from targo.models.perception.tsdf import resample, tsdf_grid

CACHE_KEYS = ("grid", "partial", "occluders", "complete", "has_complete", "occ_targ")
CACHE_VERSION = 1


def cache_path(root: Path, scene_id: str) -> Path:
    return Path(root) / "cache" / f"{scene_id}.npz"


def is_slim(root: Path) -> bool:
    return (Path(root) / "cache.json").exists()


def target_arrays(root: Path, scene_id: str, points: bool = True) -> dict[str, np.ndarray]:
    """From a full root's scene files: the scene TSDF (40^3), the target's partial cloud (pc_depth_targ),
    the occluders' points (the other objects' depth pixels in the task frame, resampled to 2048), the complete
    target (the single scene's complete_target_pc; the partial cloud where there is none, `has_complete`
    False) and the OL. Without `points` only the grid and the OL (what GIGA and VGN read)."""
    root = Path(root)
    setup = read_setup(root)
    c = load_scene(root / "scenes" / f"{scene_id}.npz")
    occ_targ = np.asarray(c.get("occ_targ", 0.0), np.float64)
    if not points:
        return {"grid": c["grid_scene"][0], "occ_targ": occ_targ}
    m = SCENE_NAME.match(scene_id)
    if m is None:
        raise DatasetError(f"{scene_id}: not a <scene>_<c|s>_<target> name")
    single_path = root / "scenes" / f"{m['scene']}_s_{m['target']}.npz"
    single = c if m["kind"] == "s" else (load_scene(single_path) if single_path.exists() else {})
    has_complete = "complete_target_pc" in single
    complete = single["complete_target_pc"] if has_complete else c["pc_depth_targ"]
    depth = c["depth_imgs"][0]
    scene_mask = c["mask_scene"][0].astype(bool) if "mask_scene" in c else np.zeros(depth.shape, bool)
    occ_mask = scene_mask & ~c["mask_targ"][0].astype(bool) & (depth > 0)
    pts = backproject(np.where(occ_mask, depth, 0.0), setup.intrinsics)[occ_mask]
    occluders = transform_points(invert(extrinsic_to_matrix(c["extrinsics"][0])), pts)
    return {
        "grid": c["grid_scene"][0],
        "partial": c["pc_depth_targ"],
        "occluders": resample(occluders, 2048) if len(occluders) else np.zeros((0, 3)),
        "complete": complete,
        "has_complete": np.asarray(has_complete),
        "occ_targ": occ_targ,
    }


def scene_grid(root: Path, scene_id: str, resolution: int) -> np.ndarray:
    """A view's scene TSDF at another resolution than the stored 40^3 (GIGA-HR's 60^3), integrated from its
    depth image as the planner integrates a capture. Full roots only: a slim one keeps no depth image."""
    if is_slim(root):
        raise DatasetError(f"{root} is a slim root: a {resolution}^3 grid is made from the full root's depth images")
    setup = read_setup(root)
    c = load_scene(Path(root) / "scenes" / f"{scene_id}.npz")
    T_cam_task = extrinsic_to_matrix(c["extrinsics"][0])
    return tsdf_grid(c["depth_imgs"][0], setup.intrinsics, T_cam_task, setup.size, resolution)


def read_cached(root: Path, scene_id: str) -> dict[str, np.ndarray]:
    """A slim root's arrays of one target (the keys of `target_arrays`)."""
    z = load_scene(cache_path(root, scene_id))
    missing = set(CACHE_KEYS) - set(z)
    if missing:
        raise DatasetError(f"{cache_path(root, scene_id)}: missing {', '.join(sorted(missing))}")
    return z


def write_cache(roots: list[Path] | Path, out: Path, progress=None) -> dict:
    """A slim training root at `out` from one or more full roots (datagen runs with other seeds or recipes:
    their scene ids differ, and their setup.json must agree): cache/<target>.npz for every target their
    grasps.csv name, setup.json, the joined grasps.csv and occ/. Resumable (a target whose file exists is
    skipped); each file is written to a temporary name and moved into place; cache.json is written last."""
    roots = [Path(r) for r in ([roots] if isinstance(roots, (str, Path)) else roots)]
    out = Path(out)
    if not roots:
        raise DatasetError("no dataset root to cache")
    check_output_folder(out, "the slim root's folder")
    if len({r.resolve() for r in roots}) < len(roots):
        raise DatasetError(f"a dataset root is named twice: {', '.join(map(str, roots))}")
    setup = _one_setup(roots)
    rows, source_of = _joined_grasps(roots)
    ids = sorted(source_of)
    (out / "cache").mkdir(parents=True, exist_ok=True)
    (out / "setup.json").write_text(json.dumps(setup))
    tmp = out / ".grasps.csv.tmp"
    write_grasps(tmp, rows)
    os.replace(tmp, out / "grasps.csv")
    _copy_occupancy(roots, out)
    written = 0
    for i, sid in enumerate(ids):
        dst = cache_path(out, sid)
        if not dst.exists():
            tmp = dst.with_name(f".{dst.stem}.tmp.npz")
            np.savez_compressed(tmp, allow_pickle=False, **target_arrays(source_of[sid], sid))
            os.replace(tmp, dst)
            written += 1
        if progress:
            progress(i + 1, len(ids))
    size = sum(f.stat().st_size for f in (out / "cache").glob("*.npz"))
    source = sum(f.stat().st_size for root in roots for f in (root / "scenes").glob("*.npz"))
    report = {
        "version": CACHE_VERSION,
        "sources": [str(r) for r in roots],
        "targets": len(ids),
        "grasps": len(rows),
        "written": written,
        "cache_bytes": size,
        "scene_bytes": source,
    }
    (out / "cache.json").write_text(json.dumps(report, indent=2))
    return report


def _one_setup(roots: list[Path]) -> dict:
    """The setup.json the full roots share (a slim root, or roots that disagree, are refused)."""
    setups = []
    for root in roots:
        if is_slim(root):
            raise DatasetError(f"{root} is already a slim root")
        setups.append(read_setup(root).to_dict())
    if any(s != setups[0] for s in setups[1:]):
        raise DatasetError(f"{', '.join(map(str, roots))}: their setup.json differ (workspace, camera)")
    return setups[0]


def _joined_grasps(roots: list[Path]) -> tuple[list[dict], dict[str, Path]]:
    """Every root's grasp rows, and the root each target comes from (a target in two roots is refused)."""
    rows: list[dict] = []
    source_of: dict[str, Path] = {}
    for root in roots:
        for r in read_grasps(root):
            sid = r["scene_id"]
            if source_of.setdefault(sid, root) != root:
                raise DatasetError(f"{sid} is in both {source_of[sid]} and {root}")
            rows.append(r)
    return rows, source_of


def _copy_occupancy(roots: list[Path], out: Path) -> None:
    """The roots' occupancy samples into out/occ/, each file moved into place whole."""
    for root in roots:
        if (root / "occ").is_dir():
            (out / "occ").mkdir(exist_ok=True)
            for f in sorted((root / "occ").glob("*.npz")):
                if not (out / "occ" / f.name).exists():
                    shutil.copyfile(f, out / "occ" / f".{f.name}.tmp")
                    os.replace(out / "occ" / f".{f.name}.tmp", out / "occ" / f.name)


def slim_info(root: Path) -> dict:
    """`targo dataset info` of a slim root, in the keys of a full root's (`dataset.info`): its targets from
    cache/, the occlusion histogram from their occ_targ, the grasps and the sources it was made from; every
    target grasps.csv names must have its cache file."""
    root = Path(root)
    setup = read_setup(root)
    try:
        report = json.loads((root / "cache.json").read_text())
        if not isinstance(report, dict):
            raise ValueError("not a table")
    except (ValueError, UnicodeDecodeError) as e:
        raise DatasetError(f"{root / 'cache.json'} is damaged: {e}") from None
    grasps = read_grasps(root)
    files = sorted(p for p in (root / "cache").glob("*.npz") if SCENE_NAME.match(p.stem))
    names = {p.stem for p in files}
    missing = sorted({g["scene_id"] for g in grasps} - names)
    if missing:
        raise DatasetError(
            f"{root}: grasps.csv names {len(missing)} target(s) with no file in cache/, e.g. {missing[0]}"
        )
    clutter = [p for p in files if scene_name(p.stem)["kind"] == "c"]
    kinds = [scene_name(g["scene_id"])["kind"] for g in grasps]
    return {
        "root": str(root),
        "format": "slim",
        "sources": report.get("sources"),
        "size": setup.size,
        "image": [setup.width, setup.height],
        "scenes": len({scene_name(n)["scene"] for n in names}),
        "scene_files": {"cluttered": len(clutter), "single": len(files) - len(clutter)},
        "targets": len({(m["scene"], m["target"]) for m in map(scene_name, names)}),
        "occlusion_histogram": occlusion_bins([scene_occlusion(p) for p in clutter]),
        "grasps": len(grasps),
        "positives": int(sum(int(float(g["label"])) for g in grasps)),
        "grasps_by_kind": {"cluttered": kinds.count("c"), "single": kinds.count("s")},
        "mesh_pose_dict_missing": None,  # a slim root carries none: rebuild reads the full roots
        "occupancy_files": len(list((root / "occ").glob("*.npz"))) if (root / "occ").is_dir() else 0,
        "cache_bytes": sum(p.stat().st_size for p in files),
    }
