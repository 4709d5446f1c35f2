"""The benchmark's statistics: a success rate's 95% interval, and two planners compared on the same cases.

Every planner meets the same cases, so two planners' outcomes are pairs. What tells them apart is the
discordant pairs (one succeeds where the other fails): the exact McNemar test is the two-sided binomial test
of those pairs against an even split, and the difference of the two success rates gets Newcombe's interval
for paired proportions (his method 10: built from the two Wilson intervals and the pairs' correlation), which
stays inside [-1, 1] and is sound at small counts, where a Wald interval is not.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field

Z95 = 1.959964


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """95% Wilson score interval of a binomial proportion (sound at small n and at 0 or 1)."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def mcnemar_exact(b: int, c: int) -> float:
    """Two-sided exact McNemar p-value of `b` and `c` discordant pairs (1.0 when there are none)."""
    from scipy.stats import binomtest

    if b + c == 0:
        return 1.0
    return float(binomtest(b, b + c, 0.5, alternative="two-sided").pvalue)


def paired_difference_interval(a: int, b: int, c: int, d: int, z: float = Z95) -> tuple[float, float]:
    """Newcombe's 95% interval (method 10) of p1 - p2 from paired counts: `a` both succeed, `b` only the
    first, `c` only the second, `d` neither."""
    n = a + b + c + d
    if n == 0:
        return (-1.0, 1.0)
    p1, p2 = (a + b) / n, (a + c) / n
    l1, u1 = wilson_interval(a + b, n, z)
    l2, u2 = wilson_interval(a + c, n, z)
    margins = (a + b) * (c + d) * (a + c) * (b + d)
    # the correlation of the pairs (0 where a margin is empty and it is undefined)
    phi = (a * d - b * c) / math.sqrt(margins) if margins else 0.0
    diff = p1 - p2
    lower = diff - math.sqrt(max(0.0, (p1 - l1) ** 2 - 2 * phi * (p1 - l1) * (u2 - p2) + (u2 - p2) ** 2))
    upper = diff + math.sqrt(max(0.0, (u1 - p1) ** 2 - 2 * phi * (u1 - p1) * (p2 - l2) + (p2 - l2) ** 2))
    return (max(-1.0, lower), min(1.0, upper))


@dataclass(frozen=True)
class PairedComparison:
    """Two planners on the same cases: both rates, the difference first - second with its 95% interval
    (None without cases), the discordant pairs and the exact McNemar p-value."""

    cases: int
    gsr_first: float | None
    gsr_second: float | None
    difference: float | None
    difference_ci95: list[float] | None
    only_first: int
    only_second: int
    mcnemar_p: float

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Comparisons:
    """Every planner against the reference, per level and "all" (a result file's `comparisons`)."""

    reference: str | None
    against: dict[str, dict[str, PairedComparison]] = field(default_factory=dict)
    difference: str | None = None  # what a difference is: "<reference> - planner"
    repeated: dict[str, int] | None = None  # a planner's second trials of a scene, left out (protocols only)

    def to_dict(self) -> dict:
        out = {
            "reference": self.reference,
            "difference": self.difference,
            "against": {n: {lvl: c.to_dict() for lvl, c in row.items()} for n, row in self.against.items()},
        }
        return out | ({"repeated": self.repeated} if self.repeated is not None else {})

    @classmethod
    def from_dict(cls, d: dict) -> Comparisons:
        """As a result file holds it."""
        against = {n: {lvl: PairedComparison(**c) for lvl, c in row.items()} for n, row in d["against"].items()}
        return cls(d.get("reference"), against, d.get("difference"), d.get("repeated"))


def paired_comparison(first: Sequence[bool], second: Sequence[bool]) -> PairedComparison:
    """`first` against `second`, outcomes of the same cases in the same order."""
    if len(first) != len(second):
        raise ValueError(f"paired outcomes of unequal length: {len(first)} and {len(second)}")
    a = sum(1 for x, y in zip(first, second) if x and y)
    b = sum(1 for x, y in zip(first, second) if x and not y)
    c = sum(1 for x, y in zip(first, second) if y and not x)
    d = len(first) - a - b - c
    n = len(first)
    lo, hi = paired_difference_interval(a, b, c, d)
    return PairedComparison(
        cases=n,
        gsr_first=round((a + b) / n, 4) if n else None,
        gsr_second=round((a + c) / n, 4) if n else None,
        difference=round((b - c) / n, 4) if n else None,
        difference_ci95=[round(lo, 4), round(hi, 4)] if n else None,
        only_first=b,
        only_second=c,
        mcnemar_p=float(f"{mcnemar_exact(b, c):.4g}"),  # 4 significant digits: small p-values stay readable
    )
