"""The person at a real cell, asked on the terminal: set the scene, type the prompt (the frame is in the
rerun viewer, or in a PNG with a pixel grid when there is none), rearrange when the estimated occlusion is
outside the level, say go or stop on the chosen grasp, and judge the trial."""

from __future__ import annotations

from collections.abc import Callable
from itertools import count
from pathlib import Path

from targo.core.errors import TargoError
from targo.models.perception.segmentation import SegmentationError
from targo.protocols.selection import parse_typed, write_prompt_grid
from targo.protocols.trial import GraspReview, Judgement, Operator, SceneInfo

REASONS = ("empty grasp", "dropped", "wrong object", "grasped another object", "other")


class NoAnswerError(TargoError):
    """The terminal closed (end of input) while the operator was being asked."""


class TerminalOperator(Operator):
    def __init__(
        self,
        ask: Callable[[str], str] = input,
        say: Callable[[str], None] = print,
        viewer=None,
        accept_level_mismatch: bool = False,
        tries: int = 3,
        frames_dir: Path | None = None,
    ):
        """`frames_dir`: where each prompt's frame goes as a PNG with a pixel grid when there is no `viewer`."""
        self._ask, self.say, self.viewer = ask, say, viewer
        self.accept_level_mismatch = accept_level_mismatch
        self.tries = tries
        self.frames_dir = frames_dir
        self._frames = count(1)

    def ask(self, question: str) -> str:
        try:
            return self._ask(question).strip()
        except EOFError:
            raise NoAnswerError(f"no answer from the operator (end of input) to: {question.strip()}") from None

    def set_up_scene(self, cell, level, rng):
        where = f" with the target at OL {level[0]:.1f}-{level[1]:.1f}" if level else ""
        self.say(f"Set up a cluttered scene of at least 5 objects in the workspace{where}.")
        objects = [
            o.strip()
            for o in self.ask("Objects in the scene, comma-separated (Enter to skip): ").split(",")
            if o.strip()
        ]
        target = self.ask("Target object's name: ") or "target"
        self.ask("Press Enter when the scene is set and the arm's path is clear: ")
        return SceneInfo(objects, target, None, "estimate")

    def prompt(self, cell, frame):
        if self.viewer is not None:
            self.viewer.frame(frame)
        elif self.frames_dir is not None:
            try:
                path = write_prompt_grid(self.frames_dir / f"frame-{next(self._frames):03d}.png", frame.rgb)
                self.say(f"The frame, with a pixel grid every 50 px: {path}")
            except OSError as e:
                self.say(f"  (the frame could not be written: {e})")
        H, W = frame.depth.shape
        for _ in range(self.tries):
            text = self.ask(f"Prompt on the {W}x{H} frame: point X,Y or box X0,Y0,X1,Y1: ")
            try:
                p = parse_typed(text)
                p.check(W, H)
                return p
            except SegmentationError as e:
                self.say(f"  {e}")
        raise SegmentationError(f"no valid prompt after {self.tries} tries")

    def level_check(self, cell, estimate: float, level) -> str:
        if level is None or level[0] <= estimate < level[1]:
            return "ok"
        if self.accept_level_mismatch:
            self.say(f"Estimated OL {estimate:.2f} is outside {level[0]:.1f}-{level[1]:.1f}: recorded, flagged.")
            return "accept"
        answer = self.ask(
            f"Estimated OL {estimate:.2f} is outside {level[0]:.1f}-{level[1]:.1f}. Rearrange the "
            "scene and press Enter, or type 'accept' to record it anyway: "
        )
        return "accept" if answer.lower() == "accept" else "rearrange"

    def confirm_grasp(self, cell, review: GraspReview) -> bool:
        for line in review.lines():
            self.say(line)
        return self.ask("Execute this grasp? [y/N]: ").lower() in ("y", "yes")

    def judge(self, cell, grasp_state):
        if grasp_state is not None:
            seen = "detects an object" if grasp_state.object_detected else "detects no object"
            self.say(f"The gripper {seen} (width {100 * grasp_state.width:.1f} cm).")
        for _ in range(self.tries):
            answer = self.ask("Is the target in the container? [y/n]: ").lower()
            if answer in ("y", "yes"):
                return Judgement(True)
            if answer in ("n", "no"):
                menu = ", ".join(f"{i} {r}" for i, r in enumerate(REASONS, 1))
                why = self.ask(f"Why? {menu}: ")
                reason = REASONS[int(why) - 1] if why.isdigit() and 1 <= int(why) <= len(REASONS) else (why or "other")
                return Judgement(False, reason)
            self.say("  please answer y or n")
        raise NoAnswerError("no y/n verdict from the operator")
