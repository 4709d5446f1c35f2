"""The sim cell laid out as a real one: [workspace], [container] and the camera's pose from a cell.toml."""

import numpy as np
import pytest

from targo.core.errors import ConfigError
from targo.core.workspace import Container, Workspace
from targo.protocols.cell_config import load_config, sim_geometry


def _config(tmp_path, text):
    p = tmp_path / "cell.toml"
    p.write_text(text)
    return load_config(p)


def test_the_default_is_the_0_3_m_sim_cell():
    ws, box, camera = sim_geometry(load_config(None))
    assert np.array_equal(ws.T_base_task, Workspace().T_base_task) and ws.size == 0.3 and ws.table_z == 0.05
    assert box == Container() and camera is None


def test_a_size_keeps_the_centre_and_moves_the_container_beside_it(tmp_path):
    ws, box, _ = sim_geometry(_config(tmp_path, "[workspace]\nsize = 0.7\n"))
    centre = ws.T_base_task @ [0.35, 0.35, 0, 1]
    assert np.allclose(centre[:2], [0.45, 0.0]) and ws.table_z == 0.05
    ymax = (ws.T_base_task @ [0, 0.7, 0, 1])[1]
    assert box.center[1] - box.half_extents[1] == pytest.approx(ymax + 0.08)  # clear of the workspace
    ws2, _, _ = sim_geometry(load_config(None), workspace_size=0.5)  # run-trial --workspace-size
    assert ws2.size == 0.5


def test_an_origin_a_container_and_a_camera_pose(tmp_path):
    c = _config(
        tmp_path,
        "[workspace]\norigin = [0.2, -0.3, -0.04]\nsize = 0.6\n[container]\ncenter = [0.3, 0.5, 0.0]\n"
        "[sim]\ncamera_position = [0.5, -0.8, 0.7]\n",
    )
    ws, box, T = sim_geometry(c)
    assert ws.table_z == pytest.approx(0.04) and np.allclose(ws.T_base_task[:3, 3], [0.2, -0.3, -0.04])
    assert box.center == (0.3, 0.5, 0.0)
    assert np.allclose(T[:3, 3], [0.5, -0.8, 0.7])
    look = T[:3, 2]  # the optical axis points at the workspace's centre on the table
    target = (ws.T_base_task @ [0.3, 0.3, 0.04, 1])[:3]
    assert np.allclose(look, (target - T[:3, 3]) / np.linalg.norm(target - T[:3, 3]))


@pytest.mark.parametrize(
    "text, why",
    [
        ("[workspace]\norigin = [0.3, -0.15, -0.05]\ntable_z = 0.0\n", r"in the sim the table top is at base z = 0"),
        ("[workspace]\norigin = [0.3, -0.15, 0.1]\n", r"the sim's table \(base z = 0\) must lie inside the cube"),
        ("[sim]\ncamera_look_at = [0.4, 0, 0]\n", "camera_look_at needs camera_position"),
        ("[sim]\ncamera_position = [0.4, 0, 0]\ncamera_look_at = [0.4, 0, 0]\n", "must differ"),
        ("[sim]\nflying_pixels = 0.7\ndepth_holes = 0.5\n", "flying_pixels \\+ depth_holes must be at most 1"),
        (
            '[sim]\ncamera_position = [0.4, 0, 0.5]\n[camera]\ntype = "replay"\nframes = "f.npz"\n[arm]\ntype = "kinematic"\n'
            '[gripper]\ntype = "robotiq-2f"\nport = "/dev/ttyUSB0"\n',
            "are for simulated cells",
        ),
    ],
)
def test_layouts_the_sim_cannot_build_are_one_line(tmp_path, text, why):
    with pytest.raises(ConfigError, match=why):
        _config(tmp_path, text)
