"""Time per stage of simulated trials (in-process, no recording unless --record). Prints JSON.

python benchmarks/trial_stages.py [--trials 10] [--level hard] [--seed 0] [--record]
"""

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

from targo.drivers.sim.objects import catalog
from targo.models.perception.registry import make_segmenter
from targo.models.planning.registry import make_planner
from targo.protocols.cell_config import build_cell, load_config
from targo.protocols.sim_operator import SimOperator
from targo.protocols.trial import TrialOptions, run_trial


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--level", default="hard")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--planner", default="targo-net")
    ap.add_argument("--record", action="store_true")
    a = ap.parse_args()
    t0 = time.perf_counter()
    cell = build_cell(load_config(None), seed=a.seed)
    build_s = time.perf_counter() - t0
    opts = TrialOptions(level=a.level, planner=a.planner, record=a.record)
    planner, segmenter, operator = (
        make_planner(a.planner),
        make_segmenter(opts.perception.segmenter),
        SimOperator(catalog()),
    )
    stages: dict[str, list[float]] = {}
    totals, outcomes, ious = [], {}, []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(a.trials):
            t = time.perf_counter()
            row = run_trial(
                cell,
                operator,
                planner,
                segmenter,
                opts,
                trial_id=f"b-{k:04d}",
                seed=a.seed + k,
                recording_path=Path(tmp) / f"b-{k:04d}.rrd",
                protocol_dir=Path(tmp),
            ).row
            totals.append(time.perf_counter() - t)
            outcomes[row.outcome] = outcomes.get(row.outcome, 0) + 1
            if row.mask_iou is not None:
                ious.append(row.mask_iou)
            for name, secs in row.stage_timings.items():
                stages.setdefault(name, []).append(secs)
    out = {"benchmark": "trial_stages", "level": a.level, "planner": a.planner, "trials": a.trials}
    out |= {"record": a.record, "cell_build_s": round(build_s, 3)}
    out["trial_total_s"] = {"median": round(statistics.median(totals), 3), "mean": round(statistics.mean(totals), 3)}
    out["stage_median_s"] = {k: round(statistics.median(v), 4) for k, v in stages.items()}
    out["stage_mean_s"] = {k: round(statistics.mean(v), 4) for k, v in stages.items()}
    out["stage_runs"] = {k: len(v) for k, v in stages.items()}
    out["outcomes"] = outcomes
    out["mask_iou"] = {"mean": round(statistics.mean(ious), 4), "min": round(min(ious), 4)} if ious else None
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
