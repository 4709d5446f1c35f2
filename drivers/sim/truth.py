"""The ground truth of the simulated cell: what an operator standing at the sim knows and a camera cannot.

The protocols (scene set-up at a level, clicking the target, judging by the container), the data tools and the
benchmarks ask these questions here instead of reading the PyBullet world's state themselves: the objects and
their boxes, each one's exact occlusion level, what the fingers touch and what lies in the container. A real
cell has no SimTruth; the code that needs one runs only where `cell.sim` is set.
"""

from __future__ import annotations

import numpy as np

from targo.core.levels import occlusion_level
from targo.core.workspace import Container
from targo.drivers.base import FrameTruth
from targo.drivers.sim.world import SimWorld


def sim_occlusion_levels(world: SimWorld, uids: list[int] | None = None, min_visible: int = 0) -> dict[int, float]:
    """Exact OL of every object (or `uids`) in a SimWorld scene, from its current state and the side view.
    Objects showing fewer than `min_visible` pixels are left out (and cost no target-alone render)."""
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


class SimTruth:
    """Ground-truth questions about one SimWorld (the world keeps its state; this only reads it, except
    `settle`, which lets the physics come to rest before a judgement)."""

    def __init__(self, world: SimWorld):
        self.world = world

    def objects(self) -> list[int]:
        """The uids of the objects in the scene (not the table, the container or the robot)."""
        return list(self.world.bodies)

    def name(self, uid: int) -> str:
        return self.world.bodies[uid].spec.name

    def pose(self, uid: int) -> np.ndarray:
        """T_base_object now."""
        return self.world.object_pose(uid)

    def boxes(self) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """(name, min xyz, max xyz) of every object's axis-aligned bounds, base frame (for the recording)."""
        return [(self.name(uid), *self.world.aabb(uid)) for uid in self.objects()]

    def frame(self, T_base_cam: np.ndarray | None = None) -> FrameTruth:
        """The segmentation and noise-free depth of a view (the side camera's without a pose)."""
        _, depth, seg = self.world.render(T_base_cam)
        return FrameTruth(seg, depth)

    def occlusion_levels(self, uids: list[int] | None = None, min_visible: int = 0) -> dict[int, float]:
        """Exact OL of each object in view of the side camera (see `sim_occlusion_levels`)."""
        return sim_occlusion_levels(self.world, uids, min_visible)

    def finger_contacts(self) -> set[int]:
        """The bodies either finger touches now."""
        return self.world.finger_contacts()

    def settle(self, max_time: float = 1.5) -> None:
        self.world.settle(max_time=max_time)

    def inside(self, container: Container) -> list[int]:
        """The objects whose origin lies in the container."""
        return [uid for uid in self.objects() if container.contains(self.pose(uid)[:3, 3])]
