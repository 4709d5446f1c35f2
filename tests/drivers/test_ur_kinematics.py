"""The UR e-Series models: forward kinematics against an independent chain (ikpy, built from the URDF the
sim loads) and against the published zero pose, every analytic IK solution reaching the pose, joint limits and
singularities refused by name, and the rehearsal arm that moves like the real one."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from targo.core.errors import UnreachableError
from targo.core.geometry import pose
from targo.drivers.context import DriverContext
from targo.drivers.kinematic_arm import KinematicArm
from targo.drivers.ur_kinematics import UR_MODELS, forward, inverse, singularity, solve, urdf

MODELS = sorted(UR_MODELS)
angles = st.lists(st.floats(-math.pi, math.pi, allow_nan=False), min_size=6, max_size=6)


def test_the_published_zero_pose():
    # all joints at zero: the arm stretched along the base's -x, the flange offset by d4 + d6 along -y
    for name, (x, y, z) in {"ur5e": (-0.8172, -0.2329, 0.0628), "ur10e": (-1.18425, -0.2907, 0.06085)}.items():
        assert forward(UR_MODELS[name], np.zeros(6))[:3, 3] == pytest.approx((x, y, z), abs=1e-6)


@pytest.mark.parametrize("name", MODELS)
def test_forward_kinematics_match_an_independent_chain_from_the_urdf(tmp_path, name):
    from ikpy.chain import Chain

    model = UR_MODELS[name]
    path = tmp_path / f"{name}.urdf"
    path.write_text(urdf(model))
    chain = Chain.from_urdf_file(str(path), base_elements=["base"])
    rng = np.random.default_rng(7)
    for _ in range(20):
        q = rng.uniform(-math.pi, math.pi, 6)
        full = np.zeros(len(chain.links))
        full[1:7] = q  # the origin link, six revolute joints, then the fixed flange and tcp
        assert np.allclose(chain.forward_kinematics(full), forward(model, q), atol=1e-6)


@pytest.mark.parametrize("name", MODELS)
@settings(max_examples=150, deadline=None)
@given(q=angles)
def test_every_ik_solution_reaches_the_pose_and_one_is_the_start(name, q):
    model = UR_MODELS[name]
    T = forward(model, q)
    sols = inverse(model, T)
    assert len(sols) <= 8
    for s in sols:
        assert np.allclose(forward(model, s), T, atol=1e-6)
    # off the wrist singularity (wrist 2 at 0 or pi: q6 free, which `solve` refuses anyway) the start is one
    # of them, modulo a turn
    if abs(math.sin(q[4])) > 1e-3:
        diff = (sols - np.asarray(q) + math.pi) % (2 * math.pi) - math.pi
        assert len(sols) >= 1 and np.abs(diff).max(axis=1).min() < 1e-5


def test_a_generic_pose_has_eight_solutions_and_a_far_one_none():
    model = UR_MODELS["ur5e"]
    assert len(inverse(model, forward(model, [0.3, -1.2, 1.4, -1.0, 1.2, 0.4]))) == 8
    assert len(inverse(model, pose(translation=(1.2, 0.0, 0.2)))) == 0


def test_refusals_name_the_reason():
    model = UR_MODELS["ur5e"]
    down = Rotation.from_euler("x", math.pi)
    assert "out of the ur5e's reach" in solve(model, pose(down, (1.0, 0.0, 0.3)), model.home).why
    assert "too near the base's axis" in solve(model, pose(down, (0.02, 0.0, 0.3)), model.home).why
    # wrist 2 at 0 (wrists 1 and 3 parallel): that branch is refused, another shoulder branch is taken
    singular = [0.0, -1.2, 1.4, -1.0, 0.0, 0.4]
    assert "wrist singularity" in singularity(model, singular, math.radians(5), 0.05, math.radians(3))
    other = solve(model, forward(model, singular), singular)
    assert other.q is not None and abs(math.sin(other.q[4])) > math.sin(math.radians(5))
    assert "stretched out" in singularity(model, [0.0, -1.2, 0.01, -1.0, 1.0, 0.4], 0.0, 0.0, math.radians(3))
    ok = solve(model, forward(model, [0.3, -1.2, 1.4, -1.0, 1.2, 0.4]), [0.3, -1.2, 1.4, -1.0, 1.2, 0.4])
    assert ok.q == pytest.approx([0.3, -1.2, 1.4, -1.0, 1.2, 0.4], abs=1e-6)


def _arm(**options):
    arm = KinematicArm(options, DriverContext())
    arm.connect()
    arm.set_tool(pose(translation=(0.0, 0.0, 0.132)))
    return arm


def test_the_rehearsal_arm_has_joints_a_home_and_limits():
    arm = _arm()
    assert arm.joint_positions() == pytest.approx(
        [math.pi, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0], abs=1e-4
    )
    assert arm.tcp_pose()[2, 2] == pytest.approx(-1.0)  # the tool points down at home
    assert arm.forward_kinematics(arm.joint_positions()) == pytest.approx(arm.tcp_pose())
    target = [3.0, -1.4, 1.8, -1.9, -1.5, 0.2]
    arm.move_joint(target)
    assert arm.joint_positions() == pytest.approx(target) and len(arm.trace) > 1
    with pytest.raises(UnreachableError, match=r"elbow 200.0 deg is beyond its limits \[-180, 180\] deg"):
        arm.move_joint([3.0, -1.4, math.radians(200), -1.9, -1.5, 0.2])
    arm.home()
    assert arm.joint_positions() == pytest.approx(arm.home_joints)
    custom = _arm(home_joints=[0.0, -1.5, 1.5, -1.5, -1.5, 0.0], model="ur10e")
    assert custom.joint_positions() == pytest.approx([0.0, -1.5, 1.5, -1.5, -1.5, 0.0])
    assert custom.model.name == "ur10e"


def test_straight_lines_are_solved_along_their_length():
    arm = _arm()
    down = Rotation.from_euler("x", math.pi)
    arm.move_linear(pose(down, (0.45, 0.0, 0.2)))
    assert arm.tcp_pose()[:3, 3] == pytest.approx((0.45, 0.0, 0.2), abs=1e-9)
    assert len(arm.trace) >= 20  # a step a centimetre
    q = arm.joint_positions()
    with pytest.raises(UnreachableError, match="out of the ur5e's reach"):
        arm.move_linear(pose(down, (1.1, 0.0, 0.2)))
    assert arm.joint_positions() == pytest.approx(q)  # refused before moving
    # a line through the column above the base: every end reachable, the middle not
    arm.move_linear(pose(down, (0.2, -0.2, 0.3)))
    with pytest.raises(UnreachableError, match="of the way"):
        arm.move_linear(pose(down, (-0.2, 0.2, 0.3)))


def test_a_trials_whole_motion_is_checked_on_the_model_before_the_first():
    """Each target alone is reachable, but the straight approach between two of them passes the wrist
    singularity: the sequence check follows the joints and names the stage; the same targets as joint moves
    pass."""
    from targo.drivers.base import Motion

    arm = _arm()
    model = arm.model
    down = Rotation.from_euler("x", math.pi).as_matrix()
    far, near = np.eye(4), np.eye(4)
    far[:3, :3] = near[:3, :3] = down
    far[:3, 3], near[:3, 3] = (0.5, 0.15, 0.3), (0.5, 0.15, 0.12)
    fine = [Motion("pre_grasp", "joint", far), Motion("approach", "line", near), Motion("home", "home")]
    assert arm.check_motions(fine) == ""
    # a line that runs the wrist over the base's axis
    over = near.copy()
    over[:3, 3] = (-0.4, 0.1, 0.12)
    assert arm.why_unreachable(over) == ""  # reachable on its own, as a joint move
    why = arm.check_motions([Motion("pre_grasp", "joint", far), Motion("approach", "line", over)])
    assert why.startswith("approach: the line ") and ("shoulder" in why or "swing" in why), why
    assert arm.check_motions([Motion("pre_grasp", "joint", far), Motion("approach", "joint", over)]) == ""
    assert arm.check_motions([Motion("pre_grasp", "line-or-joint", over)]) == ""  # falls back to a joint move
    assert model.name == "ur5e"
