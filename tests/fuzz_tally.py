"""The outcomes of a long fuzz run (`make test-slow`), with the examples that took over a minute: printed, and,
when `benchmarks/slow_suite.py` runs the slow tests, written as JSON into the folder `$TARGO_FUZZ_COUNTS` names,
so the manual's robustness table is written from what the run counted (`python -m targo.doc_tables`)."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

HANG_S = 60.0


class Tally:
    """Counts per outcome for one fuzzed input; `add` each example's outcome with the time it started."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.counts: dict[str, int] = {}
        self.hangs = 0
        self._t0 = time.monotonic()

    def add(self, outcome: str, started: float) -> None:
        self.counts[outcome] = self.counts.get(outcome, 0) + 1
        if time.perf_counter() - started > HANG_S:
            self.hangs += 1

    def restart(self) -> None:
        """Count the seconds from now (a run that waited for another's)."""
        self._t0 = time.monotonic()

    def get(self, outcome: str) -> int:
        return self.counts.get(outcome, 0)

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def report(self, capsys) -> None:
        """Print the counts past pytest's capture and write them where the slow-suite benchmark collects them."""
        seconds = round(time.monotonic() - self._t0, 1)
        with capsys.disabled():
            print(f"\n{self.name} fuzz: {self.total} examples, {self.counts}, {self.hangs} hangs (> 60 s), {seconds} s")
        folder = os.environ.get("TARGO_FUZZ_COUNTS")
        if folder:
            doc = {"input": self.name, "examples": self.total, "counts": self.counts, "hangs": self.hangs}
            doc["seconds"] = seconds
            (Path(folder) / f"{self.name}.json").write_text(json.dumps(doc, indent=2) + "\n")
