"""RealSense drivers (live and .bag playback) on the pyrealsense2 stand-in in tests/fakes (no camera or
libusb here): streams asked for, depth scale and intrinsics from the device, alignment, filters, warm-up,
timeouts, and a bag driving `targo drivers check`."""

import importlib
import json
import os
import sys

import numpy as np
import pytest
from conftest import REPO as REPO_ROOT
from conftest import targo

from targo.core.errors import CameraTimeout, ConfigError, DriverError
from targo.drivers.context import DriverContext

FAKES = REPO_ROOT / "tests" / "fakes"


@pytest.fixture
def rs(monkeypatch):
    monkeypatch.syspath_prepend(str(FAKES))
    monkeypatch.delitem(sys.modules, "pyrealsense2", raising=False)
    mod = importlib.import_module("pyrealsense2")
    assert mod.__file__.startswith(str(FAKES))
    mod.CALLS.clear()
    return mod


def test_live_camera(rs):
    from targo.drivers.realsense import RealSenseCamera

    cam = RealSenseCamera(
        {
            "serial": "123456",
            "width": 640,
            "height": 480,
            "fps": 15,
            "warmup_frames": 5,
            "filters": ["spatial", "hole-filling"],
        },
        DriverContext(),
    )
    cam.connect()
    assert ("enable_device", "123456") in rs.CALLS
    assert ("enable_stream", ("depth", 640, 480, "z16", 15)) in rs.CALLS
    assert ("enable_stream", ("color", 640, 480, "rgb8", 15)) in rs.CALLS and ("align", "color") in rs.CALLS
    i = cam.intrinsics
    assert (i.width, i.height, i.fx, i.cx, i.cy) == (640, 480, 576.0, 319.5, 241.5)
    f = cam.capture()
    assert f.depth.shape == (480, 640) and f.rgb.shape == (480, 640, 3) and f.depth.dtype == np.float32
    assert f.rgb[0, 0, 0] == 5  # the five warm-up frames were dropped
    assert f.depth[300, 300] == pytest.approx((2000 + 5) * rs.DEPTH_SCALE)  # the device's scale, not 0.001
    assert (f.depth > 0).all()  # hole filling ran (the top rows had no reading)
    assert [c[0] for c in rs.CALLS].count("spatial_filter") == 1
    cam.disconnect()
    assert rs.CALLS[-1] == ("stop", None)


def test_bag_playback_then_its_end(rs, tmp_path):
    from targo.drivers.realsense import RealSenseBagCamera

    depth = np.full((3, 240, 320), 3000, np.uint16)
    rgb = np.zeros((3, 480, 640, 3), np.uint8)
    with open(tmp_path / "session.bag", "wb") as fh:
        np.savez(fh, depth=depth, rgb=rgb)
    cam = RealSenseBagCamera({"path": "session.bag"}, DriverContext(tmp_path))
    cam.connect()
    assert ("enable_device_from_file", (str(tmp_path / "session.bag"), False)) in rs.CALLS
    assert ("set_real_time", False) in rs.CALLS
    frames = [cam.capture() for _ in range(3)]
    assert all(f.depth[0, 0] == pytest.approx(0.75) for f in frames)
    with pytest.raises(CameraTimeout, match="the end of session.bag"):
        cam.capture()


def test_config_errors_and_a_missing_package(tmp_path, monkeypatch):
    from targo.drivers.realsense import RealSenseBagCamera, RealSenseCamera

    with pytest.raises(ConfigError, match="does not exist"):
        RealSenseBagCamera({"path": "nope.bag"}, DriverContext(tmp_path))
    with pytest.raises(
        ConfigError,
        match=r'filters\[0\]: expected one of "spatial", "temporal", "hole-filling", '
        r'got "decimation"',
    ):  # decimation would break the alignment
        RealSenseCamera({"filters": ["decimation"]}, DriverContext())
    with pytest.raises(ConfigError, match="unknown option"):
        RealSenseCamera({"exposure": 3}, DriverContext())
    monkeypatch.setitem(sys.modules, "pyrealsense2", None)  # as if it could not be imported
    with pytest.raises(DriverError, match=r"pip install 'targo\[realsense\]'"):
        RealSenseCamera({}, DriverContext()).connect()


def test_drivers_check_with_a_recorded_bag(tmp_path):
    with open(tmp_path / "session.bag", "wb") as fh:
        np.savez(fh, depth=np.full((2, 240, 320), 2400, np.uint16), rgb=np.zeros((2, 480, 640, 3), np.uint8))
    cfg = tmp_path / "cell.toml"
    cfg.write_text('[cell]\nname = "bag"\n[camera]\ntype = "realsense-bag"\npath = "session.bag"\n')
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(FAKES), os.environ.get("PYTHONPATH", "")]))
    p = targo("drivers", "check", "--cell", cfg, "--json", env=env)
    assert p.returncode == 0, p.stdout + p.stderr
    cam = json.loads(p.stdout)[0]
    assert cam["ok"] and cam["type"] == "realsense-bag" and cam["facts"]["depth_range_m"] == [0.6, 0.6]
