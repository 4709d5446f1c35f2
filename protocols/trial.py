"""The trial runner: one protocol trial from scene set-up to the tracker row, each stage timed and recorded.

    set-up -> capture -> prompt -> target mask -> clouds -> plan -> pre-grasp, approach, close, lift,
    over the container, release, home -> judge -> record

What only an operator (or, in the sim, the simulator) can do - set the scene, click the target, say whether
the trial worked - goes through an Operator, so the same runner drives the sim and a real cell.
"""

from __future__ import annotations

import datetime as _dt
import logging
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from targo.core.errors import (
    DriverError,
    NoGraspError,
    NotReadyError,
    StoppedByOperator,
    TargoError,
    UnreachableError,
)
from targo.core.geometry import pose, rotation_angle, rounded
from targo.core.interrupts import STOP_REQUESTED, check_stop
from targo.core.levels import level_range
from targo.core.teardown import best_effort
from targo.drivers.base import GraspState, Motion
from targo.drivers.cell import Cell
from targo.models.perception.clouds import fuse_frames, observe
from targo.models.perception.segmentation import Prompt, Segmenter
from targo.models.planning.grasp import Grasp
from targo.models.planning.interface import Plan, Planner, describe_weights
from targo.models.planning.validation import checked_plan
from targo.protocols.cell_config import MotionSection, PerceptionSection
from targo.protocols.recording import TrialObserver, TrialRecording
from targo.protocols.scenes import SceneSetupError
from targo.protocols.selection import segment_target, target_occlusion
from targo.protocols.tracker import TrialRow

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TrialOptions:
    """What one protocol's trials are run with beside the cell: the level, the planner's name in the rows,
    the cell's [motion] and [perception] sections, and what the runner allows before it gives up."""

    level: str | None = None
    planner: str | None = None  # the name the rows carry (run-trial's --planner); None: the planner's own
    record: bool = True
    motion: MotionSection = field(default_factory=MotionSection)
    perception: PerceptionSection = field(default_factory=PerceptionSection)
    rearrangements: int = 5  # real cell: how often the operator may rearrange a scene outside the level
    reprompts: int = 5  # how often a console's operator may prompt again on the same frame
    min_free_mb: float = 16.0  # free space a trial needs in the protocol folder before it moves (1 MB unrecorded)


@dataclass
class SceneInfo:
    objects: list[str]
    target: str
    occlusion_level: float | None
    occlusion_source: str  # "sim-exact" or how it was estimated


@dataclass
class Judgement:
    success: bool
    reason: str = ""


@dataclass(frozen=True)
class MaskReview:
    """What the operator sees after a prompt: the frame, the mask and its score, the estimate and the level."""

    frame: Any
    mask: np.ndarray
    score: float
    occlusion_estimate: float
    level: tuple[float, float] | None


STOPPED = "stopped by the operator"  # the failure reason of a trial the operator stopped at go / stop


@dataclass(frozen=True)
class GraspReview:
    """What the operator sees before the arm moves to the grasp: the mask, the estimate against the level,
    the chosen grasp and the motions that carry it out."""

    mask_score: float
    mask_pixels: int
    occlusion_estimate: float
    level: tuple[float, float] | None
    grasp_score: float
    grasp_width: float
    planner: str
    checkpoint: str
    motions: tuple[tuple[str, tuple[float, float, float]], ...]  # (stage, TCP position in the base frame)
    T_base_grasp: np.ndarray | None = None  # the grasp itself, for a console to draw the hand

    def lines(self) -> list[str]:
        """The review as the terminal prints it."""
        level = f" (level {self.level[0]:.1f}-{self.level[1]:.1f})" if self.level else ""
        path = ", ".join(f"{stage} [{p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}]" for stage, p in self.motions)
        return [
            f"mask: {self.mask_pixels} px, score {self.mask_score:.2f}; estimated OL {self.occlusion_estimate:.2f}{level}",
            f"grasp: score {self.grasp_score:.2f}, width {100 * self.grasp_width:.1f} cm, planner {self.planner}"
            + (f" ({self.checkpoint})" if self.checkpoint else ""),
            f"motion: {path}, then home",
        ]


class Operator:
    """The person at the cell (or the simulator standing in for them)."""

    def begin(self, cell: Cell, seed: int) -> None:
        """Before the trial's first stage (the sim's operator resets the world to the trial's seed, so a sim
        trial depends on its seed alone)."""

    def set_up_scene(self, cell: Cell, level: tuple[float, float] | None, rng: np.random.Generator) -> SceneInfo:
        raise NotImplementedError

    def prompt(self, cell: Cell, frame) -> Prompt:
        raise NotImplementedError

    def judge(self, cell: Cell, grasp_state) -> Judgement:
        raise NotImplementedError

    def level_check(self, cell: Cell, estimate: float, level: tuple[float, float] | None) -> str:
        """After the occlusion estimate: "ok", "accept" (outside the level, recorded and flagged) or
        "rearrange" (capture again). The sim's scenes are drawn on the exact OL, so it says "ok"."""
        return "ok"

    def confirm_grasp(self, cell: Cell, review: GraspReview) -> bool:
        """Go (True) or stop (False) before the arm moves to the grasp; the sim always goes."""
        return True

    def review_mask(self, cell: Cell, review: MaskReview) -> str:
        """After the mask and the estimate: "ok", "accept" (outside the level, recorded and flagged),
        "rearrange" (capture again) or "reprompt" (prompt again on the same frame). The default is the
        level check alone."""
        return self.level_check(cell, review.occlusion_estimate, review.level)

    def after_close(self, cell: Cell, grasp_state) -> None:
        """Called once the gripper has closed (the sim notes what the fingers touch)."""

    def mask_iou(self, frame, mask) -> float | None:
        return None

    def truth(self, cell: Cell) -> list:
        """Ground-truth object boxes for the recording, where the operator knows them (the sim does)."""
        return []


@dataclass
class TrialResult:
    row: TrialRow
    recording: Path | None
    grasps: list = field(default_factory=list)
    error: BaseException | None = None  # an interrupt or a bug that ended the trial; re-raised by the caller
    fault: bool = False  # a device fault aborted it: the run stops, the cell needs a person


class _Stages:
    """Times each stage and tells the recording which stage it is in."""

    def __init__(self, recording):
        self.timings: dict[str, float] = {}
        self.recording = recording
        self.current = ""  # the stage running (or the last one run)

    @contextmanager
    def __call__(self, name: str):
        check_stop()
        self.current = name
        self.recording.event(name, "start", "DEBUG")
        t = time.perf_counter()
        try:
            yield
        finally:
            self.timings[name] = round(self.timings.get(name, 0.0) + time.perf_counter() - t, 4)
            self.recording.set_stage(name)  # what is logged next lands at the stage's end
        check_stop()


def _pose_vector(T_task_grasp: np.ndarray) -> list[float]:
    """A pose as the row's `grasp_pose`: [x, y, z, qx, qy, qz, qw]."""
    q = Rotation.from_matrix(T_task_grasp[:3, :3]).as_quat()
    return [round(float(v), 5) for v in (*T_task_grasp[:3, 3], *q)]


@dataclass(frozen=True)
class Waypoints:
    """The TCP poses (base frame) a grasp's motion passes: over the pre-grasp at the lift's height, the
    pre-grasp, the grasp, the lift clear of the container's rim, and the drop over the container."""

    above: np.ndarray
    pre: np.ndarray
    grasp: np.ndarray
    lift: np.ndarray
    drop: np.ndarray


def trial_motions(waypoints: Waypoints) -> list[Motion]:
    """The motions `execute` makes, in order, for the arm to check before the first (`Arm.check_motions`)."""
    return [
        Motion("pre_grasp", "joint", waypoints.above),
        Motion("pre_grasp", "line-or-joint", waypoints.pre),
        Motion("approach", "line", waypoints.grasp),
        Motion("lift", "line", waypoints.lift),
        Motion("place", "joint", waypoints.drop),
        Motion("home", "home"),
    ]


def choose_executable(cell: Cell, grasps, motion: MotionSection):
    """The best grasp (or its pi-flipped twin) whose whole motion the arm can make: (grasp, waypoints).

    Every waypoint is checked against the motion limits, and the sequence (above, pre-grasp, approach, lift,
    over the container, home) against the arm's model before anything moves. Of the two twins, the one
    needing less wrist rotation from the current (home) TCP goes first: it keeps the wrist joint away from
    its limits along the approach.
    """
    T_bt = cell.workspace.T_base_task
    R_now = cell.arm.tcp_pose()[:3, :3]
    table_z = (T_bt @ [0.0, 0.0, cell.workspace.table_z, 1.0])[2]
    for g in grasps:
        twins = sorted((g, g.flipped()), key=lambda c: rotation_angle(R_now, (T_bt @ c.T_task_grasp)[:3, :3]))
        for cand in twins:
            T_grasp = T_bt @ cand.T_task_grasp
            T_pre = T_bt @ cand.pre_grasp()
            T_lift = T_grasp.copy()
            # the target hangs from the fingers down to where the table was: lift it clear of the rim
            rim = cell.container.center[2] + 2 * cell.container.half_extents[2]
            hang = T_grasp[2, 3] - table_z  # how far below the TCP the target reaches
            T_lift[2, 3] = max(T_grasp[2, 3] + 0.10, rim + motion.lift_clearance + hang)
            T_above = T_pre.copy()
            T_above[2, 3] = max(T_pre[2, 3], T_lift[2, 3])
            waypoints = Waypoints(T_above, T_pre, T_grasp, T_lift, drop_pose(cell, motion, T_lift[2, 3]))
            why = cell.arm.check_motions(trial_motions(waypoints))
            if not why:
                return cand, waypoints
            log.debug("grasp %.2f at %s refused: %s", cand.score, rounded(T_grasp[:3, 3], 3), why)
    return None, None


def drop_pose(cell: Cell, motion: MotionSection, lift_z: float = 0.0) -> np.ndarray:
    """Straight down over the container, no lower than the lift so the carried target clears the rim."""
    c = np.asarray(cell.container.center, float)
    return pose(Rotation.from_euler("x", np.pi), [c[0], c[1], max(c[2] + motion.drop_height, lift_z)])


def run_trial(
    cell: Cell,
    operator: Operator,
    planner: Planner,
    segmenter: Segmenter,
    opts: TrialOptions,
    *,
    trial_id: str,
    seed: int,
    recording_path: Path | None,
    protocol_dir: Path,
) -> TrialResult:
    """Run one trial on a connected cell and return its complete tracker row (not yet written): its stages
    in order (docs/trial.md), each a method of `_Trial`; a failure ends the trial with its reason."""

    if cell.T_base_cam is None:  # the callers check first (ready_to_move); a trial cannot see without it
        raise NotReadyError(f"cell {cell.name!r} has no camera pose: calibrate it (eye-to-hand) first")
    operator.begin(cell, seed)
    trial = _Trial(cell, operator, planner, segmenter, opts, trial_id, seed, recording_path)
    try:
        trial.set_up()
        trial.see()
        waypoints = trial.plan()
        trial.go_or_stop(waypoints)
        trial.execute(waypoints)
        trial.judge()
    except NoGraspError:
        trial.no_grasp()
    except StoppedByOperator as e:  # the arm is still at home: nothing moves
        trial.row.outcome, trial.row.failure_reason = "aborted", STOPPED
        trial.rec.event("go", str(e), "WARN")
    except UnreachableError as e:
        trial.unreachable(e)
    except DriverError as e:
        trial.device_fault(e)
    except TargoError as e:
        trial.row.outcome, trial.row.failure_reason = "aborted", f"{type(e).__name__}: {e}"
        _safe_home(cell)
    except BaseException as e:
        return trial.finish(protocol_dir, error=trial.interrupted(e))
    return trial.finish(protocol_dir)


class _Trial:
    """One trial's state as its stages fill it: the row, the recording, what was seen and planned."""

    def __init__(
        self,
        cell: Cell,
        operator: Operator,
        planner: Planner,
        segmenter: Segmenter,
        opts: TrialOptions,
        trial_id: str,
        seed: int,
        recording_path: Path | None,
    ):
        self.cell, self.operator, self.planner, self.segmenter, self.opts = cell, operator, planner, segmenter, opts
        self.rng = np.random.default_rng(seed)
        self.recording_path = recording_path
        self.rec: TrialObserver = TrialObserver()
        if opts.record and recording_path is not None:
            try:
                self.rec = TrialRecording(recording_path, trial_id)
            except OSError as e:  # its folder cannot be made (a full disk): the trial runs, its row says so
                self.rec.failure = f"{type(e).__name__}: {e.strerror or e}"
        self.stage = _Stages(self.rec)
        self.row = TrialRow(
            trial_id=trial_id,
            started_at=_dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            cell=cell.name,
            planner=opts.planner or planner.name,
            level=opts.level or "",
            seed=seed,
            calibration=cell.calibration_source,
            checkpoint=planner.provenance() or None,
        )
        self.level = level_range(opts.level) if opts.level else None
        self.grasps: list[Grasp] = []
        self.plan_result: Plan | None = None
        self.grasp_state: GraspState | None = None
        self.fault = False

    def set_up(self) -> None:
        """Home, open, and the scene at the level (the sim draws it; a person sets a real one)."""
        cell, rec = self.cell, self.rec
        rec.planner(self.row.planner, self.planner.provenance())
        rec.cell(cell.workspace.T_base_task, cell.workspace.size, cell.container, cell.gripper.geometry)
        assert cell.T_base_cam is not None  # run_trial checked
        intr = cell.camera.intrinsics
        rec.camera(cell.T_base_cam, intr.K, intr.width, intr.height)
        with self.stage("setup"):
            cell.gripper.activate()
            cell.arm.home(self.opts.motion.joint_speed)
            cell.gripper.open()
            self.scene = self.operator.set_up_scene(cell, self.level, self.rng)
        scene, row = self.scene, self.row
        row.objects, row.n_objects, row.target = scene.objects, len(scene.objects), scene.target
        row.occlusion_level = scene.occlusion_level
        row.occlusion_source = scene.occlusion_source
        rec.event(
            "setup",
            f"{len(scene.objects)} objects, target {scene.target}, OL {scene.occlusion_level:.3f}"
            if scene.occlusion_level is not None
            else f"target {scene.target}",
        )
        rec.objects(self.operator.truth(cell), scene.target)
        rec.summary(
            level=self.opts.level or "any",
            target=scene.target,
            true_OL=f"{scene.occlusion_level:.3f}" if scene.occlusion_level is not None else "unknown (real cell)",
        )

    def see(self) -> None:
        """Capture, prompt, mask and occlusion estimate; on a real cell again after each rearrangement the
        operator makes when the estimate is outside the level."""
        for _ in range(self.opts.rearrangements + 1):
            if self._look() != "rearrange":
                return
            self.rec.event("occlusion", "outside the level: the operator rearranges the scene", "WARN")
        raise SceneSetupError(
            f"the scene was not at the {self.opts.level} level after {self.opts.rearrangements} rearrangements"
        )

    def _look(self) -> str:
        """One capture through to the occlusion estimate; the operator's answer to it (a console's operator
        may prompt again on the same frame: up to `opts.reprompts` times)."""
        cell, rec, stage = self.cell, self.rec, self.stage
        with stage("capture"):
            self.frame = fuse_frames([cell.camera.capture() for _ in range(self.opts.perception.frames)])
        frame = self.frame
        rec.frame(frame.rgb, frame.depth)
        for _ in range(self.opts.reprompts + 1):
            answer = self._select(frame)
            if answer != "reprompt":
                return answer
            rec.event("segment", "the operator prompts again", "WARN")
        raise SceneSetupError(f"no accepted mask after {self.opts.reprompts} prompts again")

    def _select(self, frame) -> str:
        """Prompt, mask and occlusion estimate on `frame`; the operator's review of them."""
        cell, rec, stage, row = self.cell, self.rec, self.stage, self.row
        with stage("prompt"):
            prompt = self.operator.prompt(cell, frame)
        rec.prompt(point=prompt.point, box=prompt.box)
        self.T_task_cam = cell.T_task_cam
        with stage("segment"):
            result = segment_target(cell, frame, prompt, self.segmenter)
            self.mask, self.mask_score = result.mask, float(result.score)
        iou = self.operator.mask_iou(frame, self.mask)
        row.mask_iou = round(iou, 4) if iou is not None else None
        rec.mask(self.mask, self.scene.target)
        with stage("occlusion"):
            estimate = target_occlusion(cell, frame, self.mask)
        row.occlusion_estimate = round(estimate.level, 4)
        self.estimate = estimate.level
        rec.summary(estimated_OL=f"{estimate.level:.3f}")
        if self.scene.occlusion_level is None:  # a real cell: the estimate is the trial's OL
            row.occlusion_level, row.occlusion_source = row.occlusion_estimate, "estimate"
        rec.event(
            "occlusion",
            f"estimated OL {estimate.level:.3f} ({estimate.visible} visible px, {estimate.hidden} hidden)",
        )
        answer = self.operator.review_mask(
            cell, MaskReview(frame, self.mask, self.mask_score, estimate.level, self.level)
        )
        if answer == "accept":
            row.level_flag = "accepted-mismatch"
        return answer

    def plan(self) -> Waypoints:
        """Perception, the planner, and the waypoints of the best grasp the arm reaches (the row names it)."""
        rec = self.rec
        with self.stage("perceive"):
            obs = observe(
                self.frame,
                self.T_task_cam,
                self.cell.workspace,
                self.mask,
                isolated=self.opts.perception.drop_isolated,
                hand=self.cell.gripper.geometry,
            )
        rec.clouds(obs.scene_cloud, obs.target_cloud)
        with self.stage("plan"):
            plan = self.plan_result = checked_plan(self.planner, obs)
            self.grasps = grasps = plan.grasps
            chosen, waypoints = choose_executable(self.cell, grasps, self.opts.motion) if grasps else (None, None)
        if plan.T_task_grid is not None and plan.grid_size:
            rec.planning_grid(plan.T_task_grid, plan.grid_size)
        if not grasps:
            raise NoGraspError("no grasp")
        rec.summary(
            grasps=len(grasps),
            chosen=f"score {chosen.score:.2f}, width {100 * chosen.width:.1f} cm" if chosen else "none reachable",
        )
        if plan.completed is not None:
            rec.completed_target(plan.completed)
        rec.grasps(grasps, chosen)
        rec.event("plan", f"{len(grasps)} grasps" + (f", best {chosen.score:.2f}" if chosen else ""))
        if chosen is None or waypoints is None:
            raise UnreachableError("unreachable")
        self.row.grasp_pose, self.row.grasp_width = _pose_vector(chosen.T_task_grasp), round(chosen.width, 4)
        self.chosen = chosen
        return waypoints

    def go_or_stop(self, waypoints: Waypoints) -> None:
        """The operator's go / stop on the chosen grasp, before anything moves towards it."""
        review = GraspReview(
            mask_score=self.mask_score,
            mask_pixels=int(self.mask.sum()),
            occlusion_estimate=self.estimate,
            level=self.level,
            grasp_score=float(self.chosen.score),
            grasp_width=float(self.chosen.width),
            planner=self.row.planner,
            checkpoint=describe_weights(self.planner.provenance()),
            T_base_grasp=waypoints.grasp,
            motions=tuple(
                (m.stage, (float(m.T[0, 3]), float(m.T[1, 3]), float(m.T[2, 3])))
                for m in trial_motions(waypoints)
                if m.T is not None
            ),
        )
        with self.stage("go"):
            go = self.operator.confirm_grasp(self.cell, review)
        self.rec.event("go", "the operator said go" if go else "the operator said stop")
        if not go:
            raise StoppedByOperator("the operator stopped the trial before the grasp")

    def _move(self, name: str, T: np.ndarray, speed: float, joint: bool = False, or_joint: bool = False) -> None:
        """One motion stage; `or_joint`: a joint move where no straight line stays within the limits."""
        arm = self.cell.arm
        arm.trace = []
        with self.stage(name):
            if joint:
                arm.move_joint_to(T, speed)
            else:
                try:
                    arm.move_linear(T, speed)
                except UnreachableError:  # raised before any motion: no straight line within the limits
                    if not or_joint:
                        raise
                    arm.move_joint_to(T, self.opts.motion.joint_speed / 2)
        self.rec.tcp(arm.trace or [T[:3, 3]])
        self.rec.gripper(arm.tcp_pose(), self.cell.gripper.width())

    def execute(self, wp: Waypoints) -> None:
        """Above, pre-grasp, approach, close, lift, over the container, release, home."""
        opts, arm, gripper = self.opts.motion, self.cell.arm, self.cell.gripper
        with self.stage("pre_grasp"):  # a fault here belongs to the pre-grasp, not to the plan
            gripper.open()
        self._move("pre_grasp", wp.above, opts.joint_speed, joint=True)
        self._move("pre_grasp", wp.pre, opts.free_speed, or_joint=True)  # down from above: free space
        self._move("approach", wp.grasp, opts.approach_speed)
        with self.stage("close"):
            state = self.grasp_state = gripper.grasp(opts.grasp_force)
            self.row.gripper_object = "yes" if state.object_detected else "no"
            if not self.cell.dry_run:
                self.operator.after_close(self.cell, state)
        self.rec.event("close", f"width {state.width:.4f} m, object detected: {state.object_detected}")
        self._move("lift", wp.lift, opts.free_speed / 2)
        self._move("place", wp.drop, opts.carry_speed, joint=True)
        with self.stage("release"):
            gripper.open()
        arm.trace = []
        with self.stage("home"):
            arm.home(opts.joint_speed)
        self.rec.tcp(arm.trace)

    def judge(self) -> None:
        """Success when the target is in the container (the sim's physics, or the operator's word)."""
        row, rec = self.row, self.rec
        if self.cell.dry_run:  # nothing moved: there is nothing to judge
            row.outcome, row.failure_reason = "dry-run", ""
            rec.event("judge", f"dry run: {len(self.cell.commands)} arm commands checked and recorded, none sent")
            return
        with self.stage("judge"):
            verdict = self.operator.judge(self.cell, self.grasp_state)
        rec.objects(self.operator.truth(self.cell), self.scene.target)
        row.outcome, row.failure_reason = ("success" if verdict.success else "failure"), verdict.reason

    def no_grasp(self) -> None:
        self.row.outcome, self.row.failure_reason = "failure", "no grasp"
        plan = self.plan_result
        if plan is not None and plan.completed is not None:
            self.rec.completed_target(plan.completed)
        if plan is not None and plan.rejections:
            rejected = sorted(plan.rejections.items(), key=lambda kv: -kv[1])
            self.rec.event(
                "plan", "no grasp; candidates rejected: " + ", ".join(f"{why} {n}" for why, n in rejected), "WARN"
            )

    def unreachable(self, e: UnreachableError) -> None:
        self.row.outcome, self.row.failure_reason = (
            "failure",
            "unreachable",
        )  # one reason to count; the pose is recorded
        self.rec.event("plan" if self.grasp_state is None else "lift", f"unreachable: {e}", "WARN")
        _safe_home(self.cell)

    def device_fault(self, e: DriverError) -> None:
        """A camera timeout, gripper fault, lost link or protective stop: stop, do not try to recover by
        moving; the run ends here and a person looks at the cell."""
        self.fault = True
        self.row.outcome = "aborted"
        self.row.failure_reason = f"{type(e).__name__} in {self.stage.current or 'setup'}: {e}"
        best_effort(self.cell.arm.stop, "stopping the arm after a device fault")
        self.rec.event(self.stage.current or "trial", f"device fault, motion stopped: {e}", "ERROR")

    def interrupted(self, e: BaseException) -> BaseException:
        """Ctrl-C, SIGTERM or a bug: stop the arm, record the trial as aborted, and give back the error the
        caller re-raises once the row is written."""
        best_effort(self.cell.arm.stop, "stopping the arm after an interrupt")
        # after a stop request anything may fail (a library interrupted mid-call raises its own error): it is
        # the interrupt all the same
        interrupted = isinstance(e, (KeyboardInterrupt, SystemExit)) or STOP_REQUESTED.is_set()
        if interrupted and not isinstance(e, (KeyboardInterrupt, SystemExit)):
            e = KeyboardInterrupt()
        self.row.outcome = "aborted"
        self.row.failure_reason = "interrupted" if interrupted else f"internal error: {type(e).__name__}: {e}"
        log.error("trial %s aborted: %s", self.row.trial_id, self.row.failure_reason)
        return e

    def finish(self, protocol_dir: Path, error: BaseException | None = None) -> TrialResult:
        """Close the recording, complete the row, and hand both back."""
        row = self.row
        row.stage_timings = self.stage.timings
        if error is None:
            reason = f" ({row.failure_reason})" if row.failure_reason else ""
            log.info("trial %s: %s%s", row.trial_id, row.outcome, reason)
        self.rec.outcome(row.outcome, row.failure_reason)
        _close_recording(self.rec, row, protocol_dir)
        kept = self.recording_path if _kept(row) else None
        return TrialResult(row, kept, self.grasps, error=error, fault=self.fault)


def _kept(row: TrialRow) -> bool:
    """Whether the trial's recording was written (its row names a file, not `missing: ...`)."""
    return bool(row.recording) and not row.recording.startswith("missing")


def _close_recording(rec: TrialObserver, row: TrialRow, protocol_dir: Path) -> None:
    """Close the recording and name it in the row; a recording that could not be written is marked missing
    with the reason (the trial's outcome is worth more than its recording)."""
    path = rec.close()
    if path is None:
        if rec.failure:
            row.recording = f"missing: {rec.failure}"
            log.error("trial %s: its recording could not be written (%s)", row.trial_id, rec.failure)
        return
    try:
        row.recording = str(path.relative_to(protocol_dir))
    except ValueError:
        row.recording = str(path)


def _safe_home(cell: Cell) -> None:
    """After a failed motion: open and go home if the arm can, else stop."""
    try:
        cell.gripper.open()
        cell.arm.home()
    except Exception:
        cell.arm.stop()
