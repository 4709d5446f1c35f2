import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
TARGO = [sys.executable, "-m", "targo"]


@pytest.fixture(scope="session")
def sim_cell():
    """One built-in simulated cell for the whole session (each trial resets its world)."""
    from targo.config import build_cell, load_config

    cell = build_cell(load_config(None), seed=0)
    yield cell
    cell.disconnect()


@pytest.fixture
def rerun_env(tmp_path):
    """The rerun CLI asks about analytics on first use: give it a home of its own."""
    env = dict(os.environ, HOME=str(tmp_path / "home"))
    (tmp_path / "home").mkdir()
    return env


def targo(*args, cwd=None, env=None, timeout=300):
    """Run the real `targo` command in a subprocess."""
    return subprocess.run([*TARGO, *map(str, args)], capture_output=True, text=True, cwd=cwd, env=env, timeout=timeout)
