"""Intel RealSense D4xx cameras through pyrealsense2 (`pip install 'targo[realsense]'`; it needs libusb-1.0),
live (`type = "realsense"`) or from a recorded .bag (`type = "realsense-bag"`).

Depth is aligned to colour (`rs.align`, made once), scaled by the device's own depth scale, optionally
filtered (spatial, temporal, hole-filling: filters that keep the resolution, so depth stays pixel-registered
with colour), and read with a timeout (`try_wait_for_frames`). The intrinsics are the colour stream's, read
from the device or the file. A live camera drops its first frames while auto-exposure settles.
"""

from __future__ import annotations

import contextlib
import logging
import time
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from targo.core.errors import CameraTimeout, ConfigError, DriverError
from targo.core.options import option
from targo.drivers.base import Camera, Intrinsics, RGBDFrame
from targo.drivers.context import DriverContext

log = logging.getLogger(__name__)

MAX_SIDE = 4096  # pixels a side: larger than any RealSense stream


def _rs():
    try:
        import pyrealsense2 as rs
    except ImportError as e:  # also the missing libusb-1.0 behind it
        raise DriverError(
            f"realsense: pyrealsense2 cannot be imported (pip install 'targo[realsense]'; it needs libusb-1.0): {e}"
        ) from None
    return rs


Filter = Literal["spatial", "temporal", "hole-filling"]


@dataclass(frozen=True, kw_only=True)
class _StreamOptions:
    """What the live camera and a recording share: the colour and depth streams' format and the frame wait."""

    width: int = option(640, "stream width, px", min=1, max=4096)
    height: int = option(480, "stream height, px", min=1, max=4096)
    fps: int = option(30, "frames per second", min=1, max=300)
    timeout_ms: int = option(2000, "wait for a frame at most this long", min=1, max=60000)


@dataclass(frozen=True, kw_only=True)
class RealSenseOptions(_StreamOptions):
    serial: str | None = option(None, "which camera (its serial number); default: the only one")
    filters: list[Filter] = option(
        [], "depth filters that keep the resolution (no decimation: it would break the alignment with colour)"
    )
    warmup_frames: int = option(15, "frames dropped after start while auto-exposure settles", min=0, max=1000)


@dataclass(frozen=True, kw_only=True)
class RealSenseBagOptions(_StreamOptions):
    path: str = option(help="the recorded .bag, relative to the cell.toml", required=True)
    repeat: bool = option(False, "start again at the end (else the end is a timeout)")
    filters: list[Filter] = option([], "depth filters that keep the resolution")
    warmup_frames: int = option(0, "frames dropped after start", min=0, max=1000)


class _RealSense(Camera):
    def __init__(self, options: dict | RealSenseOptions | RealSenseBagOptions, context: DriverContext):
        super().__init__()
        o = self.options = self.parse(options)
        self.width, self.height, self.fps = o.width, o.height, o.fps
        self.timeout_ms, self.warmup_frames = o.timeout_ms, o.warmup_frames
        self.filter_names = list(o.filters)
        self.pipeline: Any = None  # pyrealsense2 objects once started (the library has no stubs)
        self.align: Any = None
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
        if max(int(i.width), int(i.height)) > MAX_SIDE:  # a recording no RealSense made: refused before a frame
            self.pipeline.stop()
            raise DriverError(
                f"{self.name}: its colour stream is {int(i.width)} x {int(i.height)} px, larger than any RealSense "
                f"(at most {MAX_SIDE} a side)"
            )
        self._intrinsics = Intrinsics(int(i.width), int(i.height), float(i.fx), float(i.fy), float(i.ppx), float(i.ppy))
        self.align = rs.align(rs.stream.color)
        make = {"spatial": rs.spatial_filter, "temporal": rs.temporal_filter, "hole-filling": rs.hole_filling_filter}
        self._filters = [make[f]() for f in self.filter_names]
        self._connected = True
        log.info(
            "%s: streaming %dx%d at %d fps, depth scale %g, filters %s",
            self.name,
            self.width,
            self.height,
            self.fps,
            self.depth_scale,
            ", ".join(self.filter_names) or "none",
        )
        for _ in range(self.warmup_frames):
            self.pipeline.try_wait_for_frames(self.timeout_ms)

    def disconnect(self) -> None:
        if self.pipeline is not None and self._connected:
            with contextlib.suppress(RuntimeError):  # the pipeline was never started
                self.pipeline.stop()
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
    Options = RealSenseOptions

    def __init__(self, options: dict | RealSenseOptions, context: DriverContext):
        super().__init__(options, context)
        self.serial = self.options.serial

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
    Options = RealSenseBagOptions

    def __init__(self, options: dict | RealSenseBagOptions, context: DriverContext):
        super().__init__(options, context)
        path = self.options.path
        if not path:
            raise ConfigError("[camera] path: the .bag file is empty")
        p = context.resolve(path, "[camera] path")
        if not p.is_file():
            raise ConfigError(f"[camera] realsense-bag: {str(p)!r} does not exist")
        self.path = p
        self.repeat = self.options.repeat

    def _configure(self, rs, cfg) -> None:
        rs.config.enable_device_from_file(cfg, str(self.path), repeat_playback=self.repeat)

    def _started(self, rs, profile) -> None:
        profile.get_device().as_playback().set_real_time(False)  # every frame, however slow the trial

    def _no_frame(self) -> str:
        return f"no frame within {self.timeout_ms} ms (the end of {self.path.name}?)"
