"""The table of planners compared case by case, shared by `targo benchmark` and `targo protocol report`."""

from __future__ import annotations

from rich.table import Table

from targo.protocols.statistics import Comparisons

COLUMNS = ("easy", "medium", "hard", "all")


def comparison_table(comp: Comparisons, what: str = "same cases") -> Table:
    """One row per planner: reference - planner in points, its 95% interval, the exact McNemar p-value and
    the number of pairs, per level and overall."""
    t = Table(title=f"{comp.reference} against each planner ({what}): difference, 95% CI, McNemar p, pairs")
    t.add_column("planner")
    for lvl in COLUMNS:
        t.add_column(lvl, justify="right")
    for name, row in comp.against.items():
        cells = []
        for lvl in COLUMNS:
            r = row[lvl]
            if not r.cases or r.difference is None or r.difference_ci95 is None:
                cells.append("-")
                continue
            lo, hi = r.difference_ci95
            cells.append(
                f"{100 * r.difference:+.1f} ({100 * lo:+.1f}, {100 * hi:+.1f}) p={r.mcnemar_p:.3g} n={r.cases}"
            )
        t.add_row(name, *cells)
    return t
