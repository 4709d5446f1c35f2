"""Scenes the tests of several packages share: a planned sim scene, and hand-built observations."""

import numpy as np
from hypothesis import strategies as st

from targo.core.gripper import PANDA_HAND
from targo.core.workspace import Workspace
from targo.drivers.base import Intrinsics, RGBDFrame
from targo.drivers.sim.objects import catalog
from targo.models.perception.clouds import Observation, object_pixels, observe, task_points
from targo.models.perception.segmentation import Prompt, RegionGrowSegmenter, operator_click
from targo.models.planning.antipodal import AntipodalPlanner
from targo.protocols.scenes import draw_scene


def plan_scene(cell, seed):
    """A packed scene drawn on `seed`, its target clicked and segmented: (world, Observation, antipodal grasps)."""
    world = cell.sim
    world.reset(seed=[seed, 1])
    cell.arm.home()
    setup = draw_scene(world, catalog(), np.random.default_rng(seed), (0.0, 0.9))
    frame = cell.camera.capture()
    allowed = object_pixels(task_points(frame.depth, frame.intrinsics, cell.T_task_cam), cell.workspace)
    prompt = Prompt(point=operator_click(frame.truth.segmentation == setup.target_uid))
    mask = RegionGrowSegmenter().segment(frame, prompt, allowed).mask
    obs = observe(frame, cell.T_task_cam, cell.workspace, mask, hand=cell.gripper.geometry)
    return world, obs, AntipodalPlanner().plan(obs).grasps


def synthetic_obs(target_pts, scene_pts):
    """An Observation of hand-built task-frame clouds (no image behind them)."""
    ws = Workspace()
    frame = RGBDFrame(np.zeros((4, 4, 3), np.uint8), np.zeros((4, 4), np.float32), Intrinsics(4, 4, 1, 1, 2, 2), 0.0)
    empty = np.zeros((4, 4), bool)
    return Observation(frame, np.eye(4), ws, np.zeros((4, 4, 3)), empty, empty, scene_pts, target_pts, PANDA_HAND)


def box_surface(centre, size, step=0.003):
    """Points on the visible top and -y face of an upright box (a side camera's view)."""
    cx, cy, cz = centre
    sx, sy, sz = size
    xs = np.arange(cx - sx / 2, cx + sx / 2 + 1e-9, step)
    ys = np.arange(cy - sy / 2, cy + sy / 2 + 1e-9, step)
    zs = np.arange(cz - sz / 2, cz + sz / 2 + 1e-9, step)
    top = np.array([[x, y, cz + sz / 2] for x in xs for y in ys])
    front = np.array([[x, cy - sy / 2, z] for x in xs for z in zs])
    return np.concatenate([top, front])


# random clouds of 1 to 3,000 points over (and a little beyond) the 0.3 m cube, for hypothesis
clouds = st.integers(1, 3000).flatmap(
    lambda n: st.integers(0, 2**32 - 1).map(lambda s: np.random.default_rng(s).uniform(-0.05, 0.35, (n, 3)))
)


def default_rows(logs) -> list[dict]:
    """The rows of the default protocol's trials.csv under `logs`, as the CSV holds them."""
    import csv

    with open(logs / "default" / "trials.csv", newline="") as f:
        return list(csv.DictReader(f))


def make_fifo(path) -> None:
    """A FIFO at `path` (its folders made): a read of it would block forever, where targo expects a file."""
    import os

    path.parent.mkdir(parents=True, exist_ok=True)
    os.mkfifo(path)
