"""Balanced test sets for the offline benchmark: the same number of targets in every 0.1 occlusion bin.

Packed scenes put most targets in the lowest bins (a 50-scene run holds about half its targets in [0, 0.1)
and a handful in each bin from 0.4 up), so the hard bins decide little. A balanced set draws the benchmark's
own seeded scenes in order and keeps each target whose bin still has room, until every bin from [0, 0.1) to
[0.8, 0.9) holds `per_bin` targets. A scene is a function of (seed, index, workspace size), so the set is the
list of (scene, target) it kept; saved once, every planner and every later run meets identical cases, and its
hash names it in the results.
"""

from __future__ import annotations

import hashlib
import json
import logging
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

from targo.core.errors import StorageError
from targo.core.levels import BINS, bin_of

log = logging.getLogger(__name__)

SET_KIND = "targo-benchmark-set"
SET_VERSION = 1
MAX_SET_BYTES = 8 * 1024 * 1024  # a set file from outside is read only this far
MAX_SCENES_PER_TARGET = 40  # drawing gives up after per_bin * this many scenes
BIN_NAMES = tuple(f"[{lo:.1f}, {hi:.1f})" for lo, hi in BINS)


@dataclass(frozen=True)
class SetCase:
    """One target of a set: its scene's index, its body in that scene's world, its name and exact OL."""

    scene: int
    uid: int
    target: str
    occlusion: float


@dataclass(frozen=True)
class BenchmarkSet:
    """The cases of a balanced set and what its scenes are drawn from."""

    seed: int
    workspace_size: float
    objects: str
    per_bin: int
    scenes_drawn: int
    cases: tuple[SetCase, ...]

    def body(self) -> dict:
        return {
            "kind": SET_KIND,
            "version": SET_VERSION,
            "seed": self.seed,
            "workspace_size": self.workspace_size,
            "objects": self.objects,
            "per_bin": self.per_bin,
            "scenes_drawn": self.scenes_drawn,
            "cases": [asdict(c) for c in self.cases],
        }

    def sha256(self) -> str:
        """The hash of the set's content (canonical JSON): equal hashes, identical cases."""
        text = json.dumps(self.body(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()

    def by_scene(self) -> dict[int, dict[int, SetCase]]:
        """{scene: {uid: case}} in scene order."""
        out: dict[int, dict[int, SetCase]] = {}
        for c in sorted(self.cases, key=lambda c: (c.scene, c.uid)):
            out.setdefault(c.scene, {})[c.uid] = c
        return out

    def summary(self, path: Path | None = None) -> dict:
        """What a result records of the set it ran on."""
        return {
            "file": str(path) if path else None,
            "sha256": self.sha256(),
            "per_bin": self.per_bin,
            "cases": len(self.cases),
            "scenes": len({c.scene for c in self.cases}),
            "scenes_drawn": self.scenes_drawn,
        }


# (scene indices) -> [(uid, name, occlusion)] of each scene's candidate targets, uid order, in the same order (a pool or Ray may run them side by side)
SceneBatch = Callable[[list[int]], list[list[tuple[int, str, float]]]]


def draw_set(
    per_bin: int,
    seed: int,
    workspace_size: float,
    objects: str,
    targets_of: SceneBatch,
    batch: int = 1,
    max_scenes: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> BenchmarkSet:
    """Draw scenes 0, 1, 2, ... (`batch` at a time through `targets_of`) and keep, scene by scene and by uid,
    every target whose bin holds fewer than `per_bin`, until all nine bins are full. The cases do not depend
    on `batch`: the scenes are taken in index order and the draw stops after the scene that fills the last
    bin."""
    if per_bin < 1:
        raise ValueError("per_bin must be at least 1")
    limit = max_scenes if max_scenes is not None else per_bin * MAX_SCENES_PER_TARGET
    counts = {b: 0 for b in BIN_NAMES}
    cases: list[SetCase] = []
    k = 0
    while k < limit:
        indices = list(range(k, min(limit, k + max(1, batch))))
        for index, found in zip(indices, targets_of(indices)):
            for uid, name, ol in found:
                b = bin_of(ol)
                if b in counts and counts[b] < per_bin:
                    counts[b] += 1
                    cases.append(SetCase(index, int(uid), name, float(ol)))
            if progress:
                progress(sum(counts.values()), per_bin * len(BIN_NAMES))
            if all(n >= per_bin for n in counts.values()):
                log.info("balanced set: %d targets from scenes 0-%d", len(cases), index)
                return BenchmarkSet(seed, workspace_size, objects, per_bin, index + 1, tuple(cases))
        k = indices[-1] + 1
    short = ", ".join(f"{b} {n}" for b, n in counts.items() if n < per_bin)
    raise StorageError(f"{limit} scenes did not fill every bin to {per_bin} targets (short: {short})")


def save_set(benchmark_set: BenchmarkSet, path: Path) -> None:
    """Write the set (with its hash) whole: a temporary file renamed into place."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps({**benchmark_set.body(), "sha256": benchmark_set.sha256()}, indent=1))
    tmp.replace(path)


def load_set(path: Path) -> BenchmarkSet:
    """A set file, checked: its kind and version, every field's type, its hash against its content."""
    try:
        with open(path, "rb") as fh:
            raw = fh.read(MAX_SET_BYTES + 1)
    except OSError as e:
        raise StorageError(f"cannot read the benchmark set {path}: {e.strerror or e}") from None
    if len(raw) > MAX_SET_BYTES:
        raise StorageError(f"{path} is larger than a benchmark set can be ({MAX_SET_BYTES} bytes)")
    try:
        data = json.loads(raw)
        if not isinstance(data, dict) or data.get("kind") != SET_KIND:
            raise ValueError(f"not a {SET_KIND} file")
        if data.get("version") != SET_VERSION:
            raise ValueError(f"version {data.get('version')!r}, this targo reads {SET_VERSION}")
        cases = tuple(
            SetCase(_int(c["scene"]), _int(c["uid"]), str(c["target"]), _float(c["occlusion"])) for c in data["cases"]
        )
        s = BenchmarkSet(
            _int(data["seed"]),
            _float(data["workspace_size"]),
            str(data["objects"]),
            _int(data["per_bin"]),
            _int(data["scenes_drawn"]),
            cases,
        )
    except (ValueError, KeyError, TypeError, UnicodeDecodeError) as e:
        raise StorageError(f"{path} is not a benchmark set ({e})") from None
    if s.objects not in ("test", "train"):
        raise StorageError(f"{path}: objects must be test or train, not {s.objects!r}")
    if data.get("sha256") != s.sha256():
        raise StorageError(f"{path}: its content does not match its sha256 (edited or damaged)")
    return s


def _int(v) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        raise ValueError(f"{v!r} is not a non-negative integer")
    return v


def _float(v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not (0.0 <= float(v) <= 10.0):
        raise ValueError(f"{v!r} is not a number in range")
    return float(v)
