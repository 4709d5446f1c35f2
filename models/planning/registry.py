"""Planners by name for `--planner`: the same Observation in, ranked grasps (task frame) out.

The learned planners need a checkpoint (`--checkpoint FILE`, else the newest matching file under
`checkpoints/`); without one they stop before the cell is touched, never running untrained weights.
"""

from __future__ import annotations

import importlib
import importlib.resources
import os
from dataclasses import dataclass
from pathlib import Path

from targo.core.errors import TargoError
from targo.core.registry import Registry
from targo.models.networks.checkpoints import (
    CheckpointError,
    find_checkpoints,
    load_checkpoint,
    load_model,
    load_official,
)
from targo.models.planning.interface import Planner


@dataclass(frozen=True)
class PlannerEntry:
    """A built-in planner: its class (module:attr), the checkpoint models it takes, and the configs of those
    it takes (None: any), so two planners can run one model's files side by side (TARGO-Net and its w/o SC
    ablation)."""

    target: str
    models: tuple[str, ...] = ()
    configs: tuple[str, ...] | None = None

    def takes(self, meta: dict) -> bool:
        return meta.get("model") in self.models and (self.configs is None or meta.get("config_name") in self.configs)

    def files(self) -> str:
        """What `targo models planners` prints: the models, with the configs where only some are taken."""
        if not self.models:
            return "none"
        return ", ".join(self.models) + (f" ({', '.join(self.configs)})" if self.configs else "")


PLANNERS = {
    "antipodal": PlannerEntry("targo.models.planning.antipodal:AntipodalPlanner"),
    "giga": PlannerEntry("targo.models.planning.learned:GigaPlanner", ("giga", "giga-aff")),
    "giga-hr": PlannerEntry("targo.models.planning.learned:GigaHrPlanner", ("giga-hr",)),
    "vgn": PlannerEntry("targo.models.planning.learned:VgnPlanner", ("vgn",)),
    "targo-net": PlannerEntry("targo.models.planning.learned:TargoNetPlanner", ("targo-net",), ("lite", "faithful")),
    "targo-net-no-sc": PlannerEntry(
        "targo.models.planning.learned:TargoNetNoScPlanner", ("targo-net",), ("lite-no-sc",)
    ),
    "edge-grasp": PlannerEntry("targo.models.planning.edge:EdgePlanner", ("edge-grasp",)),
    "vn-edge-grasp": PlannerEntry("targo.models.planning.edge:VnEdgePlanner", ("vn-edge-grasp",)),
}
# the planners whose authors' published weights load with --official-weights
OFFICIAL_PLANNERS = ("giga", "giga-hr", "vgn", "edge-grasp", "vn-edge-grasp")
# a lab's own planners: an installed package registers `my-model = "pkg.module:factory"` in this group; the
# factory takes the checkpoint path (or None) and returns a Planner
ENTRY_POINT_GROUP = "targo.planners"
REGISTRY = Registry("planner", {name: e.target for name, e in PLANNERS.items()}, group=ENTRY_POINT_GROUP)
# what run-trial plans with unless told: TARGO-Net, the benchmark's best planner where the camera sees least,
# when its weights are there; else the analytic planner, which needs none
DEFAULT_PLANNER = "targo-net"
FALLBACK_PLANNER = "antipodal"
# checkpoints/ where the command runs, then the shipped ones (package data: the repository's checkpoints/ in
# an editable install, site-packages/targo/checkpoints in a wheel's); TARGO_CHECKPOINTS (folders separated by
# os.pathsep) replaces both
CHECKPOINT_DIRS = (Path("checkpoints"), Path(str(importlib.resources.files("targo.checkpoints"))))


def checkpoint_dirs() -> list[Path]:
    env = os.environ.get("TARGO_CHECKPOINTS")
    dirs = [Path(d) for d in env.split(os.pathsep) if d] if env is not None else list(CHECKPOINT_DIRS)
    return list(dict.fromkeys(d.resolve() for d in dirs))


class NoCheckpointError(TargoError):
    """A learned planner asked for without a checkpoint to run."""


def planner_names() -> list[str]:
    return REGISTRY.names()


def _default_checkpoint(entry: PlannerEntry) -> Path | None:
    for d in checkpoint_dirs():  # the first folder with one wins
        found = [(p, m) for p, m, _ in find_checkpoints([d]) if m and entry.takes(m)]
        if found:
            return max(found, key=lambda pm: pm[1].get("created_at", ""))[0]
    return None


def default_checkpoint(name: str) -> Path | None:
    """The file built-in planner `name` loads when no --checkpoint is given (None: it needs none, or none is found)."""
    entry = PLANNERS.get(name)
    return _default_checkpoint(entry) if entry is not None and entry.models else None


def planner_class(name: str):
    """The class behind planner `name` (a plugin's factory) and its built-in entry (None for a plugin: its
    factory reads its own checkpoint)."""
    return REGISTRY.load(name), PLANNERS.get(name)


def make_planner(name: str, checkpoint: str | Path | None = None, official: bool = False) -> Planner:
    """The planner `name`; learned ones load `checkpoint` (a targo checkpoint, or with `official` a bare
    official GIGA / VGN state dict, or the authors' EdgeGraspNet / VN-EdgeGraspNet folder)."""
    cls, entry = planner_class(name)
    if entry is None:
        return _plugin_planner(name, cls, checkpoint, official)
    models = entry.models
    if not models:
        if checkpoint is not None:
            raise TargoError(f"planner {name} uses no checkpoint")
        return cls()

    if checkpoint is None:
        checkpoint = _default_checkpoint(entry)
        if checkpoint is None:
            official_too = (
                f", or the authors' {name.upper()} weights with --official-weights" if name in OFFICIAL_PLANNERS else ""
            )
            raise NoCheckpointError(
                f"planner {name} needs trained weights and none were found: pass --checkpoint FILE (a targo "
                f"checkpoint{official_too}), or put one under checkpoints/ (`targo models list` shows what is there)"
            )
    if official:
        if "targo-net" in models:
            raise CheckpointError(
                "TARGO-Net's official weights cannot be loaded (its transformer code and key "
                "names are unreleased); --official-weights is for GIGA, VGN and EdgeGraspNet files"
            )
        errors = []
        for model in models:  # giga, then giga-aff: the file's keys decide
            try:
                net, meta = load_official(checkpoint, model)
                break
            except CheckpointError as e:
                errors.append(str(e))
        else:
            reasons = [e.split(" state dict: ", 1)[-1] for e in errors]
            raise CheckpointError(
                errors[0]
                if len(errors) == 1
                else f"{checkpoint} is neither a GIGA state dict ({reasons[0]}) nor a GIGA-Aff one ({reasons[1]})"
            )
    else:
        meta, _ = load_checkpoint(checkpoint)
        if not entry.takes(meta):
            config = f" ({meta.get('config_name')})" if entry.configs else ""
            raise CheckpointError(
                f"{checkpoint} is a {meta['model']}{config} checkpoint; planner {name} takes {entry.files()}"
            )
        net, meta = load_model(checkpoint)
    return cls(net, {**meta, "path": str(Path(checkpoint).resolve())})


def _plugin_planner(name: str, factory, checkpoint: str | Path | None, official: bool) -> Planner:
    """A plugin's planner: its factory called with the checkpoint path (or None); anything it raises, or
    anything but a Planner it returns, is one line."""
    if official:
        raise TargoError(f"--official-weights is for GIGA, VGN and EdgeGraspNet files, not planner {name}")
    try:
        planner = factory(Path(checkpoint) if checkpoint is not None else None)
    except TargoError:
        raise
    except Exception as e:
        raise TargoError(f"planner {name} ({REGISTRY.source(name)}) failed to build: {type(e).__name__}: {e}") from e
    if not isinstance(planner, Planner):
        raise TargoError(f"planner {name} ({REGISTRY.source(name)}) returned a {type(planner).__name__}, not a Planner")
    return planner


def default_planner() -> tuple[Planner, str, str | None]:
    """(planner, its name, why it is not the default) for a run that names none: TARGO-Net with the newest
    TARGO-Net checkpoint found, else the antipodal planner and the reason (no checkpoint, or one that does not
    load)."""
    try:
        return make_planner(DEFAULT_PLANNER), DEFAULT_PLANNER, None
    except TargoError as e:
        return make_planner(FALLBACK_PLANNER), FALLBACK_PLANNER, f"{DEFAULT_PLANNER} not used: {e}"


def describe(name: str, planner: Planner) -> str:
    """One line naming a planner and the weights it runs: "targo-net (checkpoints/x.pt, weights sha256
    0b35694a)"."""
    prov = planner.provenance()
    if not prov:
        return f"{name} (no weights)"
    path = Path(prov["path"])
    if path.is_relative_to(Path.cwd()):
        path = path.relative_to(Path.cwd())
    return f"{name} ({path}, weights sha256 {str(prov.get('weights_sha256', '?'))[:12]})"
