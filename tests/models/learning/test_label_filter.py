"""The datagen labeller's geometric pre-rejection (targo.models.learning.label_filter): its verdicts on known poses,
its agreement with the physics (no rejected candidate would have succeeded), and the rows it keeps."""

import numpy as np
import pytest

from targo.core.geometry import pose
from targo.core.gripper import PANDA_HAND as HAND
from targo.drivers.sim.objects import ObjectSpec
from targo.models.learning.datagen import DatagenConfig, generate_scene, grasp_frame
from targo.models.learning.label_filter import CandidateFilter, scene_solids, solid_shell

CUBE = ObjectSpec("c", "box", (0.04, 0.04, 0.04))
DOWN = grasp_frame(np.array([0.0, 0.0, 1.0]))  # approach straight down, fingers closing along world y


def _scene(spec=CUBE, at=(0.4, 0.0, 0.02)):
    return scene_solids([(spec, pose(translation=at))], 0)


def test_shell_lies_inside_the_solid_near_its_surface():
    shell = solid_shell(CUBE)
    half = np.asarray(CUBE.dims) / 2
    assert np.all(np.abs(shell) <= half + 1e-9)
    assert np.all(np.max(np.abs(shell) / half, axis=1) >= 1 - 0.004 / half.min())  # no deep interior point
    cyl = solid_shell(ObjectSpec("y", "cylinder", (0.03, 0.08)))
    assert np.all(np.hypot(cyl[:, 0], cyl[:, 1]) <= 0.03 + 1e-9) and len(cyl) > 100
    assert solid_shell(ObjectSpec("u", "urdf", urdf="x.urdf")) is None


def test_verdicts_on_known_poses():
    f = CandidateFilter(HAND)
    scene = _scene()
    top = 0.04
    # TCP 1 cm above the cube's top, pointing down: the fingers reach 4 cm down around it: simulate
    assert f.reject(scene, pose(DOWN, (0.4, 0.0, top + 0.01))) is None
    # 20 cm above: nothing between the fingers
    assert f.reject(scene, pose(DOWN, (0.4, 0.0, top + 0.20))) == "empty"
    # TCP at the cube's centre: the palm is inside the cube
    assert f.reject(scene, pose(DOWN, (0.4, 0.0, 0.02))) == "collides"
    # turned 90 degrees about the approach with a finger over the cube's middle: a finger lands on its top
    side = pose(DOWN, (0.4, 0.035, top + 0.005))
    assert f.reject(scene, side) == "collides"
    # beside the cube, fingers through the table
    assert f.reject(scene, pose(DOWN, (0.6, 0.0, 0.02))) == "collides"
    assert f.counts == {"collides": 3, "empty": 1, "passed": 1, "rejected_but_succeeded": 0}


def test_an_object_without_a_solid_turns_the_filter_off():
    assert scene_solids([(ObjectSpec("u", "urdf", urdf="x.urdf"), np.eye(4)), (CUBE, np.eye(4))], 1) is None


@pytest.fixture(scope="module")
def audited(tmp_path_factory):
    """A scene labelled with every candidate simulated, the filter's verdicts counted beside the physics."""
    counts = {}
    rows = generate_scene(0, tmp_path_factory.mktemp("audit"), 3, DatagenConfig(candidates=10), counts, audit=True)
    return rows, counts


def test_no_rejected_candidate_succeeds_in_the_physics(audited):
    _, counts = audited
    rejected = counts["collides"] + counts["empty"]
    assert rejected > counts["passed"] > 0  # most candidates are decided without the physics
    assert counts["rejected_but_succeeded"] == 0


def test_rows_with_the_filter_match_the_audited_run(audited, tmp_path):
    """The filter decides only failures, so every label agrees with the fully simulated run but for the
    marginal grasps whose outcome depends on the physics' history (restoreState is not history-free)."""
    rows, _ = audited
    screened = generate_scene(0, tmp_path, 3, DatagenConfig(candidates=10))
    assert [r["scene_id"] for r in screened] == [r["scene_id"] for r in rows]
    assert [(r["x"], r["y"], r["z"], r["qw"]) for r in screened] == [(r["x"], r["y"], r["z"], r["qw"]) for r in rows]
    differ = sum(a["label"] != b["label"] for a, b in zip(screened, rows))
    assert differ <= 0.02 * len(rows)
