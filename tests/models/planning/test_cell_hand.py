"""The cell's hand reaches every consumer: a cell whose gripper is a 2F-140 (or a lab's own fingers) has its
drivers declare that geometry, and the planners' collision check and width gate, the antipodal planner's
finger band and depth, the labeller's hand and screen, the recording's outline and the trial's Observation
all use it instead of the Panda hand."""

from dataclasses import replace

import numpy as np
import pytest
from scenes import box_surface, synthetic_obs

from targo.core.errors import ConfigError
from targo.core.geometry import pose
from targo.core.gripper import GRIPPER_MODELS, PANDA_HAND, GripperGeometry
from targo.drivers.context import DriverContext
from targo.drivers.onrobot import OnRobotGripper
from targo.drivers.robotiq import RobotiqGripper
from targo.drivers.sim.hand import hand_urdf
from targo.drivers.sim.objects import catalog
from targo.models.learning.datagen import DatagenConfig
from targo.models.learning.label_filter import hand_boxes
from targo.models.perception.segmentation import RegionGrowSegmenter
from targo.models.planning.antipodal import AntipodalPlanner
from targo.models.planning.grasp import gripper_lines, hand_collision
from targo.models.planning.grasp_sampling import SamplingConfig
from targo.models.planning.interface import Plan, Planner
from targo.models.planning.learned import _ranked
from targo.models.planning.validation import checked_plan
from targo.protocols.sim_operator import SimOperator
from targo.protocols.trial import TrialOptions, run_trial

F140 = GRIPPER_MODELS["robotiq-2f-140"]
RTU = {"transport": "tcp", "host": "127.0.0.1", "port": 5020}


def test_each_gripper_driver_declares_its_models_geometry():
    assert RobotiqGripper(RTU, DriverContext()).geometry is GRIPPER_MODELS["robotiq-2f-85"]
    g = RobotiqGripper({**RTU, "model": "2f-140"}, DriverContext())
    assert g.geometry is F140 and g.max_width == 0.140
    assert OnRobotGripper({"host": "h", "model": "rg6"}, DriverContext()).geometry is GRIPPER_MODELS["onrobot-rg6"]
    # every model's published stroke
    strokes = {m: GRIPPER_MODELS[m].max_opening for m in GRIPPER_MODELS}
    assert strokes == {
        "panda": 0.08,
        "robotiq-2f-85": 0.085,
        "robotiq-2f-140": 0.14,
        "onrobot-rg2": 0.11,
        "onrobot-rg6": 0.16,
    }
    for geometry in GRIPPER_MODELS.values():
        geometry.check()
        assert geometry.tcp_offset + geometry.finger_depth > 0.1  # fingertips at least 10 cm from the flange


def test_a_labs_fingers_override_the_model_and_a_bad_override_is_one_line():
    g = RobotiqGripper({**RTU, "geometry": {"finger_depth": 0.06, "tcp_offset": 0.2}}, DriverContext()).geometry
    assert (g.finger_depth, g.tcp_offset, g.max_opening) == (0.06, 0.2, 0.085)
    assert g.name == "robotiq-2f-85 (custom)"
    for bad, why in (
        ({"finger_depth": -0.01}, "finger_depth must be in (0, 0.5]"),
        ({"fingers": 2}, "unknown option(s) fingers"),
        ({"palm_boxes": [[0, 0, 0, 0.1, 0.1]]}, "each box is [x0, y0, z0, x1, y1, z1]"),
        ({"palm_boxes": [[0.1, 0, 0, 0.0, 0.1, 0.1]]}, "palm box 0: needs finite min < max"),
    ):
        with pytest.raises(ConfigError) as e:
            RobotiqGripper({**RTU, "geometry": bad}, DriverContext())
        assert why in str(e.value) and "\n" not in str(e.value) and str(e.value).startswith("[gripper]")


def test_the_collision_check_reads_the_hand():
    down = pose(np.diag([1.0, -1.0, -1.0]), (0.15, 0.15, 0.2))  # approach straight down
    # a point 8 cm to the side of the TCP, at the fingertips' height: inside a 2F-140 finger, clear of a Panda's
    point = (down @ [0.0, 0.08, 0.02, 1.0])[:3]
    scene = np.repeat(point[None], 5, axis=0)
    assert hand_collision(down, scene, 0.05, PANDA_HAND) is None
    assert hand_collision(down, scene, 0.05, F140) == "collides with the scene"


def test_the_antipodal_planner_plans_for_the_hand():
    target = box_surface((0.15, 0.15, 0.09), (0.10, 0.10, 0.08))  # 10 cm a side: wider than a Panda opens
    panda = AntipodalPlanner().plan(synthetic_obs(target, target))
    assert not panda.grasps and panda.rejections.get("too wide", 0) > 0
    obs = replace(synthetic_obs(target, target), hand=F140)
    wide = AntipodalPlanner().plan(obs)
    assert wide.grasps and wide.grasps[0].width == pytest.approx(0.10, abs=0.01)
    # the fingertips reach no further than the 2F-140's fingers below the TCP
    assert all(g.info["reach"] <= F140.finger_depth - 0.015 + 1e-9 for g in wide.grasps)
    # a hand with a narrower finger band sees fewer points under its fingers: its own band is used
    thin = replace(F140, finger_half_width=0.0005, name="thin")
    assert AntipodalPlanner().plan(replace(obs, hand=thin)).rejections.get("no points under the fingers", 0) > 0


def test_the_learned_width_gate_and_the_boundary_read_the_hand():
    cfg = SamplingConfig()
    assert _ranked(cfg, PANDA_HAND).width_range[1] == pytest.approx(0.0699)
    small = replace(PANDA_HAND, max_opening=0.05, name="small")
    assert _ranked(cfg, small).width_range[1] == pytest.approx(0.0399)

    class Wide(Planner):
        def plan(self, obs):
            return Plan([_grasp(0.12)])

    class Obs:
        hand = F140

    assert len(checked_plan(Wide(), Obs()).grasps) == 1
    Obs.hand = PANDA_HAND
    assert checked_plan(Wide(), Obs()).grasps == []


def _grasp(width):
    from targo.models.planning.grasp import Grasp

    return Grasp(pose(translation=(0.1, 0.1, 0.1)), width, 0.5)


def test_the_labeller_and_the_outline_use_the_hand():
    cfg = DatagenConfig(gripper="robotiq-2f-140")
    assert cfg.hand is F140
    swept, closing = hand_boxes(cfg.hand)
    assert closing[1][1] == pytest.approx(0.07 + 0.025)
    assert 'upper="0.07"' in open(hand_urdf(cfg.hand)).read()
    strips = gripper_lines(np.eye(4), F140)
    assert strips[0][0][1] == pytest.approx(-0.07) and strips[0][0][2] == pytest.approx(F140.finger_depth)


class _Spy(Planner):
    """The antipodal planner, noting the hand each Observation carried."""

    name = "spy"

    def __init__(self):
        self.inner, self.hands = AntipodalPlanner(), []

    def plan(self, obs):
        self.hands.append(obs.hand)
        return self.inner.plan(obs)


def test_a_trial_plans_and_records_with_the_cells_hand(sim_cell, tmp_path, monkeypatch):
    lab = GripperGeometry(max_opening=0.07, finger_depth=0.045, name="lab")
    monkeypatch.setattr(sim_cell.gripper, "geometry", lab)
    spy = _Spy()
    drawn = []
    from targo.protocols import recording

    real = recording.gripper_lines
    monkeypatch.setattr(
        recording, "gripper_lines", lambda T, hand, width=None: drawn.append(hand) or real(T, hand, width)
    )
    result = run_trial(
        sim_cell,
        SimOperator(catalog()),
        spy,
        RegionGrowSegmenter(),
        TrialOptions(level="easy"),
        trial_id="h-0001",
        seed=5,
        recording_path=tmp_path / "h-0001.rrd",
        protocol_dir=tmp_path,
    )
    assert spy.hands == [lab]
    assert drawn and all(h is lab for h in drawn)
    assert result.row.grasp_width is None or result.row.grasp_width <= 0.07
