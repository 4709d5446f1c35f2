"""`targo benchmark`: the offline target-driven evaluation and the completion metrics."""

import json
import os
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO as REPO_ROOT
from conftest import targo

from targo.protocols.offline_benchmark import completion_metrics


def _box_surface(rng, lo, hi, n):
    p = rng.uniform(lo, hi, (n, 3))
    axis = rng.integers(0, 3, n)
    side = rng.integers(0, 2, n)
    p[np.arange(n), axis] = np.where(side, np.asarray(hi)[axis], np.asarray(lo)[axis])
    return p


def test_completion_metrics_on_known_shapes():
    rng = np.random.default_rng(0)
    lo, hi = np.array([0.1, 0.1, 0.05]), np.array([0.15, 0.15, 0.13])
    truth = _box_surface(rng, lo, hi, 3000)
    same = completion_metrics(_box_surface(rng, lo, hi, 3000), truth, 0.3, rng, iou_points=20_000)
    assert same["iou"] > 0.97 and same["cd_l1_x1000_m"] < 4 * same["floor_cd_l1_x1000_m"]
    assert same["cd_l1_x1000_normalised"] == same["cd_l1_x1000_m"] / 0.3
    half = completion_metrics(_box_surface(rng, lo, [0.15, 0.15, 0.09], 3000), truth, 0.3, rng, iou_points=20_000)
    assert 0.4 < half["iou"] < 0.6 and half["cd_l1_x1000_m"] > 5 * same["cd_l1_x1000_m"]


@pytest.mark.parametrize("shape", ["sphere", "box"])
def test_the_hull_test_is_the_whole_cloud_s_triangulation(shape):
    """inside_hull (the hull's vertices triangulated) says what a triangulation of every point says, and a
    flat cloud has no hull."""
    from scipy.spatial import Delaunay, QhullError

    from targo.protocols.offline_benchmark import inside_hull

    rng = np.random.default_rng(1)
    if shape == "sphere":
        p = rng.normal(size=(1500, 3))
        p = 0.03 * p / np.linalg.norm(p, axis=1, keepdims=True) + rng.normal(0, 0.001, (1500, 3))
    else:
        p = _box_surface(rng, np.array([-0.02, -0.03, -0.01]), np.array([0.03, 0.02, 0.04]), 1500)
    x = rng.uniform(-0.04, 0.04, (20_000, 3))
    inside = inside_hull(p, x)
    assert 0.1 < inside.mean() < 0.9
    assert np.array_equal(inside, Delaunay(p).find_simplex(x) >= 0)
    with pytest.raises(QhullError):
        inside_hull(np.c_[p[:, :2], np.zeros(len(p))], x)


def test_a_benchmark_without_completion_metrics_has_the_same_outcomes(monkeypatch):
    """completion=False (the training's validation): outcomes only, no metric computed, even for a planner
    that gives its completed target."""
    import dataclasses

    from targo.models.planning.antipodal import AntipodalPlanner
    from targo.protocols import offline_benchmark as ob

    class Completing(AntipodalPlanner):
        def plan(self, obs):
            return dataclasses.replace(super().plan(obs), completed=np.asarray(obs.target_cloud, float))

    def refuse(*_a, **_k):
        raise AssertionError("a completion metric was computed")

    monkeypatch.setattr(ob, "completion_metrics", refuse)
    scene = ob.benchmark_scene({"a": Completing()}, 0, 3, completion=False)
    assert scene.cases and len(scene.outcomes["a"]) == len(scene.cases) and scene.completion["a"] == []


def test_benchmark_command(tmp_path):
    p = targo(
        "benchmark", "--planner", "antipodal", "--scenes", "1", "--seed", "3", "--out", tmp_path, "--json", cwd=tmp_path
    )
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    t = d["planners"]["antipodal"]
    assert d["cases"] == t["all"]["trials"] > 0 and set(t["bins"]) == {
        f"[{i / 10:.1f}, {(i + 1) / 10:.1f})" for i in range(9)
    }
    assert sum(b["trials"] for b in t["bins"].values()) == d["cases"]
    assert json.loads((tmp_path / "benchmark.json").read_text()) == d
    assert (tmp_path / "gsr_vs_occlusion.png").stat().st_size > 5000
    missing = targo(
        "benchmark",
        "--planner",
        "giga",
        "--scenes",
        "1",
        "--out",
        tmp_path,
        cwd=tmp_path,
        env=dict(os.environ, TARGO_CHECKPOINTS=str(tmp_path / "none")),
    )
    assert missing.returncode != 0 and "needs trained weights" in missing.stderr


def test_the_benchmark_in_the_paper_s_0_7_m_cell(tmp_path):
    """--workspace-size 0.7: the sim's workspace grown about its centre; the analytic planner's
    top grasps open at most the gripper's 8 cm and some of them hold."""
    from targo.core.workspace import Workspace
    from targo.models.planning.antipodal import AntipodalPlanner
    from targo.protocols.offline_benchmark import benchmark_scene

    same = Workspace().resized(0.3)
    assert np.array_equal(same.T_base_task, Workspace().T_base_task) and same.size == 0.3
    big = Workspace().resized(0.7)
    centre = lambda w: w.T_base_task[:2, 3] + w.size / 2  # noqa: E731
    assert np.allclose(centre(big), centre(Workspace())) and big.table_z == Workspace().table_z

    widths = []

    class Recording(AntipodalPlanner):
        def plan(self, obs):
            assert obs.workspace.size == 0.7
            plan = super().plan(obs)
            widths.extend(g.width for g in plan.grasps[:1])
            return plan

    scene = benchmark_scene({"antipodal": Recording()}, 0, 3, workspace_size=0.7)
    assert scene.cases and widths and max(widths) <= 0.08
    p = targo(
        "benchmark", "--planner", "antipodal", "--scenes", "1", "--seed", "3", "--workspace-size", "0.7",
        "--out", tmp_path, "--json", cwd=tmp_path,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert d["workspace_size"] == 0.7 and d["planners"]["antipodal"]["all"]["trials"] == len(scene.cases)
    assert d["planners"]["antipodal"]["all"]["successes"] == sum(ok for _, ok in scene.outcomes["antipodal"])


def test_giga_completion_keeps_the_component_on_the_target():
    from targo.protocols.offline_benchmark import occupancy_target_points

    size, R = 0.3, 40
    logits = -np.ones((R, R, R))
    logits[5:10, 5:10, 8:14] = 1.0  # a neighbour
    logits[20:26, 22:27, 8:20] = 1.0  # the target
    rng = np.random.default_rng(0)
    truth = _box_surface(rng, np.array([20, 22, 8]) * size / R, np.array([25, 26, 19]) * size / R, 2000)
    pts = occupancy_target_points(logits, truth, size)
    ijk = np.round(pts / (size / R)).astype(int)
    assert ijk.min(axis=0).tolist() == [20, 22, 8] and ijk.max(axis=0).tolist() == [25, 26, 19]
    assert len(pts) < 6 * 5 * 12  # the boundary only
    # a target the prediction missed entirely: the nearest component stands in
    far = truth + np.array([0.0, 0.0, 0.1])
    assert np.round(occupancy_target_points(logits, far, size) / (size / R)).astype(int).min(axis=0).tolist() == [
        20,
        22,
        8,
    ]
    assert occupancy_target_points(-(logits**2), truth, size) is None


@pytest.mark.slow  # GIGA planning and its occupancy over a whole scene: about 2 minutes
def test_benchmark_scores_gigas_scene_completion():
    """GIGA (with its occupancy decoder) gets completion metrics; GIGA-Aff has none to give."""
    import torch

    from targo.models.networks import checkpoints as ck
    from targo.models.planning.learned import GigaPlanner
    from targo.protocols.offline_benchmark import run_benchmark

    torch.manual_seed(0)
    planners = {
        "giga": GigaPlanner(ck.build("giga"), {"model": "giga"}),
        "giga-aff": GigaPlanner(ck.build("giga-aff"), {"model": "giga-aff"}),
    }
    d = run_benchmark(planners, scenes=1, seed=3)
    comp = d["planners"]["giga"]["completion"]
    assert comp["cases"] == d["cases"] > 0 and 0.0 <= comp["iou"] <= 1.0
    assert "completion" not in d["planners"]["giga-aff"]
    assert json.loads(json.dumps(d)) == d  # no NaN in the JSON


@pytest.mark.slow  # two official state dicts through the benchmark command
def test_benchmark_takes_official_weights(tmp_path):
    """An official GIGA state dict (a bare dict of tensors) is refused by name without --official-weights
    and benchmarked with it; the plot shows each bin's count."""
    import torch

    from targo.models.networks import checkpoints as ck

    torch.save(ck.build("giga").state_dict(), tmp_path / "giga_official.pt")
    args = (
        "benchmark",
        "--planner",
        "giga",
        "--checkpoint",
        f"giga={tmp_path / 'giga_official.pt'}",
        "--scenes",
        "1",
        "--seed",
        "3",
        "--out",
        tmp_path,
        "--json",
    )
    refused = targo(*args, cwd=tmp_path)
    assert refused.returncode != 0 and "--official-weights" in refused.stderr and "Traceback" not in refused.stderr
    p = targo(*args, "--official-weights", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert d["planners"]["giga"]["all"]["trials"] == d["cases"] > 0


def test_runs_of_different_planners_on_the_same_cases_merge_into_one_comparison():
    """merge_results: each planner's table from its own run, the outcomes case by case, the comparison over
    all of them as if one run had held every planner; runs of other cases are refused."""
    from targo.core.errors import StorageError
    from targo.protocols.offline_benchmark import Case, SceneResult, merge_results, summarise

    rng = np.random.default_rng(4)
    cases = [Case(k, "can", float(ol), uid=k + 2) for k, ol in enumerate(rng.uniform(0, 0.9, 40))]
    ok = {n: rng.random(40) < p for n, p in (("antipodal", 0.5), ("vgn", 0.4), ("targo-net", 0.8))}

    def scenes(names):
        return [
            SceneResult(
                [c],
                {n: [(c.occlusion, bool(ok[n][i]))] for n in names},
                {n: [0.1] for n in names},
                {n: [] for n in names},
            )
            for i, c in enumerate(cases)
        ]

    whole = summarise(["antipodal", "vgn", "targo-net"], scenes(["antipodal", "vgn", "targo-net"]), 12345)
    earlier = summarise(["antipodal", "vgn"], scenes(["antipodal", "vgn"]), 12345)
    later = summarise(["targo-net"], scenes(["targo-net"]), 12345)
    merged = merge_results([earlier, later])
    assert merged["comparisons"] == whole["comparisons"] and merged["planners"] == whole["planners"]
    assert merged["case_outcomes"] == whole["case_outcomes"]
    assert merged["comparisons"]["against"]["vgn"]["all"]["difference"] > 0
    other = summarise(["targo-net"], scenes(["targo-net"])[1:], 12345)
    with pytest.raises(StorageError, match="same cases"):
        merge_results([earlier, other])


def test_depth_noise_changes_the_views_never_the_cases():
    """`--depth-noise`: the same scene, objects and OLs (the balanced set's cases stay valid), views whose
    depth scatters by the sigma asked for."""
    from targo.protocols.offline_benchmark import _scene

    worlds = {s: _scene(3, 12345, "test", 0.3, s) for s in (0.0, 0.005)}
    try:
        (w0, levels0, _), (w5, levels5, _) = worlds[0.0], worlds[0.005]
        assert levels0 == levels5
        _, clean, _ = w0.render()
        valid = clean > 0
        assert np.array_equal(w0.noisy_depth(clean)[valid], clean[valid])
        spread = np.std(w5.noisy_depth(clean)[valid] - clean[valid])
        assert 0.004 < spread < 0.006
    finally:
        for w, _, _ in worlds.values():
            w.close()


def test_the_paper_comparison_reads_each_planner_s_decline():
    import sys

    sys.path.insert(0, str(REPO_ROOT / "benchmarks"))
    from paper_comparison import declines

    def table(first, last):
        bins = {"[0.0, 0.1)": {"gsr": first}, "[0.4, 0.5)": {"gsr": 0.5}, "[0.8, 0.9)": {"gsr": last}}
        return {"bins": bins}

    got = declines({"planners": {"a": table(0.9, 0.6), "b": table(0.8, None)}})
    assert got["a"] == {"first_bin": 0.9, "last_bin": 0.6, "decline_points": 30.0}
    assert got["b"]["decline_points"] is None


def test_a_finished_comparison_run_is_known_by_its_set_and_weights_not_their_paths(tmp_path):
    """paper_comparison.py keeps a planner's run when its options, its set and its weights are the same by
    content: the same files from another checkout or folder keep it; another weights file or noise does not."""
    import argparse
    import shutil
    import sys

    sys.path.insert(0, str(REPO_ROOT / "benchmarks"))
    from paper_comparison import SET, _key

    def key(set_path: Path, checkpoint: list[str], noise: str = "0.002") -> dict:
        a = argparse.Namespace(set=set_path, checkpoint=checkpoint)
        cmd = [sys.executable, "-m", "targo", "benchmark", "--set", str(set_path), "--depth-noise", noise]
        cmd += ["--out", "o/vgn", "--planner", "vgn", *(x for c in checkpoint for x in ("--checkpoint", c))]
        return _key(a, cmd, "vgn")

    moved = tmp_path / "elsewhere" / SET.name
    moved.parent.mkdir()
    shutil.copy(SET, moved)
    shipped = REPO_ROOT / "checkpoints" / "vgn.pt"
    shutil.copy(shipped, tmp_path / "vgn.pt")
    base = key(SET, [])
    assert base["weights"] and base["set"]
    assert key(moved, []) == base == key(SET, [f"vgn={tmp_path / 'vgn.pt'}"])
    other = REPO_ROOT / "checkpoints" / "giga.pt"
    assert key(SET, [f"vgn={other}"]) != base and key(SET, [], "0.005") != base


def test_a_protocol_run_is_kept_only_when_finished_with_the_same_weights(tmp_path):
    """sim_protocol.py --keep-finished: a folder holding this run's trials (its seeds), planned with the weights
    a run would load now, is kept; one short of its trials, of other seeds, or planned with another file, runs
    again."""
    import csv
    import sys

    import torch

    from targo.models.networks import checkpoints as ck

    sys.path.insert(0, str(REPO_ROOT / "benchmarks"))
    from sim_protocol import _finished

    files = []
    for seed in (0, 1):
        torch.manual_seed(seed)
        meta = ck.save_checkpoint(tmp_path / f"vgn{seed}.pt", "vgn", ck.build("vgn").state_dict())
        files.append((tmp_path / f"vgn{seed}.pt", meta["weights_sha256"]))

    def folder(name: str, checkpoint: str, rows: int):
        path = tmp_path / name / "trials.csv"
        path.parent.mkdir()
        with open(path, "w", newline="") as f:
            w = csv.DictWriter(f, ["trial_id", "seed", "checkpoint"])
            w.writeheader()
            w.writerows({"trial_id": str(i), "seed": str(1000 + i), "checkpoint": checkpoint} for i in range(rows))
        return path

    analytic = folder("antipodal", "", 3)
    assert _finished(analytic, 3, 1000, None) and not _finished(analytic, 4, 1000, None)
    assert not _finished(analytic, 3, 2000, None) and not _finished(analytic, 2, 1000, None)  # another run's
    learned = folder("vgn", f"{files[0][0]}, weights sha256 {files[0][1][:12]}", 3)
    assert _finished(learned, 3, 1000, files[0][0]) and not _finished(learned, 3, 1000, files[1][0])
    assert not _finished(tmp_path / "none" / "trials.csv", 1, 1000, None)


def test_the_plot_s_legend_names_the_planners_as_given():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from targo.core.levels import BINS
    from targo.protocols.offline_benchmark import draw_gsr

    bins = {f"[{lo:.1f}, {hi:.1f})": {"gsr": 0.5, "ci95": [0.4, 0.6]} for lo, hi in BINS}
    result = {"planners": {"targo-net": {"bins": bins}, "vgn": {"bins": bins}}}
    fig, ax = plt.subplots()
    draw_gsr(ax, result, {"targo-net": "TARGO-Net lite"})
    ax.legend()
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["TARGO-Net lite", "vgn"]
    plt.close(fig)
