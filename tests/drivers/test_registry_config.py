"""Drivers by name (built-in and entry-point plugins) and the cell config; a plugin that exits at import,
fails to build or connect, or raises mid-trial is one line naming it and the cause, exit 3 (mid-trial an
aborted row, the JSON still printed)."""

import csv
import json
import sys
import textwrap

import numpy as np
import pytest
from conftest import plugin_site, targo

from targo.core.errors import ConfigError, UnknownNameError
from targo.drivers import registry
from targo.drivers.context import DriverContext
from targo.protocols.cell_config import load_config


def build_driver(kind: str, table: dict, context: DriverContext):
    """A driver from a config table, as a cell config builds it: the table checked, then the driver made."""
    return registry.make_driver(registry.driver_section(kind, table), context)


def test_unknown_type_lists_the_known_ones():
    with pytest.raises(UnknownNameError) as e:
        build_driver("arm", {"type": "ur99"}, DriverContext())
    assert "unknown arm driver 'ur99'" in str(e.value) and "sim" in str(e.value)
    with pytest.raises(ConfigError, match="needs a 'type'"):
        build_driver("camera", {}, DriverContext())


def test_sim_driver_rejects_options():
    with pytest.raises(
        ConfigError, match=r"\[gripper\]: unknown option\(s\) port \(known: model, geometry, fault, fault_at\)"
    ):
        build_driver("gripper", {"type": "sim", "port": "/dev/ttyUSB0"}, DriverContext())


def test_entry_point_plugin_is_found(tmp_path, monkeypatch):
    """A third-party package registering `gripper.fake-2f` in the `targo.drivers` entry-point group."""
    (tmp_path / "fake_targo_plugin.py").write_text(
        textwrap.dedent("""
        from targo.core.gripper import GRIPPER_MODELS
        from targo.drivers.base import Gripper, GraspState
        class FakeGripper(Gripper):
            name = "fake"
            def __init__(self, options, context):
                super().__init__(); self.options = options
                self.geometry = GRIPPER_MODELS["panda"]
            def activate(self): pass
            def open(self, width=None): pass
            def grasp(self, force=20.0, speed=0.05): return GraspState(0.01, True)
            def width(self): return 0.08
    """)
    )
    dist = tmp_path / "fake_targo_plugin-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: fake-targo-plugin\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[targo.drivers]\ngripper.fake-2f = fake_targo_plugin:FakeGripper\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert "fake-2f" in registry.known_types("gripper")
    g = build_driver("gripper", {"type": "fake-2f", "port": "x"}, DriverContext())
    assert type(g).__name__ == "FakeGripper" and g.options == {"port": "x"}
    assert ("gripper", "fake-2f") in {(k, t) for k, t, _ in registry.all_drivers()}
    sys.modules.pop("fake_targo_plugin", None)


def test_config_defaults_and_values(tmp_path):
    built_in = load_config(None)
    assert built_in.arm.type == "sim" and built_in.name == "sim-cell" and built_in.perception.segmenter == "region-grow"
    (tmp_path / "objs").mkdir()
    cfg = tmp_path / "cell.toml"
    cfg.write_text('[cell]\nname = "lab-1"\n[sim]\ndepth_noise = 0.005\nobjects = "objs"\n[camera]\ntype = "sim"\n')
    c = load_config(cfg)
    assert c.name == "lab-1" and c.sim.noise.sigma == 0.005 and c.sim.objects == str((tmp_path / "objs").resolve())
    cfg.write_text("[sim]\ndepth_noise = true\n")
    with pytest.raises(ConfigError, match=r"\[sim\] depth_noise: expected a number, got True"):
        load_config(cfg)
    cfg.write_text("[sim]\ndepth_noise = 0.5\n")
    with pytest.raises(ConfigError, match=r"\[sim\] depth_noise: expected from 0.0 to 0.05"):
        load_config(cfg)


def test_user_urdf_folder_becomes_the_catalog(tmp_path):
    from pathlib import Path

    import pybullet_data

    from targo.drivers.sim.objects import catalog

    src = Path(pybullet_data.getDataPath()) / "cube_small.urdf"
    text = src.read_text().replace(
        'filename="cube.obj"', f'filename="{Path(pybullet_data.getDataPath()) / "cube.obj"}"'
    )
    (tmp_path / "my_block.urdf").write_text(text)
    objs = catalog(tmp_path)
    assert list(objs) == ["my_block"] and objs["my_block"].shape == "urdf"
    with pytest.raises(ConfigError, match="holds no .urdf"):
        catalog(tmp_path / "empty_does_not_exist_yet" if False else _empty(tmp_path))


def _empty(tmp_path):
    d = tmp_path / "empty"
    d.mkdir()
    return d


@pytest.mark.parametrize(
    "arrays, why",
    [
        ({"rgb": np.zeros((0, 4, 5, 3), np.uint8), "depth": np.zeros((0, 4, 5), np.float32)}, "no frame"),
        ({"rgb": np.zeros((1, 4, 5, 3), np.float64), "depth": np.zeros((1, 4, 5), np.float32)}, "not uint8"),
        ({"rgb": np.zeros((1, 4, 5, 3), np.uint8), "depth": np.zeros((1, 4, 5), np.int64)}, "not metres"),
        ({"rgb": np.zeros((1, 4, 5, 3), np.uint8), "depth": np.full((1, 4, 5), -1.0)}, "negative"),
        ({"rgb": np.zeros((1, 4, 5, 3), np.uint8), "depth": np.full((1, 4, 5), np.inf)}, "infinite"),
        ({"K": np.full((3, 3), np.nan)}, "K is not a camera matrix"),
        ({"K": np.diag([-540.0, 540.0, 1.0])}, "K is not a camera matrix"),
        ({"rgb": np.zeros((1, 4, 5), np.uint8)}, "rgb must be"),
        ({"depth": None}, "not an npz with rgb, depth and K"),
    ],
)
def test_damaged_replay_frames_are_one_line_refusals(tmp_path, arrays, why):
    """Frames for the replay camera are validated before use: a loop over no frames, NaN
    intrinsics or negative depth would otherwise reach the perception."""
    from targo.drivers.replay_camera import ReplayCamera

    good = {
        "rgb": np.zeros((2, 4, 5, 3), np.uint8),
        "depth": np.full((2, 4, 5), 0.5, np.float32),
        "K": np.array([[540.0, 0, 2.5], [0, 540.0, 2.0], [0, 0, 1]]),
    }
    np.savez(tmp_path / "good.npz", **good)
    assert ReplayCamera({"frames": "good.npz", "loop": True}, DriverContext(tmp_path)).intrinsics.fx == 540.0
    np.savez(tmp_path / "bad.npz", **{k: v for k, v in {**good, **arrays}.items() if v is not None})
    with pytest.raises(ConfigError, match=why) as e:
        ReplayCamera({"frames": "bad.npz", "loop": True}, DriverContext(tmp_path))
    assert "\n" not in str(e.value)


def test_a_replay_file_declaring_huge_arrays_is_refused_unread(tmp_path, monkeypatch):
    from targo.drivers import replay_camera

    np.savez_compressed(
        tmp_path / "f.npz",
        rgb=np.zeros((50, 480, 640, 3), np.uint8),  # 46 MB declared, a few kB on disk
        depth=np.zeros((50, 480, 640), np.float32),
        K=np.eye(3),
    )
    assert (tmp_path / "f.npz").stat().st_size < 1_000_000
    monkeypatch.setattr(replay_camera, "MAX_BYTES", 10_000_000)
    monkeypatch.setattr(np, "load", lambda *a, **k: pytest.fail("the data was read"))
    with pytest.raises(ConfigError, match=r"declare 0.1 GB \(at most 0.01 GB\)"):
        replay_camera.ReplayCamera({"frames": "f.npz"}, DriverContext(tmp_path))


def test_a_gripper_that_declares_no_geometry_is_refused_when_built(monkeypatch):
    """The cell's gripper decides the hand the planners plan for: a driver that sets no `geometry` gets none
    by default, it is refused in one line."""
    from targo.drivers.base import GraspState, Gripper

    class Handless(Gripper):
        name = "handless"

        def __init__(self, options, context):
            super().__init__()

        def activate(self):
            pass

        def open(self, width=None):
            pass

        def grasp(self, force=20.0, speed=0.05):
            return GraspState(0.0, False)

        def width(self):
            return 0.0

    monkeypatch.setattr(registry, "driver_class", lambda kind, name: Handless)
    with pytest.raises(ConfigError, match="gripper driver 'handless' declares no geometry"):
        build_driver("gripper", {"type": "handless"}, DriverContext())


@pytest.fixture
def plugins(tmp_path):
    _, env = plugin_site(
        tmp_path,
        "raising-driver",
        "gripper.raising = raising_driver:RaisingGripper\narm.bad-constructor = raising_driver:BadConstructorArm\n"
        "camera.not-a-class = raising_driver:NOT_A_CLASS\n",
    )
    return tmp_path, env


@pytest.mark.parametrize(
    "call, at, error, trial",
    [("grasp", 1, "IndexError", 1), ("open", 3, "ValueError", 1), ("activate", 2, "RuntimeError", 2)],
)
def test_a_plugin_raising_mid_trial_is_an_aborted_row_and_exit_3(plugins, call, at, error, trial):
    tmp_path, env = plugins
    cfg = tmp_path / "cell.toml"
    cfg.write_text(f'[gripper]\ntype = "raising"\nraise_in = "{call}"\nat = {at}\nerror = "{error}"\n')
    p = targo(
        "run-trial",
        "--cell",
        cfg,
        "--trials",
        "2",
        "--seed",
        "5",
        "--logs",
        tmp_path / "logs",
        "--json",
        "--no-record",
        env=env,
    )
    assert p.returncode == 3, p.stderr
    assert "Traceback" not in p.stderr
    out = json.loads(p.stdout)  # --json intact
    with open(tmp_path / "logs" / "default" / "trials.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    last = rows[-1]
    assert out["rows"][-1]["trial_id"] == last["trial_id"] and len(rows) == trial
    assert last["outcome"] == "aborted"
    assert f"gripper driver 'raising' ({call}): {error}" in last["failure_reason"], last["failure_reason"]


def test_a_plugin_failing_to_build_or_connect_is_one_line(plugins):
    tmp_path, env = plugins
    for table, want in [
        (
            '[arm]\ntype = "bad-constructor"\n',
            "arm driver 'bad-constructor' (constructor): ValueError: calibration table missing",
        ),
        ('[camera]\ntype = "not-a-class"\n', "camera driver 'not-a-class' is a int, not a class"),
        (
            '[gripper]\ntype = "raising"\nraise_in = "connect"\nerror = "KeyError"\n',
            "gripper driver 'raising' (connect): KeyError",
        ),
    ]:
        cfg = tmp_path / "cell.toml"
        cfg.write_text(table)
        p = targo("run-trial", "--cell", cfg, "--logs", tmp_path / "logs", env=env)
        assert p.returncode in (2, 3) and "Traceback" not in p.stderr, p.stderr
        (line,) = [x for x in p.stderr.splitlines() if x.startswith("targo: error:")]
        assert want in line, line
        assert not (tmp_path / "logs" / "default").exists()  # nothing was written
        c = targo("drivers", "check", "--cell", cfg, "--json", env=env)
        assert "Traceback" not in c.stderr
        if "not a class" in want:  # no driver to check: the config itself is refused, before any device
            assert c.returncode == 2 and want in c.stderr, c.stderr
            continue
        assert c.returncode == 3
        failed = [r for r in json.loads(c.stdout) if not r["ok"]]
        assert any(want in r["detail"] for r in failed), failed


@pytest.fixture
def exiting_plugin(tmp_path):
    return plugin_site(
        tmp_path,
        "exits",
        "gripper.exits = exits_at_import:Gripper\ngripper.raising = raising_driver:RaisingGripper\n",
    )[1]


def test_a_plugin_calling_sys_exit_at_import_is_one_line_not_success(tmp_path, exiting_plugin):
    cfg = tmp_path / "cell.toml"
    cfg.write_text('[gripper]\ntype = "exits"\n')
    want = "gripper driver 'exits' failed to load from exits_at_import:Gripper: it called sys.exit(0) at import"
    for args in (
        ("run-trial", "--cell", cfg, "--logs", tmp_path / "logs"),
        ("drivers", "check", "--cell", cfg, "--json"),
    ):
        p = targo(*args, env=exiting_plugin)
        assert p.returncode != 0, args
        assert want in p.stderr + p.stdout and "Traceback" not in p.stderr
    listed = targo("drivers", "list", "--json", env=exiting_plugin)  # one broken plugin spoils no listing
    assert listed.returncode == 0, listed.stderr
    rows = {(r["kind"], r["type"]): r for r in json.loads(listed.stdout)}
    assert want in rows[("gripper", "exits")]["error"] and "error" not in rows[("gripper", "raising")]
    assert rows[("arm", "sim")]["options"]
