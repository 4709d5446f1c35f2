"""The paper's comparison in one command: every planner on the balanced set under the camera's σ 2 mm and
σ 5 mm depth noise (the same cases for both), then the sim protocol at each level; one JSON with the GSR
per 0.1 OL bin, each planner's decline from [0, 0.1) to [0.8, 0.9), the paired comparisons against
TARGO-Net, and the protocol's table. The benchmark's own plots (one line per planner) land beside it.

    python benchmarks/paper_comparison.py --out logs/paper [--per-bin 50] [--trials 50] [--planner P ...]
        [--checkpoint PLANNER=FILE ...] [--set FILE] [--skip-protocol] [--ray auto --workers 2]

The set is the README's balanced set unless --set names another (drawn there with --per-bin when missing).
Every planner runs alone at each noise level, into `OUT/<level>/<planner>/`, and the runs are merged on
their cases; re-running with the same --out keeps every finished planner run and protocol level, so a
comparison of many hours is taken up where it stopped. The protocol runs --workers planner-levels at once.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from targo.models.networks.checkpoints import file_sha256
from targo.models.planning.registry import default_checkpoint
from targo.result_tables import NAMES

PLANNERS = ["antipodal", "vgn", "giga", "giga-hr", "edge-grasp", "vn-edge-grasp", "targo-net-no-sc", "targo-net"]
# the README's balanced set: every planner, here and there, meets the same 450 cases
SET = Path(__file__).with_name("sets") / "per-bin-50_seed-12345.json"
NOISE = {"sigma_2mm": 0.002, "sigma_5mm": 0.005}
FIRST_BIN, LAST_BIN = "[0.0, 0.1)", "[0.8, 0.9)"


def declines(result: dict) -> dict:
    """Per planner: its GSR in the first and the last occlusion bin and the drop between them, in points
    (None where a bin has no case)."""
    out = {}
    for name, table in result["planners"].items():
        first, last = table["bins"].get(FIRST_BIN, {}).get("gsr"), table["bins"].get(LAST_BIN, {}).get("gsr")
        drop = None if first is None or last is None else round(100 * (first - last), 1)
        out[name] = {"first_bin": first, "last_bin": last, "decline_points": drop}
    return out


def summary(result: dict) -> dict:
    """What the docs read of one noise level: GSR per bin and overall, the declines, the comparisons."""
    return {
        "cases": result["cases"],
        "depth_noise": result.get("depth_noise"),
        "gsr_per_bin": {n: {b: r["gsr"] for b, r in t["bins"].items()} for n, t in result["planners"].items()},
        "all": {n: t["all"] for n, t in result["planners"].items()},
        "declines": declines(result),
        "comparisons": result.get("comparisons"),
    }


def figure(results: dict[str, dict], stem: Path) -> list[Path]:
    """The paper's figure: GSR per occlusion bin, one line per planner, a panel per depth noise."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from targo.protocols.offline_benchmark import draw_gsr, save_figure

    fig, axes = plt.subplots(1, len(results), figsize=(7 * len(results), 4.8), layout="constrained", sharey=True)
    for ax, (level, result) in zip(np.atleast_1d(axes), results.items()):
        draw_gsr(ax, result, NAMES)
        ax.set_title(f"{result['cases']} targets, depth noise σ {1000 * NOISE[level]:.0f} mm", fontsize=10)
    return save_figure(fig, stem)


def _file_sha256(path: str | Path | None) -> str | None:
    return None if path is None else file_sha256(Path(path))


def _given(a, planner: str) -> list[str]:
    """The weights files --checkpoint names for `planner`."""
    return [c.split("=", 1)[1] for c in a.checkpoint if c.split("=", 1)[0] == planner]


def _key(a, cmd: list[str], planner: str) -> dict:
    """What a finished run must share with this one to be kept: the command's options, the set and the weights
    by their contents (wherever the checkout and the files lie), so a new round's file runs again."""
    given = _given(a, planner)
    options = [x for x in cmd[3:] if x not in (str(a.set), "--checkpoint", *(f"{planner}={f}" for f in given))]
    weights = _file_sha256(given[0] if given else default_checkpoint(planner))
    return {"cmd": options, "set": _file_sha256(a.set), "weights": weights}


def _benchmark(a, level: str, sigma: float, out: Path) -> dict:
    """One noise level: each planner's run in its own folder (a finished one is kept, so a long comparison is
    taken up planner by planner), merged into the level's result on the same cases."""
    from targo.protocols.offline_benchmark import merge_results

    runs = []
    for planner in a.planner:
        done = out / level / planner / "benchmark.json"
        cmd = [sys.executable, "-m", "targo", "benchmark", "--set", str(a.set), "--depth-noise", str(sigma)]
        cmd += ["--out", str(done.parent), "--json", "--threads", "1", "--planner", planner]
        cmd += [x for f in _given(a, planner) for x in ("--checkpoint", f"{planner}={f}")]
        key_file = done.with_name("run.json")
        if not (done.exists() and key_file.exists() and json.loads(key_file.read_text()) == _key(a, cmd, planner)):
            # the set is drawn by the first run and met again by every other; how the run is spread is no key
            draw = [] if a.set.exists() else ["--per-bin", str(a.per_bin)]
            spread = ["--ray", a.ray, "--workers", str(a.workers)] if a.ray else []
            done.unlink(missing_ok=True)
            subprocess.run(cmd + draw + spread, check=True, stdout=subprocess.DEVNULL)
            key_file.write_text(json.dumps(_key(a, cmd, planner), indent=1) + "\n")
        runs.append(json.loads(done.read_text()))
    merged = merge_results(runs, "targo-net" if "targo-net" in a.planner else None)
    (out / level / "benchmark.json").write_text(json.dumps(merged, indent=1) + "\n")
    return merged


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=Path("logs/paper"))
    ap.add_argument("--set", type=Path, default=SET, help="a balanced set; drawn there with --per-bin if missing")
    ap.add_argument("--per-bin", type=int, default=50)
    ap.add_argument("--trials", type=int, default=50)
    ap.add_argument("--planner", action="append")
    ap.add_argument("--checkpoint", action="append", default=[])
    ap.add_argument("--skip-protocol", action="store_true")
    ap.add_argument("--ray")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    a.planner = a.planner or PLANNERS
    a.out.mkdir(parents=True, exist_ok=True)
    result = {"planners": a.planner, "per_bin": a.per_bin, "command": " ".join(sys.argv)}
    runs = {level: _benchmark(a, level, sigma, a.out) for level, sigma in NOISE.items()}
    for level, run in runs.items():
        result[level] = summary(run)
    result["figure"] = [str(p) for p in figure(runs, a.out / "gsr_vs_occlusion")]
    if not a.skip_protocol:
        cmd = [sys.executable, str(Path(__file__).with_name("sim_protocol.py")), "--trials", str(a.trials)]
        cmd += ["--logs", str(a.out / "protocol"), "--keep-finished", "--jobs", str(a.workers)]
        cmd += [x for p in a.planner for x in ("--planner", p)]
        cmd += [x for c in a.checkpoint for x in ("--checkpoint", c)]
        result["protocol"] = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)
    (a.out / "paper_comparison.json").write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps({k: v for k, v in result.items() if k != "protocol"}, indent=2))


if __name__ == "__main__":
    main()
