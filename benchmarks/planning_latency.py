"""Planning latency per stage of the learned planners on simulated scenes, CPU (2 threads by default) or a
GPU when one is there. Prints JSON.

    python benchmarks/planning_latency.py [--scenes 5] [--threads 2] [--device cpu|cuda]

Weights are random (latency does not depend on them, except through how many voxels the completed
target's shell makes the decoders query; the query counts are printed). TARGO-Net stages: completion,
target_tsdf (the completed target's hull TSDF and masks), encoder, decoders, sampling; GIGA and VGN: tsdf,
network, sampling. Every planner runs on the same scenes and targets; the first scene is a warm-up.
"""

import argparse
import json
import statistics
import time

import numpy as np
import torch


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    from targo.models.networks.giga import GIGA
    from targo.models.networks.targo_net import TargoNet
    from targo.models.networks.vgn import VGN
    from targo.models.planning.learned import GigaPlanner, TargoNetPlanner, VgnPlanner

    observations = _observations(a.scenes + 1, a.seed)
    planners = {
        "targo-net lite": TargoNetPlanner(TargoNet("lite").eval(), {}),
        "targo-net faithful": TargoNetPlanner(TargoNet("faithful").eval(), {}),
        "giga": GigaPlanner(GIGA().eval(), {}),
        "vgn": VgnPlanner(VGN().eval(), {}),
    }
    out = {
        "benchmark": "planning_latency",
        "device": "cpu",
        "threads": a.threads,
        "scenes": a.scenes,
        "cpu_count": __import__("os").cpu_count(),
        "planners": {},
    }
    for name, planner in planners.items():
        out["planners"][name] = _timed(planner, observations)
    print(json.dumps(out, indent=2))


def _observations(n: int, seed: int) -> list:
    """The trial's Observation of `n` packed sim scenes' targets."""
    from targo.drivers.sim.objects import catalog
    from targo.models.perception.clouds import observe
    from targo.protocols.cell_config import build_cell, load_config
    from targo.protocols.scenes import draw_scene

    cell = build_cell(load_config(None), seed=seed)
    observations = []
    for k in range(n):
        cell.sim.reset(seed=[seed, k, 1])
        s = draw_scene(cell.sim, catalog(None), np.random.default_rng([seed, k]), (0.0, 0.9))
        f = cell.camera.capture()
        mask = f.truth.segmentation == s.target_uid
        observations.append(observe(f, cell.T_task_cam, cell.workspace, mask, hand=cell.gripper.geometry))
    cell.disconnect()
    return observations


def _timed(planner, observations: list) -> dict:
    """A planner's seconds per plan and per stage, the first plan a warm-up."""
    per_stage: dict[str, list] = {}
    totals, queries = [], []
    for i, obs in enumerate(observations):
        t = time.perf_counter()
        plan = planner.plan(obs)
        total = time.perf_counter() - t
        if i == 0:
            continue  # warm-up
        totals.append(total)
        for stage, v in plan.timings.items():
            per_stage.setdefault(stage, []).append(v)
        queries.append(plan.queries)
    return {
        "total_s": {"median": round(statistics.median(totals), 4), "max": round(max(totals), 4)},
        "stage_median_s": {k: round(statistics.median(v), 4) for k, v in per_stage.items()},
        **({"decoder_queries_median": int(statistics.median(queries))} if queries else {}),
    }


if __name__ == "__main__":
    main()
