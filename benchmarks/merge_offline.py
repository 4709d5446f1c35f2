"""One offline result from runs of different planners on the same cases: e.g. the networks re-measured with
new weights beside the analytic planner's earlier run on the same balanced set (its outcomes are a function
of the set and the code alone). Prints the merged JSON, with where each planner's table came from, and writes
its plot when `--plot STEM` is given.

    python benchmarks/merge_offline.py EARLIER.json LATER.json [--reference targo-net] [--plot STEM]

Each file is a `targo benchmark --json` result; a planner in several files is taken from the last one. The
files must hold the same cases in the same order (the same set or the same scenes and seed).
"""

import argparse
import json
import sys
from pathlib import Path

from targo.core.errors import TargoError
from targo.protocols.offline_benchmark import merge_results, plot


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("files", nargs="+", type=Path)
    ap.add_argument("--reference")
    ap.add_argument("--plot", type=Path, help="write STEM.png / .pdf / .svg")
    a = ap.parse_args()
    try:
        results = [json.loads(f.read_text()) for f in a.files]
        merged = merge_results(results, a.reference)
    except (OSError, ValueError, KeyError, TargoError) as e:
        sys.exit(f"merge_offline: {e}")
    merged["merged_from"] = [
        {"file": str(f), "planners": list(r["planners"]), "command": r.get("command")} for f, r in zip(a.files, results)
    ]
    merged.pop("command", None)
    if a.plot:
        plot(merged, a.plot)
    print(json.dumps(merged, indent=1))


if __name__ == "__main__":
    main()
