"""An epoch in progress, saved every few minutes and taken up where it stopped, so a training that is cut
off (a session's end, a kill) loses minutes, not the epoch: `<out>.partial.pt` beside the resume file holds
the weights, the optimiser, both random generators and the steps done. `--resume` takes it up; the epoch's
end (its validation, the resume file) removes it."""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path

from targo.core.errors import TargoError


class EpochStateError(TargoError):
    """A partial-epoch file of another run, or one that cannot be read."""


@dataclass
class EpochState:
    """Where an epoch stood: `rng_start` is the numpy generator's state when the epoch began (it draws the
    epoch's order again), `rng_now` and `torch_rng` the generators' states after `steps` steps; `history`,
    `labels_seen` (before this epoch) and `before` (the record of the weights the run started from) are the
    run's, so a run cut off in its first epoch keeps them too."""

    kind: str
    model: str
    epoch: int  # 0-based: the epoch in progress
    steps: int
    labels: int
    losses: list
    rng_start: dict
    rng_now: dict
    torch_rng: object
    state_dict: dict
    optimizer: dict
    history: list
    labels_seen: int
    before: dict | None = None


def partial_path(out: Path) -> Path:
    return out.with_name(out.stem + ".partial.pt")


def save_state(path: Path, state: EpochState) -> None:
    """Write `state` whole or not at all (a temporary file, then renamed)."""
    import torch

    tmp = path.with_name(path.name + ".tmp")
    torch.save(asdict(state), tmp)
    os.replace(tmp, path)


def load_state(path: Path, kind: str, model: str) -> EpochState | None:
    """The partial epoch saved at `path` for this kind and model, None where there is none."""
    import torch

    if not path.exists():
        return None
    try:
        doc = torch.load(path, map_location="cpu", weights_only=True)
        state = EpochState(**doc)
    except Exception as e:  # a damaged or foreign file: one line, the caller decides
        raise EpochStateError(f"{path} is not a readable partial epoch ({type(e).__name__}); remove it") from None
    if state.kind != kind or state.model != model:
        raise EpochStateError(f"{path} is a partial {state.kind} epoch of {state.model}, not {kind} of {model}")
    return state
