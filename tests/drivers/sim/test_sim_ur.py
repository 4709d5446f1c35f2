"""The lab's cell in the sim: `[arm] model` builds a UR e-Series arm in PyBullet from the same DH table the
rehearsal arm and the ur-rtde pre-checks use, `[gripper] model` its hand from the same geometry the planners
read; the Panda stays the 0.3 m cell's default; the 0.7 m layout calibrates with the UR."""

import numpy as np
import pytest
from conftest import REPO as REPO_ROOT

from targo.calibration.board import BoardSpec
from targo.calibration.calibrate import plan_calibration
from targo.calibration.poses import T_tcp_board
from targo.core.errors import ConfigError, UnreachableError
from targo.core.geometry import transform_points
from targo.core.gripper import GRIPPER_MODELS, PANDA_HAND
from targo.drivers.ur_kinematics import UR_MODELS, forward
from targo.protocols.cell_config import build_cell, load_config

EXAMPLES = REPO_ROOT / "examples"


def _cell(tmp_path, arm: str, gripper: str = "", size: float = 0.7):
    text = (
        f'[cell]\nname = "t"\n[workspace]\nsize = {size}\n[camera]\ntype = "sim"\n[arm]\ntype = "sim"\n{arm}\n'
        f'[gripper]\ntype = "sim"\n{gripper}\n'
    )
    path = tmp_path / "cell.toml"
    path.write_text(text)
    return build_cell(load_config(path))


def test_a_sim_ur5e_carries_the_cells_hand_and_moves_by_its_own_kinematics(tmp_path):
    with _cell(tmp_path, 'model = "ur5e"', 'model = "robotiq-2f-140"') as cell:
        world, f140 = cell.sim, GRIPPER_MODELS["robotiq-2f-140"]
        assert world.hand is f140 and cell.gripper.geometry is f140 and cell.gripper.max_width == 0.14
        assert len(cell.arm.joint_positions()) == 6
        cell.gripper.open()
        assert world.finger_width() == pytest.approx(0.14, abs=2e-3)
        # the simulated TCP is the DH chain's flange times the hand's offset
        q = cell.arm.joint_positions()
        flange = forward(UR_MODELS["ur5e"], q)
        assert np.allclose(
            cell.arm.tcp_pose()[:3, 3], transform_points(flange, [[0, 0, f140.tcp_offset]])[0], atol=2e-3
        )
        goal = world.top_down([0.45, 0.1, 0.25], yaw=0.3)
        cell.arm.move_linear(goal, 0.2)
        assert np.allclose(cell.arm.tcp_pose()[:3, 3], goal[:3, 3], atol=3e-3)
        # out of the UR5e's reach, and over its own base: refused before any motion, with the reason
        before = cell.arm.joint_positions()
        with pytest.raises(UnreachableError, match="reach"):
            cell.arm.move_joint_to(world.top_down([0.9, 0.3, 0.1]))
        assert "shoulder offset" in cell.arm.why_unreachable(world.top_down([0.02, 0.0, 0.3]))
        assert np.allclose(cell.arm.joint_positions(), before, atol=1e-3)


def test_the_hand_closes_on_an_object_with_its_own_fingers(tmp_path):
    from targo.drivers.sim.objects import catalog

    with _cell(tmp_path, 'model = "ur5e"', 'model = "robotiq-2f-85"') as cell:
        world = cell.sim
        spec = catalog()["cube"]
        uid = world.spawn(spec, [0.45, 0.0, spec.dims[2] / 2 + 0.001 if spec.shape == "box" else 0.03])
        world.settle()
        top = world.object_pose(uid)[:3, 3]
        cell.gripper.open()
        cell.arm.move_joint_to(world.top_down(top + [0, 0, 0.10]))
        cell.arm.move_linear(world.top_down(top + [0, 0, 0.005]), 0.1)
        state = cell.gripper.grasp(force=40.0)
        assert state.object_detected and 0.004 < state.width < 0.085
        cell.arm.move_linear(world.top_down(top + [0, 0, 0.15]), 0.1)
        assert world.object_pose(uid)[2, 3] > top[2] + 0.08  # carried up


def test_the_panda_stays_the_default_and_cannot_carry_another_hand(tmp_path):
    with _cell(tmp_path, "", "", size=0.3) as cell:
        assert cell.sim.kin.name == "panda" and cell.gripper.geometry is PANDA_HAND
        assert len(cell.arm.joint_positions()) == 7
    with pytest.raises(ConfigError, match="Panda carries its own hand"):
        _cell(tmp_path, "", 'model = "robotiq-2f-85"')
    with pytest.raises(ConfigError, match="model"):
        _cell(tmp_path, 'model = "ur7"')


def test_the_paper_layout_plans_calibration_poses_for_a_ur5e(tmp_path):
    """The 0.7 m sim example: board poses the UR5e reaches inside [safety], the board wholly in view and
    clear of the table, at the band and with the mount that give them."""
    config = load_config(EXAMPLES / "sim-0.7.toml")
    spec = BoardSpec(square_length=config.calibration.board_square, marker_length=config.calibration.board_marker)
    with build_cell(config) as cell:
        assert cell.sim.kin.name == "ur5e" and cell.gripper.geometry.name == "robotiq-2f-85"
        plan = plan_calibration(cell, spec, "eye-to-hand", 15, 0, config.calibration)
        assert len(plan.poses) == 15
        assert "m from the camera" in plan.setup
        T_tb = plan.T_tcp_board
        assert T_tb is not None
        for T_base_tcp, T_cam_board in plan.poses:
            assert not cell.arm.why_unreachable(T_base_tcp)
            assert np.allclose(cell.T_base_cam @ T_cam_board, T_base_tcp @ T_tb, atol=1e-6)
            d = np.linalg.norm(T_cam_board[:3, 3])
            assert 0.5 < d < 1.3


def test_a_board_pinched_by_the_fingers_hangs_below_them():
    spec = BoardSpec()
    T = T_tcp_board(spec, "pinched", finger_depth=0.04)
    top_corner, bottom_corner = transform_points(T, [[-spec.margin, -spec.margin, 0], [spec.width, spec.height, 0]])
    assert top_corner[2] == pytest.approx(0.04 - spec.margin)  # the margin between the fingertips
    assert bottom_corner[2] > 0.2 and abs(top_corner[1]) < 1e-12  # in the fingers' plane, hanging along +z
    with pytest.raises(ValueError, match="mount"):
        T_tcp_board(spec, "taped")
