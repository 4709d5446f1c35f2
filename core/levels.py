"""The occlusion level's definition, the levels of the paper's real-world protocol and the nine 0.1 bins of its
reports."""

from __future__ import annotations

import numpy as np

from targo.core.errors import UnknownNameError

LEVELS: dict[str, tuple[float, float]] = {"easy": (0.0, 0.3), "medium": (0.3, 0.6), "hard": (0.6, 0.9)}
BINS: tuple[tuple[float, float], ...] = tuple((round(i / 10, 1), round((i + 1) / 10, 1)) for i in range(9))
ROUNDS_PER_LEVEL = 10  # the paper: at least 10 rounds per level and planner


def occlusion_level(visible_pixels: int, alone_pixels: int) -> float:
    """OL = 1 - (target pixels visible in the scene) / (target pixels when the target alone is rendered)
    (paper §3); a target the camera cannot see even alone has no OL (raises)."""
    if alone_pixels <= 0:
        raise ValueError("the target is not in view even alone")
    return float(np.clip(1.0 - visible_pixels / alone_pixels, 0.0, 1.0))


def level_range(name: str) -> tuple[float, float]:
    try:
        return LEVELS[name.lower()]
    except KeyError:
        raise UnknownNameError("level", name, list(LEVELS)) from None


def level_of(ol: float) -> str | None:
    """The level whose half-open range holds `ol`, or None (OL >= 0.9 is out of the protocol)."""
    for name, (lo, hi) in LEVELS.items():
        if lo <= ol < hi:
            return name
    return None


def bin_of(ol: float) -> str | None:
    for lo, hi in BINS:
        if lo <= ol < hi:
            return f"[{lo:.1f}, {hi:.1f})"
    return None
