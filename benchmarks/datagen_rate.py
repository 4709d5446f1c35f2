"""Labelled grasps per second per core of `targo datagen` (one worker process: one core). Prints JSON.

    python benchmarks/datagen_rate.py [--scenes 4] [--candidates 40] [--seed 0]

A labelled grasp is one grasps_raw.csv row: a single-scene candidate tried at 6 yaws, or its clutter
counterpart (re-executed when the single scene succeeded).
"""

import argparse
import json
import tempfile
import time
from pathlib import Path

from targo.models.datagen import DatagenConfig, generate


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=4)
    ap.add_argument("--candidates", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        t = time.perf_counter()
        s = generate(Path(d), a.scenes, a.seed, workers=1, cfg=DatagenConfig(candidates=a.candidates))
        wall = time.perf_counter() - t
    print(json.dumps({"benchmark": "datagen_rate", "scenes": a.scenes, "candidates_per_target": a.candidates,
                      **s, "wall_s": round(wall, 2), "labelled_grasps_per_s_per_core": round(s["grasps_raw"] / wall, 2),
                      "scenes_per_min_per_core": round(60 * a.scenes / wall, 2)}, indent=2))


if __name__ == "__main__":
    main()
