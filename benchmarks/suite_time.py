"""How long CI takes on a fresh clone of this commit: clones the repository into a temporary folder, runs
`bash .ci/run` there (the install, ruff, mypy and `make test`), and writes what pytest reported and the
wall times as JSON (the README's suite figure is written from it by `python -m targo.doc_tables`).

    python benchmarks/suite_time.py --out benchmarks/results/suite_time_DATE.json

The load average at the start says whether the machine was quiet; the run's output is kept beside the
JSON only when CI fails (`--out` with .log).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# pytest's last line: "513 passed, 12 warnings in 309.11s (0:05:09)"
SUMMARY = re.compile(r"(\d+) passed(?:, (\d+) failed)?.* in ([\d.]+)s")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args()
    commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True)
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        clone = Path(tmp) / "clone"
        subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
        t = time.monotonic()
        ci = subprocess.run(["bash", ".ci/run"], cwd=clone, capture_output=True, text=True)
        wall = time.monotonic() - t
    found = SUMMARY.findall(ci.stdout)
    if ci.returncode != 0 or not found:
        a.out.with_suffix(".log").write_text(ci.stdout + ci.stderr)
        print(f"suite_time: CI failed (exit {ci.returncode}); output in {a.out.with_suffix('.log')}", file=sys.stderr)
        return 1
    passed, _, seconds = found[-1]
    doc = {
        "benchmark": "suite_time",
        "date": datetime.date.today().isoformat(),
        "commit": commit.stdout.strip(),
        "tests": int(passed),
        "pytest_s": round(float(seconds), 1),
        "ci_s": round(wall, 1),
        "load_average_at_start": round(load, 2),
        "cpu_count": os.cpu_count(),
    }
    a.out.write_text(json.dumps(doc, indent=2) + "\n")
    print(json.dumps(doc, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
