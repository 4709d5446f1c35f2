"""Occlusion levels of the paper's real-world protocol and the nine 0.1 bins of its reports."""

from __future__ import annotations

from targo.core.errors import UnknownNameError

LEVELS: dict[str, tuple[float, float]] = {"easy": (0.0, 0.3), "medium": (0.3, 0.6), "hard": (0.6, 0.9)}
BINS: tuple[tuple[float, float], ...] = tuple((round(i / 10, 1), round((i + 1) / 10, 1)) for i in range(9))
ROUNDS_PER_LEVEL = 10  # the paper: at least 10 rounds per level and planner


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
