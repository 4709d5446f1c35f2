"""Names to implementations, for drivers, planners and segmenters alike: built-ins as import strings (nothing
loads until one is used) and plugins from an entry-point group, where an installed package registers
`name = "pkg.module:attr"`. An unknown name, and a plugin that fails to import, is one line."""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from importlib.metadata import EntryPoint, entry_points
from typing import Any

from targo.core.errors import ConfigError, UnknownNameError


@dataclass(frozen=True)
class Registry:
    """`what` names the kind in messages ("planner", "gripper driver"); `builtin` maps names to
    "module:attr"; plugins come from entry-point `group`, their names starting with `prefix` (drivers are
    registered as "<kind>.<type>": prefix "gripper.")."""

    what: str
    builtin: dict[str, str] = field(default_factory=dict)
    group: str | None = None
    prefix: str = ""

    def plugins(self) -> dict[str, EntryPoint]:
        """The installed plugins by name (the prefix taken off), those shadowing a built-in left out."""
        if self.group is None:
            return {}
        found = {}
        for ep in entry_points(group=self.group):
            if ep.name.startswith(self.prefix) and ep.name[len(self.prefix) :]:
                name = ep.name[len(self.prefix) :]
                if name not in self.builtin:
                    found[name] = ep
        return found

    def names(self) -> list[str]:
        return sorted({*self.builtin, *self.plugins()})

    def source(self, name: str) -> str:
        """Where `name` comes from: "built-in (module:attr)" or "plugin module:attr"."""
        if name in self.builtin:
            return f"built-in ({self.builtin[name]})"
        ep = self.plugins().get(name)
        if ep is None:
            raise UnknownNameError(self.what, name, self.names())
        return f"plugin {ep.value}"

    def load(self, name: str) -> Any:
        """The class or factory behind `name`, imported now."""
        if name in self.builtin:
            module, _, attr = self.builtin[name].partition(":")
            return getattr(importlib.import_module(module), attr)
        plugin = self.plugins().get(name)
        if plugin is None:
            raise UnknownNameError(self.what, name, self.names())
        try:
            return plugin.load()
        except SystemExit as e:  # a plugin that exits at import must not end targo with its code (0: "success")
            raise ConfigError(
                f"{self.what} {name!r} failed to load from {plugin.value}: it called sys.exit({e.code!r}) at import"
            ) from None
        except Exception as e:  # a broken plugin is the user's environment, not our bug
            raise ConfigError(
                f"{self.what} {name!r} failed to load from {plugin.value}: {type(e).__name__}: {e}"
            ) from e
