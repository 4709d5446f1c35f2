"""One rerun recording (.rrd) per trial, for review in the rerun viewer.

Entity layout (world = the arm's base frame, z up):
    world/camera                 T_base_cam;  world/camera/image: pinhole, rgb, the target mask, the prompt
                                 and the target's name
    world/task                   T_base_task; workspace box, scene and target clouds, the completed target
                                 (targo-net), the learned planner's grid, grasps (the chosen one with the
                                 open hand's outline)
    world/container, world/tcp   the container box, the TCP path and the gripper
    world/sim_truth/objects      the simulator's object boxes (sim only), the target in red and named
    depth                        the depth image, in a 2D view of its own (never back-projected in 3D)
    summary                      planner, checkpoint, target, true and estimated OL, outcome and reason
    events                       stage events and the outcome (text log)
Timelines: `stage` (sequence: one step per trial stage) and `trial_time` (seconds since the trial started).
The file is written as <trial_id>.rrd.partial and renamed when complete. The blueprint (`blueprint`) frames
the workspace from above and in front of the camera's side.
"""

from __future__ import annotations

import logging
import os
import time
from pathlib import Path

import numpy as np

from targo.core.geometry import transform_points
from targo.core.gripper import GripperGeometry
from targo.models.planning.grasp import box_corners, gripper_lines
from targo.models.planning.interface import describe_weights

STAGES = (
    "setup",
    "capture",
    "prompt",
    "segment",
    "occlusion",
    "perceive",
    "plan",
    "go",
    "pre_grasp",
    "approach",
    "close",
    "lift",
    "place",
    "release",
    "home",
    "judge",
)
TARGET_CLASS = 1
log = logging.getLogger(__name__)
# a box's 12 edges as index pairs into box_corners' order (x, y, z bits from the most significant)
BOX_EDGES = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]


def review_eye(T_base_task: np.ndarray, size: float) -> tuple[np.ndarray, np.ndarray]:
    """(eye, look target), base frame: above the workspace and in front of it on the camera's (-y) side,
    looking at its centre on the table, far enough back that the whole cube is in view."""
    T = np.asarray(T_base_task, float)
    centre = (T @ [size / 2, size / 2, 0.0, 1.0])[:3]
    eye = (T @ [size / 2, -0.55 * size - 0.2, 0.8 * size + 0.3, 1.0])[:3]
    return eye, centre


def blueprint(T_base_task: np.ndarray | None = None, size: float = 0.3):
    """The views a reviewer reads a trial in: the cell in 3D (clouds, grasps, grid, arm path; no image data)
    seen from above and in front, the camera's RGB with the target mask and prompt, the depth image, the
    summary and the events log."""
    import rerun.blueprint as rrb

    eye, centre = review_eye(np.eye(4) if T_base_task is None else T_base_task, size)
    cell = rrb.Spatial3DView(
        origin="world",
        name="cell",
        contents=["+ /world/**", "- /world/camera/image/**"],
        eye_controls=rrb.EyeControls3D(position=eye, look_target=centre, eye_up=[0.0, 0.0, 1.0]),
    )
    camera = rrb.Spatial2DView(
        origin="world/camera/image",
        name="camera: target mask and prompt",
        contents=[
            "+ /world/camera/image/rgb",
            "+ /world/camera/image/target_mask",
            "+ /world/camera/image/prompt",
            "+ /world/camera/image/prompt_box",
            "+ /world/camera/image/target_label",
        ],
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(cell, rrb.TextLogView(origin="events", name="events"), row_shares=[3, 1]),
            rrb.Vertical(
                camera,
                rrb.Spatial2DView(origin="depth", name="depth"),
                rrb.TextDocumentView(origin="summary", name="summary"),
                row_shares=[2, 2, 2],
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


class TrialObserver:
    """What the trial runner reports, stage by stage, to whoever observes the trial. The runner always reports
    (no `if recording:` in it); this base keeps nothing, which is the trial without a recording, and
    `TrialRecording` keeps everything in a rerun file."""

    def set_stage(self, stage: str) -> None: ...

    def event(self, stage: str, text: str, level: str = "INFO") -> None: ...

    def planner(self, name: str, provenance: dict) -> None: ...

    def cell(self, T_base_task: np.ndarray, size: float, container, hand: GripperGeometry) -> None: ...

    def camera(self, T_base_cam: np.ndarray, K: np.ndarray, width: int, height: int) -> None: ...

    def frame(self, rgb: np.ndarray, depth: np.ndarray) -> None: ...

    def prompt(self, point=None, box=None) -> None: ...

    def mask(self, mask: np.ndarray, target: str = "") -> None: ...

    def clouds(self, scene: np.ndarray, target: np.ndarray) -> None: ...

    def completed_target(self, points: np.ndarray) -> None: ...

    def grasps(self, candidates, chosen=None) -> None: ...

    def planning_grid(self, T_task_grid: np.ndarray, size: float) -> None: ...

    def summary(self, **fields) -> None: ...

    def tcp(self, points: list[np.ndarray]) -> None: ...

    def gripper(self, T_base_tcp: np.ndarray, width: float) -> None: ...

    def objects(self, boxes: list[tuple[str, np.ndarray, np.ndarray]], target: str) -> None: ...

    def outcome(self, outcome: str, reason: str) -> None: ...

    failure: str | None = None  # why the recording is missing, once writing it failed

    def close(self) -> Path | None:
        """Finish; the file written, if any."""
        return None


class _Stream:
    """The recording stream, never the reason a trial fails: the first error writing it (a full disk, a
    folder gone) is kept in `failure` and every later call is dropped, so the trial goes on and its row is
    written with the recording marked missing."""

    def __init__(self, stream):
        self.stream = stream
        self.failure: str | None = None

    def _do(self, call: str, *args, **kwargs) -> None:
        if self.failure is not None:
            return
        try:
            getattr(self.stream, call)(*args, **kwargs)
        except Exception as e:
            self.failure = f"{type(e).__name__}: {str(e).strip().splitlines()[0] if str(e).strip() else ''}"
            log.warning("the trial's recording stopped (%s): its row says so", self.failure)

    def log(self, *args, **kwargs) -> None:
        self._do("log", *args, **kwargs)

    def set_time(self, *args, **kwargs) -> None:
        self._do("set_time", *args, **kwargs)

    def send_blueprint(self, *args, **kwargs) -> None:
        self._do("send_blueprint", *args, **kwargs)

    def flush(self) -> None:
        self._do("flush")


class TrialRecording(TrialObserver):
    """Log a trial's data as it happens; `close()` finishes the file (or, when writing it failed, removes
    what there is of it and says why in `failure`)."""

    def __init__(self, path: Path, trial_id: str):
        import rerun as rr

        self.rr = rr
        self.path = Path(path)
        self.partial = self.path.with_name(self.path.name + ".partial")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.stream = rr.RecordingStream("targo", recording_id=trial_id)
        self.rec = _Stream(self.stream)
        self.rec._do("save", str(self.partial), default_blueprint=blueprint())
        self.t0 = time.monotonic()
        self._hand: GripperGeometry | None = None  # the cell's, once `cell` names it
        self.stage_index = 0
        self.tcp_path: list[np.ndarray] = []
        self.facts: dict[str, str] = {"trial": trial_id, "outcome": "running"}
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self.rec.log(
            "/",
            rr.AnnotationContext([(0, "background", (0, 0, 0, 0)), (TARGET_CLASS, "target", (255, 40, 40, 160))]),
            static=True,
        )
        self.set_stage("setup")

    @property
    def hand(self) -> GripperGeometry:
        """The cell's hand, every grasp's outline: `cell` names it before anything is drawn with it."""
        if self._hand is None:
            raise RuntimeError("the recording draws a hand before cell() named the cell's")
        return self._hand

    # -------------------------------------------------------------------------------------------------
    def set_stage(self, stage: str) -> None:
        self.stage_index = STAGES.index(stage) if stage in STAGES else self.stage_index + 1
        self.rec.set_time("stage", sequence=self.stage_index)
        self.rec.set_time("trial_time", duration=time.monotonic() - self.t0)

    def event(self, stage: str, text: str, level: str = "INFO") -> None:
        self.set_stage(stage)
        self.rec.log("events", self.rr.TextLog(f"[{stage}] {text}", level=level))

    def planner(self, name: str, provenance: dict) -> None:
        """Which planner and which weights (checkpoint path and the weights' sha256) produced the grasps."""
        text = name if not provenance else f"{name}: {describe_weights(provenance, 64)}"
        self.rec.log("planner", self.rr.TextDocument(text), static=True)
        self.summary(planner=name, checkpoint=describe_weights(provenance) or "none")

    def summary(self, **fields) -> None:
        """Add to the summary view (a Markdown table of the trial's facts so far) and log it again."""
        self.facts.update({k: str(v) for k, v in fields.items() if v is not None and v != ""})
        rows = "\n".join(f"| {k.replace('_', ' ')} | {v} |" for k, v in self.facts.items())
        self.rec.log(
            "summary",
            self.rr.TextDocument(f"| | |\n|---|---|\n{rows}\n", media_type=self.rr.MediaType.MARKDOWN),
        )

    def cell(self, T_base_task: np.ndarray, size: float, container, hand: GripperGeometry) -> None:
        """The workspace, the container and the cell's hand (the outline every grasp is drawn with)."""
        rr = self.rr
        self._hand = hand
        self.rec.send_blueprint(blueprint(T_base_task, size), make_active=True, make_default=True)
        self.rec.log(
            "world/task", rr.Transform3D(translation=T_base_task[:3, 3], mat3x3=T_base_task[:3, :3]), static=True
        )
        self.rec.log(
            "world/task/workspace",
            rr.Boxes3D(
                centers=[[size / 2] * 3],
                half_sizes=[[size / 2] * 3],
                colors=[(120, 120, 255)],
                radii=0.001,
                fill_mode=rr.components.FillMode.MajorWireframe,
            ),
            static=True,
        )
        c, h = np.asarray(container.center, float), np.asarray(container.half_extents, float)
        self.rec.log(
            "world/container",
            rr.Boxes3D(
                centers=[c + [0, 0, h[2]]],
                half_sizes=[h],
                colors=[(90, 90, 90)],
                radii=0.001,
                fill_mode=rr.components.FillMode.MajorWireframe,
            ),
            static=True,
        )

    def camera(self, T_base_cam: np.ndarray, K: np.ndarray, width: int, height: int) -> None:
        rr = self.rr
        self.rec.log(
            "world/camera", rr.Transform3D(translation=T_base_cam[:3, 3], mat3x3=T_base_cam[:3, :3]), static=True
        )
        self.rec.log(
            "world/camera/image",
            rr.Pinhole(image_from_camera=K, resolution=[width, height], camera_xyz=rr.ViewCoordinates.RDF),
            static=True,
        )

    def frame(self, rgb: np.ndarray, depth: np.ndarray) -> None:
        rr = self.rr
        self.rec.log("world/camera/image/rgb", rr.Image(rgb))
        depth_mm = np.clip(np.nan_to_num(depth, nan=0.0) * 1000.0, 0, 65535).astype(np.uint16)
        self.rec.log("depth", rr.DepthImage(depth_mm, meter=1000.0))  # outside world/: never drawn in 3D

    def prompt(self, point=None, box=None) -> None:
        rr = self.rr
        if point is not None:
            self.rec.log(
                "world/camera/image/prompt", rr.Points2D([point], radii=6, colors=[(255, 255, 0)], labels=["prompt"])
            )
        if box is not None:
            x0, y0, x1, y1 = box
            self.rec.log(
                "world/camera/image/prompt_box",
                rr.Boxes2D(array=[[x0, y0, x1, y1]], array_format=rr.Box2DFormat.XYXY, colors=[(255, 255, 0)]),
            )

    def mask(self, mask: np.ndarray, target: str = "") -> None:
        """The target mask over the RGB (the annotation's red), and the target's name at its centre."""
        rr = self.rr
        self.rec.log("world/camera/image/target_mask", rr.SegmentationImage(mask.astype(np.uint8) * TARGET_CLASS))
        if mask.any():
            v, u = np.argwhere(mask).mean(axis=0)
            self.rec.log(
                "world/camera/image/target_label",
                rr.Points2D(
                    [[u, v]], radii=3, colors=[(255, 40, 40)], labels=[f"target: {target}" if target else "target"]
                ),
            )

    def clouds(self, scene: np.ndarray, target: np.ndarray) -> None:
        """The scene cloud small and grey under the target's, large and red, so the target stays visible in
        clutter."""
        rr = self.rr
        self.rec.log("world/task/scene_cloud", rr.Points3D(scene, colors=[(150, 150, 150)], radii=0.001))
        self.rec.log("world/task/target_cloud", rr.Points3D(target, colors=[(255, 40, 40)], radii=0.0025))

    def completed_target(self, points: np.ndarray) -> None:
        """The shape-completion module's target (task frame), beside the partial target cloud."""
        self.rec.log("world/task/completed_target", self.rr.Points3D(points, colors=[(0, 200, 255)], radii=0.0018))

    def planning_grid(self, T_task_grid: np.ndarray, size: float) -> None:
        """The cube a learned planner's grid covered, around the target (task frame)."""
        c = T_task_grid[:3, 3] + size / 2
        self.rec.log(
            "world/task/planning_grid",
            self.rr.Boxes3D(
                centers=[c],
                half_sizes=[[size / 2] * 3],
                colors=[(255, 200, 0)],
                radii=0.0012,
                fill_mode=self.rr.components.FillMode.MajorWireframe,
            ),
        )

    def grasps(self, candidates, chosen=None) -> None:
        """Candidates as thin lilac grippers; the chosen one thick and green with the open hand's outline
        (finger and palm boxes, task frame)."""

        rr = self.rr
        if candidates:
            strips = [s for g in candidates for s in gripper_lines(g.T_task_grasp, self.hand)]
            self.rec.log(
                "world/task/grasps/candidates", rr.LineStrips3D(strips, radii=0.0006, colors=[(170, 150, 230)])
            )
        if chosen is not None:
            self.rec.log(
                "world/task/grasps/chosen",
                rr.LineStrips3D(
                    gripper_lines(chosen.T_task_grasp, self.hand, chosen.width),
                    radii=0.0025,
                    colors=[(40, 230, 40)],
                    labels=[f"chosen {chosen.score:.2f}, {100 * chosen.width:.1f} cm", ""],
                ),
            )
            boxes = [*self.hand.finger_boxes(), *self.hand.palm()]  # the open hand the collision check tests
            corners = [transform_points(chosen.T_task_grasp, box_corners(lo, hi)) for lo, hi in boxes]
            self.rec.log(
                "world/task/grasps/chosen_hand",
                rr.LineStrips3D(
                    [c[list(edge)] for c in corners for edge in BOX_EDGES], radii=0.0008, colors=[(40, 230, 40)]
                ),
            )

    def tcp(self, points: list[np.ndarray]) -> None:
        """Append TCP positions (base frame) and redraw the path so far."""
        rr = self.rr
        self.tcp_path.extend(np.asarray(p, float) for p in points)
        if len(self.tcp_path) >= 2:
            self.rec.log(
                "world/tcp/path", rr.LineStrips3D([np.array(self.tcp_path)], radii=0.001, colors=[(255, 160, 0)])
            )
        if self.tcp_path:
            self.rec.log("world/tcp/now", rr.Points3D([self.tcp_path[-1]], radii=0.006, colors=[(255, 160, 0)]))

    def gripper(self, T_base_tcp: np.ndarray, width: float) -> None:
        """The gripper at the TCP, fingers at their current opening (base frame)."""

        self.rec.log(
            "world/tcp/gripper",
            self.rr.LineStrips3D(gripper_lines(T_base_tcp, self.hand, width), radii=0.0025, colors=[(255, 160, 0)]),
        )

    def objects(self, boxes: list[tuple[str, np.ndarray, np.ndarray]], target: str) -> None:
        """Ground-truth object boxes (name, AABB min, AABB max; base frame): only a simulator has them."""
        if not boxes:
            return
        lo = np.array([b[1] for b in boxes], float)
        hi = np.array([b[2] for b in boxes], float)
        colors = [(255, 60, 60) if name == target else (90, 160, 255) for name, _, _ in boxes]
        # only the target is named: a label per object piles up over a packed scene
        self.rec.log(
            "world/sim_truth/objects",
            self.rr.Boxes3D(
                centers=(lo + hi) / 2,
                half_sizes=(hi - lo) / 2,
                labels=[f"target: {b[0]}" if b[0] == target else "" for b in boxes],
                colors=colors,
                radii=0.0008,
                fill_mode=self.rr.components.FillMode.MajorWireframe,
            ),
        )

    def outcome(self, outcome: str, reason: str) -> None:
        level = "INFO" if outcome == "success" else "WARN"
        self.event("judge", f"outcome: {outcome}" + (f" ({reason})" if reason else ""), level)
        self.summary(outcome=outcome.upper(), reason=reason or "-")

    def close(self) -> Path | None:
        """Flush, finish the file and move it into place; None (the partial file removed) when writing it
        failed, with the reason in `failure`."""
        self.rec.flush()
        try:
            self.stream.disconnect()
        except Exception as e:  # the file writer already gone: the failure is known, or this is it
            self.rec.failure = self.rec.failure or f"{type(e).__name__}: {e}"
        if self.rec.failure is None:
            try:
                os.replace(self.partial, self.path)
                return self.path
            except OSError as e:
                self.rec.failure = f"{type(e).__name__}: {e.strerror or e}"
        self.partial.unlink(missing_ok=True)
        return None

    @property
    def failure(self) -> str | None:  # type: ignore[override]
        return self.rec.failure
