"""The cell config (`cell.toml`) and building a Cell from it. No file means the built-in simulated cell.

    [cell]
    name = "sim-cell"            # used in the trials CSV and calibration files
    [sim]                        # only for simulated drivers
    depth_noise = 0.002          # Gaussian sigma, metres
    objects = "my_urdfs/"        # optional: a folder of URDFs to use instead of the 18 test objects
    [camera]
    type = "sim"                 # any registered driver; its other keys are the driver's options
    [arm]
    type = "sim"
    [gripper]
    type = "sim"
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from targo.errors import ConfigError

DEFAULT = {
    "cell": {"name": "sim-cell"},
    "sim": {},
    "camera": {"type": "sim"},
    "arm": {"type": "sim"},
    "gripper": {"type": "sim"},
}
SECTIONS = ("cell", "sim", "camera", "arm", "gripper")


@dataclass
class CellConfig:
    name: str = "sim-cell"
    depth_noise: float = 0.002
    objects_dir: str | None = None
    drivers: dict = field(default_factory=lambda: {k: dict(DEFAULT[k]) for k in ("camera", "arm", "gripper")})
    source: str = "built-in simulated cell"


def _typed(table: dict, section: str, key: str, kind, default):
    if key not in table:
        return default
    v = table[key]
    ok = isinstance(v, kind) and not (kind in (int, float, (int, float)) and isinstance(v, bool))
    if not ok:
        want = {str: "a string", (int, float): "a number", bool: "true or false"}.get(kind, str(kind))
        raise ConfigError(f"[{section}] {key} must be {want}, got {v!r}")
    return v


def load_config(path: str | Path | None) -> CellConfig:
    """Read and check a cell.toml; None gives the built-in sim cell."""
    if path is None:
        return CellConfig()
    p = Path(path)
    try:
        raw = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise ConfigError(f"cell config {str(p)!r} does not exist") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"cell config {str(p)!r} cannot be read: {e}") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"cell config {str(p)!r} is not valid TOML: {e}") from None
    unknown = set(raw) - set(SECTIONS)
    if unknown:
        raise ConfigError(f"cell config {str(p)!r}: unknown section(s) {', '.join(sorted(unknown))}; "
                          f"known: {', '.join(SECTIONS)}")
    for s in SECTIONS:
        if s in raw and not isinstance(raw[s], dict):
            raise ConfigError(f"cell config {str(p)!r}: {s} must be a table ([{s}])")
    cell = raw.get("cell", {})
    sim = raw.get("sim", {})
    for key in set(sim) - {"depth_noise", "objects"}:
        raise ConfigError(f"[sim] unknown key {key!r} (known: depth_noise, objects)")
    for key in set(cell) - {"name"}:
        raise ConfigError(f"[cell] unknown key {key!r} (known: name)")
    noise = float(_typed(sim, "sim", "depth_noise", (int, float), 0.002))
    if not 0.0 <= noise <= 0.05:
        raise ConfigError(f"[sim] depth_noise must be between 0 and 0.05 m, got {noise}")
    objects = _typed(sim, "sim", "objects", str, None)
    if objects is not None and not Path(objects).is_absolute():
        objects = str((p.parent / objects).resolve())
    drivers = {}
    for kind in ("camera", "arm", "gripper"):
        table = dict(raw.get(kind, DEFAULT[kind]))
        _typed(table, kind, "type", str, None)
        if "type" not in table:
            raise ConfigError(f"[{kind}] needs a 'type'")
        drivers[kind] = table
    return CellConfig(_typed(cell, "cell", "name", str, "cell"), noise, objects, drivers, str(p))


def build_cell(config: CellConfig, seed: int = 0):
    """Build the drivers the config names (built-in or plugins), connect them, and assemble the Cell."""
    from targo.cell import Cell
    from targo.drivers.registry import make_driver

    shared: dict = {}
    if any(d["type"].startswith("sim") for d in config.drivers.values()):
        from targo.drivers.sim_world import SimConfig

        shared["sim_config"] = SimConfig(depth_noise=config.depth_noise, seed=seed, objects_dir=config.objects_dir)
    devices = {kind: make_driver(kind, config.drivers[kind], shared) for kind in ("camera", "arm", "gripper")}
    world = shared.get("sim_world")
    if world is None:
        raise ConfigError("a cell without simulated drivers needs a hand-eye calibration (`targo calibrate`), "
                          "which this version cannot load yet")
    cell = Cell(config.name, devices["camera"], devices["arm"], devices["gripper"], world.T_base_cam,
                world.workspace, world.container, sim=world)
    cell.connect()
    cell.gripper.activate()
    return cell
