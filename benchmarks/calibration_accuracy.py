"""Hand-eye calibration in the simulated cell: per-method error against the simulator's true camera pose (or
the true wrist mount). Prints JSON.
    python benchmarks/calibration_accuracy.py [--cell examples/sim-0.7.toml] [--mode eye-to-hand|eye-in-hand]
        [--poses 20] [--runs 8] [--seed 0]
A cell's [calibration] board_square / board_marker set the board (default: 30 mm squares, 22 mm markers).
"""

import argparse
import json
import statistics
import time
from dataclasses import replace

from targo.calibration.board import BoardSpec
from targo.calibration.calibrate import calibrate_cell, ground_truth_error
from targo.drivers.registry import driver_section
from targo.protocols.cell_config import build_cell, load_config


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--poses", type=int, default=20)
    ap.add_argument("--runs", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--mode", default="eye-to-hand", choices=["eye-to-hand", "eye-in-hand"])
    ap.add_argument("--cell", default=None, help="a simulated cell's config (default: the built-in 0.3 m cell)")
    a = ap.parse_args()
    config = load_config(a.cell)
    board = BoardSpec(square_length=config.calibration.board_square, marker_length=config.calibration.board_marker)
    if a.mode == "eye-in-hand":
        config = replace(config, camera=driver_section("camera", {"type": "sim-wrist"}))
    cell = build_cell(config, seed=a.seed)
    from targo.drivers.sim.panda import T_TCP_WRIST_CAM

    truth = T_TCP_WRIST_CAM if a.mode == "eye-in-hand" else cell.sim.T_base_cam
    per_method: dict[str, list[dict]] = {}
    best, times, views = [], [], []
    for k in range(a.runs):
        cell.sim.reset(seed=a.seed + k)
        t = time.perf_counter()
        run = calibrate_cell(cell, board, mode=a.mode, n_poses=a.poses, seed=a.seed + k, guesses=config.calibration)
        times.append(time.perf_counter() - t)
        views.append(len(run.samples))
        for r in run.solution.results:
            if r.ok:
                per_method.setdefault(r.method, []).append(
                    {**ground_truth_error(r.T, truth), "reprojection_px": r.reprojection_px}
                )
        best.append({"method": run.solution.best.method, **run.ground_truth_error})

    def summary(rows):
        return {
            k: {"mean": round(statistics.mean(r[k] for r in rows), 3), "max": round(max(r[k] for r in rows), 3)}
            for k in ("translation_mm", "rotation_deg", "reprojection_px")
            if k in rows[0]
        }

    print(
        json.dumps(
            {
                "benchmark": "calibration_accuracy",
                "cell": config.name,
                "arm": cell.sim.kin.name,
                "board_square_m": board.square_length,
                "mode": a.mode,
                "poses": a.poses,
                "runs": a.runs,
                "views_kept": views,
                "seconds_per_run": round(statistics.mean(times), 2),
                "kept_method": best,
                "kept": summary(best),
                "methods": {m: summary(rows) for m, rows in per_method.items()},
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
