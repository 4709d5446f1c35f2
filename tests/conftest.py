import contextlib
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

# `make test` runs one pytest-xdist worker per core: each worker's native libraries (torch, Open3D, BLAS) keep
# to one thread, and so do the subprocesses it starts, so the workers share the cores instead of fighting over
# them.
if os.environ.get("PYTEST_XDIST_WORKER"):
    for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(_var, "1")

REPO = Path(__file__).resolve().parents[1]
TARGO = [sys.executable, "-m", "targo"]
PLUGINS = Path(__file__).parent / "plugins"


@pytest.fixture(scope="session")
def sim_cell():
    """One built-in simulated cell for the whole session (each trial resets its world)."""
    from targo.protocols.cell_config import build_cell, load_config

    cell = build_cell(load_config(None), seed=0)
    yield cell
    cell.disconnect()


@pytest.fixture
def rerun_env(tmp_path):
    """The rerun CLI asks about analytics on first use: give it a home of its own."""
    env = dict(os.environ, HOME=str(tmp_path / "home"))
    (tmp_path / "home").mkdir()
    return env


def targo(*args, cwd=None, env=None, timeout=None, process=False):
    """Run the `targo` command: in this process (its `main`, as the console script calls it, with stdout and
    stderr captured, under `env` where one is given), or in a subprocess when the test needs one (`process`,
    or a `timeout` that a hang must not outlast). In-process runs skip seconds of interpreter and
    native-library start-up per call; what only a process shows (signals, the console script itself) has
    tests of its own that run one."""
    if process or timeout is not None:
        return subprocess.run(
            [*TARGO, *map(str, args)], capture_output=True, text=True, cwd=cwd, env=env, timeout=timeout or 300
        )
    return run_in_process([str(a) for a in args], cwd, env)


@contextlib.contextmanager
def environment(env: dict | None):
    """os.environ replaced by `env` (and its PYTHONPATH folders put first on sys.path, as a new interpreter
    would), both put back afterwards."""
    if env is None:
        yield
        return
    saved, path = dict(os.environ), sys.path[:]
    extra = [d for d in env.get("PYTHONPATH", "").split(os.pathsep) if d and d not in sys.path]
    os.environ.clear()
    os.environ.update(env)
    sys.path[:0] = extra
    try:
        yield
    finally:
        os.environ.clear()
        os.environ.update(saved)
        sys.path[:] = path


def run_in_process(argv: list[str], cwd=None, env: dict | None = None) -> subprocess.CompletedProcess:
    """`targo.app.main(argv)` as a process would see it: its own stdout/stderr, the working folder and
    environment, and the signal handlers and logging it changes put back afterwards; an exception that
    escapes main is a traceback on stderr and exit 1, as the interpreter would make it."""
    import io
    import logging
    import signal
    import traceback

    from targo.app import main

    out, err = io.StringIO(), io.StringIO()
    handlers = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    root = logging.getLogger()
    saved = (root.handlers[:], root.level)
    here = os.getcwd()
    code = 0
    try:
        if cwd is not None:
            os.chdir(cwd)
        with environment(env), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(argv)
            except SystemExit as e:
                code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
            except BaseException:
                traceback.print_exc()
                code = 1
    finally:
        os.chdir(here)
        for sig, h in handlers.items():
            signal.signal(sig, h)
        root.handlers[:] = saved[0]
        root.setLevel(saved[1])
    return subprocess.CompletedProcess(["targo", *argv], code, out.getvalue(), err.getvalue())


def plugin_site(tmp_path, name: str, drivers: str, group: str = "targo.drivers") -> tuple[Path, dict]:
    """A site folder holding an installed distribution `name` whose entry points in `group` are the lines
    `drivers` (modules from tests/plugins), and the environment a `targo` subprocess finds them with."""
    site = tmp_path / "site"
    dist = site / f"{name.replace('-', '_')}-0.1.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(f"[{group}]\n" + drivers)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(site), str(PLUGINS), os.environ.get("PYTHONPATH", "")]))
    return site, env


@pytest.fixture
def real_cell(tmp_path, monkeypatch):
    """A cell.toml naming plugin drivers (found through the entry-point group), and the motion log they write."""
    site, env = plugin_site(
        tmp_path,
        "fake-real-cell",
        "camera.lab-cam = fake_real_cell:FakeCamera\narm.lab-arm = fake_real_cell:FakeArm\n"
        "gripper.lab-gripper = fake_real_cell:FakeGripper\n",
    )
    monkeypatch.syspath_prepend(str(site))
    monkeypatch.syspath_prepend(str(PLUGINS))
    log = tmp_path / "motion.jsonl"
    cfg = tmp_path / "cell.toml"
    cfg.write_text(
        textwrap.dedent(f'''
        [cell]
        name = "lab-1"
        calibration = "calib/lab-1.json"
        max_calibration_age_days = 10
        [workspace]
        origin = [0.3, -0.15, -0.05]
        size = 0.7
        [calibration]
        camera_guess = [0.45, -0.75, 0.55]
        [camera]
        type = "lab-cam"
        [arm]
        type = "lab-arm"
        log = "{log}"
        [gripper]
        type = "lab-gripper"
        log = "{log}"
    ''')
    )
    return cfg, log, env


@pytest.fixture(scope="session")
def small_dataset(tmp_path_factory):
    """Two generated scenes of training objects (6 candidates per target), shared by the datagen and
    training tests."""
    from filelock import FileLock

    from targo.models.learning.datagen import DatagenConfig, generate

    # generated once for all the xdist workers (under their common temporary folder), then copied: each
    # worker's tests may rewrite their copy
    base = tmp_path_factory.getbasetemp()
    shared = (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "small_dataset"
    with FileLock(str(shared) + ".lock"):
        if not (shared / "summary.json").exists():  # a failed try leaves nothing another worker would take
            shutil.rmtree(shared, ignore_errors=True)
            summary = generate(shared / "root", 2, seed=1, workers=1, cfg=DatagenConfig(candidates=6))
            (shared / "summary.json").write_text(json.dumps(summary))
    out = tmp_path_factory.mktemp("datagen")
    shutil.copytree(shared / "root", out, dirs_exist_ok=True)
    return out, json.loads((shared / "summary.json").read_text())
