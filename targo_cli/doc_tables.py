"""The manual's tables that mirror the code, written from it: `python -m targo.doc_tables` rewrites them in
docs/, `--check` says which differ (and exits 1). Each sits between `<!-- NAME -->` and `<!-- /NAME -->`."""

from __future__ import annotations

import re
import sys
from collections.abc import Callable
from pathlib import Path

from targo.cmd_drivers import options_markdown
from targo.exit_codes import codes_markdown
from targo.protocols.tracker import columns_markdown

TABLES: dict[str, Callable[[], str]] = {
    "driver-options": options_markdown,
    "exit-codes": codes_markdown,
    "trial-columns": columns_markdown,
}


def _pattern(name: str) -> re.Pattern[str]:
    return re.compile(rf"(<!-- {name} -->\n)(.*?)(<!-- /{name} -->)", re.S)


def stale(text: str) -> tuple[str, list[str]]:
    """The text with every table rewritten from the code, and the names of those that differed."""
    changed = []
    for name, make in TABLES.items():
        table = make()
        for m in list(_pattern(name).finditer(text)):
            if m.group(2) != table:
                changed.append(name)
        text = _pattern(name).sub(lambda m: m.group(1) + table + m.group(3), text)
    return text, changed


def main(argv: list[str]) -> int:
    check = "--check" in argv
    root = Path(__file__).resolve().parent.parent / "docs"
    bad = []
    for path in sorted(root.glob("*.md")):
        text, changed = stale(path.read_text())
        if changed:
            bad += [f"{path.name}: {name}" for name in changed]
            if not check:
                path.write_text(text)
    for line in bad:
        print(("stale " if check else "rewrote ") + line)
    return 1 if check and bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
