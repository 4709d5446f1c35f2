"""Labelled rows trained per CPU-second, one label per encoder pass (the old trainer: 32 targets x 1 row)
against many (8 targets x 64 rows, the trainer now), for TARGO-Net lite, GIGA and VGN, in float32 and
(`--precisions fp32,bf16`) under bfloat16 autocast (`targo train grasp --precision bf16`). Prints JSON.

    python benchmarks/training_throughput.py --data DATASET [--steps 10] [--threads 2]
        [--models targo-net,giga,vgn] [--settings one,many] [--precisions fp32]

Each setting runs `--steps` full optimiser steps (forward, backward, Adam) on the same cached inputs after
one warm-up step (which also fills the input cache), so the figure is the network's, not the disk's.
"""

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", required=True)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--models", default="targo-net,giga,vgn")
    ap.add_argument("--settings", default="one,many", help="one (32 x 1) and/or many (8 x 64)")
    ap.add_argument("--precisions", default="fp32", help="fp32 and/or bf16")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    from targo.models.learning.training import GraspSamples, _grasp_batch_loss
    from targo.models.networks import checkpoints as ck

    every = {"one": ("one label per pass (32 x 1)", (32, 1)), "many": ("many labels per pass (8 x 64)", (8, 64))}
    settings = dict(every[k] for k in a.settings.split(","))
    precisions = a.precisions.split(",")
    out = {"threads": a.threads, "steps": a.steps, "cpu": _cpu(), "models": {}}
    for model, precision in ((m, p) for m in a.models.split(",") for p in precisions):
        torch.manual_seed(0)
        net = ck.build(model, "lite" if model == "targo-net" else "default")
        module = net.grasp if model == "targo-net" else net
        opt = torch.optim.Adam(module.parameters(), lr=1e-4)
        data = GraspSamples(a.data, model, 0.0, completion=None)
        rng = np.random.default_rng(0)
        res = {}
        for name, (targets, queries) in settings.items():
            times, labels = [], 0
            for step in range(a.steps + 1):
                batch = [data.train[i] for i in rng.choice(len(data.train), targets, replace=False)]
                picked = [(sid, data.pick(sid, queries, rng)) for sid in batch]
                for sid, _ in picked:
                    data.inputs(sid)  # cached before the clock starts
                t = time.perf_counter()
                loss = _grasp_batch_loss(net, data, picked, "cpu", rng, 2048, precision=precision).loss
                opt.zero_grad()
                loss.backward()
                opt.step()
                if step:  # the first is a warm-up
                    times.append(time.perf_counter() - t)
                    labels += sum(len(i) for _, i in picked)
            res[name] = {
                "seconds_per_step": round(float(np.mean(times)), 4),
                "labels_per_step": labels // a.steps,
                "labels_per_s": round(labels / sum(times), 1),
            }
        names = list(settings)
        if len(names) == 2:
            res["speed-up"] = round(res[names[1]]["labels_per_s"] / res[names[0]]["labels_per_s"], 1)
        out["models"][model if precisions == ["fp32"] else f"{model} {precision}"] = res
    print(json.dumps(out, indent=2))


def _cpu() -> str:
    """The CPU's model name and whether it has AMX (bfloat16 matrix units), which bf16's speed depends on."""
    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        return "unknown"
    name = next((ln.split(":", 1)[1].strip() for ln in info.splitlines() if ln.startswith("model name")), "unknown")
    return f"{name}{', AMX' if 'amx_bf16' in info else ''}"


if __name__ == "__main__":
    main()
