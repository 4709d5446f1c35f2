"""How well the occlusion estimate (no ground truth) matches the simulator's exact OL. Every object with at
least 80 visible pixels and an exact OL below 0.9 in each of --scenes packed scenes is a target; masks are
the true visible masks, and with --segmenter also the prompt segmenter's mask from the operator's click.
Prints JSON.

    python benchmarks/occlusion_estimate.py [--scenes 200] [--seed 0] [--segmenter region-grow]
    python benchmarks/occlusion_estimate.py --objects train --fit     # refit OCCLUDED_EXTENT

--objects test (default) uses the 18 test objects; --objects train the training-object generator, which never
yields a test object. --fit prints the occluded extent with the least mean absolute error on those scenes:
fit it on training objects, report on test objects.
"""

import argparse
import json
import time

import numpy as np

from targo.core.levels import level_of
from targo.drivers.sim.objects import catalog, training_objects
from targo.drivers.sim.truth import sim_occlusion_levels
from targo.models.perception.clouds import object_pixels, task_points
from targo.models.perception.occlusion import OCCLUDED_EXTENT, estimate_occlusion
from targo.models.perception.registry import make_segmenter
from targo.models.perception.segmentation import Prompt, SegmentationError, operator_click
from targo.protocols.cell_config import build_cell, load_config


def summary(err: np.ndarray) -> dict:
    if len(err) == 0:
        return {"n": 0}
    return {
        "n": int(len(err)),
        "mae": round(float(np.abs(err).mean()), 4),
        "bias": round(float(err.mean()), 4),
        "p90_abs": round(float(np.quantile(np.abs(err), 0.9)), 4),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--objects", choices=("test", "train"), default="test")
    ap.add_argument("--segmenter", default=None)
    ap.add_argument("--fit", action="store_true")
    a = ap.parse_args()
    cell = build_cell(load_config(None), seed=a.seed)
    seg = make_segmenter(a.segmenter) if a.segmenter else None
    rows, times = [], []
    for k in range(a.scenes):
        r, t = _scene_rows(cell, a, k, seg)
        rows += r
        times += t
    fx = cell.camera.intrinsics.fx
    cell.disconnect()
    exact = np.array([r["exact"] for r in rows])
    out = {
        "objects": a.objects,
        "scenes": a.scenes,
        "targets": len(rows),
        "occluded_extent": OCCLUDED_EXTENT,
        "estimate": _report([r["estimate"] for r in rows], exact),
        "hull_only": _report([r["hull_only"] for r in rows], exact),
        "estimate_ms_median": round(1000 * float(np.median(times)), 1),
    }
    if seg is not None:
        ok = [r for r in rows if r["estimate_segmented"] is not None]
        out[f"{a.segmenter}_mask"] = summary(np.array([r["estimate_segmented"] - r["exact"] for r in ok]))
    if a.fit:
        grid = np.round(np.arange(0.0, 0.0301, 0.0002), 4)
        mae = [float(np.mean([abs(r["est"].with_extent(e, fx) - r["exact"]) for r in rows])) for e in grid]
        out["fit"] = {"occluded_extent": float(grid[int(np.argmin(mae))]), "mae": round(min(mae), 4)}
    print(json.dumps(out, indent=2))


def _scene_rows(cell, a, k: int, seg) -> tuple[list[dict], list[float]]:
    """Scene `k`: each target's exact OL beside the camera's estimate (from the true mask, and from the
    segmenter's where one is named), and the estimates' seconds."""
    world, objects = cell.sim, catalog(None)
    rng = np.random.default_rng([a.seed, k])
    world.reset(seed=[a.seed, k, 1])
    n = int(rng.integers(5, 9))
    chosen = (
        training_objects(rng, n)
        if a.objects == "train"
        else [objects[x] for x in rng.choice(sorted(objects), size=n, replace=False)]
    )
    world.place_packed(chosen, rng)
    exact = sim_occlusion_levels(world, min_visible=80)
    frame = cell.camera.capture()
    allowed = object_pixels(task_points(frame.depth, frame.intrinsics, cell.T_task_cam), cell.workspace)
    rows, times = [], []
    for uid, ol in exact.items():
        if ol >= 0.9:
            continue
        truth = frame.truth.segmentation == uid
        t = time.perf_counter()
        try:
            est = estimate_occlusion(frame.depth, frame.intrinsics, cell.T_task_cam, truth, cell.workspace)
        except SegmentationError:
            continue
        times.append(time.perf_counter() - t)
        row = {"exact": ol, "estimate": est.level, "hull_only": est.with_extent(0.0, frame.intrinsics.fx), "est": est}
        if seg is not None:
            try:
                mask = seg.segment(frame, Prompt(point=operator_click(truth)), allowed).mask
                row["estimate_segmented"] = estimate_occlusion(
                    frame.depth, frame.intrinsics, cell.T_task_cam, mask, cell.workspace
                ).level
            except SegmentationError:
                row["estimate_segmented"] = None
        rows.append(row)
    return rows, times


def _report(values, exact: np.ndarray) -> dict:
    """The estimate's error against the exact OL, overall and per level, and how often the level agrees."""
    levels = np.array([level_of(x) for x in exact])
    err = np.asarray(values) - exact
    return {
        "all": summary(err),
        **{lvl: summary(err[levels == lvl]) for lvl in ("easy", "medium", "hard")},
        "level_agreement": round(
            float(np.mean([level_of(x) == level_of(min(v, 0.899)) for x, v in zip(exact, values)])), 4
        ),
    }


if __name__ == "__main__":
    main()
