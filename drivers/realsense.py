"""Intel RealSense D4xx cameras through pyrealsense2 (`pip install 'targo[realsense]'`; it needs libusb-1.0),
live (`type = "realsense"`) or from a recorded .bag (`type = "realsense-bag"`; ecosystem.md §5).

Depth is aligned to colour (`rs.align`, made once), scaled by the device's own depth scale, optionally
filtered (spatial, temporal, hole-filling: filters that keep the resolution, so depth stays pixel-registered
with colour), and read with a timeout (`try_wait_for_frames`). The intrinsics are the colour stream's, read
from the device or the file. A live camera drops its first frames while auto-exposure settles.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from targo.drivers.base import Camera, Intrinsics, RGBDFrame
from targo.errors import CameraTimeout, ConfigError, DriverError

FILTERS = ("spatial", "temporal", "hole-filling")


def _rs():
    try:
        import pyrealsense2 as rs
    except ImportError as e:  # also the missing libusb-1.0 behind it
        raise DriverError(f"realsense: pyrealsense2 cannot be imported (pip install 'targo[realsense]'; it needs "
                          f"libusb-1.0): {e}") from None
    return rs


class _RealSense(Camera):
    KNOWN = {"width", "height", "fps", "filters", "timeout_ms", "warmup_frames"}

    def __init__(self, options: dict, shared: dict):
        super().__init__()
        unknown = set(options) - self.KNOWN
        if unknown:
            raise ConfigError(f"[camera] {self.name}: unknown option(s) {', '.join(sorted(unknown))}")
        self.width = int(options.get("width", 640))
        self.height = int(options.get("height", 480))
        self.fps = int(options.get("fps", 30))
        self.timeout_ms = int(options.get("timeout_ms", 2000))
        self.warmup_frames = int(options.get("warmup_frames", 15))
        self.filter_names = list(options.get("filters", []))
        bad = [f for f in self.filter_names if f not in FILTERS]
        if bad:
            raise ConfigError(f"[camera] {self.name}: unknown filter(s) {', '.join(bad)}; known: {', '.join(FILTERS)} "
                              "(decimation would break the alignment with colour)")
        self.pipeline = self.align = None
        self.depth_scale = 0.001
        self._intrinsics: Intrinsics | None = None
        self._filters: list = []

    def _configure(self, rs, cfg) -> None:
        raise NotImplementedError

    def _started(self, rs, profile) -> None:
        """After the pipeline started (a bag turns real-time playback off here)."""

    def connect(self) -> None:
        rs = _rs()
        self.pipeline, cfg = rs.pipeline(), rs.config()
        self._configure(rs, cfg)
        try:
            profile = self.pipeline.start(cfg)
        except RuntimeError as e:
            raise DriverError(f"{self.name}: cannot start the streams: {e}") from None
        self._started(rs, profile)
        self.depth_scale = float(profile.get_device().first_depth_sensor().get_depth_scale())
        i = profile.get_stream(rs.stream.color).as_video_stream_profile().get_intrinsics()
        self._intrinsics = Intrinsics(int(i.width), int(i.height), float(i.fx), float(i.fy), float(i.ppx), float(i.ppy))
        self.align = rs.align(rs.stream.color)
        make = {"spatial": rs.spatial_filter, "temporal": rs.temporal_filter, "hole-filling": rs.hole_filling_filter}
        self._filters = [make[f]() for f in self.filter_names]
        self._connected = True
        for _ in range(self.warmup_frames):
            self.pipeline.try_wait_for_frames(self.timeout_ms)

    def disconnect(self) -> None:
        if self.pipeline is not None and self._connected:
            try:
                self.pipeline.stop()
            except RuntimeError:
                pass
        self._connected = False

    @property
    def intrinsics(self) -> Intrinsics:
        if self._intrinsics is None:
            raise DriverError(f"{self.name}: not connected (the intrinsics come from the device)")
        return self._intrinsics

    def capture(self) -> RGBDFrame:
        self._require_connected()
        ok, frames = self.pipeline.try_wait_for_frames(self.timeout_ms)
        if not ok:
            raise CameraTimeout(f"{self.name}: {self._no_frame()}")
        aligned = self.align.process(frames)
        depth, color = aligned.get_depth_frame(), aligned.get_color_frame()
        if not depth or not color:
            raise CameraTimeout(f"{self.name}: frame dropped (depth or colour missing)")
        for f in self._filters:
            depth = f.process(depth)
        d = np.asanyarray(depth.get_data()).astype(np.float32) * self.depth_scale
        rgb = np.array(np.asanyarray(color.get_data()), dtype=np.uint8)
        if d.shape != rgb.shape[:2]:
            raise DriverError(f"{self.name}: depth {d.shape} and colour {rgb.shape[:2]} differ after alignment")
        return RGBDFrame(rgb, d, self.intrinsics, time.time(), extra={"device_timestamp_ms": frames.get_timestamp()})

    def _no_frame(self) -> str:
        return f"no frame within {self.timeout_ms} ms"


class RealSenseCamera(_RealSense):
    """type = "realsense". Options: serial (which camera), width, height, fps (640 x 480 at 30), filters,
    timeout_ms (2000), warmup_frames (15)."""

    name = "realsense"
    KNOWN = _RealSense.KNOWN | {"serial"}

    def __init__(self, options: dict, shared: dict):
        super().__init__(options, shared)
        self.serial = options.get("serial")

    def _configure(self, rs, cfg) -> None:
        if self.serial:
            cfg.enable_device(str(self.serial))
        cfg.enable_stream(rs.stream.depth, self.width, self.height, rs.format.z16, self.fps)
        cfg.enable_stream(rs.stream.color, self.width, self.height, rs.format.rgb8, self.fps)


class RealSenseBagCamera(_RealSense):
    """type = "realsense-bag": a recorded session (`path`, relative to the cell config) played back as the
    camera, frame by frame (not in real time), so a trial runs with no hardware. Options: path, repeat
    (start again at the end; default false: the end is a timeout), filters, timeout_ms."""

    name = "realsense-bag"
    KNOWN = _RealSense.KNOWN | {"path", "repeat"}

    def __init__(self, options: dict, shared: dict):
        super().__init__({"warmup_frames": 0, **options}, shared)
        path = options.get("path")
        if not isinstance(path, str) or not path:
            raise ConfigError("[camera] realsense-bag needs path = \"session.bag\"")
        p = Path(path)
        if not p.is_absolute() and shared.get("config_dir"):
            p = Path(shared["config_dir"]) / p
        if not p.is_file():
            raise ConfigError(f"[camera] realsense-bag: {str(p)!r} does not exist")
        self.path = p
        self.repeat = bool(options.get("repeat", False))

    def _configure(self, rs, cfg) -> None:
        rs.config.enable_device_from_file(cfg, str(self.path), repeat_playback=self.repeat)

    def _started(self, rs, profile) -> None:
        profile.get_device().as_playback().set_real_time(False)  # every frame, however slow the trial

    def _no_frame(self) -> str:
        return f"no frame within {self.timeout_ms} ms (the end of {self.path.name}?)"
