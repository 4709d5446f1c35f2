"""Progress of the long commands (datagen, benchmark, run-trial, calibrate, train): a rich bar on a terminal,
and a plain line per step on stderr otherwise (a log file, CI, `nohup`), so a job that runs for minutes is
never silent."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn


@contextmanager
def tracked(
    what: str, total: int | None, console: Console | None = None, every_s: float = 0.0
) -> Iterator[Callable[..., None]]:
    """`update(done, total=None, note="")` for `what` ("scenes", "trials", ...): the bar on a terminal, else a
    line `targo: scenes 3/50 (1m12s) note` on stderr each time `done` or `note` changes, at most one per
    `every_s` seconds after the first (a training's thousands of steps), the last of `total` always."""
    console = console or Console()
    if console.is_terminal:
        # the bar is drawn from the first update on: a question asked before the work starts (the
        # calibration's "the arm will move ...") is never drawn over
        progress = Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            console=console,
            transient=True,
        )
        task = progress.add_task(what, total=total)
        started_bar = [False]

        def update(done: int, total_now: int | None = None, note: str = "") -> None:
            if not started_bar[0]:
                progress.start()
                started_bar[0] = True
            progress.update(
                task,
                completed=done,
                total=total_now if total_now is not None else total,
                description=f"{what} {note}".strip(),
            )

        try:
            yield update
        finally:
            if started_bar[0]:
                progress.stop()
        return
    started = time.monotonic()
    last: list = [None, None]  # (done, note) last printed, and when

    def update_line(done: int, total_now: int | None = None, note: str = "") -> None:
        n = total_now if total_now is not None else total
        now = time.monotonic()
        if last[0] == (done, note) or (last[1] is not None and now - last[1] < every_s and done != n):
            return
        last[:] = [(done, note), now]
        s = int(now - started)
        print(
            f"targo: {what} {done}{'' if n is None else f'/{n}'} ({s // 60}m{s % 60:02d}s){' ' + note if note else ''}",
            file=sys.stderr,
            flush=True,
        )

    yield update_line
