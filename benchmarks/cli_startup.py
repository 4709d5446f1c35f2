"""`targo --help` start-up cost against a bare `import typer`, in CPU seconds (user + system) of the child
process, over alternating pairs so that both meet the same machine load. Prints JSON with the ratio of the
medians (the aim: at most 1.5).

    python benchmarks/cli_startup.py [--pairs 12]
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path


def _cpu(cmd: list[str]) -> float:
    """CPU seconds of one run of `cmd` (its user and system time, children included)."""
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _, status, usage = os.wait4(proc.pid, 0)
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"{' '.join(cmd)} failed")
    return usage.ru_utime + usage.ru_stime


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--pairs", type=int, default=12)
    a = ap.parse_args()
    exe = str(Path(sys.executable).with_name("targo"))
    help_cmd, typer_cmd = [exe, "--help"], [sys.executable, "-c", "import typer"]
    _cpu(help_cmd), _cpu(typer_cmd)  # warm the file cache
    helps, typers = [], []
    for _ in range(a.pairs):
        helps.append(_cpu(help_cmd))
        typers.append(_cpu(typer_cmd))
    h, t = statistics.median(helps), statistics.median(typers)
    print(
        json.dumps(
            {
                "benchmark": "cli_startup",
                "pairs": a.pairs,
                "targo_help_cpu_s": {"median": round(h, 4), "min": round(min(helps), 4), "max": round(max(helps), 4)},
                "import_typer_cpu_s": {
                    "median": round(t, 4),
                    "min": round(min(typers), 4),
                    "max": round(max(typers), 4),
                },
                "ratio": round(h / t, 2),
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
