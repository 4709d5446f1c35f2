"""How long `make test-slow` takes and what its fuzzers counted: runs the slow tests in this working tree on both
cores (as `make test-slow` does), collects each test's time from pytest's JUnit report and the fuzzers' counts
(written where `$TARGO_FUZZ_COUNTS` points, see tests/fuzz_tally.py), and writes them as JSON; the README's
sentence and the manual's robustness table are written from it by `python -m targo.doc_tables`.

    python benchmarks/slow_suite.py --out benchmarks/results/slow_suite_DATE.json

A run with a failed test writes pytest's output beside the JSON (.log) and no JSON.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _git(*args: str) -> str:
    return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()


def _cases(junit: Path) -> list[dict]:
    """Each test case of the JUnit report: its id, seconds and whether it passed."""
    cases = []
    for case in ET.parse(junit).getroot().iter("testcase"):  # our own pytest's report, not a file from outside
        failed = any(child.tag in ("failure", "error") for child in case)
        name = f"{case.get('classname', '')}::{case.get('name', '')}"
        cases.append({"test": name, "seconds": round(float(case.get("time", 0)), 1), "passed": not failed})
    return cases


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args()
    load = os.getloadavg()[0]
    commit, clean = _git("rev-parse", "HEAD"), _git("status", "--porcelain") == ""  # the tree the tests run on
    with tempfile.TemporaryDirectory() as tmp:
        junit, counts = Path(tmp) / "junit.xml", Path(tmp) / "counts"
        counts.mkdir()
        cmd = [sys.executable, "-m", "pytest", "-q", "-m", "slow", "-n", "auto", "--dist", "worksteal"]
        t = time.monotonic()
        run = subprocess.run(
            [*cmd, f"--junitxml={junit}"], cwd=ROOT, capture_output=True, text=True,
            env={**os.environ, "TARGO_FUZZ_COUNTS": str(counts)},
        )  # fmt: skip
        wall = time.monotonic() - t
        cases = _cases(junit) if junit.exists() else []
        fuzz = [json.loads(f.read_text()) for f in sorted(counts.glob("*.json"))]
    if run.returncode != 0 or not cases or not all(c["passed"] for c in cases):
        a.out.with_suffix(".log").write_text(run.stdout + run.stderr)
        print(
            f"slow_suite: a test failed (exit {run.returncode}); output in {a.out.with_suffix('.log')}", file=sys.stderr
        )
        return 1
    doc = {
        "benchmark": "slow_suite",
        "date": datetime.date.today().isoformat(),
        "commit": commit,
        "tree_clean": clean,
        "tests": len(cases),
        "wall_s": round(wall, 1),
        "load_average_at_start": round(load, 2),
        "cpu_count": os.cpu_count(),
        "slowest": sorted(cases, key=lambda c: -c["seconds"])[:5],
        "fuzz": fuzz,
    }
    a.out.write_text(json.dumps(doc, indent=2) + "\n")
    print(json.dumps(doc, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
