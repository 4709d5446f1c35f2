"""Ship what a training round (`scripts/comparison_round.sh` or `cpu_round.sh`) made: each network that
finished its pass and whose file's epoch beat its start on the validation (the file always holds the best
trained epoch; the start is the history's epoch 0, ranked by the trainer's own rule) is copied with its
metrics files into checkpoints/; the faithful TARGO-Net only where it also beats TARGO-Net lite of the same
round on the same validation. Prints what it did as JSON.

    python scripts/ship_round.py OUT [--into checkpoints] [--dry-run]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

from targo.models.learning.training import beats
from targo.models.networks.checkpoints import CheckpointError, load_checkpoint

ROOT = Path(__file__).resolve().parent.parent
NETWORKS = ("targo-net-lite", "targo-net-no-sc", "giga", "giga-hr", "vgn", "edge-grasp", "vn-edge-grasp")
FAITHFUL = "targo-net-faithful"


def held(out: Path, name: str) -> tuple[dict, dict | None] | None:
    """The validation rows of the epoch `out/name.pt` holds and of its start (None: no mark), where the
    network finished a pass."""
    path = out / f"{name}.pt"
    if not path.exists() or not list(out.glob(f"{name}.done-*")):
        return None
    try:
        meta, _ = load_checkpoint(path)
    except CheckpointError:
        return None
    grasp = meta["metrics"]["grasp"]
    return grasp["best"], next((r for r in grasp.get("history", []) if r["epoch"] == 0), None)


def decide(out: Path) -> dict[str, dict]:
    """Per network: whether it ships and why."""
    found = {name: held(out, name) for name in (*NETWORKS, FAITHFUL)}
    rows = {name: None if f is None else f[0] for name, f in found.items()}
    decisions = {}
    for name, f in found.items():
        if f is None:
            decisions[name] = {"ship": False, "why": "no finished pass"}
            continue
        best, start = f
        ship = best["epoch"] > 0 and beats(best, start)
        why = f"holds epoch {best['epoch']}, val GSR {best['val_gsr']}"
        if not ship:
            why += f", not above its start's {start['val_gsr']}" if start and best["epoch"] > 0 else " (its start)"
        lite = rows["targo-net-lite"]
        if name == FAITHFUL and ship and lite is not None and best["val_gsr"] <= lite["val_gsr"]:
            ship, why = False, f"{why}, not above TARGO-Net lite's {lite['val_gsr']}"
        decisions[name] = {"ship": ship, "why": why}
    return decisions


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("out", type=Path)
    ap.add_argument("--into", type=Path, default=ROOT / "checkpoints", help="where the shipped files go")
    ap.add_argument("--dry-run", action="store_true", help="say what would ship, copy nothing")
    a = ap.parse_args()
    if not a.out.is_dir():
        print(f"ship_round: {a.out} is not a folder", file=sys.stderr)
        return 2
    decisions = decide(a.out)
    for name, d in decisions.items():
        files = [a.out / f"{name}.pt", *sorted(a.out.glob(f"{name}.*.metrics.csv"))]
        d["files"] = [f.name for f in files]
        if d["ship"] and not a.dry_run:
            for f in files:
                shutil.copy2(f, a.into / f.name)
    print(json.dumps(decisions, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
