"""Crash safety of a protocol: `kill -9` a recording `targo run-trial` at random times, again and again, and
check after every kill what the README promises: every row parses, trial ids are unique and continuous, every
finished recording verifies (`rerun rrd verify`), and the next run works (it removes the killed trial's
unfinished .partial recording). Prints JSON.

    python benchmarks/crash_safety.py --kills 100 --logs /tmp/crash
"""

import argparse
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from targo.protocols.tracker import Tracker


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--kills", type=int, default=100)
    ap.add_argument("--logs", type=Path, default=None, help="Logs folder (default: a temporary one).")
    ap.add_argument("--min-s", type=float, default=2.0, help="Earliest kill after the start, s.")
    ap.add_argument("--max-s", type=float, default=9.0, help="Latest kill after the start, s.")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    logs = a.logs or Path(tempfile.mkdtemp(prefix="targo-crash-"))
    shutil.rmtree(logs / "crash", ignore_errors=True)
    env = {**os.environ, "HOME": os.environ.get("HOME") or tempfile.mkdtemp()}
    rerun = str(Path(sys.executable).with_name("rerun"))
    targo = [sys.executable, "-m", "targo", "run-trial", "--level", "easy", "--protocol", "crash", "--logs", str(logs)]
    rng = random.Random(a.seed)
    problems: list[str] = []
    kills = mid_write = 0
    started = time.time()
    for k in range(a.kills):
        p = subprocess.Popen(
            [*targo, "--trials", "50", "--seed", str(1000 * k)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env=env,
            start_new_session=True,
        )
        time.sleep(rng.uniform(a.min_s, a.max_s))
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            kills += 1
        p.wait()
        problems += check(logs / "crash", rerun, env, k)
        mid_write += len(list((logs / "crash" / "recordings").glob("*.partial")))
    problems += _after_the_kills(targo, logs, rerun, env, a.kills)
    rows = Tracker(logs / "crash").rows()
    every = sorted(str(f) for f in (logs / "crash" / "recordings").glob("*.rrd"))
    print(
        json.dumps(
            {
                "benchmark": "crash_safety",
                "kills": kills,
                "runs": a.kills + 1,
                "rows": len(rows),
                "recordings_verified": len(every),
                "unfinished_recordings_seen_after_kills": mid_write,
                "problems": problems,
                "minutes": round((time.time() - started) / 60, 1),
                "logs": str(logs),
            },
            indent=2,
        )
    )


def _after_the_kills(targo: list, logs: Path, rerun: str, env: dict, kills: int) -> list[str]:
    """The next run works and leaves no unfinished recording behind, and every recording verifies."""
    problems = []
    final = subprocess.run([*targo, "--trials", "1", "--seed", "999999"], capture_output=True, text=True, env=env)
    if final.returncode != 0:
        problems.append(f"the run after the kills failed: {final.stderr.strip()[-300:]}")
    problems += check(logs / "crash", rerun, env, kills)
    left = sorted(p.name for p in (logs / "crash" / "recordings").glob("*.partial"))
    if left:
        problems.append(f"unfinished recordings left after a good run: {left}")
    every = sorted(str(f) for f in (logs / "crash" / "recordings").glob("*.rrd"))
    v = subprocess.run([rerun, "rrd", "verify", *every], capture_output=True, text=True, env=env) if every else None
    if v is not None and v.returncode != 0:
        problems.append(f"rrd verify of every recording failed: {v.stderr.strip()[-300:]}")
    return problems


def check(directory: Path, rerun: str, env: dict, k: int) -> list[str]:
    """What must hold after a kill: rows parse, ids 1..n in order, each row's recording exists and verifies."""
    out = []
    try:
        rows = Tracker(directory).rows()
    except Exception as e:  # the benchmark's finding, reported, not raised
        return [f"after kill {k}: the rows do not parse: {e}"]
    ids = [int(r.trial_id.rsplit("-", 1)[1]) for r in rows]
    if ids != list(range(1, len(ids) + 1)):
        out.append(f"after kill {k}: trial ids are not 1..{len(ids)}: {ids[-5:]}")
    files = [directory / r.recording for r in rows if r.recording]
    missing = [str(f) for f in files if not f.is_file()]
    if missing:
        out.append(f"after kill {k}: recordings missing: {missing[:3]}")
    new = [str(f) for f in files if f.is_file()][-3:]  # the newest ones (the older ones were checked before)
    if new:
        v = subprocess.run([rerun, "rrd", "verify", *new], capture_output=True, text=True, env=env)
        if v.returncode != 0:
            out.append(f"after kill {k}: rrd verify failed: {v.stderr.strip()[-300:]}")
        for f in new:  # `rrd verify` passes an empty file: each must hold the trial it records
            why = lacks_data(Path(f))
            if why:
                out.append(f"after kill {k}: {f} {why}")
    return out


TRIAL_ENTITIES = ("/world/camera/image/rgb", "/depth", "/summary", "/events")


def lacks_data(path: Path) -> str | None:
    """Why a finished recording does not hold its trial (its frame, depth, summary and events), or None."""
    from rerun.chunk import RrdReader

    try:
        found = {str(c.entity_path) for c in RrdReader(str(path)).store().stream().collect().stream()}
    except Exception as e:
        return f"cannot be read: {type(e).__name__}: {e}"
    gone = [e for e in TRIAL_ENTITIES if e not in found]
    return f"holds no {', '.join(gone)}" if gone else None


if __name__ == "__main__":
    main()
