"""One change at a time for TARGO-Net on the offline benchmark's cases: checkpoints x run-time shells (the
completed hull's TSDF truncation in voxels, dilations). Every variant plans on the same cases; prints JSON.

    python benchmarks/targo_ablation.py --checkpoint old=FILE --checkpoint new=FILE [--scenes 10]
        [--shell 4,2 --shell 2,1] [--seed 12345]
"""

import argparse
import json

import torch


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--checkpoint", action="append", required=True, help="NAME=FILE")
    ap.add_argument("--shell", action="append", help="TRUNC,DILATION (default: 4,2 and 2,1)")
    ap.add_argument("--scenes", type=int, default=10)
    ap.add_argument("--seed", type=int, default=12345)
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    from targo.models.networks.checkpoints import load_model
    from targo.models.planning.grasp_sampling import SamplingConfig
    from targo.models.planning.learned import TargoNetPlanner
    from targo.protocols.offline_benchmark import run_benchmark

    shells = [tuple(int(v) for v in s.split(",")) for s in (a.shell or ["4,2", "2,1"])]
    planners = {}
    for item in a.checkpoint:
        name, _, path = item.partition("=")
        net, meta = load_model(path, "targo-net")
        for trunc, dil in shells:
            planners[f"{name} shell {trunc}+{dil}"] = TargoNetPlanner(
                net, meta, SamplingConfig(hull_trunc=trunc * 0.0075, dilation=dil * 0.0075)
            )
    r = run_benchmark(planners, a.scenes, a.seed)
    out = {"scenes": a.scenes, "seed": a.seed, "cases": r["cases"], "variants": {}}
    for name, t in r["planners"].items():
        out["variants"][name] = {
            lvl: f"{t['levels'][lvl]['successes']}/{t['levels'][lvl]['trials']}" for lvl in ("easy", "medium", "hard")
        }
        out["variants"][name]["all"] = f"{t['all']['successes']}/{t['all']['trials']}"
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
