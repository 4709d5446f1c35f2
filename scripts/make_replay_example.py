"""Write examples/replay-0.7/: recorded frames of a 0.7 m scene for the replay example cell.

A seeded scene of the simulated 0.7 m cell, captured three times through a depth camera's noise (sigma
growing with depth, flying pixels and holes at edges), the camera's pose as an eye-to-hand calibration file,
and scene.json: the objects, the target, its centre (task frame) and the pixel an operator clicks on it. The same command writes the
same files (the seed fixes the scene and the noise).

    python scripts/make_replay_example.py [--out examples/replay-0.7] [--seed 4]
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
from pathlib import Path

import numpy as np

from targo.core.cell import Workspace
from targo.drivers.base import RGBDFrame
from targo.drivers.replay_camera import save_frames
from targo.drivers.sim.camera import DepthNoise
from targo.drivers.sim.objects import catalog
from targo.drivers.sim.truth import sim_occlusion_levels
from targo.drivers.sim.world import SimConfig, SimWorld
from targo.models.perception.segmentation import operator_click

NOISE = DepthNoise(sigma=0.001, sigma_per_m2=0.002, flying=0.3, holes=0.2)
OBJECTS = ("tea_box", "can", "bottle", "duck", "hex_tall", "cube")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=Path("examples/replay-0.7"))
    ap.add_argument("--seed", type=int, default=4)
    a = ap.parse_args()
    ws = Workspace().resized(0.7)
    world = SimWorld(SimConfig(workspace=ws, depth_noise=NOISE, seed=a.seed))
    try:
        uids = world.place_packed([catalog()[n] for n in OBJECTS], np.random.default_rng(a.seed))
        levels = sim_occlusion_levels(world, uids, min_visible=200)
        target = max((u for u in levels if levels[u] < 0.6), key=lambda u: levels[u])  # the most occluded below hard
        rgb, clean, seg = world.render()
        frames = [RGBDFrame(rgb, world.noisy_depth(clean), world.intrinsics, float(k)) for k in range(3)]
        a.out.mkdir(parents=True, exist_ok=True)
        save_frames(a.out / "frames.npz", frames)
        (a.out / "calibration.json").write_text(
            json.dumps(
                {
                    "schema": 1,
                    "kind": "targo-hand-eye",
                    "mode": "eye-to-hand",
                    "transform": np.round(world.T_base_cam, 9).tolist(),
                    "created_at": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
                    "cell": "replay-0.7",
                    "intrinsics": world.intrinsics.to_dict(),
                    "note": "the simulated camera's true pose (the frames were rendered there)",
                },
                indent=2,
            )
            + "\n"
        )
        x, y = operator_click(seg == target)
        names = [world.bodies[u].spec.name for u in uids]
        lo, hi = world.aabb(target)
        centre = (np.linalg.inv(ws.T_base_task) @ np.r_[(lo + hi) / 2, 1.0])[:3]
        scene = {
            "objects": names,
            "target": world.bodies[target].spec.name,
            "click": [int(x), int(y)],
            "occlusion_level": round(float(levels[target]), 4),
            "target_centre_task": np.round(centre, 4).tolist(),
            "seed": a.seed,
            "noise": NOISE.__dict__,
        }
        (a.out / "scene.json").write_text(json.dumps(scene, indent=2) + "\n")
        print(json.dumps(scene))
    finally:
        world.close()


if __name__ == "__main__":
    main()
