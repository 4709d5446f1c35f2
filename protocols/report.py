"""Where a protocol stands and how well each planner did: counts against the paper's 10 rounds per level,
success rates with 95% Wilson score intervals, and planners compared on the trials they share."""

from __future__ import annotations

from collections import defaultdict

from targo.core.levels import BINS, LEVELS, ROUNDS_PER_LEVEL, bin_of
from targo.protocols.statistics import Comparisons, PairedComparison, paired_comparison, wilson_interval
from targo.protocols.tracker import TrialRow


def _key(row: TrialRow) -> tuple[str, str]:
    return (row.level or "any", row.planner)


def status(rows: list[TrialRow], target: int = ROUNDS_PER_LEVEL) -> list[dict]:
    """Per level and planner: trials judged, aborted, and how many remain to reach `target`."""
    judged: dict = defaultdict(int)
    aborted: dict = defaultdict(int)
    rows = [r for r in rows if r.outcome != "dry-run"]  # rehearsals count for nothing
    planners = sorted({r.planner for r in rows})
    for r in rows:
        (aborted if r.outcome == "aborted" else judged)[_key(r)] += 1
    out = []
    for planner in planners:
        for level in (*LEVELS, "any"):
            k = (level, planner)
            if level == "any" and k not in judged and k not in aborted:
                continue
            out.append(
                {
                    "level": level,
                    "planner": planner,
                    "trials": judged[k],
                    "aborted": aborted[k],
                    "target": target,
                    "remaining": max(0, target - judged[k]),
                }
            )
    return out


def _rate(succ: int, n: int) -> dict:
    lo, hi = wilson_interval(succ, n)
    return {
        "trials": n,
        "successes": succ,
        "success_rate": (succ / n) if n else None,
        "ci95": [round(lo, 4), round(hi, 4)],
    }


def report(rows: list[TrialRow]) -> dict:
    """Success rates per level and planner, per 0.1 occlusion bin, and the failure reasons."""
    by_level: dict = defaultdict(lambda: [0, 0])
    by_bin: dict = defaultdict(lambda: [0, 0])
    reasons: dict = defaultdict(lambda: defaultdict(int))
    aborted: dict = defaultdict(int)
    for r in rows:
        planner = r.planner
        if r.outcome == "dry-run":
            continue
        if r.outcome == "aborted":
            aborted[planner] += 1
            continue
        ok = r.outcome == "success"
        cell = by_level[_key(r)]
        cell[0] += ok
        cell[1] += 1
        b = bin_of(r.occlusion_level) if r.occlusion_level is not None else None
        if b:
            by_bin[(b, planner)][0] += ok
            by_bin[(b, planner)][1] += 1
        if not ok:
            reasons[planner][r.failure_reason or "unknown"] += 1
    rank = {name: i for i, name in enumerate((*LEVELS, "any"))}
    levels = [
        {"level": lvl, "planner": p, **_rate(s, n)}
        for (lvl, p), (s, n) in sorted(by_level.items(), key=lambda kv: (kv[0][1], rank.get(kv[0][0], 99)))
    ]
    order = {f"[{lo:.1f}, {hi:.1f})": i for i, (lo, hi) in enumerate(BINS)}
    bins = [
        {"bin": b, "planner": p, **_rate(s, n)}
        for (b, p), (s, n) in sorted(by_bin.items(), key=lambda kv: (kv[0][1], order[kv[0][0]]))
    ]
    return {
        "levels": levels,
        "bins": bins,
        "failure_reasons": {p: dict(v) for p, v in reasons.items()},
        "aborted": dict(aborted),
        "total_trials": len(rows),
    }


def compare_trials(rows: list[TrialRow], reference: str | None = None) -> Comparisons:
    """Each planner against `reference` (default: targo-net when it ran, else the first planner by name) on
    the trials both ran with the same level and seed (the same scene and target): per level and overall, the
    difference reference - planner with its 95% interval and the exact McNemar p-value. Aborted and dry-run
    trials pair with nothing; a planner's second trial of the same level and seed is left out."""
    outcomes: dict[str, dict[tuple[str, int], bool]] = defaultdict(dict)
    repeated: dict[str, int] = defaultdict(int)
    for r in rows:
        if r.outcome in ("dry-run", "aborted") or r.seed is None:
            continue
        key = (r.level or "any", r.seed)
        mine = outcomes[r.planner]
        if key in mine:
            repeated[r.planner] += 1
            continue
        mine[key] = r.outcome == "success"
    names = sorted(outcomes)
    if not names:
        return Comparisons(reference, {}, None, {})
    ref = reference or ("targo-net" if "targo-net" in names else names[0])
    if ref not in outcomes:
        raise ValueError(f"the reference planner {ref!r} has no judged trials")
    against: dict[str, dict[str, PairedComparison]] = {}
    for name in names:
        if name == ref:
            continue
        shared = sorted(set(outcomes[ref]) & set(outcomes[name]))
        row = {}
        for level in (*LEVELS, "all"):
            keys = [k for k in shared if level == "all" or k[0] == level]
            row[level] = paired_comparison([outcomes[ref][k] for k in keys], [outcomes[name][k] for k in keys])
        against[name] = row
    return Comparisons(ref, against, f"{ref} - planner", dict(repeated))
