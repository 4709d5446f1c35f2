"""`targo drivers check`: bring each configured driver up on its own and exercise it without moving the arm.

camera: connect, one frame (resolution, share of valid depth, depth range); arm: connect, TCP pose and joints;
gripper: connect, activate, open, close, open (unless gripper motion is skipped). Each step is timed and a
failure is reported with its message, not raised, so one command shows everything that is wrong.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field

import numpy as np

from targo.core.teardown import disconnect_all
from targo.drivers.context import DriverContext
from targo.drivers.registry import DriverSection, make_driver


@dataclass
class CheckResult:
    kind: str
    type: str
    ok: bool
    detail: str
    seconds: float
    facts: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)


def _camera(d) -> tuple[str, dict]:
    f = d.capture()
    valid = f.depth > 0
    if not valid.any():
        raise RuntimeError("the frame has no valid depth")
    facts = {
        "width": int(f.depth.shape[1]),
        "height": int(f.depth.shape[0]),
        "valid_depth": round(float(valid.mean()), 4),
        "fx": round(f.intrinsics.fx, 2),
        "fy": round(f.intrinsics.fy, 2),
        "depth_range_m": [round(float(f.depth[valid].min()), 3), round(float(f.depth[valid].max()), 3)],
    }
    return f"{facts['width']}x{facts['height']}, {100 * facts['valid_depth']:.0f}% valid depth", facts


def _arm(d) -> tuple[str, dict]:
    T = d.tcp_pose()
    q = d.joint_positions()
    facts = {"tcp_xyz": np.round(T[:3, 3], 4).tolist(), "joints": np.round(np.asarray(q, float), 4).tolist()}
    return f"TCP at {facts['tcp_xyz']} m", facts


def _gripper(d, move: bool) -> tuple[str, dict]:
    if not move:
        return f"width {d.width():.4f} m (motion skipped)", {"width": round(d.width(), 4)}
    d.activate()
    d.open()
    opened = d.width()
    closed = d.grasp()
    d.open()
    facts = {
        "open_width": round(opened, 4),
        "closed_width": round(closed.width, 4),
        "object_detected": bool(closed.object_detected),
    }
    return (
        f"activated; open {opened:.4f} m, closed {closed.width:.4f} m"
        f"{' (object detected)' if closed.object_detected else ''}",
        facts,
    )


def check_drivers(
    sections: Sequence[DriverSection], context: DriverContext, move_gripper: bool = True
) -> list[CheckResult]:
    """One CheckResult per configured device, in the order given (the cell's camera, arm, gripper);
    `context`: what they share (the config's `driver_context`)."""
    results = []
    built = []
    for section in sections:
        kind = section.kind
        t = time.perf_counter()
        try:
            d = make_driver(section, context)
            built.append(d)
            d.connect()
            detail, facts = {"camera": _camera, "arm": _arm}.get(kind, lambda x: _gripper(x, move_gripper))(d)
            results.append(CheckResult(kind, section.type, True, detail, round(time.perf_counter() - t, 3), facts))
        except Exception as e:  # reported, not raised: the check's job is to show every failure
            results.append(
                CheckResult(kind, section.type, False, f"{type(e).__name__}: {e}", round(time.perf_counter() - t, 3))
            )
    disconnect_all(built)
    return results
