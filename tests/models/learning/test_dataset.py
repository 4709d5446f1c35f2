"""The TARGO dataset layout: written by our code and read back identical, info, rebuild, and the
restricted unpickler refusing a crafted pickle."""

import json
import os
import pickle

import numpy as np
import pytest
from conftest import targo

from targo.drivers.sim.objects import TEST_OBJECTS
from targo.models.learning import dataset as ds
from targo.models.learning.safe_pickle import UnsafePickleError, load_mesh_pose_dict


@pytest.fixture(scope="module")
def sim_dataset(sim_cell, tmp_path_factory):
    """Two packed sim scenes, two targets each, written in the TARGO layout by our own writer."""
    from targo.drivers.sim.truth import sim_occlusion_levels

    root = tmp_path_factory.mktemp("dataset")
    world = sim_cell.sim
    objects = {o.name: o for o in TEST_OBJECTS}
    grasps, written = [], {}
    for k in range(2):
        world.reset(seed=[50 + k, 1])
        rng = np.random.default_rng(50 + k)
        world.place_packed([objects[n] for n in ("can", "tea_box", "bottle", "duck", "hex_tall")], rng)
        frame = sim_cell.camera.capture()
        levels = sim_occlusion_levels(world, min_visible=80)
        for uid in sorted(levels)[:2]:
            arrays, poses = ds.scene_from_sim(sim_cell, uid, frame)
            name = f"scene{k:02d}_c_{uid}"
            ds.write_scene(root / "scenes" / f"{name}.npz", arrays)
            written[name] = arrays
            grasps += [
                {
                    "scene_id": name,
                    "qx": 0,
                    "qy": 0,
                    "qz": 0,
                    "qw": 1,
                    "x": 0.15,
                    "y": 0.15,
                    "z": 0.1,
                    "width": 0.05,
                    "label": label,
                }
                for label in (1, 0, 0)
            ]
        ds.write_mesh_pose_dict(root / "mesh_pose_dict" / f"scene{k:02d}_c.npz", poses)
    (root / "setup.json").write_text(json.dumps(ds.setup_from_cell(sim_cell).to_dict()))
    ds.write_grasps(root / "grasps.csv", grasps)
    world.reset(seed=0)
    return root, written


def test_round_trip_reads_back_identical(sim_dataset):
    root, written = sim_dataset
    for name, arrays in written.items():
        back = ds.load_scene(root / "scenes" / f"{name}.npz")
        assert set(back) == set(arrays)
        for k, v in arrays.items():
            assert back[k].dtype == np.asarray(v).dtype and np.array_equal(back[k], v), k
        assert back["grid_scene"].shape == (1, 40, 40, 40) and back["mask_targ"].dtype == np.int64
        assert back["pc_depth_targ"].shape == (2048, 3)
    poses = load_mesh_pose_dict(root / "mesh_pose_dict" / "scene00_c.npz")
    assert poses[0][0] == "setup/plane" and len(poses) == 6
    assert all(T.shape == (4, 4) for _, _, T in poses.values())
    setup = ds.read_setup(root)
    assert setup.size == 0.3 and setup.width == 640 and np.allclose(setup.K[0, 0], 540.0)


def test_info_and_rebuild(sim_dataset, tmp_path):
    root, written = sim_dataset
    d = json.loads(targo("dataset", "info", root, "--json").stdout)
    assert d["scenes"] == 2 and d["targets"] == 4 and d["scene_files"] == {"cluttered": 4, "single": 0}
    assert d["grasps"] == 12 and d["positives"] == 4 and sum(d["occlusion_histogram"].values()) == 4
    out = tmp_path / "rebuilt"
    p = targo("dataset", "rebuild", root, "--out", out)
    assert p.returncode == 0, p.stderr
    report = json.loads(p.stdout)
    assert report["scenes"] == 4 and report["grid_scene_mean_abs_diff"] == 0.0  # our perception, both times
    for name, arrays in written.items():
        back = ds.load_scene(out / "scenes" / f"{name}.npz")
        for k in ds.REBUILT_KEYS:
            assert np.array_equal(back[k], arrays[k]), k
    assert (out / "mesh_pose_dict" / "scene01_c.npz").read_bytes() == (
        root / "mesh_pose_dict" / "scene01_c.npz"
    ).read_bytes()
    again = targo("dataset", "rebuild", root, "--out", out)
    assert again.returncode != 0 and "is not empty" in again.stderr


class _Boom:
    def __reduce__(self):
        return (os.system, ("touch pwned",))


def test_restricted_unpickler_refuses_a_crafted_pickle(tmp_path, sim_dataset):
    evil = np.empty((), dtype=object)
    evil[()] = {1: ("mesh.obj", 1.0, _Boom())}
    np.savez(tmp_path / "evil.npz", pc=evil)
    with pytest.raises(UnsafePickleError, match="posix.system|os.system"):
        load_mesh_pose_dict(tmp_path / "evil.npz")
    assert not (tmp_path / "pwned").exists() and not os.path.exists("pwned")
    # a plain-data pickle of the wrong shape, and an arbitrary object that is not code, are refused too
    odd = np.empty((), dtype=object)
    odd[()] = {1: ("mesh.obj", 1.0)}
    np.savez(tmp_path / "odd.npz", pc=odd)
    with pytest.raises(Exception, match="not \\(mesh path, scale, finite 4x4 pose\\)"):
        load_mesh_pose_dict(tmp_path / "odd.npz")
    with open(tmp_path / "pc.npy", "wb") as f:
        np.lib.format.write_array_header_1_0(f, {"descr": "|O", "fortran_order": False, "shape": ()})
        pickle.dump(np.array(set([1]), dtype=object), f)
    import zipfile

    with zipfile.ZipFile(tmp_path / "set.npz", "w") as z:
        z.write(tmp_path / "pc.npy", "pc.npy")
    with pytest.raises(UnsafePickleError, match="holds a set, not plain data"):
        load_mesh_pose_dict(tmp_path / "set.npz")  # no global needed, caught by the plain-data check
    import collections

    other = np.empty((), dtype=object)
    other[()] = collections.OrderedDict({1: ("m", 1.0, np.eye(4))})
    np.savez(tmp_path / "ordered.npz", pc=other)
    with pytest.raises(UnsafePickleError, match="collections.OrderedDict"):
        load_mesh_pose_dict(tmp_path / "ordered.npz")
    # a dataset holding the crafted file is refused as a whole, before anything is written
    root, _ = sim_dataset
    bad = tmp_path / "bad"
    import shutil

    shutil.copytree(root, bad)
    shutil.copy(tmp_path / "evil.npz", bad / "mesh_pose_dict" / "scene00_c.npz")
    p = targo("dataset", "rebuild", bad, "--out", tmp_path / "out", cwd=tmp_path)
    assert p.returncode != 0 and "only plain data" in p.stderr and len(p.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists() and not (tmp_path / "out.partial").exists()
    assert not (tmp_path / "pwned").exists()


def test_dataset_errors(sim_dataset, tmp_path):
    root, _ = sim_dataset
    p = targo("dataset", "info", tmp_path)
    assert p.returncode != 0 and "setup.json is missing" in p.stderr
    import shutil

    broken = tmp_path / "broken"
    shutil.copytree(root, broken)
    (broken / "scenes" / "scene01_c_1.npz").unlink(missing_ok=True)
    victim = sorted((broken / "scenes").glob("*.npz"))[-1]
    victim.unlink()
    p = targo("dataset", "info", broken)
    assert p.returncode != 0 and f"{victim.stem}.npz" in p.stderr and "no file in scenes/" in p.stderr
    with pytest.raises(ds.DatasetError, match="pickled"):
        ds.write_scene(tmp_path / "x.npz", {"pc": np.array([None], dtype=object)})


def test_shared_references_are_bounded_work(tmp_path):
    """A few KB of a list shared 200 times at each of 4 levels: 200^4 paths through it. The plain-data check
    visits each container once, so it answers at once (it hung for minutes)."""
    import time

    level = [0.0]
    for _ in range(4):
        level = [level] * 200
    wrapped = np.empty((), dtype=object)
    wrapped[()] = {1: ("mesh.obj", 1.0, level)}
    np.savez(tmp_path / "shared.npz", pc=wrapped)
    assert (tmp_path / "shared.npz").stat().st_size < 4000
    t = time.perf_counter()
    with pytest.raises(Exception, match="not \\(mesh path, scale, finite 4x4 pose\\)"):
        load_mesh_pose_dict(tmp_path / "shared.npz")
    assert time.perf_counter() - t < 5.0
    wide = np.empty((), dtype=object)  # many distinct values: refused by the budget, not walked forever
    wide[()] = {i: ("m", 1.0, [float(i)] * 4) for i in range(300_000)}
    np.savez(tmp_path / "wide.npz", pc=wide)
    from targo.models.learning.safe_pickle import UnsafePickleError

    with pytest.raises(UnsafePickleError, match="more than 1,000,000 values"):
        load_mesh_pose_dict(tmp_path / "wide.npz")


@pytest.mark.parametrize(
    "command, damage, why",
    [
        (
            "info",
            lambda r: (r / "grasps.csv").write_text((r / "grasps.csv").read_text().replace(",1\n", ",abc\n", 1)),
            "label 'abc' is not a number",
        ),
        (
            "info",
            lambda r: (r / "grasps.csv").write_text((r / "grasps.csv").read_text().replace(",1\n", ",2\n", 1)),
            "label '2' is not 0 or 1",
        ),
        (
            "info",
            lambda r: (r / "grasps.csv").write_bytes((r / "grasps.csv").read_bytes() + b"\xff\xfe,\n"),
            "not UTF-8",
        ),
        (
            "info",
            lambda r: (r / "setup.json").write_text(
                (r / "setup.json").read_text().replace('"size": 0.3', '"size": NaN')
            ),
            "positive and finite",
        ),
        (
            "info",
            lambda r: sorted((r / "scenes").glob("*.npz"))[0].write_bytes(os.urandom(2000)),
            "not a readable .npz",
        ),
        ("info", lambda r: sorted((r / "scenes").glob("*.npz"))[0].write_bytes(b""), "not a readable .npz"),
        (
            "rebuild",
            lambda r: np.savez(
                sorted((r / "scenes").glob("*.npz"))[0], grid_scene=np.zeros((40, 40)), occ_targ=np.float64(0.1)
            ),
            "grid_scene has shape \\[40, 40\\]",
        ),
        (
            "rebuild",
            lambda r: np.savez(
                sorted((r / "scenes").glob("*.npz"))[0], extrinsics=np.full((1, 7), np.nan), occ_targ=np.float64(0.1)
            ),
            "extrinsics is not all finite",
        ),
    ],
)
def test_damaged_dataset_files_are_one_line_refusals(sim_dataset, tmp_path, command, damage, why):
    """Dataset reproductions: each is one line naming the file and what is wrong, never a
    traceback, never "interrupted"; a rebuild writes nothing."""
    import re
    import shutil

    root, _ = sim_dataset
    bad = tmp_path / "bad"
    shutil.copytree(root, bad)
    assert '"size": 0.3' in (bad / "setup.json").read_text()
    damage(bad)
    extra = ["--out", str(tmp_path / "out")] if command == "rebuild" else []
    p = targo("dataset", command, bad, *extra)
    assert p.returncode == 2 and "Traceback" not in p.stderr and "interrupted" not in p.stderr, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and re.search(why, p.stderr), p.stderr
    assert not (tmp_path / "out").exists()
