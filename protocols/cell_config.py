"""The cell config (`cell.toml`) as typed sections, and building a Cell from it (`build_cell`). No file
means the built-in simulated cell.

Each section is a dataclass of `targo.core.options` fields, kept typed to the part that reads it: [cell],
[sim], [workspace], [container], [perception], [operator] and [motion] here, [safety] the motion limits'
(`targo.drivers.safety.SafetySection`), [calibration] the pose generator's, and [camera] / [arm] /
[gripper] each its driver's `Options` (`targo.drivers.registry.driver_section`). docs/cells.md lists every
key with its default, written from these classes (`python -m targo.doc_tables`).
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

import numpy as np

from targo.calibration.calibrate import CalibrationSection
from targo.calibration.files import load_cell_calibration
from targo.core.errors import ConfigError
from targo.core.geometry import look_at, pose
from targo.core.gripper import GripperGeometry
from targo.core.options import check_vector3, key_name, option, parse_options
from targo.core.storage import check_regular_file, usable_path
from targo.core.teardown import disconnect_all
from targo.core.workspace import Container, Workspace
from targo.drivers.base import declared_geometry
from targo.drivers.cell import CameraView, Cell
from targo.drivers.context import DriverContext
from targo.drivers.registry import DriverSection, driver_section, make_driver
from targo.drivers.safety import SafetySection, limits_for
from targo.drivers.sim.camera import DepthNoise
from targo.drivers.sim.devices import MirroredGripper, SimArmOptions, SimGripper, SimGripperOptions
from targo.drivers.sim.robots import sim_robot
from targo.drivers.sim.world import SimConfig

BUILT_IN = "built-in simulated cell"
DRIVER_KINDS = ("camera", "arm", "gripper")


# One typed dataclass per section (targo.core.options), kept typed all the way to what reads it: an unknown
# key, a wrong type, a non-finite number or one out of range is one line naming the key. [safety] is the
# motion limits' own (targo.drivers.safety), [calibration] the pose generator's (targo.calibration), the
# driver sections their drivers' Options.
@dataclass(frozen=True, kw_only=True)
class CellSection:
    """[cell]"""

    name: str = option("sim-cell", "used in the trials CSV and calibration files (a real cell names itself)")
    calibration: str | None = option(None, "the calibration file a real cell moves with (relative to the cell.toml)")
    max_calibration_age_days: float = option(30.0, "older: run-trial warns", min=0.001, max=36500.0)

    def __post_init__(self) -> None:
        # it names files (logs/calibration/<name>.json): a plain file name, nothing that walks elsewhere
        if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}", self.name):
            raise ValueError(
                f"name must be 1-64 letters, digits, '.', '_' or '-' starting with a letter or "
                f"digit (it names files), got {key_name(self.name)}"
            )


@dataclass(frozen=True, kw_only=True)
class SimSection:
    """[sim]: only for simulated drivers."""

    depth_noise: float = option(0.002, "Gaussian depth noise sigma, m", min=0.0, max=0.05)
    depth_noise_per_m2: float = option(
        0.0, "more sigma per squared metre of depth, m (a stereo camera's grows as z^2)", min=0.0, max=0.05
    )
    flying_pixels: float = option(0.0, "fraction of depth-edge pixels read between the two surfaces", min=0.0, max=1.0)
    depth_holes: float = option(0.0, "fraction of depth-edge pixels with no reading", min=0.0, max=1.0)
    objects: str | None = option(None, "a folder of URDFs to use instead of the 18 test objects")
    camera_position: list[float] | None = option(
        None, "the side camera's position, base frame, m (default: TARGO's side view, scaled with the workspace)"
    )
    camera_look_at: list[float] | None = option(
        None, "the point it looks at, base frame, m (default: the workspace's centre on the table)"
    )

    def __post_init__(self) -> None:
        check_vector3("camera_position", self.camera_position)
        check_vector3("camera_look_at", self.camera_look_at)
        if self.flying_pixels + self.depth_holes > 1.0:
            raise ValueError("flying_pixels + depth_holes must be at most 1")
        if self.camera_look_at is not None and self.camera_position is None:
            raise ValueError("camera_look_at needs camera_position")
        if self.camera_position is not None and self.camera_position == self.camera_look_at:
            raise ValueError("camera_position and camera_look_at must differ")

    @property
    def noise(self) -> DepthNoise:
        return DepthNoise(self.depth_noise, self.depth_noise_per_m2, self.flying_pixels, self.depth_holes)


@dataclass(frozen=True, kw_only=True)
class WorkspaceSection:
    """[workspace]: the cell's task frame (unset keys: the sim's layout; in the sim the table top is at base
    z = 0, so table_z is -origin[2])."""

    origin: list[float] | None = option(None, "the task frame's corner in the arm's base frame, m")
    size: float | None = option(None, "the cube's side, m (default 0.30; the grid stays 40^3)", min=0.05, max=2.0)
    table_z: float | None = option(None, "the table top, task frame, m", min=-1.0, max=2.0)

    def __post_init__(self) -> None:
        check_vector3("origin", self.origin)


@dataclass(frozen=True, kw_only=True)
class ContainerSection:
    """[container]: where a grasped target is placed (unset keys: the sim's layout)."""

    center: list[float] | None = option(None, "floor centre, base frame, m")
    half_extents: list[float] | None = option(None, "inner half-extents, m")

    def __post_init__(self) -> None:
        check_vector3("center", self.center)
        check_vector3("half_extents", self.half_extents)
        if self.half_extents is not None and any(h <= 0 for h in self.half_extents):
            raise ValueError("half_extents must be positive")


@dataclass(frozen=True, kw_only=True)
class OperatorSection:
    """[operator]: how the person at the cell answers (run-trial --operator, --port, --bind override it)."""

    type: Literal["terminal", "web"] = option("terminal", "terminal, or web: a console in a browser")
    port: int = option(8765, "the web console's port (0: any free one)", min=0, max=65535)
    bind: str = option("127.0.0.1", "the web console's interface (another exposes it to that network)")


@dataclass(frozen=True, kw_only=True)
class PerceptionSection:
    """[perception]: target selection (any cell)."""

    segmenter: str = option("region-grow", "region-grow or sam")
    sam_checkpoint: str | None = option(None, "a local SAM checkpoint (relative to the cell.toml)")
    sam_model: str = option("vit_b", "vit_b, vit_l, vit_h")
    sam_device: str = option("cpu", "cpu, cuda, auto")
    sam_config: str | None = option(None, "SAM 2 only: its config")
    frames: int = option(
        1, "depth frames of the static camera fused per capture (noise falls as 1/sqrt(N))", min=1, max=32
    )
    drop_isolated: bool = option(True, "drop isolated points (flying pixels) from the scene cloud")

    def overridden(
        self, segmenter: str | None, checkpoint: str | None, model: str | None, device: str | None
    ) -> PerceptionSection:
        """This section with the command line's --segmenter and --sam-* values over it, where given."""
        return replace(
            self,
            segmenter=segmenter or self.segmenter,
            sam_checkpoint=checkpoint or self.sam_checkpoint,
            sam_model=model or self.sam_model,
            sam_device=device or self.sam_device,
        )

    def segmenter_options(self) -> dict:
        """The segmenter's keyword options (SAM's; none for region growing)."""
        if self.segmenter != "sam":
            return {}
        opts = {"checkpoint": self.sam_checkpoint, "model": self.sam_model, "device": self.sam_device}
        return opts | ({"config": self.sam_config} if self.sam_config else {})


@dataclass(frozen=True, kw_only=True)
class MotionSection:
    """[motion]: how a trial moves the arm and the gripper; every speed within [safety]'s caps."""

    grasp_force: float = option(
        20.0, "the gripper's grasp force, N (each driver keeps to its hand's range)", min=1.0, max=400.0
    )
    free_speed: float = option(0.25, "straight-line moves in free space, m/s (lifting: half)", min=0.001, max=3.0)
    approach_speed: float = option(0.05, "the straight-line approach to the grasp, m/s", min=0.001, max=3.0)
    joint_speed: float = option(0.8, "joint-space moves high above the table, rad/s", min=0.01, max=6.3)
    carry_speed: float = option(0.4, "carrying the target to the container, rad/s", min=0.01, max=6.3)
    lift_clearance: float = option(
        0.06, "the held target's bottom clears the container's rim by this much, m", min=0.0, max=0.5
    )
    drop_height: float = option(0.22, "the TCP over the container floor when releasing (at least), m", min=0.0, max=1.0)

    def check_against(self, safety: SafetySection) -> None:
        """A speed over [safety]'s cap would be capped silently at every move: refused here instead."""
        for name, cap, key in (
            ("free_speed", safety.max_speed, "max_speed"),
            ("approach_speed", safety.max_speed, "max_speed"),
            ("joint_speed", safety.max_joint_speed, "max_joint_speed"),
            ("carry_speed", safety.max_joint_speed, "max_joint_speed"),
        ):
            if getattr(self, name) > cap:
                raise ConfigError(f"[motion] {name} = {getattr(self, name):g} is over [safety] {key} = {cap:g}")


# the sections that are this module's (or a layer's below) dataclasses; the driver sections are their drivers'
SECTION_TYPES: dict[str, type] = {
    "cell": CellSection,
    "sim": SimSection,
    "workspace": WorkspaceSection,
    "container": ContainerSection,
    "calibration": CalibrationSection,
    "perception": PerceptionSection,
    "operator": OperatorSection,
    "safety": SafetySection,
    "motion": MotionSection,
}


SECTIONS = (*SECTION_TYPES, *DRIVER_KINDS)


@dataclass(frozen=True)
class CellConfig:
    """A cell.toml as its typed sections (paths in them resolved against the file's folder), from the file to
    each part that reads it; `source`: the file, or BUILT_IN for the built-in simulated cell."""

    cell: CellSection
    sim: SimSection
    workspace: WorkspaceSection
    container: ContainerSection
    calibration: CalibrationSection
    perception: PerceptionSection
    operator: OperatorSection
    safety: SafetySection
    motion: MotionSection
    camera: DriverSection
    arm: DriverSection
    gripper: DriverSection
    source: str = BUILT_IN

    @property
    def name(self) -> str:
        return self.cell.name

    @property
    def drivers(self) -> tuple[DriverSection, DriverSection, DriverSection]:
        """The driver sections in the order a cell builds its devices' checks: camera, arm, gripper."""
        return (self.camera, self.arm, self.gripper)

    @property
    def is_sim(self) -> bool:
        return any(d.type.startswith("sim") for d in self.drivers)

    def segmenter_options(
        self,
        segmenter: str | None = None,
        checkpoint: str | None = None,
        model: str | None = None,
        device: str | None = None,
    ) -> tuple[str, dict]:
        """The segmenter to use and its options: command-line values over [perception] (and its defaults)."""
        chosen = self.perception.overridden(segmenter, checkpoint, model, device)
        return chosen.segmenter, chosen.segmenter_options()


def load_config(path: str | Path | None) -> CellConfig:
    """Read and check a cell.toml; None gives the built-in sim cell."""
    if path is None:
        return config_from_table({}, None)
    p = Path(path)
    check_regular_file(p, "cell config")
    try:
        raw = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise ConfigError(f"cell config {str(p)!r} does not exist") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"cell config {str(p)!r} cannot be read: {e}") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"cell config {str(p)!r} is not valid TOML: {e}") from None
    return config_from_table(raw, p)


def _beside(p: Path | None, path: str | None, what: str) -> str | None:
    """A path of the config's, relative to the cell.toml's folder."""
    if path is None:
        return None
    path = str(usable_path(path, what))
    return path if Path(path).is_absolute() or p is None else str((p.parent / path).resolve())


def _sections(raw: dict, p: Path | None) -> dict:
    """Each section's typed value, paths resolved (`p`: the file, None for the built-in cell)."""
    where = "the built-in cell" if p is None else f"cell config {str(p)!r}"
    unknown = set(raw) - set(SECTIONS)
    if unknown:
        raise ConfigError(
            f"{where}: unknown section(s) {', '.join(map(key_name, sorted(unknown, key=str)))}; "
            f"known: {', '.join(SECTIONS)}"
        )
    for s in SECTIONS:
        if s in raw and not isinstance(raw[s], dict):
            raise ConfigError(f"{where}: {s} must be a table ([{s}])")
    out = {name: parse_options(cls, raw.get(name, {}), f"[{name}]") for name, cls in SECTION_TYPES.items()}
    out["cell"] = replace(out["cell"], calibration=_beside(p, out["cell"].calibration, "[cell] calibration"))
    out["sim"] = replace(out["sim"], objects=_beside(p, out["sim"].objects, "[sim] objects"))
    ckpt = _beside(p, out["perception"].sam_checkpoint, "[perception] sam_checkpoint")
    out["perception"] = replace(out["perception"], sam_checkpoint=ckpt)
    for kind in DRIVER_KINDS:
        out[kind] = driver_section(kind, raw.get(kind, {"type": "sim"}))
    return out


def config_from_table(raw: dict, p: Path | None) -> CellConfig:
    """Check a cell.toml's parsed table (`p`: its path, for messages and relative paths; None: the built-in
    cell) into its typed sections, and the checks across sections."""
    config = CellConfig(**_sections(raw, p), source=BUILT_IN if p is None else str(p))
    config.motion.check_against(config.safety)
    if config.is_sim:
        if config.cell.calibration:
            raise ConfigError(
                "[cell] calibration is for real cells; the simulated camera's pose is known "
                "(use run-trial --calibration to try a file)"
            )
        sim_geometry(config)  # a layout the sim cannot build is refused here, in one line
        sim_arm_and_hand(config)  # and an arm that cannot carry the hand
    else:
        if config.sim.camera_position is not None:
            raise ConfigError("[sim] camera_position and camera_look_at are for simulated cells")
        if "name" not in raw.get("cell", {}):
            raise ConfigError("[cell] name: required for a real cell (it names its calibration and trial rows)")
    return config


def real_geometry(config: CellConfig) -> tuple[Workspace, Container]:
    """A real cell's workspace and container from [workspace] and [container] (unset: the sim's layout)."""
    w, c, ws, box = config.workspace, config.container, Workspace(), Container()
    if w.origin is not None or w.size is not None or w.table_z is not None:
        ws = Workspace(
            pose(translation=w.origin if w.origin is not None else ws.T_base_task[:3, 3]),
            w.size if w.size is not None else ws.size,
            w.table_z if w.table_z is not None else ws.table_z,
        )
    return ws, _placed(c, box)


def _placed(c: ContainerSection, box: Container) -> Container:
    """The container [container] places, its unset keys from `box`."""
    return Container(
        tuple(c.center) if c.center is not None else box.center,
        tuple(c.half_extents) if c.half_extents is not None else box.half_extents,
    )


def sim_geometry(config: CellConfig, workspace_size: float | None = None):
    """The simulated cell's (workspace, container, T_base_cam or None for TARGO's side view) from [workspace],
    [container] and [sim] camera_*: the default is the 0.3 m sim cell; `workspace_size` (run-trial
    --workspace-size) overrides [workspace] size. An origin places the cube's corner; without one the cube
    keeps the sim cell's centre. The container goes beside the workspace unless [container] places it."""
    w = config.workspace
    size = workspace_size if workspace_size is not None else (w.size if w.size is not None else Workspace().size)
    if w.origin is not None:
        origin = np.asarray(w.origin, float)
        ws = Workspace(pose(translation=origin), size, float(-origin[2]))
    else:
        ws = Workspace().resized(size)
    if w.table_z is not None and abs(w.table_z - ws.table_z) > 1e-9:
        raise ConfigError(
            f"[workspace] table_z = {w.table_z}: in the sim the table top is at base z = 0, so the task "
            f"frame's table is at {ws.table_z:g} (-origin[2]); leave table_z out or set it so"
        )
    if w.origin is not None and not 0.0 < ws.table_z < size:
        raise ConfigError(
            f"[workspace] origin z = {-ws.table_z:g}: the sim's table (base z = 0) must lie inside the cube, "
            "so origin[2] must be between -size and 0"
        )
    box = _placed(config.container, Container.beside(ws))
    camera = None
    if config.sim.camera_position is not None:
        centre = (ws.T_base_task @ [size / 2, size / 2, ws.table_z, 1.0])[:3]
        look = config.sim.camera_look_at if config.sim.camera_look_at is not None else centre
        camera = look_at(config.sim.camera_position, look)
    return ws, box, camera


def sim_arm_and_hand(config: CellConfig) -> tuple[str, GripperGeometry | None]:
    """The simulated arm's model and its hand (None: the arm's own) from [arm] model and [gripper] model and
    geometry when those drivers are the sim's; a gripper that is not is mirrored by the arm's own hand, or by
    its declared geometry (build_cell) on a UR."""
    arm, grip = config.arm.options, config.gripper.options
    model = arm.model if isinstance(arm, SimArmOptions) else "panda"
    hand = None
    if isinstance(grip, SimGripperOptions) and (grip.model is not None or grip.geometry is not None):
        base = grip.model or ("panda" if model == "panda" else "robotiq-2f-85")
        hand = declared_geometry(base, grip.geometry)
    try:
        sim_robot(model, hand)
    except ValueError as e:
        raise ConfigError(f"[arm] / [gripper]: {e}") from None
    return model, hand


def driver_context(config: CellConfig, seed: int = 0, workspace_size: float | None = None) -> DriverContext:
    """What the drivers of one cell share: the config's folder (for relative paths) and the sim's settings."""
    sim = None
    if config.is_sim:
        ws, box, camera = sim_geometry(config, workspace_size)
        arm, hand = sim_arm_and_hand(config)
        sim = SimConfig(
            depth_noise=config.sim.noise,
            seed=seed,
            objects_dir=config.sim.objects,
            workspace=ws,
            container=box,
            camera_pose=camera,
            arm=arm,
            hand=hand,
        )
    return DriverContext(None if config.source == BUILT_IN else Path(config.source).parent, sim)


def _camera_pose(config: CellConfig, calibration: str | Path | None, world):
    """(T_base_cam or None, where it came from, the calibration or None, the configured file not made yet or
    None): the sim's true camera, else the calibration given or [cell] calibration."""
    T_base_cam = world.T_base_cam if world is not None else None
    path = calibration if calibration is not None else (None if world is not None else config.cell.calibration)
    configured = None
    if calibration is None and path is not None and not Path(path).exists():
        configured, path = str(path), None  # configured but not made yet: `targo calibrate` writes it
    calib = load_cell_calibration(path) if path is not None else None
    source = "sim ground truth" if world is not None else ""
    if calib is not None and calib.mode == "eye-to-hand":
        T_base_cam, source = calib.transform, calib.path
    return T_base_cam, source, calib, configured


def build_view(config: CellConfig, seed: int = 0, calibration: str | Path | None = None) -> Cell | CameraView:
    """What `targo select` checks a prompt with: a real cell's camera alone, connected, with its pose from the
    calibration (the arm and the gripper are neither built nor connected); a simulated cell whole (its camera
    is the sim's, which needs the world)."""
    if config.is_sim:
        return build_cell(config, seed=seed, calibration=calibration)
    camera = make_driver(config.camera, driver_context(config, seed))
    ws, _ = real_geometry(config)
    T_base_cam, _, _, _ = _camera_pose(config, calibration, None)
    camera.connect()
    return CameraView(config.name, camera, T_base_cam, ws)


def build_cell(
    config: CellConfig,
    seed: int = 0,
    calibration: str | Path | None = None,
    dry_run: bool = False,
    workspace_size: float | None = None,
) -> Cell:
    """Build the drivers the config names (built-in or plugins), connect them, and assemble the Cell, whose
    arm is behind the motion limits ([safety]); with `dry_run` the arm and gripper are sent nothing.

    A real cell's camera pose comes from its calibration file (`calibration`, else [cell] calibration); without
    one the Cell has T_base_cam None and may be used only to calibrate. Nothing moves here.
    """

    if workspace_size is not None and not config.is_sim:
        raise ConfigError("--workspace-size resizes the simulated cell; a real cell's is [workspace] size")
    context = driver_context(config, seed, workspace_size)
    # the gripper first: a real one mirrored in the sim gives a UR there its declared hand
    gripper = make_driver(config.gripper, context)
    if context.sim_config is not None and context.world is None and context.sim_config.arm != "panda":
        context.sim_config = replace(context.sim_config, hand=gripper.geometry)
    camera = make_driver(config.camera, context)
    arm = make_driver(config.arm, context)
    arm.set_tool(pose(translation=(0.0, 0.0, gripper.geometry.tcp_offset)))
    world = context.world
    if world is not None:
        if not isinstance(gripper, SimGripper):  # only the sim's fingers hold a simulated object
            gripper = MirroredGripper(gripper, context)
        ws, box = world.workspace, world.container
    else:
        ws, box = real_geometry(config)
    T_base_cam, source, calib, configured = _camera_pose(config, calibration, world)
    devices = (camera, arm, gripper)
    try:
        for d in devices:
            d.connect()  # connecting moves nothing; the gripper is activated by the first command that moves
        limits = limits_for(ws, box, arm.tcp_pose(), config.safety)
        return Cell(
            config.name,
            camera,
            arm,
            gripper,
            T_base_cam,
            ws,
            box,
            limits,
            dry_run=dry_run,
            sim=world,
            calibration_source=source,
            calibration=calib,
            calibration_path=calib.path if calib is not None else configured,
        )
    except BaseException:
        disconnect_all(devices)
        raise
