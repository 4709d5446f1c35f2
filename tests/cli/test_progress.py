"""The long commands' progress off a terminal: a line on stderr when the count or its note changes, at most
one per `every_s` after the first, the last of a known total always."""

import io

from rich.console import Console

from targo import progress


def _lines(capsys) -> list[str]:
    return [ln.split(" (")[0] + " " + ln.split(") ", 1)[-1] for ln in capsys.readouterr().err.splitlines()]


def test_lines_off_a_terminal_follow_the_count_the_note_and_the_interval(monkeypatch, capsys):
    clock = iter([0.0, 1.0, 2.0, 3.0, 40.0, 41.0, 42.0, 90.0])
    monkeypatch.setattr(progress.time, "monotonic", lambda: next(clock))
    plain = Console(file=io.StringIO(), force_terminal=False)
    with progress.tracked("steps", 5, plain, every_s=30.0) as update:  # started at 0 s
        update(1, note="a")  # 1 s: the first line
        update(1, note="a")  # 2 s: nothing changed
        update(2, note="b")  # 3 s: within 30 s of the last line
        update(3, note="c")  # 40 s: printed
        update(3, note="c")  # 41 s: nothing changed
        update(5, note="d")  # 42 s: the last of the total, printed
        update(5, note="e")  # 90 s: the note changed, printed
    assert _lines(capsys) == ["targo: steps 1/5 a", "targo: steps 3/5 c", "targo: steps 5/5 d", "targo: steps 5/5 e"]


def test_without_an_interval_every_change_is_a_line(capsys):
    plain = Console(file=io.StringIO(), force_terminal=False)
    with progress.tracked("scenes", None, plain) as update:
        for done in (1, 1, 2, 3):
            update(done)
    assert [ln.split(" (")[0] for ln in capsys.readouterr().err.splitlines()] == [
        "targo: scenes 1",
        "targo: scenes 2",
        "targo: scenes 3",
    ]
