"""How well the occlusion estimate (no ground truth: visible cloud extruded to the table, hull projected)
matches the simulator's exact OL. Every object with at least 80 visible pixels and an exact OL below 0.9 in
each of --scenes packed scenes is a target; masks are the true visible masks, and with --segmenter also the
prompt segmenter's mask from the operator's click. Prints JSON.

    python benchmarks/occlusion_estimate.py [--scenes 200] [--seed 0] [--segmenter region-grow]
"""

import argparse
import json
import time

import numpy as np

from targo.config import build_cell, load_config
from targo.drivers.sim_objects import catalog
from targo.models.segmentation import Prompt, SegmentationError, make_segmenter, operator_click
from targo.models.perception import object_pixels, task_points
from targo.protocols.levels import level_of
from targo.protocols.occlusion import estimate_occlusion, sim_occlusion_levels


def summary(err: np.ndarray) -> dict:
    if len(err) == 0:
        return {"n": 0}
    return {"n": int(len(err)), "mae": round(float(np.abs(err).mean()), 4), "bias": round(float(err.mean()), 4),
            "p90_abs": round(float(np.quantile(np.abs(err), 0.9)), 4)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--segmenter", default=None)
    a = ap.parse_args()
    cell = build_cell(load_config(None), seed=a.seed)
    world, objects = cell.sim, catalog(None)
    names = sorted(objects)
    seg = make_segmenter(a.segmenter) if a.segmenter else None
    rows, times = [], []
    for k in range(a.scenes):
        rng = np.random.default_rng([a.seed, k])
        world.reset(seed=[a.seed, k, 1])
        chosen = [objects[n] for n in rng.choice(names, size=int(rng.integers(5, 9)), replace=False)]
        world.place_packed(chosen, rng)
        exact = sim_occlusion_levels(world, min_visible=80)
        frame = cell.camera.capture()
        allowed = object_pixels(task_points(frame.depth, frame.intrinsics, cell.T_task_cam), cell.workspace)
        for uid, ol in exact.items():
            if ol >= 0.9:
                continue
            truth = frame.extra["segmentation"] == uid
            t = time.perf_counter()
            try:
                est = estimate_occlusion(frame.depth, frame.intrinsics, cell.T_task_cam, truth,
                                         cell.workspace.table_z).level
            except SegmentationError:
                continue
            times.append(time.perf_counter() - t)
            row = {"scene": k, "object": world.bodies[uid].spec.name, "exact": ol, "estimate": est}
            if seg is not None:
                try:
                    mask = seg.segment(frame, Prompt(point=operator_click(truth)), allowed).mask
                    row["estimate_segmented"] = estimate_occlusion(frame.depth, frame.intrinsics, cell.T_task_cam,
                                                                   mask, cell.workspace.table_z).level
                except SegmentationError:
                    row["estimate_segmented"] = None
            rows.append(row)
    cell.disconnect()
    exact = np.array([r["exact"] for r in rows])
    err = np.array([r["estimate"] for r in rows]) - exact
    out = {"scenes": a.scenes, "targets": len(rows), "true_mask": summary(err),
           "by_level": {lvl: summary(err[[level_of(x) == lvl for x in exact]]) for lvl in ("easy", "medium", "hard")},
           "level_agreement": round(float(np.mean([level_of(r["exact"]) == level_of(min(r["estimate"], 0.899))
                                                   for r in rows])), 4),
           "estimate_ms_median": round(1000 * float(np.median(times)), 1)}
    if seg is not None:
        ok = [r for r in rows if r["estimate_segmented"] is not None]
        out[f"{a.segmenter}_mask"] = summary(np.array([r["estimate_segmented"] - r["exact"] for r in ok]))
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
