"""What must hold before a real cell moves for a trial, and what only deserves a warning.

The simulated cell always passes: its camera pose is the simulator's. A real cell needs an eye-to-hand
calibration file; it warns when that file is old (counted from the file, or from its latest passed
`targo calibrate --check`), when that check failed, when the file was made on another cell, or when the
camera's intrinsics are not the ones it was solved with.
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path

import numpy as np

from targo.calibration.files import read_check
from targo.core.errors import ConfigError, NotReadyError
from targo.drivers.cell import Cell
from targo.protocols.sim_operator import SimOperator


def _when(text: str | None) -> _dt.datetime | None:
    if text is None:
        return None
    try:
        t = _dt.datetime.fromisoformat(text)
    except (TypeError, ValueError):
        return None
    return t if t.tzinfo else t.replace(tzinfo=_dt.UTC)


def ready_to_move(cell: Cell, max_age_days: float = 30.0, now: _dt.datetime | None = None) -> list[str]:
    """Raise NotReadyError if the cell may not move; otherwise return the warnings to show first."""
    if cell.sim is not None:
        return []

    if cell.calibration is None:
        where = (
            f"its calibration file {cell.calibration_path} does not exist"
            if cell.calibration_path
            else "no calibration file is set ([cell] calibration, or --calibration)"
        )
        raise NotReadyError(f"refusing to move cell {cell.name!r}: {where}; run `targo calibrate --cell ...` first")
    if cell.T_base_cam is None:
        raise NotReadyError(
            f"refusing to move cell {cell.name!r}: {cell.calibration_path} is an "
            f"{cell.calibration.mode} calibration; trials need the fixed camera's (eye-to-hand)"
        )
    now = now or _dt.datetime.now(_dt.UTC)
    calib, warnings = cell.calibration, []
    check = read_check(Path(calib.path))
    made = _when(calib.created_at)
    checked = _when(check.get("checked_at")) if check else None
    if check is not None and (made is None or checked is None or checked < made):
        check = None  # a check of an earlier file with the same name
    if check is not None and not check.get("passed"):
        warnings.append(
            f"the latest check of {cell.calibration_path} failed ({checked:%Y-%m-%d}): reprojection "
            f"{check.get('reprojection_px', float('nan')):.2f} px, spread {check.get('spread_mm', float('nan')):.1f} mm; "
            "re-run `targo calibrate`"
        )
    valid_since = (
        max(t for t in (made, checked if check and check.get("passed") else None) if t is not None) if made else None
    )
    if valid_since is None:
        warnings.append(f"{cell.calibration_path} does not say when it was made")
    else:
        age = (now - valid_since).total_seconds() / 86400
        if age > max_age_days:
            warnings.append(
                f"{cell.calibration_path} was last made or checked {age:.0f} days ago (limit "
                f"{max_age_days:g}): run `targo calibrate --check {cell.calibration_path}`"
            )
    if calib.cell not in (None, "offline", cell.name):
        warnings.append(f"{cell.calibration_path} was made on cell {calib.cell!r}, this is {cell.name!r}")
    intr = calib.intrinsics or {}
    now_i = cell.camera.intrinsics
    if intr and (
        (intr.get("width"), intr.get("height")) != (now_i.width, now_i.height)
        or not np.allclose(np.asarray(intr.get("K"), float).reshape(3, 3), now_i.K, rtol=0.01)
    ):
        warnings.append(f"the camera's intrinsics differ from those {cell.calibration_path} was solved with")
    return warnings


def check_protocol_name(protocol: str, dry_run: bool) -> None:
    """Names ending in -dry-run hold the rehearsals of --dry-run: judged trials never go there."""
    if protocol.endswith("-dry-run") and not dry_run:
        raise ConfigError(
            f"protocol names ending in -dry-run hold the rehearsals of --dry-run; {protocol!r} would mix judged "
            f"trials into them (use --protocol {protocol[: -len('-dry-run')]!r} --dry-run, or another name)"
        )


def trial_cell_warnings(cell: Cell, max_age_days: float = 30.0) -> list[str]:
    """Raise if the cell cannot run trials (a wrist camera, an eye-in-hand calibration, a sim cell without
    the sim camera's ground truth) or a real cell may not move (`ready_to_move`); else its warnings."""
    if cell.camera.mount != "fixed":
        raise ConfigError(
            "trials use the fixed side-view camera; a wrist camera is for `targo calibrate --mode eye-in-hand`"
        )
    if cell.calibration and cell.calibration.mode != "eye-to-hand":
        raise ConfigError(
            f"{cell.calibration_path} is an {cell.calibration.mode} calibration; the trial camera is fixed (eye-to-hand)"
        )
    if cell.sim is not None:
        SimOperator.check_cell(cell)
    return ready_to_move(cell, max_age_days)
