"""What the drivers of one cell share, handed to every driver's constructor beside its own options table."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from targo.core.storage import usable_path
from targo.drivers.sim.world import SimConfig, SimWorld


@dataclass
class DriverContext:
    """`config_dir`: the cell config's folder, where a table's relative paths (a replay file, a .bag) are
    read from (None for the built-in config). `sim_config`: the simulated cell's settings; the sim drivers
    build its one `world` on first use and share it, so the camera sees what the arm moves."""

    config_dir: Path | None = None
    sim_config: SimConfig | None = None
    world: SimWorld | None = None

    def sim_world(self) -> SimWorld:
        """The cell's one SimWorld, built on first use."""
        if self.world is None:
            self.world = SimWorld(self.sim_config or SimConfig())
        return self.world

    def resolve(self, path: str | Path, what: str) -> Path:
        """A path from a driver's table (`what`: its key, for the message): relative ones are read from the
        config's folder."""
        p = usable_path(path, what)
        return self.config_dir / p if not p.is_absolute() and self.config_dir is not None else p
