"""Scene set-up in the simulated cell for a protocol level: packed scenes of test objects, redrawn
(seeded) until a target's exact occlusion level falls in the level's range."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from targo.core.errors import TargoError
from targo.drivers.sim.truth import sim_occlusion_levels


class SceneSetupError(TargoError):
    """No scene in the allowed number of draws had a target at the asked level."""


@dataclass
class SceneSetup:
    object_names: list[str]
    target_uid: int
    target_name: str
    occlusion_level: float  # exact, from the simulator
    draws: int  # scenes drawn until one fitted


def draw_scene(
    world,
    objects: dict,
    rng: np.random.Generator,
    level: tuple[float, float],
    n_objects: tuple[int, int] = (5, 8),
    max_draws: int = 40,
    min_visible: int = 80,
) -> SceneSetup:
    """Place at least 5 test objects upright (packed), then pick at random a target whose OL is in
    [lo, hi). Targets that show fewer than `min_visible` pixels are never chosen: an operator must be able
    to click them."""
    lo, hi = level
    names = sorted(objects)
    for draw in range(1, max_draws + 1):
        world.clear()
        k = int(rng.integers(n_objects[0], n_objects[1] + 1))
        chosen = [objects[n] for n in rng.choice(names, size=min(k, len(names)), replace=False)]
        uids = world.place_packed(chosen, rng)
        if len(uids) < n_objects[0]:
            continue
        levels = sim_occlusion_levels(world, uids, min_visible=max(min_visible, 1))
        candidates = [(uid, ol) for uid, ol in levels.items() if lo <= ol < hi]
        if candidates:
            uid, ol = candidates[int(rng.integers(len(candidates)))]
            return SceneSetup([world.bodies[u].spec.name for u in uids], uid, world.bodies[uid].spec.name, ol, draw)
    raise SceneSetupError(f"no target with occlusion in [{lo:.1f}, {hi:.1f}) after {max_draws} scenes")
