"""The layer contract (docs/architecture.md), checked over the AST of every module.

The design card's folders are mapped to `targo.*` names (pyproject's package-dir), which import-linter's
graph builder cannot follow, so the contract is checked here: the trial's data flow is the dependency
direction (CLI -> protocols -> models | calibration -> drivers -> core), every import of targo sits at the top
of its module (or in its `if TYPE_CHECKING:` block, for annotations), and no two modules import each other, directly or round a loop.
"""

from __future__ import annotations

import ast
import graphlib
import tomllib
from pathlib import Path

from conftest import REPO as REPO_ROOT

ROOT = REPO_ROOT

# A package may import its own modules and those of a lower rank; equal ranks are independent siblings.
RANKS = {
    "targo": 4,
    "targo.protocols": 3,
    "targo.models": 2,
    "targo.calibration": 2,
    "targo.drivers": 1,
    "targo.core": 0,
    "targo.checkpoints": 0,
}  # checkpoints/: package data, no code
# Within models/, by job: the networks and perception know nothing of each other, planning builds on both, and
# learning (data generation, data sets, training) on everything; only learning drives the simulator.
MODEL_RANKS = {
    "targo.models.networks": 0,
    "targo.models.perception": 0,
    "targo.models.planning": 1,
    "targo.models.learning": 2,
}


def package_dirs(root: Path) -> dict[str, Path]:
    """import name -> folder, as pyproject installs them."""
    doc = tomllib.loads((root / "pyproject.toml").read_text())
    return {name: root / folder for name, folder in doc["tool"]["setuptools"]["package-dir"].items()}


def modules(root: Path) -> dict[str, Path]:
    """Every module's import name -> its file, sub-packages (folders with an __init__.py) included; a
    sub-package ranks with the package that holds it."""
    out = {}
    for pkg, folder in package_dirs(root).items():
        for f in sorted(folder.rglob("*.py")):
            rel = f.relative_to(folder)
            if any(not (folder / Path(*rel.parts[:k]) / "__init__.py").exists() for k in range(1, len(rel.parts))):
                continue
            parts = [pkg, *rel.parts[:-1]] + ([] if f.stem == "__init__" else [f.stem])
            out[".".join(parts)] = f
    return out


def package_of(module: str, packages) -> str:
    """The longest installed package holding `module` (targo's own top-level modules are the CLI's)."""
    return max((p for p in packages if module == p or module.startswith(p + ".")), key=len)


def job_of(module: str) -> str | None:
    """The models/ sub-package (its job) holding `module`, if any."""
    return next((j for j in MODEL_RANKS if module == j or module.startswith(j + ".")), None)


def targo_imports(tree: ast.Module):
    """(node, imported module names) for every import of targo anywhere in the module."""
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module and node.module.startswith("targo"):
            yield node, [f"{node.module}.{a.name}" for a in node.names] + [node.module]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names if a.name.startswith("targo")]
            if names:
                yield node, names


def violations(root: Path, ranks: dict[str, int] = RANKS) -> list[str]:
    """Every breach of the contract, one line each (file:line and why)."""
    mods = modules(root)
    packages = list(package_dirs(root))
    out, graph = [], {m: set() for m in mods}
    for mod, path in mods.items():
        tree = ast.parse(path.read_text(), str(path))
        top = {id(n) for n in tree.body}
        typing_only = {  # `if TYPE_CHECKING:` at the top: annotations only, so no edge of the import graph
            id(n)
            for block in tree.body
            if isinstance(block, ast.If) and isinstance(block.test, ast.Name) and block.test.id == "TYPE_CHECKING"
            for n in block.body
        }
        src_pkg = package_of(mod, packages)
        for node, names in targo_imports(tree):
            where = f"{path.relative_to(root)}:{node.lineno}"
            if id(node) not in top | typing_only:
                out.append(f"{where}: imports targo inside a function or block")
            sim = next((n for n in names if n.startswith("targo.drivers.sim")), None)
            if src_pkg == "targo.models" and sim and job_of(mod) != "targo.models.learning":
                out.append(f"{where}: only targo.models.learning drives the simulator ({node.module})")
            target = next((n for n in names if n in mods), None)
            if target is None:
                continue
            if id(node) not in typing_only:
                graph[mod].add(target)
            dst_pkg = package_of(target, packages)
            if dst_pkg != src_pkg and ranks[dst_pkg] >= ranks[src_pkg]:
                out.append(f"{where}: {src_pkg} may not import {dst_pkg} ({target})")
            src_job, dst_job = job_of(mod), job_of(target)
            if src_job and dst_job and src_job != dst_job and MODEL_RANKS[dst_job] >= MODEL_RANKS[src_job]:
                out.append(f"{where}: {src_job} may not import {dst_job} ({target})")
            if (
                src_pkg == "targo.models"
                and target.startswith("targo.drivers.sim")
                and src_job != "targo.models.learning"
            ):
                out.append(f"{where}: only targo.models.learning drives the simulator ({target})")
    try:
        tuple(graphlib.TopologicalSorter(graph).static_order())
    except graphlib.CycleError as e:
        out.append(f"import cycle: {' -> '.join(e.args[1])}")
    return out


def test_the_house_keeps_its_layers():
    assert violations(ROOT) == []


def test_every_package_has_a_rank():
    assert set(package_dirs(ROOT)) == set(RANKS)


def _house(tmp_path: Path, files: dict[str, str]) -> Path:
    (tmp_path / "pyproject.toml").write_text(
        '[tool.setuptools]\npackage-dir = { "targo" = "cli", "targo.models" = "models", "targo.drivers" = "drivers" }\n'
    )
    for rel, text in files.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    return tmp_path


def test_a_back_edge_a_local_import_and_a_loop_are_each_reported(tmp_path):
    root = _house(
        tmp_path,
        {
            "cli/__init__.py": "",
            "cli/app.py": "from targo.models import a\n",
            "models/__init__.py": "",
            "models/a.py": "from targo.models import b\n",
            "models/b.py": "from targo.models.a import thing\n",
            "drivers/__init__.py": "",
            "drivers/d.py": "def f():\n    from targo.app import main\n",
        },
    )
    found = violations(root, {"targo": 4, "targo.models": 2, "targo.drivers": 1})
    assert any(v.startswith("drivers/d.py:2: imports targo inside") for v in found)
    assert any("targo.drivers may not import targo (targo.app)" in v for v in found)
    assert any(v.startswith("import cycle:") and "targo.models.a" in v and "targo.models.b" in v for v in found)
    assert not any(v.startswith("cli/app.py") for v in found)  # downward: allowed


SIM = "targo.drivers.sim"  # the simulator's door


def pybullet_uses(root: Path) -> list[str]:
    """Every import of PyBullet and every `<world>.p.<call>` outside drivers/sim/ (the simulator's door)."""
    out = []
    for mod, path in modules(root).items():
        if mod == SIM or mod.startswith(SIM + "."):
            continue
        tree = ast.parse(path.read_text(), str(path))
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            if any(n.split(".")[0] in ("pybullet", "pybullet_data", "pybullet_utils") for n in names):
                out.append(f"{path.relative_to(root)}:{node.lineno}: imports PyBullet")
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Attribute) and node.value.attr == "p":
                out.append(f"{path.relative_to(root)}:{node.lineno}: .p.{node.attr}")
    return out


def test_only_the_sim_sub_package_touches_pybullet():
    assert pybullet_uses(ROOT) == []


def test_the_pybullet_check_sees_a_raw_call(tmp_path):
    root = _house(
        tmp_path,
        {
            "cli/__init__.py": "",
            "models/__init__.py": "",
            "models/m.py": "def f(world):\n    return world.p.getAABB(1)\n",
            "drivers/__init__.py": "",
            "drivers/d.py": "import pybullet_data\n",
            "drivers/sim/__init__.py": "",
            "drivers/sim/w.py": "import pybullet\n",
        },
    )
    assert sorted(pybullet_uses(root)) == ["drivers/d.py:1: imports PyBullet", "models/m.py:2: .p.getAABB"]


def test_a_sub_package_ranks_with_its_package(tmp_path):
    root = _house(
        tmp_path,
        {
            "cli/__init__.py": "",
            "models/__init__.py": "",
            "drivers/__init__.py": "",
            "drivers/base.py": "",
            "drivers/sim/__init__.py": "",
            "drivers/sim/w.py": "from targo.drivers.base import x\nfrom targo.models import m\n",
        },
    )
    assert "targo.drivers.sim.w" in modules(root)
    found = violations(root, {"targo": 4, "targo.models": 2, "targo.drivers": 1})
    assert found == ["drivers/sim/w.py:2: targo.drivers may not import targo.models (targo.models)"]


def long_functions(root: Path, limit: int = 60) -> list[str]:
    """Every function or method longer than `limit` lines (its def to its end) in the installed package,
    benchmarks/, scripts/ and tests/."""
    more = [f for d in ("benchmarks", "scripts", "tests") for f in sorted((root / d).rglob("*.py"))]
    files = [*modules(root).values(), *more]
    out = []
    for path in files:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > limit:
                    out.append(f"{path.relative_to(root)}:{node.lineno} {node.name} is {n} lines")
    return out


def test_no_function_is_longer_than_60_lines():
    assert long_functions(ROOT) == []


def test_a_long_function_is_found(tmp_path):
    (tmp_path / "pyproject.toml").write_text('[tool.setuptools]\npackage-dir = { "targo.core" = "core" }\n')
    (tmp_path / "core").mkdir()
    (tmp_path / "core" / "__init__.py").write_text("")
    body = "\n".join(f"    x{i} = {i}" for i in range(65))
    (tmp_path / "core" / "big.py").write_text(f"def big():\n{body}\n\n\ndef small():\n    return 1\n")
    (tmp_path / "benchmarks").mkdir()
    (tmp_path / "benchmarks" / "run.py").write_text(f"def main():\n{body}\n")
    assert long_functions(tmp_path) == ["core/big.py:1 big is 66 lines", "benchmarks/run.py:1 main is 66 lines"]


def test_models_jobs_keep_their_order(tmp_path):
    (tmp_path / "pyproject.toml").write_text('[tool.setuptools]\npackage-dir = { "targo.models" = "models" }\n')
    for job in ("networks", "planning", "learning", "perception"):
        (tmp_path / "models" / job).mkdir(parents=True)
        (tmp_path / "models" / job / "__init__.py").write_text("")
    (tmp_path / "models" / "__init__.py").write_text("")
    (tmp_path / "models" / "networks" / "net.py").write_text("from targo.models.planning.plan import x\n")
    (tmp_path / "models" / "planning" / "plan.py").write_text("from targo.drivers.sim.world import w\n")
    (tmp_path / "models" / "learning" / "train.py").write_text("from targo.models.planning.plan import x\n")
    found = violations(tmp_path, {"targo.models": 2})
    assert (
        "models/networks/net.py:1: targo.models.networks may not import targo.models.planning (targo.models.planning.plan)"
        in found
    )
    assert (
        "models/planning/plan.py:1: only targo.models.learning drives the simulator (targo.drivers.sim.world)" in found
    )
    assert not any("learning/train.py" in v for v in found)
