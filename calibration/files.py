"""The calibration file (JSON, schema 1) and the raw samples folder kept beside it for offline re-solving."""

from __future__ import annotations

import datetime as _dt
import json
import os
from pathlib import Path

import numpy as np

from targo.core.errors import TargoError
from targo.core.geometry import rigid_violation, to_pos_quat
from targo.core.storage import check_regular_file
from targo.drivers.cell import CellCalibration

SCHEMA = 1


class CalibrationFileError(TargoError):
    """A calibration file or samples folder that is missing, unreadable or of another schema."""


def _atomic_write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def write_calibration(
    path: Path,
    *,
    mode: str,
    solution,
    intrinsics: dict,
    board: dict,
    samples: list,
    cell: str,
    rejected: list[str],
    ground_truth_error: dict | None = None,
) -> dict:

    t, q = to_pos_quat(solution.best.T)
    doc = {
        "schema": SCHEMA,
        "kind": "targo-hand-eye",
        "mode": mode,
        "transform_name": "T_base_cam" if mode == "eye-to-hand" else "T_gripper_cam",
        "transform": solution.best.T.tolist(),
        "translation": t.tolist(),
        "quaternion_xyzw": q.tolist(),
        "method": solution.best.method,
        "residuals": {
            "spread_mm": solution.best.spread_mm,
            "spread_deg": solution.best.spread_deg,
            "reprojection_px": solution.best.reprojection_px,
        },
        "methods": [r.to_dict() for r in solution.results],
        "intrinsics": intrinsics,
        "board": board,
        "samples": [
            {
                "T_base_gripper": s.T_base_gripper.tolist(),
                "T_cam_board": s.T_cam_board.tolist(),
                "corners": int(len(s.ids)),
                "reprojection_px": s.reprojection_px,
            }
            for s in samples
        ],
        "rejected_views": rejected,
        "created_at": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "cell": cell,
    }
    if ground_truth_error is not None:
        doc["ground_truth_error"] = ground_truth_error
    _atomic_write(Path(path), json.dumps(doc, indent=2))
    return doc


def read_calibration(path: Path) -> dict:
    check_regular_file(Path(path), "calibration file")
    try:
        doc = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise CalibrationFileError(f"calibration file {str(path)!r} does not exist") from None
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as e:
        raise CalibrationFileError(f"calibration file {str(path)!r} is not readable JSON: {e}") from None
    if not isinstance(doc, dict) or doc.get("kind") != "targo-hand-eye" or doc.get("schema") != SCHEMA:
        raise CalibrationFileError(f"{path} is not a targo hand-eye calibration of schema {SCHEMA}")
    if doc.get("mode") not in ("eye-to-hand", "eye-in-hand"):
        raise CalibrationFileError(f"{path}: 'mode' is {doc.get('mode')!r}, not eye-to-hand or eye-in-hand")
    try:
        T = np.asarray(doc.get("transform"), float)
    except (TypeError, ValueError):
        raise CalibrationFileError(f"{path}: 'transform' is not a 4x4 matrix of numbers") from None
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise CalibrationFileError(f"{path}: 'transform' is not a finite 4x4 matrix")
    if rigid_violation(T, tol=1e-4):
        raise CalibrationFileError(
            f"{path}: 'transform' is not a rigid transform (orthonormal rotation, bottom row 0 0 0 1)"
        )
    if np.linalg.norm(T[:3, 3]) > MAX_CAMERA_DISTANCE:
        raise CalibrationFileError(
            f"{path}: the camera is {np.linalg.norm(T[:3, 3]):.1f} m from the "
            f"{'base' if doc['mode'] == 'eye-to-hand' else 'gripper'}: not a cell's "
            f"(at most {MAX_CAMERA_DISTANCE:g} m; a transform in millimetres?)"
        )
    created = doc.get("created_at")
    if created is not None and not isinstance(created, str):
        raise CalibrationFileError(f"{path}: 'created_at' is not a date")
    return doc


def load_cell_calibration(path: str | Path) -> CellCalibration:
    """A calibration file, checked as `read_calibration` does, as the typed record a Cell holds."""
    doc = read_calibration(Path(path))
    return CellCalibration(
        path=str(path),
        mode=doc["mode"],
        transform=np.asarray(doc["transform"], float),
        created_at=doc.get("created_at"),
        cell=doc.get("cell") if isinstance(doc.get("cell"), str) else None,
        intrinsics=doc.get("intrinsics") if isinstance(doc.get("intrinsics"), dict) else None,
        document=doc,
    )


MAX_CAMERA_DISTANCE = 5.0  # m: a camera farther than this from the base (or the gripper) is a unit error


def save_samples(folder: Path, samples: list, *, mode: str, intrinsics: dict, board: dict) -> None:
    """Images (PNG) and everything detected in them, so `targo calibrate --from-samples` can re-solve."""
    import cv2

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    views = []
    for i, s in enumerate(samples):
        name = f"view_{i:03d}.png"
        if s.gray is not None:
            cv2.imwrite(str(folder / name), s.gray)
        views.append(
            {
                "image": name,
                "T_base_gripper": s.T_base_gripper.tolist(),
                "ids": s.ids.tolist(),
                "image_points": s.image_points.tolist(),
                "object_points": s.object_points.tolist(),
            }
        )
    _atomic_write(
        folder / "samples.json",
        json.dumps(
            {
                "schema": SCHEMA,
                "kind": "targo-hand-eye-samples",
                "mode": mode,
                "intrinsics": intrinsics,
                "board": board,
                "views": views,
            },
            indent=1,
        ),
    )


def load_samples(folder: Path) -> dict:
    path = Path(folder) / "samples.json"
    check_regular_file(path, "calibration samples")
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise CalibrationFileError(f"no samples in {str(folder)!r} ({path.name} missing)") from None
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as e:
        raise CalibrationFileError(f"{path} is not readable JSON: {e}") from None
    if not isinstance(doc, dict) or doc.get("kind") != "targo-hand-eye-samples" or doc.get("schema") != SCHEMA:
        raise CalibrationFileError(f"{path} is not a targo samples file of schema {SCHEMA}")
    _check_samples(doc, path)
    return doc


MAX_VIEWS, MAX_CORNERS = 1000, 10000  # bounded work on a samples file from outside


def _matrix(value, shape: tuple, what: str, path: Path) -> np.ndarray:
    try:
        a = np.asarray(value, float)
    except (TypeError, ValueError):
        raise CalibrationFileError(f"{path}: {what} is not numbers") from None
    if a.ndim != len(shape) or any(n is not None and a.shape[i] != n for i, n in enumerate(shape)):
        raise CalibrationFileError(
            f"{path}: {what} has shape {list(a.shape)}, expected {['N' if n is None else n for n in shape]}"
        )
    if not np.all(np.isfinite(a)):
        raise CalibrationFileError(f"{path}: {what} is not finite")
    return a


def _check_samples(doc: dict, path: Path) -> None:
    """Everything `solve_from_samples` reads, checked before OpenCV sees it: the mode, K, the board, and per
    view a rigid T_base_gripper and matching 3D/2D corner lists (at least 4)."""
    if doc.get("mode") not in ("eye-to-hand", "eye-in-hand"):
        raise CalibrationFileError(f"{path}: 'mode' is {doc.get('mode')!r}, not eye-to-hand or eye-in-hand")
    if not isinstance(doc.get("intrinsics"), dict) or "K" not in doc["intrinsics"]:
        raise CalibrationFileError(f"{path}: no 'intrinsics' with K")
    try:  # stored 3x3 (a flat 9 is read the same)
        K = np.asarray(doc["intrinsics"]["K"], float).reshape(-1)
    except (TypeError, ValueError):
        raise CalibrationFileError(f"{path}: intrinsics K is not a 3x3 matrix of numbers") from None
    K = _matrix(K, (9,), "intrinsics K", path)
    if K[0] <= 0 or K[4] <= 0:
        raise CalibrationFileError(f"{path}: intrinsics K has no positive focal lengths")
    if not isinstance(doc.get("board"), dict):
        raise CalibrationFileError(f"{path}: no 'board'")
    views = doc.get("views")
    if not isinstance(views, list) or not views:
        raise CalibrationFileError(f"{path}: 'views' is not a list of views")
    if len(views) > MAX_VIEWS:
        raise CalibrationFileError(f"{path}: {len(views)} views, more than {MAX_VIEWS}")
    for i, v in enumerate(views):
        where = f"view {i}"
        if not isinstance(v, dict):
            raise CalibrationFileError(f"{path}: {where} is not an object")
        T = _matrix(v.get("T_base_gripper"), (4, 4), f"{where} T_base_gripper", path)
        if rigid_violation(T, tol=1e-4):
            raise CalibrationFileError(f"{path}: {where} T_base_gripper is not a rigid transform")
        obj = _matrix(v.get("object_points"), (None, 3), f"{where} object_points", path)
        img = _matrix(v.get("image_points"), (None, 2), f"{where} image_points", path)
        ids = v.get("ids")
        if not isinstance(ids, list) or not all(isinstance(i, int) and not isinstance(i, bool) for i in ids):
            raise CalibrationFileError(f"{path}: {where} ids is not a list of corner numbers")
        if not 4 <= len(obj) <= MAX_CORNERS or len(img) != len(obj) or len(ids) != len(obj):
            raise CalibrationFileError(
                f"{path}: {where} needs 4 to {MAX_CORNERS} corners with as many object "
                f"points, image points and ids (has {len(obj)}, {len(img)}, {len(ids)})"
            )


def check_path(calibration: Path) -> Path:
    """Where `targo calibrate --check` keeps its latest result for a calibration file."""
    calibration = Path(calibration)
    return calibration.with_name(calibration.stem + ".check.json")


def write_check(calibration: Path, result: dict) -> Path:
    path = check_path(calibration)
    doc = {
        "schema": SCHEMA,
        "kind": "targo-hand-eye-check",
        "calibration": Path(calibration).name,
        "checked_at": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        **result,
    }
    _atomic_write(path, json.dumps(doc, indent=2))
    return path


def read_check(calibration: Path) -> dict | None:
    """The latest check of this calibration file, or None if there is none (or it cannot be read)."""
    try:
        check_regular_file(check_path(calibration), "calibration check")
        doc = json.loads(check_path(calibration).read_text())
    except (OSError, json.JSONDecodeError, TargoError):
        return None
    if not isinstance(doc, dict) or doc.get("kind") != "targo-hand-eye-check" or doc.get("schema") != SCHEMA:
        return None
    return doc
