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

from targo.core.errors import ConfigError, DriverError, NoGraspError, NotReadyError, TargoError, UnreachableError
from targo.core.geometry import pose, rotation_angle
from targo.core.interrupts import STOP_REQUESTED, check_stop
from targo.core.levels import level_range
from targo.drivers.cell import Cell
from targo.drivers.sim.truth import SimTruth
from targo.models.occlusion import estimate_occlusion
from targo.models.perception import fuse_frames, object_pixels, observe, task_points
from targo.models.planning import Planner
from targo.models.segmentation import Prompt, operator_click
from targo.protocols.recording import TrialObserver, TrialRecording
from targo.protocols.scenes import SceneSetupError, draw_scene

log = logging.getLogger(__name__)


@dataclass
class TrialOptions:
    level: str | None = None
    planner: str = "antipodal"
    segmenter: str = "region-grow"
    record: bool = True
    grasp_force: float = 20.0
    free_speed: float = 0.3  # m/s, straight-line moves
    joint_speed: float = 0.8  # rad/s, joint-space moves high above the table
    carry_speed: float = 0.4  # rad/s, carrying the target to the container
    approach_speed: float = 0.05
    rearrangements: int = 5  # real cell: how often the operator may rearrange a scene outside the level
    lift_clearance: float = 0.06  # the held target's bottom clears the container's rim by this much
    drop_height: float = 0.22  # TCP over the container floor when releasing (at least)
    dry_run: bool = False  # plan and record every motion, send none (the cell's arm and gripper are dry-run ones)
    min_free_mb: float = 16.0  # free space a trial needs in the protocol folder before it moves (1 MB unrecorded)
    frames: int = 1  # depth frames of the static camera fused per capture (perception.fuse_frames)
    drop_isolated: bool = True  # the scene cloud drops isolated points (a depth camera's flying pixels)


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


class Operator:
    """The person at the cell (or the simulator standing in for them)."""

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

    def after_close(self, cell: Cell, grasp_state) -> None:
        """Called once the gripper has closed (the sim notes what the fingers touch)."""

    def mask_iou(self, frame, mask) -> float | None:
        return None

    def truth(self, cell: Cell) -> list:
        """Ground-truth object boxes for the recording, where the operator knows them (the sim does)."""
        return []


class SimOperator(Operator):
    """Sets packed scenes at the asked level, clicks the visible target, and judges by the container: what it
    knows, it asks the simulator's ground truth (`SimTruth`, the frame's `truth`)."""

    def __init__(self, objects: dict):
        self.objects = objects
        self.target_uid: int | None = None
        self.touched: set[int] = set()

    @staticmethod
    def check_cell(cell: Cell) -> None:
        """The simulated operator clicks the target and judges from the sim's ground truth: a sim cell whose
        camera is another driver (a replay of recorded frames) has none to give it."""
        if not cell.camera.ground_truth:
            raise ConfigError(
                f"a simulated cell's operator clicks the target from the sim camera's ground truth, and this "
                f'cell\'s camera ({cell.camera.name}) has none: use [camera] type = "sim", or real arm and '
                "gripper drivers for a real cell"
            )

    def set_up_scene(self, cell, level, rng):
        self.check_cell(cell)
        setup = draw_scene(cell.sim, self.objects, rng, level or (0.0, 0.9))
        self.target_uid = setup.target_uid
        self.touched = set()
        return SceneInfo(setup.object_names, setup.target_name, setup.occlusion_level, "sim-exact")

    def prompt(self, cell, frame):
        return Prompt(point=operator_click(frame.truth.visible(self.target_uid)))

    def after_close(self, cell, grasp_state):
        self.touched = SimTruth(cell.sim).finger_contacts()

    def judge(self, cell, grasp_state):
        truth = SimTruth(cell.sim)
        truth.settle(max_time=1.5)
        inside = truth.inside(cell.container)
        if self.target_uid in inside:
            return Judgement(True)
        if inside:
            return Judgement(False, "wrong object")
        if grasp_state is not None and grasp_state.object_detected:
            if self.target_uid not in self.touched:
                return Judgement(False, "grasped another object")
            return Judgement(False, "dropped")
        return Judgement(False, "empty grasp")

    def truth(self, cell):
        return SimTruth(cell.sim).boxes()

    def mask_iou(self, frame, mask):
        truth = frame.truth.visible(self.target_uid)
        union = (truth | mask).sum()
        return float((truth & mask).sum() / union) if union else None


@dataclass
class TrialResult:
    row: dict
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
        check_stop()


def _grasp_row(T_task_grasp: np.ndarray) -> list[float]:
    q = Rotation.from_matrix(T_task_grasp[:3, :3]).as_quat()
    return [round(float(v), 5) for v in (*T_task_grasp[:3, 3], *q)]


def choose_executable(cell: Cell, grasps, opts: TrialOptions):
    """The best grasp (or its pi-flipped twin) whose every waypoint the arm can reach: (grasp, waypoints).

    Of the two twins, the one needing less wrist rotation from the current (home) TCP goes first: it keeps
    the wrist joint away from its limits along the approach.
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
            T_lift[2, 3] = max(T_grasp[2, 3] + 0.10, rim + opts.lift_clearance + hang)
            T_above = T_pre.copy()
            T_above[2, 3] = max(T_pre[2, 3], T_lift[2, 3])
            waypoints = {
                "above": T_above,
                "pre": T_pre,
                "grasp": T_grasp,
                "lift": T_lift,
                "drop": drop_pose(cell, opts, T_lift[2, 3]),
            }
            if all(cell.arm.reachable(T) for T in waypoints.values()):
                return cand, waypoints
    return None, None


def drop_pose(cell: Cell, opts: TrialOptions, lift_z: float = 0.0) -> np.ndarray:
    """Straight down over the container, no lower than the lift so the carried target clears the rim."""
    c = np.asarray(cell.container.center, float)
    return pose(Rotation.from_euler("x", np.pi), [c[0], c[1], max(c[2] + opts.drop_height, lift_z)])


def run_trial(
    cell: Cell,
    operator: Operator,
    planner: Planner,
    segmenter,
    opts: TrialOptions,
    *,
    trial_id: str,
    seed: int,
    recording_path: Path | None,
    protocol_dir: Path,
) -> TrialResult:
    """Run one trial on a connected cell and return its complete tracker row (not yet written)."""

    if cell.T_base_cam is None:  # the callers check first (ready_to_move); a trial cannot see without it
        raise NotReadyError(f"cell {cell.name!r} has no camera pose: calibrate it (eye-to-hand) first")
    rng = np.random.default_rng(seed)
    if cell.sim is not None:
        cell.sim.reset(seed=[seed, 1])  # a sim trial depends on its seed alone (own stream for noise)
    started = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    recorded = bool(opts.record and recording_path)
    rec: TrialObserver = TrialObserver()
    if recorded and recording_path is not None:
        try:
            rec = TrialRecording(recording_path, trial_id)
        except OSError as e:  # its folder cannot be made (a full disk): the trial runs, its row says so
            rec.failure = f"{type(e).__name__}: {e.strerror or e}"
    stage = _Stages(rec)
    row: dict[str, Any] = {
        "trial_id": trial_id,
        "started_at": started,
        "cell": cell.name,
        "planner": opts.planner,
        "level": opts.level or "",
        "occlusion_level": "",
        "n_objects": "",
        "objects": [],
        "target": "",
        "outcome": "aborted",
        "failure_reason": "",
        "grasp_pose": "",
        "grasp_width": "",
        "stage_timings": {},
        "seed": seed,
        "recording": "",
        "occlusion_source": "",
        "mask_iou": "",
        "calibration": cell.calibration_source,
        "occlusion_estimate": "",
        "level_flag": "",
        "checkpoint": planner.provenance() or "",
    }
    grasps: list = []
    plan = None
    grasp_state = None
    fault = False
    try:
        rec.planner(opts.planner, planner.provenance())
        rec.cell(cell.workspace.T_base_task, cell.workspace.size, cell.container)
        rec.camera(
            cell.T_base_cam, cell.camera.intrinsics.K, cell.camera.intrinsics.width, cell.camera.intrinsics.height
        )
        with stage("setup"):
            cell.gripper.activate()
            cell.arm.home(opts.joint_speed)
            cell.gripper.open()
            scene = operator.set_up_scene(cell, level_range(opts.level) if opts.level else None, rng)
        row.update(
            objects=scene.objects,
            n_objects=len(scene.objects),
            target=scene.target,
            occlusion_level=scene.occlusion_level if scene.occlusion_level is not None else "",
            occlusion_source=scene.occlusion_source,
        )
        rec.event(
            "setup",
            f"{len(scene.objects)} objects, target {scene.target}, OL {scene.occlusion_level:.3f}"
            if scene.occlusion_level is not None
            else f"target {scene.target}",
        )
        rec.objects(operator.truth(cell), scene.target)
        rec.summary(
            level=opts.level or "any",
            target=scene.target,
            true_OL=f"{scene.occlusion_level:.3f}" if scene.occlusion_level is not None else "unknown (real cell)",
        )
        level = level_range(opts.level) if opts.level else None
        for _ in range(opts.rearrangements + 1):
            with stage("capture"):
                frame = fuse_frames([cell.camera.capture() for _ in range(max(1, opts.frames))])
            rec.set_stage("capture")
            rec.frame(frame.rgb, frame.depth)
            with stage("prompt"):
                prompt = operator.prompt(cell, frame)
            rec.set_stage("prompt")
            rec.prompt(point=prompt.point, box=prompt.box)
            T_task_cam = cell.T_task_cam
            with stage("segment"):
                allowed = object_pixels(task_points(frame.depth, frame.intrinsics, T_task_cam), cell.workspace)
                masked = segmenter.segment(frame, prompt, allowed)
            iou = operator.mask_iou(frame, masked.mask)
            row["mask_iou"] = round(iou, 4) if iou is not None else ""
            rec.set_stage("segment")
            rec.mask(masked.mask, scene.target)
            with stage("occlusion"):
                estimate = estimate_occlusion(frame.depth, frame.intrinsics, T_task_cam, masked.mask, cell.workspace)
            row["occlusion_estimate"] = round(estimate.level, 4)
            rec.summary(estimated_OL=f"{estimate.level:.3f}")
            if scene.occlusion_level is None:  # a real cell: the estimate is the trial's OL
                row.update(occlusion_level=row["occlusion_estimate"], occlusion_source="estimate")
            rec.event(
                "occlusion",
                f"estimated OL {estimate.level:.3f} ({estimate.visible} visible px, {estimate.hidden} hidden)",
            )
            answer = operator.level_check(cell, estimate.level, level)
            if answer == "accept":
                row["level_flag"] = "accepted-mismatch"
            if answer != "rearrange":
                break
            rec.event("occlusion", "outside the level: the operator rearranges the scene", "WARN")
        else:
            raise SceneSetupError(
                f"the scene was not at the {opts.level} level after {opts.rearrangements} rearrangements"
            )
        with stage("perceive"):
            obs = observe(frame, T_task_cam, cell.workspace, masked.mask, isolated=opts.drop_isolated)
        rec.set_stage("perceive")
        rec.clouds(obs.scene_cloud, obs.target_cloud)
        with stage("plan"):
            plan = planner.plan(obs)
            grasps = plan.grasps
            if plan.T_task_grid is not None and plan.grid_size:
                rec.set_stage("plan")
                rec.planning_grid(plan.T_task_grid, plan.grid_size)
            if not grasps:
                raise NoGraspError("no grasp")
            chosen, wp = choose_executable(cell, grasps, opts)
        rec.set_stage("plan")
        rec.summary(
            grasps=len(grasps),
            chosen=f"score {chosen.score:.2f}, width {100 * chosen.width:.1f} cm" if chosen else "none reachable",
        )
        if plan.completed is not None:
            rec.completed_target(plan.completed)
        rec.grasps(grasps, chosen)
        rec.event("plan", f"{len(grasps)} grasps" + (f", best {chosen.score:.2f}" if chosen else ""))
        if chosen is None:
            raise UnreachableError("unreachable")
        row.update(grasp_pose=_grasp_row(chosen.T_task_grasp), grasp_width=round(chosen.width, 4))
        arm, gripper = cell.arm, cell.gripper

        def move(name, T, speed, joint=False, joint_if_no_line=False):
            arm.trace = []
            with stage(name):
                if joint:
                    arm.move_joint_to(T, speed)
                else:
                    try:
                        arm.move_linear(T, speed)
                    except UnreachableError:  # raised before any motion: no straight line within the limits
                        if not joint_if_no_line:
                            raise
                        arm.move_joint_to(T, opts.joint_speed / 2)
            rec.set_stage(name)
            rec.tcp(arm.trace or [T[:3, 3]])
            rec.gripper(arm.tcp_pose(), gripper.width())

        with stage("pre_grasp"):  # a fault here belongs to the pre-grasp, not to the plan
            gripper.open()
        move("pre_grasp", wp["above"], opts.joint_speed, joint=True)
        move("pre_grasp", wp["pre"], opts.free_speed, joint_if_no_line=True)  # down from above: free space
        move("approach", wp["grasp"], opts.approach_speed)
        with stage("close"):
            grasp_state = gripper.grasp(opts.grasp_force)
            if not opts.dry_run:
                operator.after_close(cell, grasp_state)
        rec.event("close", f"width {grasp_state.width:.4f} m, object detected: {grasp_state.object_detected}")
        move("lift", wp["lift"], opts.free_speed / 2)
        move("place", wp["drop"], opts.carry_speed, joint=True)
        with stage("release"):
            gripper.open()
        arm.trace = []
        with stage("home"):
            arm.home(opts.joint_speed)
        rec.set_stage("home")
        rec.tcp(arm.trace)
        if opts.dry_run:  # nothing moved: there is nothing to judge
            row.update(outcome="dry-run", failure_reason="")
            rec.event(
                "judge", f"dry run: {len(getattr(arm, 'commands', []))} arm commands checked and recorded, none sent"
            )
        else:
            with stage("judge"):
                verdict = operator.judge(cell, grasp_state)
            rec.set_stage("judge")
            rec.objects(operator.truth(cell), scene.target)
            row.update(outcome="success" if verdict.success else "failure", failure_reason=verdict.reason)
    except NoGraspError:
        row.update(outcome="failure", failure_reason="no grasp")
        if plan is not None and plan.completed is not None:
            rec.completed_target(plan.completed)
        if plan is not None and plan.rejections:
            rec.event(
                "plan",
                "no grasp; candidates rejected: "
                + ", ".join(f"{why} {n}" for why, n in sorted(plan.rejections.items(), key=lambda kv: -kv[1])),
                "WARN",
            )
    except UnreachableError as e:
        row.update(outcome="failure", failure_reason="unreachable")  # one reason to count; the pose is recorded
        rec.event("plan" if grasp_state is None else "lift", f"unreachable: {e}", "WARN")
        _safe_home(cell)
    except DriverError as e:
        # a device fault (camera timeout, gripper fault, lost link, protective stop): stop, do not try to
        # recover by moving; the run ends here and a person looks at the cell
        fault = True
        row.update(outcome="aborted", failure_reason=f"{type(e).__name__} in {stage.current or 'setup'}: {e}")
        try:
            cell.arm.stop()
        except Exception:
            pass
        rec.event(stage.current or "trial", f"device fault, motion stopped: {e}", "ERROR")
    except TargoError as e:
        row.update(outcome="aborted", failure_reason=f"{type(e).__name__}: {e}")
        _safe_home(cell)
    except BaseException as e:
        # Ctrl-C, SIGTERM or a bug: stop the arm, record the trial as aborted, and hand the error back so the
        # caller writes the row and then re-raises it
        try:
            cell.arm.stop()
        except Exception:
            pass
        # after a stop request anything may fail (a library interrupted mid-call raises its own error): it is
        # the interrupt all the same
        interrupted = isinstance(e, (KeyboardInterrupt, SystemExit)) or STOP_REQUESTED.is_set()
        if interrupted and not isinstance(e, (KeyboardInterrupt, SystemExit)):
            e = KeyboardInterrupt()
        row.update(
            outcome="aborted",
            failure_reason="interrupted" if interrupted else f"internal error: {type(e).__name__}: {e}",
        )
        row["stage_timings"] = stage.timings
        log.error("trial %s aborted: %s", row["trial_id"], row["failure_reason"])
        rec.outcome(row["outcome"], row["failure_reason"])
        _finish(rec, row, protocol_dir)
        return TrialResult(row, recording_path if _kept(row) else None, grasps, error=e)
    row["stage_timings"] = stage.timings
    log.info(
        "trial %s: %s%s",
        row["trial_id"],
        row["outcome"],
        f" ({row['failure_reason']})" if row["failure_reason"] else "",
    )
    rec.outcome(row["outcome"], row["failure_reason"])
    _finish(rec, row, protocol_dir)
    return TrialResult(row, recording_path if _kept(row) else None, grasps, fault=fault)


def _kept(row: dict) -> bool:
    """Whether the trial's recording was written (its row names a file, not `missing: ...`)."""
    return bool(row["recording"]) and not row["recording"].startswith("missing")


def _finish(rec: TrialObserver, row: dict, protocol_dir: Path) -> None:
    """Close the recording and name it in the row; a recording that could not be written is marked missing
    with the reason (the trial's outcome is worth more than its recording)."""
    path = rec.close()
    if path is None:
        if rec.failure:
            row["recording"] = f"missing: {rec.failure}"
            log.error("trial %s: its recording could not be written (%s)", row["trial_id"], rec.failure)
        return
    try:
        row["recording"] = str(path.relative_to(protocol_dir))
    except ValueError:
        row["recording"] = str(path)


def _safe_home(cell: Cell) -> None:
    """After a failed motion: open and go home if the arm can, else stop."""
    try:
        cell.gripper.open()
        cell.arm.home()
    except Exception:
        cell.arm.stop()
