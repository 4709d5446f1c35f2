"""The training's planner in the loop: the offline GSR of a network planning as at run time on fixed scenes of
training objects, the figure that picks a training's best epoch. A validation of the comparison round's 66
scenes takes an hour on one thread, so finished scenes are kept in a cache file, per weights: a training cut
off mid-validation (the end of a session) takes it up scene by scene instead of from its first scene."""

from __future__ import annotations

import copy
import json
import logging
from collections.abc import Callable
from pathlib import Path

from targo.models.networks.checkpoints import weights_sha256
from targo.models.planning.registry import planner_class
from targo.protocols.offline_benchmark import benchmark_scene

log = logging.getLogger(__name__)

VALIDATION_SEED = 777  # scenes of training objects; the datagen runs documented in the README use other seeds
MAX_CACHE_BYTES = 64 << 20  # a cache is a few kB a validation; a larger file is not read


def planner_validation(
    model: str,
    scenes: int = 24,
    seed: int = VALIDATION_SEED,
    grid: dict | None = None,
    progress: Callable[[int, int], None] | None = None,
    cache: Path | None = None,
) -> Callable[..., dict]:
    """`evaluate(net) -> {"val_gsr", "val_cases"}`: the offline GSR of a copy of `net` (CPU, eval mode) on
    `scenes` fixed packed scenes of training objects, on the grid the checkpoint will record (`grid`: size,
    table_z, resolution); `progress(done, scenes)` after each scene; `cache` (JSON lines) keeps each scene's
    counts under the weights' hash and the validation's settings, and a scene found there is not run again."""

    name = {"giga-aff": "giga"}.get(model, model)
    cls, _ = planner_class(name)

    def evaluate(net) -> dict:
        net = copy.deepcopy(net).cpu().eval()
        key = {"weights": weights_sha256(net.state_dict()), "model": model, "seed": seed, "grid": grid}
        counts = _cached(cache, key)
        planner = cls(net, {"model": model, **({"grid": grid} if grid else {})})
        for k in range(scenes):
            if k not in counts:
                # outcomes only: the completion metrics (half of a TARGO-Net validation's time) are not read
                result = benchmark_scene({name: planner}, k, seed, "train", completion=False)
                wins = [bool(s) for _, s in result.outcomes[name]]
                counts[k] = (sum(wins), len(wins))
                _keep(cache, key, k, counts[k])
            if progress:
                progress(k + 1, scenes)
        successes, cases = (sum(counts[k][i] for k in range(scenes)) for i in (0, 1))
        return {"val_gsr": round(successes / cases, 4) if cases else None, "val_cases": cases}

    return evaluate


def _cached(cache: Path | None, key: dict) -> dict[int, tuple[int, int]]:
    """The scenes `cache` holds for `key`: {scene: (successes, cases)}; a torn or foreign line is skipped."""
    if cache is None or not cache.is_file() or cache.stat().st_size > MAX_CACHE_BYTES:
        return {}
    counts: dict[int, tuple[int, int]] = {}
    for line in cache.read_text(errors="replace").splitlines():
        try:
            row = json.loads(line)
            if row["key"] == key:
                counts[int(row["scene"])] = (int(row["successes"]), int(row["cases"]))
        except (ValueError, KeyError, TypeError):
            continue
    if counts:
        log.info("validation: %d scenes from %s", len(counts), cache)
    return counts


def _keep(cache: Path | None, key: dict, scene: int, counts: tuple[int, int]) -> None:
    """One finished scene appended to `cache` as a line (a cut leaves at most the last one torn, and the next
    row starts a line of its own)."""
    if cache is None:
        return
    row = {"key": key, "scene": scene, "successes": counts[0], "cases": counts[1]}
    with cache.open("a+b") as f:
        torn = False
        if f.seek(0, 2) > 0:
            f.seek(-1, 2)
            torn = f.read(1) != b"\n"
        f.write((b"\n" if torn else b"") + json.dumps(row).encode() + b"\n")
