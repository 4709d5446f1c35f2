"""The occlusion level of a target: the fraction of it that the camera would see alone but cannot see in
the scene (paper §3; sim_pipeline.md §1.6 gives the code's meaning).

    OL = 1 - (target pixels visible in the scene) / (target pixels when the target alone is rendered)
"""

from __future__ import annotations

import numpy as np


def occlusion_level(visible_pixels: int, alone_pixels: int) -> float:
    """OL from the two pixel counts; a target the camera cannot see even alone has no OL (raises)."""
    if alone_pixels <= 0:
        raise ValueError("the target is not in view even alone")
    return float(np.clip(1.0 - visible_pixels / alone_pixels, 0.0, 1.0))


def occlusion_from_segmentation(seg_scene: np.ndarray, seg_alone: np.ndarray, target_id: int) -> float:
    """Exact OL from the scene's segmentation and the target-alone segmentation of the same camera."""
    return occlusion_level(int((seg_scene == target_id).sum()), int((seg_alone == target_id).sum()))


def sim_occlusion_levels(world, uids: list[int] | None = None, min_visible: int = 0) -> dict[int, float]:
    """Exact OL of every object (or `uids`) in a SimWorld scene, from its current state. Objects showing fewer
    than `min_visible` pixels are left out (and cost no target-alone render)."""
    _, _, seg = world.render()
    out = {}
    for uid in uids if uids is not None else list(world.bodies):
        visible = int((seg == uid).sum())
        if visible < min_visible:
            continue
        alone = int((world.render_alone(uid) == uid).sum())
        if alone > 0:
            out[uid] = occlusion_level(visible, alone)
    return out
