"""One gripper geometry: the planners' collision boxes, the labeller's swept boxes, the sim hand's URDF and
the recording all come from `targo.core.gripper`; the table height and the finger depth are separate fields
of a data set's setup, so a cell whose table is at 0 writes a setup it can read back."""

import json
import re

import numpy as np
import pytest

from targo.core.gripper import PANDA_HAND, GripperGeometry
from targo.drivers.sim.hand import hand_urdf
from targo.models.learning import dataset as ds
from targo.models.learning.label_filter import hand_boxes
from targo.models.planning import grasp


def test_the_planners_boxes_are_the_geometry():
    (lo_l, hi_l), (lo_r, hi_r), *palm = grasp.gripper_boxes(PANDA_HAND)
    assert np.allclose(lo_l, [-0.011, 0.04, -0.01]) and np.allclose(hi_l, [0.011, 0.058, 0.05])
    assert np.allclose(lo_r, [-0.011, -0.058, -0.01]) and np.allclose(hi_r, [0.011, -0.04, 0.05])
    assert len(palm) == 2 and np.allclose(palm[1][0], [-0.033, -0.106, -0.096])


def test_a_wider_gripper_changes_every_consumer():
    wide = GripperGeometry(max_opening=0.14, finger_depth=0.06, finger_thickness=0.02)
    (lo, hi), _ = wide.finger_boxes()
    assert lo[1] == pytest.approx(0.07) and hi[1] == pytest.approx(0.09) and hi[2] == pytest.approx(0.06)
    swept, closing = hand_boxes(wide)
    assert closing[0][1] == pytest.approx(-0.09) and closing[1][1] == pytest.approx(0.09)
    assert swept[0][1][1] == pytest.approx(0.09) and swept[0][0][2] == pytest.approx(-0.01 - grasp.APPROACH_DISTANCE)
    urdf = open(hand_urdf(wide)).read()
    assert 'upper="0.07"' in urdf
    sizes = re.findall(r'<box size="([^"]+)"/>', urdf)
    assert "0.0220 0.0200 0.0700" in sizes  # each finger: 2 x half width, thickness, back + depth
    assert open(hand_urdf(PANDA_HAND)).read() != urdf


def test_the_fingers_close_to_any_opening():
    (lo, hi), (lo2, hi2) = PANDA_HAND.finger_boxes(0.03)
    assert lo[1] == pytest.approx(0.015) and hi2[1] == pytest.approx(-0.015)


def test_a_cell_whose_table_is_at_zero_writes_a_setup_it_reads_back(tmp_path, sim_cell):
    setup = ds.setup_from_cell(sim_cell)
    setup.table_z = 0.0
    (tmp_path / "setup.json").write_text(json.dumps(setup.to_dict()))
    back = ds.read_setup(tmp_path)
    assert back.table_z == 0.0 and back.finger_depth == PANDA_HAND.finger_depth


def test_a_published_setup_without_table_z_has_its_table_at_the_finger_depth(tmp_path, sim_cell):
    d = ds.setup_from_cell(sim_cell).to_dict()
    del d["table_z"]
    d["finger_depth"] = 0.04
    (tmp_path / "setup.json").write_text(json.dumps(d))
    assert ds.read_setup(tmp_path).table_z == 0.04


@pytest.mark.parametrize("table_z", [-0.01, float("nan"), 0.3])
def test_a_table_outside_the_workspace_is_refused(tmp_path, sim_cell, table_z):
    d = ds.setup_from_cell(sim_cell).to_dict()
    d["table_z"] = table_z
    (tmp_path / "setup.json").write_text(json.dumps(d))
    with pytest.raises(ds.DatasetError, match="table_z"):
        ds.read_setup(tmp_path)
