"""Scenes the tests of several packages share: a planned sim scene, and hand-built observations."""

import numpy as np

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
