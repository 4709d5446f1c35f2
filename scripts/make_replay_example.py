"""Write examples/replay-0.7/: recorded frames of a 0.7 m scene for the replay example cell.

A seeded scene of the simulated 0.7 m cell, captured three times through a depth camera's noise (sigma
growing with depth, flying pixels and holes at edges), and scene.json: the objects, the target, its centre
(task frame) and the pixel an operator clicks on it. Then the camera's calibration as a lab makes it:
`targo calibrate` in the same layout with the lab's arm (examples/sim-0.7.toml: a UR5e with a 2F-85, the
60 mm board), its detections kept in calibration_samples/samples.json (without the images) so that
`targo calibrate --from-samples` reproduces calibration.json, and its error against the camera the frames
were rendered from. The same command writes the same files (the seed fixes the scene, the noise and the
calibration poses).

    python scripts/make_replay_example.py [--out examples/replay-0.7] [--seed 4] [--calibration-only]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from targo.drivers.base import RGBDFrame
from targo.drivers.replay_camera import save_frames
from targo.drivers.sim.camera import DepthNoise
from targo.drivers.sim.objects import catalog
from targo.drivers.sim.truth import sim_occlusion_levels
from targo.drivers.sim.world import SimConfig, SimWorld
from targo.models.perception.segmentation import operator_click

SIM_07 = Path(__file__).resolve().parent.parent / "examples" / "sim-0.7.toml"
NOISE = DepthNoise(sigma=0.001, sigma_per_m2=0.002, flying=0.3, holes=0.2)
OBJECTS = ("tea_box", "can", "bottle", "duck", "hex_tall", "cube")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=Path("examples/replay-0.7"))
    ap.add_argument("--seed", type=int, default=4)
    ap.add_argument("--calibration-only", action="store_true", help="keep the frames, calibrate again")
    a = ap.parse_args()
    if not a.calibration_only:
        write_frames(a)
    write_calibration_example(a.out)


def write_calibration_example(out: Path) -> None:
    """calibration.json and calibration_samples/ from a calibration in the 0.7 m sim with the UR5e."""
    from targo.calibration.board import BoardSpec
    from targo.calibration.calibrate import calibrate_cell
    from targo.calibration.files import save_samples, write_calibration
    from targo.protocols.cell_config import build_cell, load_config

    config = load_config(SIM_07)
    g = config.calibration
    spec = BoardSpec(square_length=g.board_square, marker_length=g.board_marker)
    with build_cell(config, seed=0) as cell:
        run = calibrate_cell(cell, spec, "eye-to-hand", 20, 0, guesses=g)
        intr = cell.camera.intrinsics.to_dict()
    for sample in run.samples:
        sample.gray = None  # the detections re-solve; the images stay out of the example
    save_samples(out / "calibration_samples", run.samples, mode="eye-to-hand", intrinsics=intr, board=spec.to_dict())
    write_calibration(
        out / "calibration.json",
        mode="eye-to-hand",
        solution=run.solution,
        intrinsics=intr,
        board=spec.to_dict(),
        samples=run.samples,
        cell="replay-0.7",
        rejected=run.rejected,
        ground_truth_error=run.ground_truth_error,
    )
    print(json.dumps({"calibration": run.solution.best.method, "error_against_the_camera": run.ground_truth_error}))


def write_frames(a: argparse.Namespace) -> None:
    from targo.protocols.cell_config import load_config, sim_geometry

    ws, _, _ = sim_geometry(load_config(SIM_07))  # the layout the calibration is made in
    world = SimWorld(SimConfig(workspace=ws, depth_noise=NOISE, seed=a.seed))
    try:
        uids = world.place_packed([catalog()[n] for n in OBJECTS], np.random.default_rng(a.seed))
        levels = sim_occlusion_levels(world, uids, min_visible=200)
        target = max((u for u in levels if levels[u] < 0.6), key=lambda u: levels[u])  # the most occluded below hard
        rgb, clean, seg = world.render()
        frames = [RGBDFrame(rgb, world.noisy_depth(clean), world.intrinsics, float(k)) for k in range(3)]
        a.out.mkdir(parents=True, exist_ok=True)
        save_frames(a.out / "frames.npz", frames)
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
