"""The operator console's state, apart from any web library: the one step the trial is waiting on, the
answers a page may give to it, and who may give them.

A trial thread calls `ask(kind, info, image)`; it blocks until the controlling page answers that step (or
the run is stopped: Ctrl-C still stops the arm). Pages read the state (`view`) and answer (`answer`). The
rules that make the console fail safe live here, where they are tested without a browser: one answer per
step, only for the step shown now, only from the controlling page (a second page is read-only until the
first has been silent for `lease_s`), each answer checked against its step's choices and the frame's
size before the trial sees it. Nothing here reaches a driver: the trial acts on the answer.
"""

from __future__ import annotations

import secrets
import shlex
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from targo.core.errors import TargoError
from targo.core.interrupts import STOP_REQUESTED
from targo.protocols.report import report, status
from targo.protocols.tracker import TrialRow

KINDS = ("setup", "prompt", "mask", "go", "judge")
MAX_TEXT = 200  # characters in any string of an answer
MAX_OBJECTS = 40


class ConsoleError(TargoError):
    """An answer the console refuses (its message goes back to the page, one line)."""


@dataclass
class Step:
    """What the trial waits on: its `kind`, what the page shows (`info`, `image`: PNG bytes) and, once
    answered, the answer."""

    id: int
    kind: str
    info: dict
    image: bytes | None = None
    answer: dict | None = None
    answered: threading.Event = field(default_factory=threading.Event)


def _text(value: Any, what: str) -> str:
    if not isinstance(value, str) or len(value) > MAX_TEXT:
        raise ConsoleError(f"{what} must be text of at most {MAX_TEXT} characters")
    return value.strip()


def _int(value: Any, what: str, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ConsoleError(f"{what} must be a whole number in [{lo}, {hi}]")
    return value


def checked_answer(step: Step, answer: Any) -> dict:
    """The answer as the trial reads it, or ConsoleError: the kinds' shapes, every number inside the frame."""
    if not isinstance(answer, dict):
        raise ConsoleError("an answer is a JSON object")
    info = step.info
    if step.kind == "setup":
        objects = answer.get("objects", [])
        if not isinstance(objects, list) or len(objects) > MAX_OBJECTS:
            raise ConsoleError(f"objects must be a list of at most {MAX_OBJECTS} names")
        names = [n for n in (_text(o, "an object's name") for o in objects) if n]
        return {"objects": names, "target": _text(answer.get("target", ""), "the target") or "target"}
    if step.kind == "prompt":
        w, h = info["width"], info["height"]
        if "point" in answer:
            p = answer["point"]
            if not isinstance(p, list) or len(p) != 2:
                raise ConsoleError("a point is [x, y]")
            return {"point": [_int(p[0], "x", 0, w - 1), _int(p[1], "y", 0, h - 1)]}
        if "box" in answer:
            b = answer["box"]
            if not isinstance(b, list) or len(b) != 4:
                raise ConsoleError("a box is [x0, y0, x1, y1]")
            x0, y0 = _int(b[0], "x0", 0, w - 1), _int(b[1], "y0", 0, h - 1)
            x1, y1 = _int(b[2], "x1", 0, w - 1), _int(b[3], "y1", 0, h - 1)
            if x1 - x0 < 2 or y1 - y0 < 2:
                raise ConsoleError("a box needs x1 > x0 and y1 > y0 (drag across the target)")
            return {"box": [x0, y0, x1, y1]}
        raise ConsoleError("a prompt is a point or a box")
    choice = _text(answer.get("choice", ""), "the choice")
    if choice not in info["choices"]:
        raise ConsoleError(f"the choice must be one of {', '.join(info['choices'])}")
    out: dict = {"choice": choice}
    if step.kind == "judge" and choice == "failure":
        reason = _text(answer.get("reason", ""), "the reason")
        if reason not in info["reasons"]:
            raise ConsoleError(f"the reason must be one of {', '.join(info['reasons'])}")
        out["reason"] = reason
    return out


class ConsoleState:
    """The console of one run: the current step, the controlling page, the protocol's figures."""

    def __init__(self, lease_s: float = 15.0):
        self.lock = threading.Lock()
        self.step: Step | None = None
        self.next_id = 1
        self.lease_s = lease_s
        self.controller: str | None = None
        self.seen_at = 0.0
        self.summary: dict = {}  # the protocol's counts and trials, refreshed by the runner
        self.message = ""  # what the run is doing between steps
        self.closed = False
        self.final_seen = threading.Event()  # a page has read the state since the run ended

    # ---------------------------------------------------------------- the trial's side
    def ask(self, kind: str, info: dict, image: bytes | None = None, poll_s: float = 0.2) -> dict:
        """Show a step and wait for its answer; a stop request (Ctrl-C, SIGTERM) ends the wait with
        KeyboardInterrupt, so the run stops as it would at a terminal prompt."""
        if kind not in KINDS:
            raise ValueError(f"unknown console step {kind!r}")
        with self.lock:
            step = self.step = Step(self.next_id, kind, info, image)
            self.next_id += 1
        while not step.answered.wait(poll_s):
            if STOP_REQUESTED.is_set():
                raise KeyboardInterrupt
        assert step.answer is not None
        return step.answer

    def say(self, message: str) -> None:
        with self.lock:
            self.message = message

    def close(self) -> None:
        with self.lock:
            self.closed, self.step = True, None

    # ---------------------------------------------------------------- the pages' side
    def claim(self, client: str) -> str:
        """The page's role: "controller" for the first page (and the same page after a reload or a dropped
        connection), or for any page once the controller has been silent for the lease; else "viewer"."""
        now = time.monotonic()
        with self.lock:
            if self.controller is None or client == self.controller or now - self.seen_at > self.lease_s:
                self.controller, self.seen_at = client, now
                return "controller"
            return "viewer"

    def view(self, client: str) -> dict:
        role = self.claim(client)
        with self.lock:
            step = self.step
            shown = None
            if step is not None and step.answer is None:
                shown = {"id": step.id, "kind": step.kind, "info": step.info, "image": step.image is not None}
            if self.closed:
                self.final_seen.set()
            return {
                "role": role,
                "step": shown,
                "message": self.message,
                "summary": self.summary,
                "closed": self.closed,
            }

    def recording_of(self, trial: Any) -> Path | None:
        """The recording of a trial the summary lists (the page may open nothing else), if it exists."""
        with self.lock:
            for item in self.summary.get("trials", []):
                if isinstance(trial, str) and item.get("trial_id") == trial and item.get("recording_path"):
                    path = Path(item["recording_path"])
                    return path if path.is_file() else None
        return None

    def image(self, step_id: int) -> bytes | None:
        with self.lock:
            step = self.step
            return step.image if step is not None and step.id == step_id else None

    def answer(self, client: str, step_id: Any, answer: Any) -> dict:
        """Take the controlling page's answer to the current step (ConsoleError otherwise)."""
        if self.claim(client) != "controller":
            raise ConsoleError("this page is read-only: another page is answering")
        with self.lock:
            step = self.step
            if step is None or step.id != step_id:
                raise ConsoleError("that step is over: the page shows the current one")
            if step.answer is not None:
                raise ConsoleError("that step was answered already")
            step.answer = checked_answer(step, answer)
            step.answered.set()
            return step.answer


def new_token() -> str:
    """The token every page's URL and every answer carries (the page cannot be driven from elsewhere)."""
    return secrets.token_urlsafe(24)


def console_summary(rows: list[TrialRow], planner: str, protocol_dir: Path, last: int = 20) -> dict:
    """The protocol as the console shows it: per level, this planner's judged trials, how many the paper's
    10 rounds still need and the success with its Wilson interval; the latest trials, each with the commands
    that open its recording in rerun's web viewer (served locally by the rerun-sdk package) and desktop viewer."""
    mine = [r for r in rows if r.planner == planner]
    rates = {r["level"]: r for r in report(mine)["levels"]}
    levels = []
    for s in status(mine):
        rate = rates.get(s["level"], {})
        levels.append(
            {
                "level": s["level"],
                "trials": s["trials"],
                "needed": s["remaining"],
                "successes": rate.get("successes", 0),
                "ci95": rate.get("ci95"),
            }
        )
    trials = []
    for r in rows[-last:][::-1]:
        item = {k: getattr(r, k) for k in ("trial_id", "level", "target", "outcome", "failure_reason", "planner")}
        rec = r.recording
        if rec and not rec.startswith("missing"):
            path = shlex.quote(str(protocol_dir / rec))
            item["web_viewer"], item["viewer"] = f"rerun --web-viewer {path}", f"rerun {path}"
            item["recording_path"] = str(protocol_dir / rec)
        trials.append(item)
    return {"planner": planner, "levels": levels, "trials": trials}
