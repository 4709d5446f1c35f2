"""Labelled grasps per second per core of `targo datagen`, before and after the faster labeller (one process:
one core), on the same scenes. Prints JSON.

    python benchmarks/datagen_rate.py [--scenes 4] [--candidates 40] [--seed 0] [--audit]

A labelled grasp is one grasps_raw.csv row: a single-scene candidate tried at 6 yaws, or its clutter
counterpart (re-executed when the single scene succeeded). "before" is the labeller without pre-rejection
(every candidate simulated, 150 solver iterations: `--no-screen --solver-iterations 150`);
"screen" adds the geometric pre-rejection; "after" is today's default (the pre-rejection and 50 iterations).
The rows of the three runs are the same candidates, so their labels are compared one by one. `--audit`
also simulates every rejected candidate and counts those that succeed (the filter's check against the
physics; it should be 0).
"""

import argparse
import json
import tempfile
import time
from pathlib import Path

from targo.models.learning.datagen import DatagenConfig, generate_scene

RUNS = {
    "before": dict(screen=False, solver_iterations=150),
    "screen": dict(screen=True, solver_iterations=150),
    "after": dict(screen=True, solver_iterations=50),
}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=4)
    ap.add_argument("--candidates", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--audit", action="store_true")
    a = ap.parse_args()
    out: dict = {"benchmark": "datagen_rate", "scenes": a.scenes, "candidates_per_target": a.candidates, "seed": a.seed}
    rows: dict = {name: [] for name in RUNS}
    wall = {name: 0.0 for name in RUNS}
    counts: dict = {}
    for k in range(a.scenes):  # interleaved, so a change in the machine's load falls on every run alike
        for name, opts in RUNS.items():
            cfg = DatagenConfig(candidates=a.candidates, **opts)
            with tempfile.TemporaryDirectory() as d:
                t = time.perf_counter()
                rows[name] += generate_scene(k, Path(d), a.seed, cfg, counts if name == "after" else None)
                wall[name] += time.perf_counter() - t
    for name in RUNS:
        n = len(rows[name])
        out[name] = {
            **RUNS[name],
            "grasps_raw": n,
            "positives": sum(int(r["label"]) for r in rows[name]),
            "wall_s": round(wall[name], 2),
            "labelled_grasps_per_s_per_core": round(n / wall[name], 2),
            "scenes_per_min_per_core": round(60 * a.scenes / wall[name], 2),
        }
        if name != "before":
            out[name]["speed_up"] = round(wall["before"] / wall[name], 3)
            out[name]["labels_differing_from_before"] = sum(
                x["label"] != y["label"] for x, y in zip(rows["before"], rows[name])
            )
    decided = counts.get("collides", 0) + counts.get("empty", 0)
    tried = decided + counts.get("passed", 0)
    out["after"]["candidate_trials"] = tried
    out["after"]["pre_rejected"] = {
        "collides": counts.get("collides", 0),
        "empty": counts.get("empty", 0),
        "fraction": round(decided / tried, 4) if tried else None,
    }
    if a.audit:
        audit: dict = {}
        for k in range(a.scenes):
            with tempfile.TemporaryDirectory() as d:
                generate_scene(k, Path(d), a.seed, DatagenConfig(candidates=a.candidates), audit, audit=True)
        out["audit"] = {
            "rejected": audit["collides"] + audit["empty"],
            "rejected_but_succeeded": audit["rejected_but_succeeded"],
        }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
