"""The person at the cell, answering in a browser: the same steps as the terminal operator, in the same order,
with what they need to see drawn on the frame (the mask, the hand's outline at the chosen grasp).

In a simulated cell the simulator still sets the scene and judges from the physics (`sim`); the person
prompts, reviews the mask and says go or stop. Images are PNGs drawn with OpenCV; the page gets them through
the console's state (`targo.protocols.console`), never the drivers.
"""

from __future__ import annotations

import numpy as np

from targo.core.geometry import invert, transform_points
from targo.models.perception.segmentation import Prompt
from targo.models.planning.grasp import gripper_lines
from targo.protocols.console import ConsoleState
from targo.protocols.selection import prompt_grid
from targo.protocols.terminal_operator import REASONS
from targo.protocols.trial import GraspReview, Judgement, MaskReview, Operator, SceneInfo


def png(bgr: np.ndarray) -> bytes:
    import cv2

    ok, data = cv2.imencode(".png", bgr)
    if not ok:
        raise ValueError("the frame could not be encoded as a PNG")
    return data.tobytes()


def mask_overlay(rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The frame (BGR) with the mask tinted green and outlined."""
    import cv2

    img = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR)
    m = mask.astype(bool)
    img[m] = (0.5 * img[m] + 0.5 * np.array([60, 220, 60])).astype(np.uint8)
    contours, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    cv2.drawContours(img, contours, -1, (40, 255, 40), 2)
    return img


def hand_overlay(rgb: np.ndarray, mask: np.ndarray, cell, review: GraspReview) -> np.ndarray:
    """The mask and the hand's outline at the chosen grasp (open, then at the grasp's width) projected
    through the camera."""
    import cv2

    img = mask_overlay(rgb, mask)
    if review.T_base_grasp is None or cell.T_base_cam is None:
        return img
    K = cell.camera.intrinsics.K
    T_cam_base = invert(cell.T_base_cam)
    hand = cell.gripper.geometry
    for width, colour in ((None, (0, 200, 255)), (review.grasp_width, (0, 0, 255))):
        for strip in gripper_lines(review.T_base_grasp, hand, width):
            p = transform_points(T_cam_base, strip)
            if np.any(p[:, 2] <= 0.01):
                continue
            uv = (K @ (p / p[:, 2:3]).T).T[:, :2]
            cv2.polylines(img, [np.round(uv).astype(np.int32)], False, colour, 2, cv2.LINE_AA)
    return img


class WebOperator(Operator):
    """The operator's answers from the console. `objects`: the names offered at set-up (the 18 test
    objects); `sim`: the simulated cell's own operator, which sets the scene and judges there."""

    def __init__(self, console: ConsoleState, objects: list[str], sim: Operator | None = None):
        self.console, self.objects, self.sim = console, list(objects), sim
        self.frame = None
        self.mask: np.ndarray | None = None

    def begin(self, cell, seed):
        if self.sim is not None:
            self.sim.begin(cell, seed)

    def set_up_scene(self, cell, level, rng):
        if self.sim is not None:
            self.console.say("the simulator sets the scene")
            return self.sim.set_up_scene(cell, level, rng)
        info = {
            "level": list(level) if level else None,
            "objects": self.objects,
            "text": "Set up a cluttered scene of at least 5 objects in the workspace"
            + (f", the target at OL {level[0]:.1f}-{level[1]:.1f}" if level else "")
            + "; name them and the target, clear the arm's path, then press Done.",
        }
        a = self.console.ask("setup", info)
        return SceneInfo(a["objects"], a["target"], None, "estimate")

    def prompt(self, cell, frame):
        self.frame = frame
        h, w = frame.depth.shape
        info = {"width": w, "height": h, "text": "Click the target (a point) or drag a box around it."}
        if self.sim is not None:  # a rehearsal in the sim: where the simulator's own operator would click
            hint = self.sim.prompt(cell, frame).point
            info["sim_click"] = None if hint is None else [int(hint[0]), int(hint[1])]
        a = self.console.ask("prompt", info, png(prompt_grid(frame.rgb, step=100)))
        if "point" in a:
            return Prompt(point=(a["point"][0], a["point"][1]))
        x0, y0, x1, y1 = a["box"]
        return Prompt(box=(x0, y0, x1, y1))

    def review_mask(self, cell, review: MaskReview) -> str:
        self.mask = review.mask
        level = review.level
        inside = level is None or level[0] <= review.occlusion_estimate < level[1]
        info = {
            "score": round(review.score, 3),
            "pixels": int(review.mask.sum()),
            "occlusion_estimate": round(review.occlusion_estimate, 3),
            "level": list(level) if level else None,
            "inside_level": inside,
            "choices": ["accept", "reprompt", "rearrange"],
        }
        a = self.console.ask("mask", info, png(mask_overlay(review.frame.rgb, review.mask)))
        if a["choice"] == "accept":
            return "ok" if inside else "accept"
        return a["choice"]

    def confirm_grasp(self, cell, review: GraspReview) -> bool:
        info = {
            "score": round(review.grasp_score, 3),
            "width": round(review.grasp_width, 4),
            "planner": review.planner,
            "checkpoint": review.checkpoint,
            "occlusion_estimate": round(review.occlusion_estimate, 3),
            "motions": [[stage, [round(v, 3) for v in p]] for stage, p in review.motions],
            "lines": review.lines(),
            "choices": ["go", "stop"],
        }
        image = None
        if self.frame is not None and self.mask is not None:
            image = png(hand_overlay(self.frame.rgb, self.mask, cell, review))
        return self.console.ask("go", info, image)["choice"] == "go"

    def after_close(self, cell, grasp_state):
        if self.sim is not None:
            self.sim.after_close(cell, grasp_state)

    def judge(self, cell, grasp_state):
        if self.sim is not None:
            verdict = self.sim.judge(cell, grasp_state)
            self.console.say(f"the simulator judged: {'success' if verdict.success else verdict.reason}")
            return verdict
        detected = None if grasp_state is None else bool(grasp_state.object_detected)
        info = {
            "text": "Is the target in the container?",
            "object_detected": detected,
            "width": None if grasp_state is None else round(float(grasp_state.width), 4),
            "choices": ["success", "failure"],
            "reasons": list(REASONS),
        }
        a = self.console.ask("judge", info)
        return Judgement(True) if a["choice"] == "success" else Judgement(False, a["reason"])

    def mask_iou(self, frame, mask):
        return None if self.sim is None else self.sim.mask_iou(frame, mask)

    def truth(self, cell):
        return [] if self.sim is None else self.sim.truth(cell)
