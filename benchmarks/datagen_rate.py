"""Labelled grasps per second per core of `targo datagen`, labeller against labeller (one process: one core),
on the same scenes and candidates. Prints JSON.

    python benchmarks/datagen_rate.py [--scenes 4] [--candidates 40] [--antipodal-candidates 12] [--seed 0]
        [--runs shipped,after] [--reference-checkout DIR] [--audit]

A labelled grasp is one grasps_raw.csv row: a single-scene candidate tried at 6 yaws, an antipodal proposal,
a geometric negative, or its clutter counterpart (re-executed when the single scene succeeded). The labellers:

- "before": every candidate simulated, 150 solver iterations, the arm in the world, the trial's hand motion
  (`--no-screen --solver-iterations 150 --arm-in-world` and the trial's motion: the oldest folders);
- "shipped": the geometric pre-rejection and 50 iterations, the arm in the world, every grasp simulated to its
  end with the trial's motion (the labeller of the shipped networks' data);
- "early-end": as shipped, but no arm in the labelling world and each grasp's simulation ended once its
  outcome is decided (the close when the fingers are still; a close on nothing or a target lost in the
  retreat fails at once);
- "after": today's default (`DatagenConfig()`): early-end with 6 solver iterations and a quicker motion: 3
  settling steps after each move instead of 10, fingers closing at 0.2 m/s instead of 0.1, 6 mm per step on
  the lift and 8 in the shake instead of 2 and 4, the close ended below 10 mm/s instead of 1.

The first run named is the reference: the others' rows are the same candidates, so their labels are compared
with its one by one. The runs are interleaved scene by scene, so a change in the machine's load falls on all
alike. `--reference-checkout DIR` runs the reference in another checkout of this project (an earlier version,
with its own .venv: `git worktree add DIR REV && make -C DIR install`) in a process of its own, so that a
version is measured against an earlier one on the same scenes; the other runs' speed-ups are then against
that version. `--audit` also simulates every candidate the pre-rejection refuses and counts those that
succeed (the filter's check against the physics; it should be 0).
"""

import argparse
import json
import subprocess
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

import cv2  # noqa: F401  (these three load once per worker in a run; here before the clock starts)
import open3d  # noqa: F401
import pybullet  # noqa: F401

from targo.models.learning.datagen import DatagenConfig, generate_scene

# the trial's hand motion (and the 1 mm/s still fingers of the first early-ending labeller)
TRIAL_MOTION = dict(settle_steps=10, close_speed=0.1, lift_step=0.002, shake_step=0.004, still_speed=1e-3)
RUNS = {
    "before": dict(screen=False, solver_iterations=150, early_end=False, arm_in_world=True, **TRIAL_MOTION),
    "shipped": dict(screen=True, solver_iterations=50, early_end=False, arm_in_world=True, **TRIAL_MOTION),
    "early-end": dict(screen=True, solver_iterations=50, early_end=True, arm_in_world=False, **TRIAL_MOTION),
    "after": {},  # DatagenConfig's defaults
}

# The reference labeller in another checkout: one process for all scenes (imports paid once, before the
# clock), a scene per line of stdin, its rows and seconds per line of stdout. A version from before an option
# existed ran with the option's old value, so options it does not know are left out.
SERVE = """
import dataclasses, json, sys, tempfile, time
from pathlib import Path
import cv2, open3d, pybullet
from targo.models.learning.datagen import DatagenConfig, generate_scene
known = {f.name for f in dataclasses.fields(DatagenConfig)}
for line in sys.stdin:
    a = json.loads(line)
    cfg = DatagenConfig(**{k: v for k, v in a["cfg"].items() if k in known})
    with tempfile.TemporaryDirectory() as d:
        t = time.perf_counter()
        rows = generate_scene(a["scene"], Path(d), a["seed"], cfg)
        wall = time.perf_counter() - t
    print(json.dumps({"rows": rows, "wall": wall}), flush=True)
"""


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=4)
    ap.add_argument("--candidates", type=int, default=40)
    ap.add_argument("--antipodal-candidates", type=int, default=12)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--runs", default="shipped,after", help="comma-separated, from: " + ", ".join(RUNS))
    ap.add_argument("--reference-checkout", type=Path, help="run the first of --runs in this checkout")
    ap.add_argument("--audit", action="store_true")
    a = ap.parse_args()
    runs = a.runs.split(",")
    if not runs or any(r not in RUNS for r in runs):
        ap.error(f"--runs takes names from {', '.join(RUNS)}")
    server = None
    if a.reference_checkout:
        python = a.reference_checkout / ".venv" / "bin" / "python"
        if not python.is_file():
            ap.error(f"{python} is missing: install that checkout first (make -C {a.reference_checkout} install)")
        server = subprocess.Popen(
            [str(python), "-c", SERVE],
            cwd=a.reference_checkout,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
    out, keys = _header(a, runs)
    cfgs = {
        name: DatagenConfig(candidates=a.candidates, antipodal_candidates=a.antipodal_candidates, **RUNS[name])
        for name in runs
    }
    counts: dict = {}
    rows, wall = _label_scenes(a, keys, runs, cfgs, server, counts)
    for key, name in zip(keys, runs):
        out[key] = {"config": asdict(cfgs[name]), **_rate(rows[key], wall[key], a.scenes)}
        if key != keys[0]:
            out[key] |= _agreement(rows[keys[0]], rows[key], wall[keys[0]], wall[key])
    _pre_rejected(out[keys[-1]], counts)
    if a.audit:
        out["audit"] = _audit(a)
    print(json.dumps(out, indent=2))


def _header(a, runs: list[str]) -> tuple[dict, list[str]]:
    """The JSON's settings, and each run's key in it: its name, the reference's with the checkout's commit
    when it ran there."""
    out: dict = {
        "benchmark": "datagen_rate",
        "scenes": a.scenes,
        "candidates_per_target": a.candidates,
        "antipodal_candidates_per_target": a.antipodal_candidates,
        "seed": a.seed,
        "reference": runs[0],
    }
    keys = list(runs)
    if a.reference_checkout:
        rev = subprocess.run(
            ["git", "-C", str(a.reference_checkout), "rev-parse", "HEAD"], capture_output=True, text=True
        )
        commit = rev.stdout.strip() or None
        out["reference_checkout"] = {"path": str(a.reference_checkout), "commit": commit}
        keys[0] = f"{runs[0]}@{(commit or 'checkout')[:10]}"
        out["reference"] = keys[0]
    return out, keys


def _label_scenes(a, keys: list[str], runs: list[str], cfgs: dict, server, counts: dict) -> tuple[dict, dict]:
    """Every scene labelled by every run (the reference's in its checkout when `server` serves it): each
    run's rows and wall seconds; the last run's filter verdicts are added to `counts`."""
    rows: dict = {key: [] for key in keys}
    wall = {key: 0.0 for key in keys}
    for k in range(a.scenes):
        for i, (key, name) in enumerate(zip(keys, runs)):
            cfg = cfgs[name]
            if server is not None and i == 0:
                server.stdin.write(json.dumps({"scene": k, "seed": a.seed, "cfg": asdict(cfg)}) + "\n")
                server.stdin.flush()
                answer = json.loads(server.stdout.readline())
                rows[key] += answer["rows"]
                wall[key] += answer["wall"]
                continue
            with tempfile.TemporaryDirectory() as d:
                t = time.perf_counter()
                rows[key] += generate_scene(k, Path(d), a.seed, cfg, counts if i == len(runs) - 1 else None)
                wall[key] += time.perf_counter() - t
    if server is not None:
        server.stdin.close()
        server.wait()
    return rows, wall


def _pre_rejected(last: dict, counts: dict) -> None:
    """The geometric filter's verdicts on the last run's candidates."""
    decided = counts.get("collides", 0) + counts.get("empty", 0)
    tried = decided + counts.get("passed", 0)
    if tried:
        last["candidate_trials"] = tried
        last["pre_rejected"] = {
            "collides": counts.get("collides", 0),
            "empty": counts.get("empty", 0),
            "fraction": round(decided / tried, 4),
        }


def _audit(a) -> dict:
    """Every candidate the filter rejects simulated anyway: how many of them would have succeeded."""
    audit: dict = {}
    for k in range(a.scenes):
        with tempfile.TemporaryDirectory() as d:
            cfg = DatagenConfig(candidates=a.candidates, antipodal_candidates=a.antipodal_candidates)
            generate_scene(k, Path(d), a.seed, cfg, audit, audit=True)
    return {"rejected": audit["collides"] + audit["empty"], "rejected_but_succeeded": audit["rejected_but_succeeded"]}


def _rate(rows: list[dict], wall: float, scenes: int) -> dict:
    return {
        "grasps_raw": len(rows),
        "positives": sum(int(r["label"]) for r in rows),
        "wall_s": round(wall, 2),
        "labelled_grasps_per_s_per_core": round(len(rows) / wall, 2),
        "scenes_per_min_per_core": round(60 * scenes / wall, 2),
    }


def _agreement(ref: list[dict], rows: list[dict], ref_wall: float, wall: float) -> dict:
    """A run against the reference: its speed-up, and whether it labelled the same candidates alike."""
    same = len(rows) == len(ref) and all(
        (x["scene_id"], x["x"], x["y"], x["z"]) == (y["scene_id"], y["x"], y["y"], y["z"]) for x, y in zip(ref, rows)
    )
    differ = sum(int(x["label"]) != int(y["label"]) for x, y in zip(ref, rows))
    return {
        "speed_up": round(ref_wall / wall, 3),
        "same_candidates_as_reference": same,
        "labels_differing_from_reference": differ,
        "labels_identical_fraction": round(1 - differ / max(1, len(ref)), 5),
        "positives_differing": {
            "gained": sum(int(y["label"]) > int(x["label"]) for x, y in zip(ref, rows)),
            "lost": sum(int(y["label"]) < int(x["label"]) for x, y in zip(ref, rows)),
        },
    }


if __name__ == "__main__":
    main()
