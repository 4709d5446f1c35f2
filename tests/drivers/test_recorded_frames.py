"""Bounded work on recorded frames: a replay file whose frames are larger than any camera, or whose arrays
would take more memory than a recording can need, is refused from its headers before anything is
decompressed; a frame without depth readings says so; `targo select` opens only the camera, so a prompt can
be checked with the arm and the gripper off."""

import json
import resource
import zipfile

import numpy as np
import pytest
from conftest import REPO as REPO_ROOT
from conftest import targo

from targo.core.errors import ConfigError
from targo.drivers.base import Intrinsics, RGBDFrame
from targo.drivers.context import DriverContext
from targo.drivers.replay_camera import MAX_SIDE, ReplayCamera
from targo.models.perception.segmentation import Prompt, RegionGrowSegmenter, SegmentationError


def _npz_with_header(path, arrays: dict[str, tuple[tuple, str]]):
    """An npz whose members declare these shapes and dtypes with almost no data (what a bomb looks like)."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, (shape, dtype) in arrays.items():
            with zf.open(f"{name}.npy", "w") as f:
                np.lib.format.write_array_header_2_0(
                    f, {"descr": np.dtype(dtype).str, "fortran_order": False, "shape": shape}
                )
                f.write(b"\0" * 64)


def _peak_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def test_a_frame_larger_than_any_camera_is_refused_before_loading(tmp_path):
    path = tmp_path / "frames.npz"
    _npz_with_header(
        path,
        {"rgb": ((1, 20000, 20000, 3), "|u1"), "depth": ((1, 20000, 20000), "<f4"), "K": ((3, 3), "<f8")},
    )
    before = _peak_mb()
    with pytest.raises(ConfigError) as e:
        ReplayCamera({"frames": str(path)}, DriverContext())
    assert f"20000 x 20000 px, larger than any supported camera (at most {MAX_SIDE} a side)" in str(e.value)
    assert _peak_mb() - before < 100  # nothing was decompressed


def test_an_archive_beyond_the_memory_bound_is_refused(tmp_path):
    path = tmp_path / "frames.npz"
    _npz_with_header(
        path, {"rgb": ((2000, 480, 640, 3), "|u1"), "depth": ((2000, 480, 640), "<f4"), "K": ((3, 3), "<f8")}
    )
    with pytest.raises(ConfigError, match=r"declare 4\.3 GB \(at most 1 GB\)"):
        ReplayCamera({"frames": str(path)}, DriverContext())


@pytest.mark.parametrize("hole", [np.nan, 0.0])
def test_a_frame_without_depth_says_so(hole):
    frame = RGBDFrame(
        np.zeros((48, 64, 3), np.uint8), np.full((48, 64), hole, np.float32), Intrinsics(64, 48, 50, 50, 32, 24), 0.0
    )
    with pytest.raises(SegmentationError, match="the frame has no depth readings"):
        RegionGrowSegmenter().segment(frame, Prompt(point=(10, 10)))


def test_select_opens_only_the_camera(tmp_path):
    # the replay example's frames with a gripper nobody serves: select still checks the prompt
    cell = tmp_path / "cell.toml"
    root = REPO_ROOT / "examples"
    scene = json.loads((root / "replay-0.7" / "scene.json").read_text())
    x, y = scene["click"]
    cell.write_text(
        '[cell]\nname = "replay-0.7"\n'
        f'calibration = "{root / "replay-0.7" / "calibration.json"}"\nmax_calibration_age_days = 36500\n'
        "[workspace]\norigin = [0.10, -0.35, -0.05]\nsize = 0.70\ntable_z = 0.05\n"
        f'[camera]\ntype = "replay"\nframes = "{root / "replay-0.7" / "frames.npz"}"\n'
        '[arm]\ntype = "ur-rtde"\nhost = "127.0.0.1"\n'
        '[gripper]\ntype = "robotiq-2f"\ntransport = "tcp"\nhost = "127.0.0.1"\nport = 1\n'
    )
    p = targo("select", "--cell", cell, "--point", f"{x},{y}", "--no-viewer", "--json", "--out", tmp_path / "s.rrd")
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert d["mask_area"] > 100 and d["occlusion_estimate"] is not None
