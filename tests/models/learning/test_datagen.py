"""`targo datagen`: label semantics, balancing, resume after an interruption, determinism, and no test
object in training data."""

import csv
import dataclasses
import json
import re

import numpy as np
import pytest
from conftest import targo

from targo.core.gripper import PANDA_HAND
from targo.models.learning.datagen import DatagenConfig, balance, generate, longest_run_middle
from targo.models.learning.safe_pickle import load_mesh_pose_dict

CFG = DatagenConfig(candidates=6)


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture
def small(small_dataset):
    return small_dataset


def _key(r):
    return tuple(round(float(r[k]), 5) for k in ("qx", "qy", "qz", "qw", "x", "y", "z"))


def test_labels_clutter_success_implies_single_success(small):
    out, summary = small
    rows = _rows(out / "grasps_raw.csv")
    assert summary["scenes"] == 2 and summary["grasps_raw"] == len(rows) > 0
    single = {(r["scene_id"].replace("_s_", "_"), _key(r)): int(r["label"]) for r in rows if "_s_" in r["scene_id"]}
    clutter = [r for r in rows if "_c_" in r["scene_id"]]
    assert len(clutter) == len(single)  # every single-scene candidate has its clutter row
    for r in clutter:
        s = single[(r["scene_id"].replace("_c_", "_"), _key(r))]
        assert int(r["label"]) <= s  # clutter can only remove successes
    assert any(int(r["label"]) for r in rows)
    assert all(0.0 < float(r["width"]) <= 0.08 for r in rows)


def test_dataset_layout_and_no_test_objects(small):
    from targo.drivers.sim.objects import TEST_OBJECTS
    from targo.models.learning import dataset as ds

    out, _ = small
    d = json.loads(targo("dataset", "info", out, "--json").stdout)
    assert d["scenes"] == 2 and d["scene_files"]["cluttered"] == d["scene_files"]["single"] > 0
    assert d["occupancy_files"] == d["scene_files"]["single"] + d["scenes"]  # one per target alone, one per scene
    test_names = {o.name for o in TEST_OBJECTS}
    for f in (out / "mesh_pose_dict").glob("*.npz"):
        for uid, (mesh, _, _) in load_mesh_pose_dict(f).items():
            assert uid == 0 or (mesh.startswith("targo-train/train_") and mesh.split("/")[1] not in test_names)
    single = ds.load_scene(sorted((out / "scenes").glob("*_s_*.npz"))[0])
    clutter = ds.load_scene(sorted((out / "scenes").glob("*_c_*.npz"))[0])
    assert single["complete_target_pc"].shape == (2048, 3) and single["pc_depth_targ"].shape == (2048, 3)
    assert single["complete_target_tsdf"].shape == (1, 40, 40, 40) and "mask_scene" not in single
    assert clutter["mask_scene"].shape == (1, 480, 640) and 0.0 <= float(clutter["occ_targ"]) <= 0.95


def test_balancing():
    rng = np.random.default_rng(0)
    rows = [
        {"scene_id": f"a_{k}_1", "x": 0.1, "y": 0.1, "z": 0.1, "label": int(i < 3)}
        for k in ("c", "s")
        for i in range(10)
    ]
    rows.append({"scene_id": "a_c_1", "x": 0.01, "y": 0.1, "z": 0.1, "label": 1})  # too near the edge: dropped
    out = balance(rows, rng)
    for kind in ("_c_", "_s_"):
        rs = [r for r in out if kind in r["scene_id"]]
        assert sum(r["label"] for r in rs) == 3 and len(rs) == 6
    assert all(r["x"] >= 0.02 for r in out)
    assert longest_run_middle([False, True, True, True, False, True]) == 2
    assert longest_run_middle([True, True, False, False, False, False]) == 0
    assert longest_run_middle([False] * 6) is None


def test_resume_after_an_interruption(tmp_path):
    out = tmp_path / "d"
    generate(out, 1, seed=5, workers=1, cfg=CFG)
    first = out / "done" / "0005000000.csv"
    stamp, text = first.stat().st_mtime_ns, first.read_text()
    # an interrupted scene leaves a scratch folder and no done/ record: it is redone from the start
    junk = out / ".partial" / "0005000001" / "scenes"
    junk.mkdir(parents=True)
    (junk / "0005000001_c_99.npz").write_bytes(b"half-written")
    summary = generate(out, 2, seed=5, workers=1, cfg=CFG)
    assert summary["scenes"] == 2 and first.stat().st_mtime_ns == stamp and first.read_text() == text
    assert not (out / "scenes" / "0005000001_c_99.npz").exists() and not (out / ".partial" / "0005000001").exists()
    # the same scene in another folder: the same rows (seeded)
    again = tmp_path / "e"
    generate(again, 1, seed=5, workers=1, cfg=CFG)
    assert (again / "done" / "0005000000.csv").read_text() == text
    from targo.core.errors import TargoError

    with pytest.raises(TargoError, match="other settings"):
        generate(out, 2, seed=6, workers=1, cfg=CFG)
    p = targo("datagen", "--out", out, "--scenes", "2", "--seed", "5", "--candidates", "6", "--workers", "1")
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["scenes"] == 2 and first.stat().st_mtime_ns == stamp
    # another run holding the folder: refused, nothing written
    from filelock import FileLock

    with FileLock(out / ".datagen.lock"):
        p = targo("datagen", "--out", out, "--scenes", "3", "--seed", "5", "--candidates", "6")
    assert p.returncode == 2 and "another targo datagen is writing" in p.stderr
    assert not (out / "done" / "0005000002.csv").exists()


def test_a_folder_from_before_the_faster_labeller_resumes_only_with_its_labeller(tmp_path):
    """datagen.json of a folder written before the labeller's options existed names none of them: it was
    labelled with every candidate simulated at 150 solver iterations, the arm in the world and every grasp
    to its end with the trial's motion, and resumes only with those."""
    from targo.core.errors import TargoError
    from targo.models.learning.datagen import LEGACY

    out = tmp_path / "old"
    generate(out, 1, seed=5, workers=1, cfg=DatagenConfig(candidates=6, **LEGACY))
    meta = json.loads((out / "datagen.json").read_text())
    for key in LEGACY:
        del meta["config"][key]
    (out / "datagen.json").write_text(json.dumps(meta))
    asked = dataclasses.asdict(CFG)
    # every labeller option, in the config's order, with its old value and the one asked for
    changed = ", ".join(f"{k} {LEGACY[k]} (asked {v})" for k, v in asked.items() if k in LEGACY)
    assert changed.startswith("screen False (asked True), solver_iterations 150 (asked ")
    with pytest.raises(TargoError, match=re.escape(changed)):
        generate(out, 2, seed=5, workers=1, cfg=CFG)
    old_motion = ["--still-speed", "0.001", "--settle-steps", "10", "--close-speed", "0.1", "--lift-step", "0.002"]
    p = targo(
        "datagen",
        "--out",
        out,
        "--scenes",
        "1",
        "--seed",
        "5",
        "--candidates",
        "6",
        "--no-screen",
        "--solver-iterations",
        "150",
        "--no-early-end",
        "--arm-in-world",
        *old_motion,
        "--shake-step",
        "0.004",
    )
    assert p.returncode == 0, p.stderr


def test_the_fast_labeller_labels_the_same_candidates_alike():
    """The default labeller (no arm, each grasp's simulation ended once decided, fewer solver iterations, a
    quicker motion) labels the same candidates as the shipped data's, which simulates every grasp to its end
    with the trial's motion and the arm in the world (the measured agreement is in
    benchmarks/datagen_rate.py; here at least 98% of two scenes' rows)."""
    import tempfile
    from pathlib import Path

    from targo.models.learning.datagen import generate_scene

    rows = {}
    for name, cfg in (
        (
            "full",
            DatagenConfig(
                candidates=6,
                solver_iterations=50,
                early_end=False,
                arm_in_world=True,
                settle_steps=10,
                close_speed=0.1,
                lift_step=0.002,
                shake_step=0.004,
            ),
        ),
        ("fast", DatagenConfig(candidates=6)),
    ):
        rows[name] = []
        for k in (0, 1):
            with tempfile.TemporaryDirectory() as d:
                rows[name] += generate_scene(k, Path(d), 11, cfg)
    full, fast = rows["full"], rows["fast"]
    # the same candidates (a label's yaw, the middle of its run of successes, may move with a marginal yaw)
    assert [(r["scene_id"], r["x"], r["y"], r["z"]) for r in full] == [
        (r["scene_id"], r["x"], r["y"], r["z"]) for r in fast
    ]
    assert len(full) > 40 and sum(r["label"] for r in full) > 3
    assert sum(x["label"] == y["label"] for x, y in zip(full, fast)) >= 0.98 * len(full)


def test_occupancy_samples(small):
    """GIGA's occupancy files: in the padded box of the objects, float16 points, and for the target alone the
    occupied points lie in the hull of its complete surface."""
    from scipy.spatial import Delaunay

    from targo.models.learning import dataset as ds

    out, _ = small
    clutter = sorted((out / "occ").glob("*_c.npz"))
    assert clutter and all(np.load(f)["points"].dtype == np.float16 for f in clutter)
    for f in sorted((out / "scenes").glob("*_s_*.npz"))[:3]:
        pts, occ = ds.read_occupancy(out, f.stem)
        complete = ds.load_scene(f)["complete_target_pc"]
        assert 0.05 < occ.mean() < 0.7
        inside = Delaunay(complete).find_simplex(pts[occ]) >= 0
        assert inside.mean() > 0.95
        assert (Delaunay(complete).find_simplex(pts[~occ]) >= 0).mean() < 0.05
    c_pts, c_occ = ds.read_occupancy(out, sorted((out / "scenes").glob("*_c_*.npz"))[0].stem)
    assert c_occ.sum() > 0 and len(c_pts) == DatagenConfig().occupancy_points


def test_unreachable_grasps_cannot_reach_the_object():
    """The geometric negatives: pointing down over the top with the fingertips above it, or backed off along a
    normal with the fingertips short of the surface point."""
    from targo.models.learning.datagen import unreachable_grasps

    FINGER_DEPTH = PANDA_HAND.finger_depth

    rng = np.random.default_rng(0)
    top = 0.12
    pts = np.c_[rng.uniform(-0.02, 0.02, (50, 2)), np.full(50, top)]
    side = np.c_[np.full(50, 0.02), rng.uniform(-0.02, 0.02, 50), rng.uniform(0.05, top, 50)]
    nrm = np.r_[np.tile([0, 0, 1.0], (50, 1)), np.tile([1.0, 0, 0], (50, 1))]
    poses = unreachable_grasps(np.r_[pts, side], nrm, top, rng, column=8, far=6, finger_depth=PANDA_HAND.finger_depth)
    assert len(poses) == 14
    for T in poses[:8]:
        assert T[2, 2] < -0.999  # approach straight down
        assert T[2, 3] + FINGER_DEPTH * T[2, 2] > top  # fingertips stay above the top
        assert abs(T[0, 3]) <= 0.02 and abs(T[1, 3]) <= 0.02
    for T in poses[8:]:
        z = T[:3, 2]
        tip = T[:3, 3] + FINGER_DEPTH * z
        # the fingertip stops at least 1 cm short of the surface along the approach
        hit = np.r_[pts, side][np.argmin(np.linalg.norm(np.cross(np.r_[pts, side] - T[:3, 3], z), axis=1))]
        assert np.dot(hit - tip, z) >= 0.0099


def test_generated_labels_keep_the_negatives_and_the_column(small):
    """grasps.csv keeps every negative (no balancing) and holds the column negatives above each target."""
    out, summary = small
    rows = _rows(out / "grasps.csv")
    pos = sum(int(r["label"]) for r in rows)
    assert summary["grasps"] == len(rows) and len(rows) - pos > 2 * pos
    down = [r for r in rows if int(r["label"]) == 0 and float(r["width"]) == 0.08]
    assert len(down) >= 8 * summary["scenes"]
    # the column: each target has negatives higher above its top than any simulated candidate can be (the
    # TCP of those is at most 5.5 cm off the surface), and nothing labelled there succeeds
    from targo.models.learning import dataset as ds

    for f in sorted((out / "scenes").glob("*_s_*.npz")):
        top = ds.load_scene(f)["complete_target_pc"][:, 2].max()
        above = [r for r in rows if r["scene_id"] == f.stem and float(r["z"]) > top + 0.056]
        assert len(above) >= 3 and all(int(r["label"]) == 0 for r in above)


def test_antipodal_proposals_and_the_robustness_label_add_to_the_same_scene(small, tmp_path):
    """With antipodal candidates, a scene keeps every row it had (their draws come from the same stream) and
    gains the planner's grasps, mostly positives; with a robustness depth, labels only ever drop to 0."""
    out, _ = small
    plain = {(r["scene_id"], _key(r)): int(r["label"]) for r in _rows(out / "done" / "0001000000.csv")}
    a = tmp_path / "a"
    generate(a, 1, seed=1, workers=1, cfg=DatagenConfig(candidates=6, antipodal_candidates=4))
    rows = {(r["scene_id"], _key(r)): int(r["label"]) for r in _rows(a / "done" / "0001000000.csv")}
    assert set(plain) < set(rows) and all(rows[k] == v for k, v in plain.items())
    extra = [(k, v) for k, v in rows.items() if k not in plain]
    single = [v for k, v in extra if "_s_" in k[0]]
    assert 0 < len(single) <= 4 * len({k[0] for k in plain if "_s_" in k[0]})
    assert sum(single) >= len(single) / 2, single
    r = tmp_path / "r"
    generate(r, 1, seed=1, workers=1, cfg=DatagenConfig(candidates=6, robust_depth=0.01))
    robust = {(x["scene_id"], _key(x)): int(x["label"]) for x in _rows(r / "done" / "0001000000.csv")}
    assert robust.keys() == plain.keys() and all(robust[k] <= v for k, v in plain.items())
    # a folder from before the options existed resumes with their defaults (nothing left to generate in it)
    import shutil

    old = tmp_path / "old"
    shutil.copytree(out, old)
    meta = json.loads((old / "datagen.json").read_text())
    for k in ("antipodal_candidates", "robust_depth"):
        meta["config"].pop(k)
    (old / "datagen.json").write_text(json.dumps(meta))
    assert generate(old, 2, seed=1, workers=1, cfg=CFG)["scenes"] == 2


def test_the_robustness_label_refuses_a_rim_grasp_that_the_plain_label_accepts():
    """A cube grasped top-down 4.5 cm above its top (the fingers overlap it by 5 mm) survives the lift and
    the shake; 1 cm shallower it cannot be held, so the robustness label says no. 2 cm above, both say yes."""
    from targo.core.geometry import pose
    from targo.drivers.sim.hand import FloatingHand, GraspMotion, execute_grasp
    from targo.drivers.sim.objects import catalog
    from targo.drivers.sim.world import SimConfig, SimWorld
    from targo.models.learning.datagen import grasp_frame, robust_success

    world = SimWorld(SimConfig(seed=0))
    world.reset(seed=0)
    c = world.workspace.T_base_task @ [0.15, 0.15, 0, 1]
    uid = world.spawn(catalog(None)["cube"], [c[0], c[1], world.workspace.table_z + 0.05])
    world.settle()
    hand = FloatingHand(world, PANDA_HAND)
    state = world.p.saveState()
    lo, hi = (np.asarray(v) for v in world.p.getAABB(uid))
    verdicts = {}
    for h in (0.02, 0.045):
        T = pose(grasp_frame(np.array([0.0, 0.0, 1.0])), ((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, hi[2] + h))
        world.p.restoreState(state)
        plain = execute_grasp(world, hand, T, uid)[0]
        world.p.restoreState(state)
        verdicts[h] = (plain, robust_success(world, hand, T, uid, 0.01, GraspMotion()))
    world.p.disconnect()
    assert verdicts == {0.02: (True, True), 0.045: (True, False)}
