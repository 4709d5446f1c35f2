"""Target selection as an operator does it: a frame, a typed prompt, the mask, and the occlusion estimate,
shown in the rerun viewer so a prompt can be checked before a trial (`targo select`, and run-trial on a
real cell)."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from targo.core.levels import level_of
from targo.drivers.sim.truth import SimTruth
from targo.models.perception.clouds import object_pixels, task_points
from targo.models.perception.occlusion import OcclusionEstimate, estimate_occlusion
from targo.models.perception.segmentation import MaskResult, Prompt, SegmentationError
from targo.protocols.recording import TARGET_CLASS

# ASCII digits, spaces and tabs only (\s and \d would let control characters and other scripts' digits in)
_NUMBERS = re.compile(r"[ \t]*-?[0-9]+([ \t]*,[ \t]*-?[0-9]+)*[ \t]*")


def parse_prompt(point: str | None = None, box: str | None = None) -> Prompt:
    """`X,Y` for a point or `X0,Y0,X1,Y1` for a box (pixels): what --point / --box and the terminal take."""
    text = point if point is not None else box
    if text is None or not _NUMBERS.fullmatch(text):
        raise SegmentationError(f"a prompt is X,Y (a point) or X0,Y0,X1,Y1 (a box) in pixels, got {text!r}")
    v = [int(t) for t in text.split(",")]
    if point is not None and len(v) == 2:
        return Prompt(point=(v[0], v[1]))
    if box is not None and len(v) == 4:
        if v[2] <= v[0] or v[3] <= v[1]:
            raise SegmentationError(f"box {text!r}: X1 must exceed X0 and Y1 exceed Y0")
        return Prompt(box=(v[0], v[1], v[2], v[3]))
    raise SegmentationError(f"a point is X,Y and a box X0,Y0,X1,Y1; got {text!r}")


def parse_typed(text: str) -> Prompt:
    """A prompt typed at the terminal: two numbers are a point, four a box."""
    n = len(text.split(","))
    return parse_prompt(point=text) if n == 2 else parse_prompt(box=text)


@dataclass
class Selection:
    prompt: Prompt
    result: MaskResult
    estimate: OcclusionEstimate | None  # when the camera pose is known
    exact: float | None = None  # the simulator's OL of the selected object, in the sim

    def to_dict(self) -> dict:
        d = {
            "prompt": {"point": self.prompt.point, "box": self.prompt.box},
            "mask_area": int(self.result.mask.sum()),
            "score": round(float(self.result.score), 4),
            "segmenter": self.result.method,
            "occlusion_estimate": None,
            "level_estimate": None,
        }
        if self.estimate is not None:
            d.update(
                occlusion_estimate=round(self.estimate.level, 4),
                level_estimate=level_of(self.estimate.level),
                visible_px=self.estimate.visible,
                hidden_px=self.estimate.hidden,
            )
        if self.exact is not None:
            d.update(occlusion_exact=round(self.exact, 4), level_exact=level_of(self.exact))
        return d


def prompt_grid(rgb: np.ndarray, step: int = 50) -> np.ndarray:
    """The frame (RGB) with a labelled pixel grid every `step` px, as BGR for a PNG: an operator without a
    viewer reads a prompt's coordinates off it."""
    import cv2

    img = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR)
    h, w = img.shape[:2]
    for x in range(0, w, step):
        cv2.line(img, (x, 0), (x, h - 1), (0, 255, 255) if x % (2 * step) == 0 else (0, 160, 160), 1)
        cv2.putText(img, str(x), (x + 2, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 255, 255), 1, cv2.LINE_AA)
    for y in range(0, h, step):
        cv2.line(img, (0, y), (w - 1, y), (0, 255, 255) if y % (2 * step) == 0 else (0, 160, 160), 1)
        cv2.putText(img, str(y), (2, y + 12), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 255, 255), 1, cv2.LINE_AA)
    return img


def write_prompt_grid(path: Path, rgb: np.ndarray, step: int = 50) -> Path:
    """`prompt_grid` written as a PNG at `path` (its folder made); the path."""
    import cv2

    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), prompt_grid(rgb, step)):
        raise OSError(f"could not write {path}")
    return path


def segment_target(cell, frame, prompt: Prompt, segmenter) -> MaskResult:
    """The prompted object's mask; where the camera pose is known, only pixels on objects in the workspace
    (not the table, not the background) may be prompted and grown into."""
    H, W = frame.depth.shape
    prompt.check(W, H)
    allowed = None
    if cell.T_base_cam is not None:
        allowed = object_pixels(task_points(frame.depth, frame.intrinsics, cell.T_task_cam), cell.workspace)
    return segmenter.segment(frame, prompt, allowed)


def target_occlusion(cell, frame, mask: np.ndarray) -> OcclusionEstimate:
    """The masked target's occlusion estimated from the camera alone (needs the camera pose)."""
    return estimate_occlusion(frame.depth, frame.intrinsics, cell.T_task_cam, mask, cell.workspace)


def select_target(cell, frame, prompt: Prompt, segmenter) -> Selection:
    """Segment the prompted object and estimate its occlusion (needs the camera pose: sim or calibrated)."""
    result = segment_target(cell, frame, prompt, segmenter)
    estimate = target_occlusion(cell, frame, result.mask) if cell.T_base_cam is not None else None
    exact = None
    if cell.sim is not None and frame.truth is not None:
        truth = SimTruth(cell.sim)
        ids, counts = np.unique(frame.truth.segmentation[result.mask], return_counts=True)
        uid = int(ids[np.argmax(counts)])
        if uid in truth.objects():
            exact = truth.occlusion_levels([uid]).get(uid)
    return Selection(prompt, result, estimate, exact)


class SelectionViewer:
    """The frame, then the prompt and mask, in a rerun recording saved to `path` and, where there is a
    display and `live`, streamed to a viewer started for it."""

    def __init__(self, path: Path, live: bool):
        import rerun as rr

        self.rr = rr
        self.path = Path(path)
        self.partial = self.path.with_name(self.path.name + ".partial")  # `path` only once a mask is chosen
        self._made = [d for d in self.path.parents if not d.exists()]  # deepest first
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.rec = rr.RecordingStream("targo-select")
        self.live = live
        if live:
            self.rec.spawn(connect=False)
            self.rec.set_sinks(rr.GrpcSink(), rr.FileSink(str(self.partial)))
        else:
            self.rec.save(str(self.partial))
        self.rec.log(
            "/",
            rr.AnnotationContext([(0, "background", (0, 0, 0, 0)), (TARGET_CLASS, "target", (255, 40, 40, 160))]),
            static=True,
        )
        self.step = 0

    def frame(self, frame) -> None:
        rr = self.rr
        intr = frame.intrinsics
        self.rec.set_time("step", sequence=self.step)
        self.rec.log("image", rr.Pinhole(image_from_camera=intr.K, resolution=[intr.width, intr.height]), static=True)
        self.rec.log("image/rgb", rr.Image(frame.rgb))
        depth_mm = np.clip(np.nan_to_num(frame.depth, nan=0.0) * 1000.0, 0, 65535).astype(np.uint16)
        self.rec.log("image/depth", rr.DepthImage(depth_mm, meter=1000.0))

    def selection(self, sel: Selection | None, prompt: Prompt, note: str) -> None:
        rr = self.rr
        self.step += 1
        self.rec.set_time("step", sequence=self.step)
        if prompt.point is not None:
            self.rec.log("image/prompt", rr.Points2D([prompt.point], radii=6, colors=[(255, 255, 0)]))
        else:
            self.rec.log(
                "image/prompt", rr.Boxes2D(array=[prompt.box], array_format=rr.Box2DFormat.XYXY, colors=[(255, 255, 0)])
            )
        if sel is not None:
            self.rec.log("image/target_mask", rr.SegmentationImage(sel.result.mask.astype(np.uint8) * TARGET_CLASS))
        self.rec.log("log", rr.TextLog(note, level="INFO" if sel is not None else "WARN"))

    def close(self, keep: bool) -> Path:
        """End the recording: moved to `path` when `keep` (a selection was made), else removed with the
        folders made for it, so a refused prompt leaves nothing."""
        self.rec.flush()
        self.rec.disconnect()
        if keep:
            self.partial.replace(self.path)
            return self.path
        self.partial.unlink(missing_ok=True)
        for d in self._made:
            try:
                d.rmdir()
            except OSError:
                break
        return self.path
