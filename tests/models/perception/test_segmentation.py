"""The weight-free prompt segmenter on rendered scenes, and its refusals."""

import numpy as np
import pytest

from targo.drivers.sim.objects import catalog
from targo.models.perception.clouds import object_pixels, task_points
from targo.models.perception.segmentation import Prompt, RegionGrowSegmenter, SegmentationError, operator_click
from targo.protocols.scenes import draw_scene


def _scene(cell, seed):
    cell.sim.reset(seed=[seed, 1])
    setup = draw_scene(cell.sim, catalog(), np.random.default_rng(seed), (0.0, 0.9))
    frame = cell.camera.capture()
    allowed = object_pixels(task_points(frame.depth, frame.intrinsics, cell.T_task_cam), cell.workspace)
    return setup, frame, allowed


def test_masks_match_the_visible_target(sim_cell):
    ious = []
    for seed in range(6):
        setup, frame, allowed = _scene(sim_cell, seed)
        seg = frame.truth.segmentation
        for uid in sim_cell.sim.bodies:
            visible = seg == uid
            if visible.sum() < 300:
                continue
            result = RegionGrowSegmenter().segment(frame, Prompt(point=operator_click(visible)), allowed)
            ious.append((result.mask & visible).sum() / (result.mask | visible).sum())
    assert len(ious) >= 20
    assert np.mean(ious) > 0.9 and np.median(ious) > 0.93


def test_box_prompt_keeps_the_mask_inside_the_box(sim_cell):
    setup, frame, allowed = _scene(sim_cell, 2)
    visible = frame.truth.segmentation == setup.target_uid
    ys, xs = np.nonzero(visible)
    box = (int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max()))
    mask = RegionGrowSegmenter().segment(frame, Prompt(box=box), allowed).mask
    ys2, xs2 = np.nonzero(mask)
    assert xs2.min() >= box[0] and xs2.max() <= box[2] and ys2.min() >= box[1] and ys2.max() <= box[3]
    assert (mask & visible).sum() / visible.sum() > 0.7


def test_bad_prompts_are_refused(sim_cell):
    setup, frame, allowed = _scene(sim_cell, 0)
    seg = RegionGrowSegmenter()
    with pytest.raises(SegmentationError, match="outside"):
        seg.segment(frame, Prompt(point=(700, 10)), allowed)
    table_pixel = np.argwhere(~allowed & (frame.depth > 0))[0]
    with pytest.raises(SegmentationError, match="table or background"):
        seg.segment(frame, Prompt(point=(int(table_pixel[1]), int(table_pixel[0]))), allowed)
    with pytest.raises(SegmentationError, match="table-sized"):
        seg.segment(frame, Prompt(point=(320, 400)), None)  # nothing tells it where objects can be
    with pytest.raises(SegmentationError, match="not visible"):
        operator_click(np.zeros((4, 4), bool))
