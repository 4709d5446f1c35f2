"""Motion safety: no command outside the limits reaches a driver; dry runs send nothing; the sim cell's
default limits let its trials through."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from targo.core.errors import ConfigError, SafetyLimitError, UnreachableError
from targo.core.geometry import pose
from targo.core.options import parse_options
from targo.drivers.base import Arm
from targo.drivers.safety import MotionLimits, SafeArm, SafetySection, limits_for

LIMITS = MotionLimits(
    box_min=(0.1, -0.4, 0.0),
    box_max=(0.8, 0.4, 0.7),
    table_z=0.0,
    min_height=0.01,
    max_speed=0.25,
    max_joint_speed=1.0,
    max_step=0.5,
    max_tilt_deg=60.0,
)


def safety(table: dict) -> SafetySection:
    """[safety] as the cell config reads it."""
    return parse_options(SafetySection, table, "[safety]")


class RecordingArm(Arm):
    """A driver that records what reaches it; it reaches anything within 1 m of its base."""

    name = "recording arm"

    def __init__(self):
        super().__init__()
        self.received, self.trace = [], []
        self.T = pose(Rotation.from_euler("x", 180, degrees=True), (0.4, 0.0, 0.4))
        self.stopped = 0

    def tcp_pose(self):
        return self.T.copy()

    def joint_positions(self):
        return np.zeros(6)

    def reachable(self, T):
        return bool(np.linalg.norm(T[:3, 3]) < 1.0)

    def move_linear(self, T, speed=0.1):
        self.received.append(("linear", np.array(T), speed, self.T.copy()))
        self.T = np.array(T)

    def move_joint(self, q, speed=0.5):
        self.received.append(("joint", None, speed, self.T.copy()))

    def move_joint_to(self, T, speed=0.5):
        self.received.append(("joint_to", np.array(T), speed, self.T.copy()))
        self.T = np.array(T)

    def home(self, speed=0.5):
        self.received.append(("home", None, speed, self.T.copy()))

    def stop(self):
        self.stopped += 1


def test_no_command_outside_the_limits_reaches_the_driver():
    rng = np.random.default_rng(0)
    inner = RecordingArm()
    arm = SafeArm(inner, LIMITS)
    refused = unreachable = 0
    for k in range(5000):
        p = rng.uniform([-0.2, -0.7, -0.2], [1.1, 0.7, 1.0])
        if k % 3 == 0:  # a third near the current pose, so that straight moves pass too
            p = inner.T[:3, 3] + rng.normal(0, 0.15, 3)
        R = (
            Rotation.random(random_state=int(rng.integers(2**31)))
            if k % 2
            else Rotation.from_euler("x", 180, degrees=True) * Rotation.from_rotvec(rng.normal(0, 0.4, 3))
        )
        speed = float(rng.uniform(0, 3))
        try:
            (arm.move_linear if k % 4 else arm.move_joint_to)(pose(R, p), speed)
        except SafetyLimitError:
            refused += 1
        except UnreachableError:
            unreachable += 1
    assert len(inner.received) > 300 and refused > 2000 and unreachable > 0
    assert len(arm.commands) == len(inner.received)
    for kind, T, speed, before in inner.received:
        assert not LIMITS.violations(T), (kind, T)
        assert np.all(T[:3, 3] >= LIMITS.box_min) and np.all(T[:3, 3] <= LIMITS.box_max)
        assert T[2, 3] >= LIMITS.table_z + LIMITS.min_height
        assert np.degrees(np.arccos(-T[2, 2])) <= LIMITS.max_tilt_deg + 1e-6
        cap = LIMITS.max_speed if kind == "linear" else LIMITS.max_joint_speed
        assert 0 <= speed <= cap
        if kind == "linear":
            assert np.linalg.norm(T[:3, 3] - before[:3, 3]) <= LIMITS.max_step + 1e-9


@pytest.mark.filterwarnings("error::RuntimeWarning")
@pytest.mark.parametrize("where", [(0, 3), (3, 0), (0, 0)])
def test_a_huge_finite_entry_is_refused_with_a_message_and_no_overflow(where):
    """1e307 in the translation, the bottom row or the rotation block: a limit error naming it, not an
    overflow warning from formatting or testing it."""
    T = pose(Rotation.from_euler("x", 180, degrees=True), (0.4, 0.0, 0.3))
    T[where] = 1e307
    inner = RecordingArm()
    with pytest.raises(SafetyLimitError, match="1e[+]?307|rigid transform"):
        SafeArm(inner, LIMITS).move_linear(T)
    assert inner.received == []


def test_refusals_and_stop():
    inner = RecordingArm()
    arm = SafeArm(inner, LIMITS)
    down = Rotation.from_euler("x", 180, degrees=True)
    with pytest.raises(SafetyLimitError, match="below the minimum height"):
        arm.move_linear(pose(down, (0.4, 0.0, 0.005)))
    with pytest.raises(SafetyLimitError, match=r"outside the \[safety\] tool box"):
        arm.move_joint_to(pose(down, (0.9, 0.0, 0.3)))
    with pytest.raises(SafetyLimitError, match="tilted"):
        arm.move_linear(pose(Rotation.identity(), (0.4, 0.0, 0.3)))  # tool pointing up
    with pytest.raises(SafetyLimitError, match="longer than the limit"):
        arm.move_linear(pose(down, (0.75, 0.35, 0.05)))  # 0.61 m from (0.4, 0, 0.4)
    with pytest.raises(SafetyLimitError, match="finite"):
        arm.move_linear(np.full((4, 4), np.nan))
    with pytest.raises(SafetyLimitError, match="forward kinematics"):
        arm.move_joint(np.zeros(6))
    assert inner.received == []
    arm.move_linear(pose(down, (0.45, 0.05, 0.35)), speed=5.0)
    assert inner.received[-1][2] == LIMITS.max_speed  # capped, never raised
    arm.stop()
    assert inner.stopped == 1


def test_a_dry_run_sends_nothing_but_tracks_the_pose():
    inner = RecordingArm()
    arm = SafeArm(inner, LIMITS, dry_run=True)
    down = Rotation.from_euler("x", 180, degrees=True)
    T = pose(down, (0.5, 0.1, 0.3))
    arm.move_joint_to(T)
    arm.move_linear(pose(down, (0.5, 0.1, 0.2)))
    assert inner.received == [] and arm.tcp_pose()[2, 3] == pytest.approx(0.2)
    assert [c.kind for c in arm.commands] == ["joint_to", "linear"] and all(c.dry_run for c in arm.commands)
    with pytest.raises(SafetyLimitError):  # still checked
        arm.move_linear(pose(down, (0.5, 0.1, -0.1)))
    arm.stop()
    assert inner.stopped == 1  # a stop always goes through


def test_default_limits_from_the_cell_and_safety_config():
    from targo.core.workspace import Container, Workspace

    ws, box = Workspace(), Container()
    home = pose(Rotation.from_euler("x", 180, degrees=True), (0.3, 0.0, 0.5))
    lim = limits_for(ws, box, home)
    assert lim.table_z == pytest.approx(0.0)  # the sim's table is the base's z = 0
    assert all(np.asarray(lim.box_min)[:2] <= ws.corners_base().min(axis=0)[:2]) and lim.box_max[2] >= 0.85
    custom = limits_for(ws, box, home, safety({"max_speed": 0.1, "box_max": [1, 1, 1]}))
    assert custom.max_speed == 0.1 and custom.box_max == (1.0, 1.0, 1.0)
    for bad, msg in [
        ({"max_speed": -1}, "positive"),
        ({"box_min": [0, 0]}, "three finite numbers"),
        ({"speed": 1}, "unknown option"),
        ({"box_min": [2, 2, 2]}, "below box_max"),
    ]:
        with pytest.raises(ConfigError, match=msg):
            limits_for(ws, box, home, safety(bad))


# ------------------------------------------------------------------ NaN, inf, negative and malformed input
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True) | st.sampled_from([0.0, -0.0, -1.0, 1e300, -1e-300])
ANY_SPEED = ANY_FLOAT | st.sampled_from(["fast", None, "0.1", [0.1]])
DOWN = pose(Rotation.from_euler("x", 180, degrees=True), (0.45, 0.05, 0.35))


class FkArm(RecordingArm):
    """A driver with forward kinematics: joint q moves the TCP by q[:3] from a fixed pose."""

    def forward_kinematics(self, q):
        T = DOWN.copy()
        T[:3, 3] += np.asarray(q, float)[:3] * 0.01
        return T


def _malformed(T: np.ndarray, draw) -> np.ndarray:
    """DOWN broken in one of the ways a pose can be: a NaN or inf entry, a bottom row, a scaled, sheared,
    reflected or zero rotation block."""
    T = T.copy()
    kind = draw(st.sampled_from(["entry", "bottom", "scale", "reflect", "zero", "shear"]))
    if kind == "entry":
        T[draw(st.integers(0, 3)), draw(st.integers(0, 3))] = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
    elif kind == "bottom":
        T[3] = draw(st.sampled_from([[5, 5, 5, 0], [0, 0, 0, 2], [0, 0, 1e-3, 1]]))
    elif kind == "scale":
        T[:3, :3] *= draw(st.sampled_from([2.0, 0.5, 1.001]))
    elif kind == "reflect":
        T[:3, 0] *= -1
    elif kind == "zero":
        T[:3, :3] = 0.0
    else:
        T[0, 1] += 0.05
    return T


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_no_nan_inf_negative_or_malformed_number_reaches_the_driver(data):
    """Every Arm method with any speed, any pose (valid or broken) and any joint vector: either the limit
    error (or unreachable) and nothing sent, or a command with a positive finite speed within its cap and a
    valid rigid pose inside the limits."""
    from targo.core.geometry import rigid_violation

    inner = FkArm()
    arm = SafeArm(inner, LIMITS)
    method = data.draw(st.sampled_from(["move_linear", "move_joint_to", "move_joint", "home"]))
    speed = data.draw(ANY_SPEED)
    if method == "home":
        args = ()
    elif method == "move_joint":
        n = data.draw(st.sampled_from([6, 6, 6, 5, 7, 0]))
        args = (np.array([data.draw(ANY_FLOAT) if data.draw(st.booleans()) else 0.5 for _ in range(n)]),)
    else:
        T = DOWN if data.draw(st.booleans()) else _malformed(DOWN, data.draw)
        args = (T,)
    try:
        getattr(arm, method)(*args, speed)
    except (SafetyLimitError, UnreachableError):
        assert inner.received == []
        return
    ((kind, T, sent, _),) = inner.received
    cap = LIMITS.max_speed if kind == "linear" else LIMITS.max_joint_speed
    assert isinstance(sent, float) and np.isfinite(sent) and 0 < sent <= cap
    if T is not None:
        assert rigid_violation(T) is None and not LIMITS.violations(T)


@settings(max_examples=300, deadline=None)
@given(
    key=st.sampled_from(
        [
            "min_height",
            "max_speed",
            "max_joint_speed",
            "max_acceleration",
            "max_step",
            "max_tilt_deg",
            "max_joint_acceleration",
            "box_min",
            "box_max",
        ]
    ),
    value=ANY_FLOAT | st.sampled_from(["1", True, None]) | st.lists(ANY_FLOAT, min_size=0, max_size=4),
)
def test_every_safety_key_refuses_what_would_switch_its_check_off(key, value):
    """`[safety]` values: NaN, inf, negative, zero, wrong types and shapes are one ConfigError; an accepted
    table gives limits whose every number is finite and positive (so no comparison with it is vacuous)."""
    from targo.core.workspace import Container, Workspace

    home = pose(Rotation.from_euler("x", 180, degrees=True), (0.3, 0.0, 0.5))
    try:
        lim = limits_for(Workspace(), Container(), home, safety({key: value}))
    except ConfigError as e:
        assert "[safety]" in str(e)
        return
    for k in (
        "min_height",
        "max_speed",
        "max_joint_speed",
        "max_acceleration",
        "max_step",
        "max_tilt_deg",
        "max_joint_acceleration",
    ):
        assert np.isfinite(getattr(lim, k)) and getattr(lim, k) > 0
    assert lim.max_tilt_deg <= 180
    assert np.all(np.isfinite(lim.box_min)) and np.all(np.isfinite(lim.box_max))
    assert all(a < b for a, b in zip(lim.box_min, lim.box_max))


def test_driver_accelerations_are_checked_and_capped():
    class UrLike(RecordingArm):
        acceleration, joint_acceleration = 5.0, 1000.0

    inner = UrLike()
    SafeArm(inner, LIMITS)
    assert inner.acceleration == LIMITS.max_acceleration and inner.joint_acceleration == LIMITS.max_joint_acceleration
    for key, bad in (
        ("acceleration", float("nan")),
        ("acceleration", -5.0),
        ("joint_acceleration", float("inf")),
        ("joint_acceleration", -3.0),
        ("acceleration", "fast"),
    ):
        arm_ = UrLike()
        setattr(arm_, key, bad)
        with pytest.raises(SafetyLimitError, match=key):
            SafeArm(arm_, LIMITS)
    arm = SafeArm(inner, LIMITS)
    inner.joint_acceleration = float("nan")  # changed after the wrap: caught before the next command
    with pytest.raises(SafetyLimitError, match="joint_acceleration"):
        arm.move_joint_to(DOWN, 0.5)
    assert inner.received == []
