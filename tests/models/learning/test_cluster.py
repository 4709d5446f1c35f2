"""`targo datagen --ray` and `targo benchmark --ray` on a real local Ray instance: the same files and results
as a local run, a killed worker's scene retried, a failing task reported."""

import csv
import json
import os
import signal
import threading
import time

import numpy as np
import pytest
from conftest import targo

ray = pytest.importorskip("ray")

from targo.core.cluster import ray_map  # noqa: E402
from targo.core.errors import ClusterError  # noqa: E402
from targo.models.learning.datagen import DatagenConfig, datagen_scene, generate  # noqa: E402
from targo.models.learning.safe_pickle import load_mesh_pose_dict  # noqa: E402

SCENES, SEED, CANDIDATES = 2, 4, 4


def _arrays(root):
    """Every array of every .npz under root, by relative path (npz bytes hold write times; arrays do not);
    the mesh-pose dicts (object arrays) through the safe loader."""
    out = {}
    for f in sorted(root.rglob("*.npz")):
        if f.parent.name == "mesh_pose_dict":
            d = load_mesh_pose_dict(f)
            out[str(f.relative_to(root))] = {f"{uid}/{i}": np.asarray(v[i]) for uid, v in d.items() for i in range(3)}
            continue
        with np.load(f) as z:
            out[str(f.relative_to(root))] = {k: z[k] for k in z.files}
    return out


def _same_data(a, b):
    for name in ("grasps.csv", "grasps_raw.csv", "setup.json", "datagen.json"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    for sub in ("done",):
        assert sorted(p.name for p in (a / sub).iterdir()) == sorted(p.name for p in (b / sub).iterdir())
    xa, xb = _arrays(a), _arrays(b)
    assert sorted(xa) == sorted(xb) and len(xa) > 3 * SCENES
    for f in xa:
        assert sorted(xa[f]) == sorted(xb[f]), f
        for k in xa[f]:
            np.testing.assert_array_equal(xa[f][k], xb[f][k], err_msg=f"{f}:{k}")


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    generate(out, SCENES, SEED, workers=1, cfg=DatagenConfig(candidates=CANDIDATES))
    return out


@pytest.mark.slow
def test_cli_datagen_on_a_local_ray_instance_equals_the_local_pool(local_run, tmp_path):
    """`--ray auto` starts (and stops) its own local instance; the files equal a --workers 1 run's (the
    library's Ray run is held to the same data by the killed-worker test of `make test`)."""
    assert not ray.is_initialized()
    out = tmp_path / "ray"
    cmd = ("datagen", "--out", out, "--scenes", SCENES, "--seed", SEED, "--candidates", CANDIDATES)
    r = targo(*cmd, "--workers", 2, "--ray", "auto", process=True)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["scenes"] == SCENES
    assert not ray.is_initialized()
    _same_data(local_run, out)
    # resumable like the local pool: a second call finds every scene done and starts no task
    r = targo(*cmd, "--ray", "auto", process=True)
    assert r.returncode == 0, r.stderr
    _same_data(local_run, out)


def test_an_unreachable_or_malformed_cluster_address_is_one_line(tmp_path):
    r = targo("datagen", "--out", tmp_path / "x", "--scenes", 1, "--ray", "127.0.0.1:1", process=True)
    assert r.returncode == 3 and "cannot start or join Ray at '127.0.0.1:1'" in r.stderr
    r = targo(
        "benchmark",
        "--scenes",
        1,
        "--planner",
        "antipodal",
        "--ray",
        "head-node",
        "--out",
        tmp_path / "b",
        process=True,
    )
    assert r.returncode == 2 and "--ray takes 'auto' or a cluster's HOST:PORT" in r.stderr
    assert not (tmp_path / "x").exists() and not (tmp_path / "b").exists()  # refused before anything was written
    assert "Traceback" not in r.stderr


@pytest.fixture(scope="module")
def cluster():
    """A Ray instance in this process (2 CPUs, loopback), as a cluster the library joins and leaves running."""
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        log_to_driver=False,
        _node_ip_address="127.0.0.1",
        object_store_memory=256 * 1024**2,
        _system_config={"worker_niceness": 0},
    )
    yield
    ray.shutdown()


def _scene_workers():
    import psutil

    found = []
    for p in psutil.process_iter(["cmdline"]):
        try:
            if " ".join(p.info["cmdline"] or []).startswith("ray::targo-datagen-scene"):
                found.append(p.pid)
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            pass
    return found


@pytest.mark.slow  # a worker killed mid-scene: about 25 s of Ray start-up and datagen
def test_a_killed_worker_s_scene_is_retried_and_the_data_is_complete(cluster, local_run, tmp_path):
    out = tmp_path / "killed"
    killed = []

    def kill_one():
        deadline = time.time() + 120
        while time.time() < deadline and not killed:
            pids = _scene_workers()
            if pids:
                time.sleep(1.0)  # mid-scene: its scratch folder is being written
                os.kill(pids[0], signal.SIGKILL)
                killed.append(pids[0])
            time.sleep(0.2)

    t = threading.Thread(target=kill_one)
    t.start()
    summary = generate(out, SCENES, SEED, workers=2, cfg=DatagenConfig(candidates=CANDIDATES), ray="auto")
    t.join()
    assert killed, "no scene task was seen running"
    assert summary["scenes"] == SCENES
    assert not (out / ".partial").exists() or not any((out / ".partial").iterdir())
    _same_data(local_run, out)


@pytest.mark.slow  # a Ray instance's start-up and a scene: about 12 s, so every Ray case is in make test-slow
def test_a_task_that_keeps_failing_is_reported_and_the_others_finish(cluster, tmp_path):
    good = (0, str(tmp_path / "ok"), SEED, DatagenConfig(candidates=CANDIDATES))
    bad = (1, str(tmp_path / "bad"), SEED, "not a config")  # raises in the worker, every time
    with pytest.raises(ClusterError, match=r"1 of 2 tasks failed after 1 retries: \(1, .*AttributeError"):
        ray_map(datagen_scene, [bad, good], "auto", retries=1)
    with open(tmp_path / "ok" / "done" / f"{SEED:04d}000000.csv", newline="") as f:
        assert len(list(csv.DictReader(f))) > 0  # the good scene was committed


@pytest.mark.slow  # about 20 s of benchmark twice
def test_benchmark_over_ray_gives_the_local_result(cluster):
    from targo.models.planning.registry import make_planner
    from targo.protocols.offline_benchmark import PlannerSpec, run_benchmark, run_benchmark_ray

    local = run_benchmark({"antipodal": make_planner("antipodal")}, 2, 12345)
    seen = []
    remote = run_benchmark_ray([PlannerSpec("antipodal")], 2, "auto", 12345, progress=lambda k, n: seen.append(k))
    assert local["cases"] > 0 and seen == [1, 2]
    for j in (local, remote):
        for table in j["planners"].values():
            assert table.pop("plan_s_median") > 0  # each machine's own timing
    assert json.dumps(local, sort_keys=True) == json.dumps(remote, sort_keys=True)
    # a balanced set's cases (here two of scene 1's targets) give the same result over Ray too
    from targo.protocols.benchmark_sets import BenchmarkSet, SetCase
    from targo.protocols.offline_benchmark import scene_targets

    cases = tuple(SetCase(1, uid, name, ol) for uid, name, ol in scene_targets(1, 12345)[:2])
    bset = BenchmarkSet(12345, 0.3, "test", 1, 2, cases)
    local = run_benchmark({"antipodal": make_planner("antipodal")}, 0, 0, benchmark_set=bset)
    remote = run_benchmark_ray([PlannerSpec("antipodal")], 0, "auto", 0, benchmark_set=bset)
    assert local["cases"] == 2 and local["set"]["sha256"] == bset.sha256()
    for j in (local, remote):
        for table in j["planners"].values():
            table.pop("plan_s_median")
    assert json.dumps(local, sort_keys=True) == json.dumps(remote, sort_keys=True)


@pytest.mark.slow  # draws about 15 scenes twice and benchmarks the set
def test_a_balanced_set_is_drawn_alike_here_and_over_ray_and_fills_every_bin(tmp_path):
    from targo.core.levels import bin_of
    from targo.protocols.benchmark_sets import BIN_NAMES, load_set
    from targo.protocols.offline_benchmark import draw_benchmark_set

    here = draw_benchmark_set(1, 12345)
    over_ray = draw_benchmark_set(1, 12345, ray="auto", workers=2)
    assert here == over_ray and sorted(bin_of(c.occlusion) for c in here.cases) == sorted(BIN_NAMES)
    p = targo("benchmark", "--planner", "antipodal", "--per-bin", "1", "--out", tmp_path, "--json", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert load_set(tmp_path / "set.json") == here and json.loads(p.stdout)["set"]["sha256"] == here.sha256()
    assert json.loads(p.stdout)["occlusion_histogram"] == {b: 1 for b in BIN_NAMES}


@pytest.mark.slow
def test_ctrl_c_cancels_the_tasks_and_keeps_the_finished_scenes(local_run, tmp_path):
    import subprocess

    from conftest import TARGO

    out = tmp_path / "int"
    scenes = 24  # the signal must find scenes still running: a fast labeller finishes 8 before it arrives
    args = [
        "datagen",
        "--out",
        out,
        "--scenes",
        scenes,
        "--seed",
        SEED,
        "--candidates",
        CANDIDATES,
        "--workers",
        2,
        "--ray",
        "auto",
    ]
    p = subprocess.Popen([*TARGO, *map(str, args)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 600  # a loaded machine (the other test worker) starts Ray slowly

    def started() -> bool:
        return (out / "done").is_dir() and any((out / "done").iterdir())

    while time.time() < deadline and not started() and p.poll() is None:
        time.sleep(0.5)
    assert started() and p.poll() is None, "no scene finished before the deadline, or the run ended first"
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130 and "interrupted" in err and "Traceback" not in err
    kept = sorted(f.name for f in (out / "done").iterdir())
    assert 1 <= len(kept) < scenes and not _scene_workers()
    r = targo(*args, process=True)  # the same command resumes; its scenes equal the local run's
    assert r.returncode == 0, r.stderr
    assert len(list((out / "done").iterdir())) == scenes
    for f in sorted((local_run / "done").iterdir()):
        assert (out / "done" / f.name).read_bytes() == f.read_bytes()
