"""A stand-in for pyrealsense2 (which needs a camera, or at least libusb, neither of which is here): the
slice of its Python API the RealSense drivers use, with the same names and call shapes.

A "device" delivers depth at half the colour resolution (as a D4xx's depth and colour sensors differ), so a
driver that forgets `align` gets mismatched frames. A "bag" is an .npz of `depth` (N, h, w) uint16 and `rgb`
(N, H, W, 3) uint8 at the given path; playback ends after its frames unless repeat_playback is set.
"""

import numpy as np

CALLS = []  # (name, args) of every call that matters, for tests
DEPTH_SCALE = 0.00025  # not the usual 0.001: a driver must read it from the device


class stream:
    depth = "depth"
    color = "color"


class format:
    z16 = "z16"
    rgb8 = "rgb8"


class intrinsics:
    def __init__(self, width, height):
        self.width, self.height = width, height
        self.fx = self.fy = 0.9 * width
        self.ppx, self.ppy = width / 2 - 0.5, height / 2 + 1.5
        self.model, self.coeffs = "brown_conrady", [0.0] * 5


class _Frame:
    def __init__(self, data):
        self.data = data

    def get_data(self):
        return self.data

    def __bool__(self):
        return self.data is not None


class _Frameset:
    def __init__(self, depth, rgb, t):
        self.depth, self.rgb, self.t = depth, rgb, t

    def get_depth_frame(self):
        return _Frame(self.depth)

    def get_color_frame(self):
        return _Frame(self.rgb)

    def get_timestamp(self):
        return self.t


class config:
    def __init__(self):
        self.streams, self.serial, self.file, self.repeat = [], None, None, True

    def enable_device(self, serial):
        CALLS.append(("enable_device", serial))
        self.serial = serial

    def enable_stream(self, s, width, height, fmt, fps):
        CALLS.append(("enable_stream", (s, width, height, fmt, fps)))
        self.streams.append((s, width, height, fmt, fps))

    def enable_device_from_file(self, file_name, repeat_playback=True):
        CALLS.append(("enable_device_from_file", (file_name, repeat_playback)))
        self.file, self.repeat = file_name, repeat_playback


class _Playback:
    def set_real_time(self, value):
        CALLS.append(("set_real_time", value))


class _Sensor:
    def get_depth_scale(self):
        return DEPTH_SCALE


class _Device:
    def first_depth_sensor(self):
        return _Sensor()

    def as_playback(self):
        return _Playback()


class _VideoProfile:
    def __init__(self, w, h):
        self.w, self.h = w, h

    def as_video_stream_profile(self):
        return self

    def get_intrinsics(self):
        return intrinsics(self.w, self.h)


class _Profile:
    def __init__(self, w, h):
        self.w, self.h = w, h

    def get_device(self):
        return _Device()

    def get_stream(self, s):
        return _VideoProfile(self.w, self.h)


class pipeline:
    def __init__(self):
        self.frames, self.k, self.repeat, self.running = None, 0, True, False

    def start(self, cfg):
        if cfg.file is not None:
            with np.load(cfg.file) as z:
                self.frames = list(zip(z["depth"], z["rgb"]))
            self.repeat = cfg.repeat
            h, w = self.frames[0][1].shape[:2]
        else:
            _, w, h, _, _ = next(s for s in cfg.streams if s[0] == stream.color)
            self.size = (h, w)
        self.running = True
        CALLS.append(("start", cfg.file or cfg.serial))
        return _Profile(w, h)

    def _live(self, k):
        h, w = self.size
        depth = np.full((h // 2, w // 2), 2000 + k, np.uint16)  # 0.5 m and a little more each frame
        depth[: h // 8] = 0  # no reading at the top
        rgb = np.zeros((h, w, 3), np.uint8)
        rgb[..., 0] = k % 256
        return depth, rgb

    def try_wait_for_frames(self, timeout_ms=5000):
        if not self.running:
            raise RuntimeError("wait_for_frames cannot be called before start()")
        if self.frames is not None:
            if self.k >= len(self.frames):
                if not self.repeat:
                    return False, None
                self.k = 0
            depth, rgb = self.frames[self.k]
        else:
            depth, rgb = self._live(self.k)
        self.k += 1
        return True, _Frameset(depth, rgb, 1000.0 * self.k / 30)

    def stop(self):
        CALLS.append(("stop", None))
        self.running = False


class align:
    def __init__(self, to):
        CALLS.append(("align", to))

    def process(self, frames):
        d, rgb = frames.depth, frames.rgb
        h, w = rgb.shape[:2]
        if d.shape != (h, w):  # depth registered onto the colour pixels (here: nearest upsampling)
            d = np.repeat(np.repeat(d, h // d.shape[0], axis=0), w // d.shape[1], axis=1)
        return _Frameset(d, rgb, frames.t)


class _Filter:
    def process(self, frame):
        CALLS.append((type(self).__name__, None))
        return frame


class spatial_filter(_Filter):
    pass


class temporal_filter(_Filter):
    pass


class hole_filling_filter(_Filter):
    def process(self, frame):
        CALLS.append(("hole_filling_filter", None))
        d = frame.get_data().copy()
        d[d == 0] = d[d > 0].max() if (d > 0).any() else 0  # "farthest from around"
        return _Frame(d)
