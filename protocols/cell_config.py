"""The cell config (`cell.toml`) and building a Cell from it (`build_cell`). No file means the built-in
simulated cell.

[cell]
name = "sim-cell"            # used in the trials CSV and calibration files
calibration = "logs/calibration/lab.json"   # a real cell moves only with one (`targo calibrate`)
max_calibration_age_days = 30                # older: run-trial warns (default 30)
[workspace]                  # the task frame (the sim's too: unset keys keep the 0.3 m sim cell)
origin = [0.30, -0.15, -0.05]  # the task frame's corner in the arm's base frame, metres
size = 0.30                  # the cube's side (the paper's real cell: 0.7); learned planners keep their grid
table_z = 0.05               # the table top, task frame (in the sim: -origin[2])
[container]                  # default in the sim: beside the workspace
center = [0.45, 0.33, 0.0]   # floor centre, base frame
half_extents = [0.10, 0.10, 0.06]
[calibration]                # rough guesses the pose generator aims from, real cells only
camera_guess = [0.45, -0.75, 0.55]   # eye-to-hand: camera position, base frame (it looks at the workspace)
wrist_camera_offset = [0.0, -0.07, 0.05]  # eye-in-hand: camera position in the TCP frame, looking along z
board_position = [0.45, 0.0, 0.0]    # eye-in-hand: board centre on the table, base frame
board_square = 0.030                 # the board `targo calibrate` expects (--square, --marker override)
board_marker = 0.022
[sim]                        # only for simulated drivers
depth_noise = 0.002          # Gaussian sigma, metres
depth_noise_per_m2 = 0.0     # more sigma per squared metre of depth (a stereo camera's)
flying_pixels = 0.0          # fractions of the pixels at depth edges read between two surfaces...
depth_holes = 0.0            # ... or not at all
camera_position = [0.45, -0.75, 0.55]   # optional: the side camera (default: TARGO's view, scaled)
camera_look_at = [0.45, 0.0, 0.0]
objects = "my_urdfs/"        # optional: a folder of URDFs to use instead of the 18 test objects
[perception]                 # target selection (any cell)
segmenter = "region-grow"    # or "sam"
sam_checkpoint = "weights/sam_vit_b_01ec64.pth"
sam_model = "vit_b"          # vit_b, vit_l, vit_h
sam_device = "cpu"           # cpu, cuda, auto
sam_config = "configs/sam2.1/sam2.1_hiera_t.yaml"   # SAM 2 only (with a SAM 2 checkpoint)
frames = 1                   # depth frames of the static camera fused per capture
drop_isolated = true         # isolated points (flying pixels) out of the scene cloud
[operator]                   # how the person at the cell answers (run-trial --operator overrides)
type = "terminal"            # or "web": a console in a browser on http://127.0.0.1:PORT/?token=...
port = 8765                  # the console's port (0: any free one)
bind = "127.0.0.1"           # another interface exposes the console (token-protected) to that network
[camera]
type = "sim"                 # any registered driver; its other keys are the driver's options
[arm]
type = "sim"
[gripper]
type = "sim"
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Literal

import numpy as np

from targo.calibration.files import load_cell_calibration
from targo.core.cell import Container, Workspace
from targo.core.errors import ConfigError
from targo.core.geometry import look_at, pose
from targo.core.options import key_name, option, parse_options
from targo.core.storage import check_regular_file, usable_path
from targo.drivers.base import NoOptions, declared_geometry
from targo.drivers.cell import CameraView, Cell
from targo.drivers.context import DriverContext
from targo.drivers.registry import driver_class, make_driver
from targo.drivers.safety import LIMIT_KEYS, limits_for
from targo.drivers.sim.camera import DepthNoise
from targo.drivers.sim.devices import MirroredGripper, SimArm, SimArmOptions, SimGripper, SimGripperOptions
from targo.drivers.sim.robots import sim_robot
from targo.drivers.sim.world import SimConfig

DEFAULT = {
    "cell": {"name": "sim-cell"},
    "sim": {},
    "camera": {"type": "sim"},
    "arm": {"type": "sim"},
    "gripper": {"type": "sim"},
}
SECTIONS = (
    "cell",
    "sim",
    "workspace",
    "container",
    "calibration",
    "perception",
    "operator",
    "safety",
    "camera",
    "arm",
    "gripper",
)


# One typed dataclass per section (targo.core.options): an unknown key, a wrong type, a non-finite number or
# one out of range is one line naming the key. [safety] is the motion limits' own (targo.drivers.safety), the
# driver sections their drivers' Options.
def _vector3(name: str, v: list[float] | None) -> None:
    if v is not None and len(v) != 3:
        raise ValueError(f"{name} must be a list of 3 numbers, got {len(v)}")


@dataclass(frozen=True, kw_only=True)
class CellSection:
    """[cell]"""

    name: str = option("cell", "used in the trials CSV and calibration files")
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
        _vector3("camera_position", self.camera_position)
        _vector3("camera_look_at", self.camera_look_at)
        if self.flying_pixels + self.depth_holes > 1.0:
            raise ValueError("flying_pixels + depth_holes must be at most 1")
        if self.camera_look_at is not None and self.camera_position is None:
            raise ValueError("camera_look_at needs camera_position")
        if self.camera_position is not None and self.camera_position == self.camera_look_at:
            raise ValueError("camera_position and camera_look_at must differ")


@dataclass(frozen=True, kw_only=True)
class WorkspaceSection:
    """[workspace]: the cell's task frame (unset keys: the sim's layout; in the sim the table top is at base
    z = 0, so table_z is -origin[2])."""

    origin: list[float] | None = option(None, "the task frame's corner in the arm's base frame, m")
    size: float | None = option(None, "the cube's side, m (the grid stays 40^3)", min=0.05, max=2.0)
    table_z: float | None = option(None, "the table top, task frame, m", min=-1.0, max=2.0)

    def __post_init__(self) -> None:
        _vector3("origin", self.origin)


@dataclass(frozen=True, kw_only=True)
class ContainerSection:
    """[container]: where a grasped target is placed (unset keys: the sim's layout)."""

    center: list[float] | None = option(None, "floor centre, base frame, m")
    half_extents: list[float] | None = option(None, "inner half-extents, m")

    def __post_init__(self) -> None:
        _vector3("center", self.center)
        _vector3("half_extents", self.half_extents)
        if self.half_extents is not None and any(h <= 0 for h in self.half_extents):
            raise ValueError("half_extents must be positive")


@dataclass(frozen=True, kw_only=True)
class CalibrationSection:
    """[calibration]: rough guesses the pose generator aims from (real cells)."""

    camera_guess: list[float] | None = option(None, "eye-to-hand: camera position, base frame, m")
    wrist_camera_offset: list[float] | None = option(None, "eye-in-hand: camera position in the TCP frame, m")
    board_position: list[float] | None = option(None, "eye-in-hand: board centre on the table, base frame, m")
    board_square: float | None = option(
        None, "the cell's ChArUco board: square side, m (default 0.030)", min=0.005, max=0.2
    )
    board_marker: float | None = option(None, "its marker side, m (default 0.022)", min=0.004, max=0.2)

    def __post_init__(self) -> None:
        for name in ("camera_guess", "wrist_camera_offset", "board_position"):
            _vector3(name, getattr(self, name))


@dataclass(frozen=True, kw_only=True)
class OperatorSection:
    """[operator]: how the person at the cell answers (run-trial --operator, --port, --bind override it)."""

    type: Literal["terminal", "web"] = option("terminal", "terminal, or web: a console in a browser")
    port: int = option(8765, "the web console's port (0: any free one)", min=0, max=65535)
    bind: str = option("127.0.0.1", "the web console's interface (another exposes it to that network)")


@dataclass(frozen=True, kw_only=True)
class PerceptionSection:
    """[perception]: target selection (any cell)."""

    segmenter: str | None = option(None, "region-grow (default) or sam")
    sam_checkpoint: str | None = option(None, "a local SAM checkpoint (relative to the cell.toml)")
    sam_model: str | None = option(None, "vit_b (default), vit_l, vit_h")
    sam_device: str | None = option(None, "cpu (default), cuda, auto")
    sam_config: str | None = option(None, "SAM 2 only: its config")
    frames: int | None = option(
        None, "depth frames of the static camera fused per capture (default 1; noise falls as 1/sqrt(N))", min=1, max=32
    )
    drop_isolated: bool | None = option(None, "drop isolated points from the scene cloud (default true)")


def given(section) -> dict:
    """The keys a section's table set (None: not given), as a dict."""
    return {k: v for k, v in asdict(section).items() if v is not None}


@dataclass
class CellConfig:
    name: str = "sim-cell"
    depth_noise: DepthNoise = field(default_factory=DepthNoise)
    objects_dir: str | None = None
    drivers: dict = field(default_factory=lambda: {k: dict(DEFAULT[k]) for k in ("camera", "arm", "gripper")})
    source: str = "built-in simulated cell"
    calibration: str | None = None  # the file a real cell's camera pose comes from
    max_calibration_age_days: float = 30.0
    workspace: dict = field(default_factory=dict)  # origin, size, table_z (real cells)
    container: dict = field(default_factory=dict)  # center, half_extents (real cells)
    camera: dict = field(default_factory=dict)  # sim: [sim] camera_position, camera_look_at
    guesses: dict = field(default_factory=dict)  # [calibration]: camera_guess, wrist_camera_offset, board_position
    perception: dict = field(default_factory=dict)  # [perception]: segmenter and SAM settings
    safety: dict = field(default_factory=dict)  # [safety]: motion limits (targo.drivers.safety.LIMIT_KEYS)
    operator: OperatorSection = field(default_factory=OperatorSection)  # [operator], kept typed

    def segmenter_options(
        self,
        segmenter: str | None = None,
        checkpoint: str | None = None,
        model: str | None = None,
        device: str | None = None,
    ) -> tuple[str, dict]:
        """The segmenter to use and its options: command-line values over [perception] over defaults."""
        name = segmenter or self.perception.get("segmenter", "region-grow")
        if name != "sam":
            return name, {}
        opts = {
            "checkpoint": checkpoint or self.perception.get("sam_checkpoint"),
            "model": model or self.perception.get("sam_model", "vit_b"),
            "device": device or self.perception.get("sam_device", "cpu"),
        }
        if self.perception.get("sam_config"):
            opts["config"] = self.perception["sam_config"]
        return name, opts

    @property
    def frames(self) -> int:
        """Depth frames fused per capture ([perception] frames)."""
        return int(self.perception.get("frames", 1))

    @property
    def drop_isolated(self) -> bool:
        return bool(self.perception.get("drop_isolated", True))

    @property
    def is_sim(self) -> bool:
        return any(d["type"].startswith("sim") for d in self.drivers.values())


def load_config(path: str | Path | None) -> CellConfig:
    """Read and check a cell.toml; None gives the built-in sim cell."""
    if path is None:
        return CellConfig()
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


def config_from_table(raw: dict, p: Path) -> CellConfig:
    """Check a cell.toml's parsed table (`p`: its path, for messages and relative paths)."""
    unknown = set(raw) - set(SECTIONS)
    if unknown:
        raise ConfigError(
            f"cell config {str(p)!r}: unknown section(s) {', '.join(map(key_name, sorted(unknown)))}; "
            f"known: {', '.join(SECTIONS)}"
        )
    for s in SECTIONS:
        if s in raw and not isinstance(raw[s], dict):
            raise ConfigError(f"cell config {str(p)!r}: {s} must be a table ([{s}])")
    cell = parse_options(CellSection, raw.get("cell", {}), "[cell]")
    sim = parse_options(SimSection, raw.get("sim", {}), "[sim]")
    workspace = given(parse_options(WorkspaceSection, raw.get("workspace", {}), "[workspace]"))
    container = given(parse_options(ContainerSection, raw.get("container", {}), "[container]"))
    guesses = given(parse_options(CalibrationSection, raw.get("calibration", {}), "[calibration]"))
    perception = given(parse_options(PerceptionSection, raw.get("perception", {}), "[perception]"))
    operator = parse_options(OperatorSection, raw.get("operator", {}), "[operator]")

    def beside(path: str | None, what: str) -> str | None:  # a path relative to the cell.toml
        if path is None:
            return None
        path = str(usable_path(path, what))
        return path if Path(path).is_absolute() else str((p.parent / path).resolve())

    if perception.get("sam_checkpoint"):
        perception["sam_checkpoint"] = beside(perception["sam_checkpoint"], "[perception] sam_checkpoint")
    calibration = beside(cell.calibration, "[cell] calibration")
    objects = beside(sim.objects, "[sim] objects")
    drivers = {}
    for kind in ("camera", "arm", "gripper"):
        table = dict(raw.get(kind, DEFAULT[kind]))
        if "type" not in table:
            raise ConfigError(f"[{kind}] needs a 'type'")
        if not isinstance(table["type"], str):
            raise ConfigError(f"[{kind}] type: expected a string, got {table['type']!r}")
        drivers[kind] = table

    safety = dict(raw.get("safety", {}))
    unknown_keys = sorted(set(safety) - set(LIMIT_KEYS))
    if unknown_keys:
        raise ConfigError(
            f"[safety]: unknown option(s) {', '.join(map(key_name, unknown_keys))} (known: {', '.join(LIMIT_KEYS)})"
        )
    camera = {k: v for k, v in (("position", sim.camera_position), ("look_at", sim.camera_look_at)) if v}
    config = CellConfig(
        cell.name,
        DepthNoise(sim.depth_noise, sim.depth_noise_per_m2, sim.flying_pixels, sim.depth_holes),
        objects,
        drivers,
        str(p),
        calibration,
        cell.max_calibration_age_days,
        workspace,
        container,
        camera,
        guesses,
        perception,
        safety,
        operator,
    )
    if config.is_sim and calibration:
        raise ConfigError(
            "[cell] calibration is for real cells; the simulated camera's pose is known "
            "(use run-trial --calibration to try a file)"
        )
    if config.is_sim:
        sim_geometry(config)  # a layout the sim cannot build is refused here, in one line
        sim_arm_and_hand(config)  # and an arm that cannot carry the hand
    elif camera:
        raise ConfigError("[sim] camera_position and camera_look_at are for simulated cells")
    return config


def check_driver_tables(config: CellConfig) -> None:
    """Each driver table against its driver's typed Options, without building the driver (a plugin that
    declares none is checked when it is built)."""
    for kind in ("camera", "arm", "gripper"):
        table = config.drivers[kind]
        cls = driver_class(kind, table["type"])
        if getattr(cls, "Options", NoOptions) is not NoOptions:  # a plugin may not derive from the bases
            parse_options(cls.Options, {k: v for k, v in table.items() if k != "type"}, f"[{kind}]")


def real_geometry(config: CellConfig):
    """A real cell's workspace and container from [workspace] and [container] (defaults: the sim's layout)."""

    ws = Workspace()
    if config.workspace:
        ws = Workspace(
            pose(translation=config.workspace.get("origin", ws.T_base_task[:3, 3])),
            float(config.workspace.get("size", ws.size)),
            float(config.workspace.get("table_z", ws.table_z)),
        )
    box = Container()
    if config.container:
        box = Container(
            tuple(config.container.get("center", box.center)),
            tuple(config.container.get("half_extents", box.half_extents)),
        )
    return ws, box


def sim_geometry(config: CellConfig, workspace_size: float | None = None):
    """The simulated cell's (workspace, container, T_base_cam or None for TARGO's side view) from [workspace],
    [container] and [sim] camera_*: the default is the 0.3 m sim cell; `workspace_size` (run-trial
    --workspace-size) overrides [workspace] size. An origin places the cube's corner; without one the cube
    keeps the sim cell's centre. The container goes beside the workspace unless [container] places it."""
    w = config.workspace
    size = float(workspace_size if workspace_size is not None else w.get("size", Workspace().size))
    if "origin" in w:
        origin = np.asarray(w["origin"], float)
        ws = Workspace(pose(translation=origin), size, float(-origin[2]))
    else:
        ws = Workspace().resized(size)
    if "table_z" in w and abs(float(w["table_z"]) - ws.table_z) > 1e-9:
        raise ConfigError(
            f"[workspace] table_z = {w['table_z']}: in the sim the table top is at base z = 0, so the task "
            f"frame's table is at {ws.table_z:g} (-origin[2]); leave table_z out or set it so"
        )
    if "origin" in w and not 0.0 < ws.table_z < size:
        raise ConfigError(
            f"[workspace] origin z = {-ws.table_z:g}: the sim's table (base z = 0) must lie inside the cube, "
            "so origin[2] must be between -size and 0"
        )
    box = Container.beside(ws)
    if config.container:
        box = Container(
            tuple(config.container.get("center", box.center)),
            tuple(config.container.get("half_extents", box.half_extents)),
        )
    camera = None
    if config.camera:
        centre = ws.T_base_task @ [size / 2, size / 2, ws.table_z, 1.0]
        camera = look_at(config.camera["position"], config.camera.get("look_at", centre[:3]))
    return ws, box, camera


def sim_arm_and_hand(config: CellConfig):
    """The simulated arm's model and its hand (None: the arm's own) from [arm] model and [gripper] model and
    geometry when those drivers are the sim's; a gripper that is not is mirrored by the arm's own hand, or by
    its declared geometry (build_cell) on a UR."""
    arm, grip = config.drivers["arm"], config.drivers["gripper"]
    model = "panda"
    if driver_class("arm", arm["type"]) is SimArm:
        model = parse_options(SimArmOptions, {k: v for k, v in arm.items() if k != "type"}, "[arm]").model
    hand = None
    if driver_class("gripper", grip["type"]) is SimGripper:
        o = parse_options(SimGripperOptions, {k: v for k, v in grip.items() if k != "type"}, "[gripper]")
        if o.model is not None or o.geometry is not None:
            base = o.model or ("panda" if model == "panda" else "robotiq-2f-85")
            hand = declared_geometry(base, o.geometry)
    try:
        sim_robot(model, hand)
    except ValueError as e:
        raise ConfigError(f"[arm] / [gripper]: {e}") from None
    return model, hand


def driver_context(config: CellConfig, seed: int = 0, workspace_size: float | None = None) -> DriverContext:
    """What the drivers of one cell share: the config's folder (for relative paths) and the sim's settings."""
    from_file = config.source != CellConfig.source
    sim = None
    if config.is_sim:
        ws, box, camera = sim_geometry(config, workspace_size)
        arm, hand = sim_arm_and_hand(config)
        sim = SimConfig(
            depth_noise=config.depth_noise,
            seed=seed,
            objects_dir=config.objects_dir,
            workspace=ws,
            container=box,
            camera_pose=camera,
            arm=arm,
            hand=hand,
        )
    return DriverContext(Path(config.source).parent if from_file else None, sim)


def _camera_pose(config: CellConfig, calibration: str | Path | None, world):
    """(T_base_cam or None, where it came from, the calibration or None, the configured file not made yet or
    None): the sim's true camera, else the calibration given or [cell] calibration."""
    T_base_cam = world.T_base_cam if world is not None else None
    path = calibration if calibration is not None else (None if world is not None else config.calibration)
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
    camera = make_driver("camera", config.drivers["camera"], driver_context(config, seed))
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
    gripper = make_driver("gripper", config.drivers["gripper"], context)
    if context.sim_config is not None and context.world is None and context.sim_config.arm != "panda":
        context.sim_config = replace(context.sim_config, hand=gripper.geometry)
    camera = make_driver("camera", config.drivers["camera"], context)
    arm = make_driver("arm", config.drivers["arm"], context)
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
        for d in devices:
            try:
                d.disconnect()
            except Exception:
                pass
        raise
