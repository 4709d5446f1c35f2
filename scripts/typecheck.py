"""Type-check targo with mypy (`make lint` runs it). The folders install under one import name (pyproject's
package-dir: core/ is `targo.core`), which mypy cannot map, so this lays them out as an installed `targo`
would be, in symlinks under .typecheck/, and checks the packages named (default: all of `targo`)
with the [tool.mypy] settings of pyproject.toml.

    python scripts/typecheck.py [PACKAGE ...]
"""

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CHECKED = ("targo",)


def lay_out(tree: Path) -> None:
    """tree/targo/... as the installed package: a symlink per module of targo_cli/, one per sub-package."""
    dirs = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
    shutil.rmtree(tree, ignore_errors=True)
    top = tree / "targo"
    top.mkdir(parents=True)
    for f in (ROOT / dirs["targo"]).glob("*.py"):
        os.symlink(f, top / f.name)
    for name, folder in dirs.items():
        if name != "targo":
            os.symlink(ROOT / folder, top / name.split(".", 1)[1])


def main(argv: list[str]) -> int:
    tree = ROOT / ".typecheck"
    lay_out(tree)
    packages = [f"targo.{p}" if not p.startswith("targo") else p for p in argv] or list(CHECKED)
    cmd = [sys.executable, "-m", "mypy", "--config-file", str(ROOT / "pyproject.toml")]
    for p in packages:
        cmd += ["-p", p]
    env = {**os.environ, "MYPYPATH": str(tree)}
    return subprocess.run(cmd, cwd=tree, env=env).returncode


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
