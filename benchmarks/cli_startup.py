"""`targo --help` start-up time (the CLI imports nothing heavy before a command runs). Prints JSON."""

import json
import statistics
import subprocess
import sys
import time
from pathlib import Path


def main(runs: int = 10) -> None:
    exe = str(Path(sys.executable).with_name("targo"))
    subprocess.run([exe, "--help"], capture_output=True, check=True)  # warm the file cache
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        subprocess.run([exe, "--help"], capture_output=True, check=True)
        times.append(time.perf_counter() - t)
    print(
        json.dumps(
            {
                "benchmark": "cli_startup",
                "command": "targo --help",
                "runs": runs,
                "median_s": round(statistics.median(times), 4),
                "min_s": round(min(times), 4),
                "max_s": round(max(times), 4),
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
