"""Planning latency per stage of the learned planners on simulated scenes, on the CPU with T torch threads,
the machine idle or beside B single-threaded CPU burners (as a camera driver and a viewer would be on a
cell PC): one run per (T, B) given. Prints JSON.

    python benchmarks/planning_latency.py [--scenes 5] [--threads 1 --threads 2] [--busy 0 --busy 2]

Weights are random (latency does not depend on them, except through how many voxels the completed
target's shell makes the decoders query; the query counts are printed). TARGO-Net stages: completion,
target_tsdf (the completed target's hull TSDF and masks), encoder, decoders, sampling; GIGA and VGN: tsdf,
network, sampling. Every planner runs on the same scenes and targets; the first scene is a warm-up.
"""

import argparse
import contextlib
import json
import multiprocessing
import os
import statistics
import time

import numpy as np
import torch


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=5)
    ap.add_argument("--threads", type=int, action="append", help="torch threads (repeat; default 1 and 2)")
    ap.add_argument("--busy", type=int, action="append", help="CPU burners beside (repeat; default 0 and 2)")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    torch.manual_seed(0)
    observations = _observations(a.scenes + 1, a.seed)
    planners = _planners()
    out = {"benchmark": "planning_latency", "device": "cpu", "scenes": a.scenes, "cpu_count": os.cpu_count()}
    out["runs"] = []
    for threads in a.threads or [1, 2]:
        for busy in a.busy or [0, 2]:
            torch.set_num_threads(threads)
            with _burners(busy):
                timed = {name: _timed(planner, observations) for name, planner in planners.items()}
            out["runs"].append({"threads": threads, "busy": busy, "planners": timed})
    print(json.dumps(out, indent=2))


def _planners() -> dict:
    """Every learned planner at its shipped size, random weights."""
    from targo.models.networks.edge_grasp import EdgeGraspNet, VNEdgeGraspNet
    from targo.models.networks.giga import GIGA
    from targo.models.networks.targo_net import TargoNet
    from targo.models.networks.vgn import VGN
    from targo.models.planning.edge import EdgePlanner, VnEdgePlanner
    from targo.models.planning.learned import GigaHrPlanner, GigaPlanner, TargoNetPlanner, VgnPlanner

    return {
        "targo-net lite": TargoNetPlanner(TargoNet("lite").eval(), {}),
        "targo-net faithful": TargoNetPlanner(TargoNet("faithful").eval(), {}),
        "giga": GigaPlanner(GIGA().eval(), {}),
        "giga-hr": GigaHrPlanner(GIGA().eval(), {"grid": {"size": 0.3, "table_z": 0.05, "resolution": 60}}),
        "vgn": VgnPlanner(VGN().eval(), {}),
        "edge-grasp": EdgePlanner(EdgeGraspNet().eval(), {}),
        "vn-edge-grasp": VnEdgePlanner(VNEdgeGraspNet().eval(), {}),
    }


def _burn() -> None:
    """One core's worth of work until killed (numpy on one thread, as a single-threaded process is)."""
    x = np.random.default_rng(0).random((200, 200))
    while True:
        x = np.tanh(x @ x)


@contextlib.contextmanager
def _burners(n: int):
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"  # read by the burners' numpy, not by this process's (already loaded)
    procs = [multiprocessing.get_context("spawn").Process(target=_burn, daemon=True) for _ in range(n)]
    for p in procs:
        p.start()
    time.sleep(1.0 if n else 0.0)  # running before the first plan
    try:
        yield
    finally:
        for p in procs:
            p.kill()
            p.join()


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
