"""Shell completion for the options that take one name from a fixed list (`targo --install-completion`).

The values stay strings that the library checks, so a wrong one gets the same one-line "unknown planner
'magic' (known: ...)" error with its exit code whether it came from the command line or a cell.toml.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable


def complete(names: Iterable[str]) -> Callable[[str], list[str]]:
    """A typer `autocompletion` callback offering the names that start with what was typed."""
    known = sorted(names)

    def _complete(incomplete: str) -> list[str]:
        return [n for n in known if n.startswith(incomplete)]

    return _complete
