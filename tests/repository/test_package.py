"""The package installs whole: a wheel built from the repository holds the shipped checkpoints, and an install
of it (not the source tree) finds them. Building and installing the wheel takes about 7 s, so both cases are in
`make test-slow`."""

import json
import os
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest
from conftest import REPO
from conftest import REPO as REPO_ROOT

ROOT = REPO_ROOT
pytestmark = pytest.mark.slow

SHIPPED = sorted(p.name for p in (ROOT / "checkpoints").glob("*.pt") if not p.name.endswith(".resume.pt"))


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    # build from a copy of the tracked files: a local checkout's untracked leftovers must not decide the test
    # (outside a git checkout, from the tree itself)
    listed = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True)
    src = out / "src" if listed.returncode == 0 else ROOT
    for rel in filter(None, listed.stdout.decode().split("\0")) if listed.returncode == 0 else ():
        if (ROOT / rel).is_file():
            (src / rel).parent.mkdir(parents=True, exist_ok=True)
            (src / rel).write_bytes((ROOT / rel).read_bytes())
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "--disable-pip-version-check",
            "-w",
            str(out),
            str(src),
        ],
        check=True,
        capture_output=True,
    )
    (found,) = out.glob("targo-*.whl")
    return found


def test_the_wheel_carries_the_checkpoints_and_the_license(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    assert SHIPPED and all(f"targo/checkpoints/{n}" in names for n in SHIPPED)
    assert not any(n.endswith(".resume.pt") for n in names)
    assert any(n.endswith("licenses/LICENSE") or n.endswith("/LICENSE") for n in names)
    assert "targo/core/errors.py" in names and "targo/app.py" in names


def test_an_install_of_the_wheel_finds_its_checkpoints(wheel, tmp_path):
    site = tmp_path / "site"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--no-deps",
            "-q",
            "--disable-pip-version-check",
            "--target",
            str(site),
            str(wheel),
        ],
        check=True,
        capture_output=True,
    )
    env = {**os.environ, "PYTHONPATH": str(site)}
    env.pop("TARGO_CHECKPOINTS", None)
    code = (
        "import targo, sys\nfrom targo.app import main\nprint(targo.__file__)\n"
        "sys.exit(main(['models', 'list', '--json']))"
    )
    run = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    first, rest = run.stdout.split("\n", 1)
    assert Path(first).is_relative_to(site)  # the installed copy, not the source tree
    found = json.loads(rest)
    paths = [Path(f["path"]) for f in found]
    assert sorted(p.name for p in paths) == SHIPPED
    assert all(p.is_relative_to(site / "targo" / "checkpoints") for p in paths)
    version = subprocess.run(
        [sys.executable, "-c", "from targo.app import main; main(['--version'])"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
    )
    declared = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["version"]
    assert version.stdout.strip() == f"targo {declared}"
