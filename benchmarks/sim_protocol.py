"""The sim protocol table: `targo run-trial` at each level for each planner, the same seeds for all, then
`targo protocol report`. Prints JSON (successes / trials per planner and level, with Wilson intervals).

    python benchmarks/sim_protocol.py [--trials 10] [--seed 1000] [--planner antipodal --planner targo-net ...]
        [--checkpoint PLANNER=FILE ...] [--logs DIR] [--threads 1] [--cell CELL.toml] [--workspace-size 0.7]
        [--report-only] [--keep-finished] [--jobs 2]

Trial k of a level uses seed S + k, so every planner meets the same scenes and targets. Rows land in
`<logs>/sim-<planner>-<level>/trials.csv`; re-running writes each folder afresh, except with
`--keep-finished` a folder that already holds this run's trials (its seeds) planned with the weights a run would load
now (a long run taken up where it stopped; a planner with a new file runs again).
`--jobs N` runs N planner-level runs side by side (one core each). The
JSON ends with the planners compared trial by trial (`targo protocol report --compare` over every folder of
the planners named: difference against TARGO-Net, 95% interval, exact McNemar p). `--report-only` runs no
trial and reports the folders already there (runs made side by side, one planner set each).
"""

import argparse
import csv
import json
import os
import shutil
import subprocess
import sys
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from targo.models.networks.checkpoints import load_checkpoint
from targo.models.planning.registry import default_checkpoint


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--planner", action="append")
    ap.add_argument("--checkpoint", action="append", default=[])
    ap.add_argument("--logs", default="logs/sim-protocol")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--levels", default="easy,medium,hard")
    ap.add_argument("--cell", help="a sim cell.toml (layout, camera noise, perception settings)")
    ap.add_argument("--workspace-size", type=float, help="run-trial --workspace-size")
    ap.add_argument("--report-only", action="store_true", help="report the folders already in --logs")
    ap.add_argument("--keep-finished", action="store_true", help="keep a folder that holds its --trials rows")
    ap.add_argument("--jobs", type=int, default=1, help="planner-level runs side by side")
    a = ap.parse_args()
    given = dict(c.split("=", 1) for c in a.checkpoint)
    planners = a.planner or ["antipodal", "vgn", "giga", "targo-net"]
    env = dict(os.environ, OMP_NUM_THREADS=str(a.threads), MKL_NUM_THREADS=str(a.threads))
    targo = [sys.executable, "-m", "targo"]
    out = {
        "trials_per_level": a.trials,
        "seed": a.seed,
        "cell": Path(a.cell).read_text() if a.cell else "built-in sim cell",
        "workspace_size": a.workspace_size,
        "planners": {},
    }
    units = [(planner, level) for planner in planners for level in a.levels.split(",")]
    with ThreadPoolExecutor(max(1, a.jobs)) as pool:  # each unit is its own `targo run-trial` process
        done = list(pool.map(lambda u: _unit(targo, a, *u, given, env), units))
    for (planner, level), res in zip(units, done):
        if res is not None:
            out["planners"].setdefault(planner, {})[level] = res
    comparisons = _comparisons(targo, a, planners)
    if comparisons is not None:
        out["comparisons"] = comparisons
    print(json.dumps(out, indent=2))


def _unit(targo: list, a, planner: str, level: str, given: dict, env: dict) -> dict | None:
    """One planner's trials at one level, run (or kept, or only reported) and reported."""
    protocol = f"sim-{planner}-{level}"
    trials = Path(a.logs) / protocol / "trials.csv"
    if a.report_only or (
        a.keep_finished and _finished(trials, a.trials, a.seed, given.get(planner) or default_checkpoint(planner))
    ):
        return _level_result(targo, protocol, level, a.logs, env) if trials.exists() else None
    shutil.rmtree(Path(a.logs) / protocol, ignore_errors=True)
    p = subprocess.run(_trial_command(targo, a, planner, level, given), capture_output=True, text=True, env=env)
    if p.returncode != 0:
        return {"error": p.stderr.strip().splitlines()[-1:]}
    return _level_result(targo, protocol, level, a.logs, env)


def _finished(trials_csv: Path, trials: int, seed: int, checkpoint: str | Path | None) -> bool:
    """Whether a folder holds this run's trials (seeds `seed` to `seed + trials - 1`), every one planned with
    the weights a run would load now."""
    if not trials_csv.exists():
        return False
    with open(trials_csv, newline="") as f:
        rows = list(csv.DictReader(f))
    sha = load_checkpoint(checkpoint)[0]["weights_sha256"][:12] if checkpoint else None
    same = all((sha is None and not r["checkpoint"]) or (sha is not None and sha in r["checkpoint"]) for r in rows)
    return same and [r["seed"] for r in rows] == [str(seed + k) for k in range(trials)]


def _trial_command(targo: list, a, planner: str, level: str, given: dict) -> list[str]:
    """The run-trial command of one planner's trials at one level (unrecorded, into its own protocol)."""
    cmd = [*targo, "run-trial", "--level", level, "--trials", str(a.trials), "--planner", planner]
    cmd += ["--protocol", f"sim-{planner}-{level}", "--seed", str(a.seed), "--logs", a.logs, "--no-record"]
    if planner in given:
        cmd += ["--checkpoint", given[planner]]
    if a.cell:
        cmd += ["--cell", a.cell]
    if a.workspace_size:
        cmd += ["--workspace-size", str(a.workspace_size)]
    return cmd


def _comparisons(targo: list, a, planners: list[str]):
    """Every planner against TARGO-Net trial by trial (`targo protocol report --compare`), where more than
    one planner has trials; the error's text where the report failed."""
    folders = [
        f"sim-{planner}-{level}"
        for planner in planners
        for level in a.levels.split(",")
        if (Path(a.logs) / f"sim-{planner}-{level}" / "trials.csv").exists()
    ]
    if len({f.rsplit("-", 1)[0] for f in folders}) <= 1:
        return None
    args = [*targo, "protocol", "report", "--logs", a.logs, "--json", "--compare"]
    rep = subprocess.run([*args, *(x for f in folders for x in ("--protocol", f))], capture_output=True, text=True)
    return json.loads(rep.stdout)["comparisons"] if rep.returncode == 0 else rep.stderr.strip()


def _level_result(targo: list, protocol: str, level: str, logs: str, env: dict) -> dict:
    """One planner's trials at one level: successes, Wilson interval, failure reasons, median plan time."""
    rep = subprocess.run(
        [*targo, "protocol", "report", "--protocol", protocol, "--logs", logs, "--json"],
        capture_output=True,
        text=True,
        env=env,
    )
    report = json.loads(rep.stdout)
    (row,) = [r for r in report["levels"] if r["level"] == level]
    with open(Path(logs) / protocol / "trials.csv", newline="") as f:
        reasons = Counter(r["failure_reason"] for r in csv.DictReader(f) if r["outcome"] != "success")
    return {
        "successes": row["successes"],
        "trials": row["trials"],
        "success_rate": row["success_rate"],
        "ci95": row["ci95"],
        "failures": dict(reasons.most_common()),
        "plan_s_median": _median_plan_s(Path(logs) / protocol / "trials.csv"),
    }


def _median_plan_s(trials_csv: Path) -> float | None:
    """The median of the trials' plan-stage seconds."""
    with open(trials_csv, newline="") as f:
        times = sorted(json.loads(r["stage_timings"]).get("plan", float("nan")) for r in csv.DictReader(f))
    times = [t for t in times if t == t]
    return round(times[len(times) // 2], 3) if times else None


if __name__ == "__main__":
    main()
