"""A camera that replays recorded RGB-D frames: dry runs of `targo select` and of the perception on frames
captured earlier (on the real cell, or saved from the sim with `save_frames`), with no camera attached.

    [camera]
    type = "replay"
    frames = "frames.npz"   # rgb (N, H, W, 3) uint8, depth (N, H, W) float32 metres, K (3, 3); optional mount
    loop = true             # after the last frame, start again (default: raise)
"""

from __future__ import annotations

import time
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from targo.core.errors import ConfigError, DriverError
from targo.core.options import option
from targo.core.storage import check_regular_file
from targo.drivers.base import Camera, Intrinsics, RGBDFrame
from targo.drivers.context import DriverContext


def save_frames(path: str | Path, frames: list[RGBDFrame]) -> None:
    """Write frames in the layout the replay camera reads (no pickles)."""
    if not frames:
        raise ValueError("no frames to save")
    np.savez_compressed(
        path,
        rgb=np.stack([f.rgb for f in frames]).astype(np.uint8),
        depth=np.stack([f.depth for f in frames]).astype(np.float32),
        K=frames[0].intrinsics.K,
    )


@dataclass(frozen=True, kw_only=True)
class ReplayOptions:
    frames: str = option(
        help="npz of rgb (N, H, W, 3), depth (N, H, W) and K, relative to the cell.toml", required=True
    )
    loop: bool = option(False, "start again after the last frame (else the end is a timeout)")
    mount: Literal["fixed", "wrist"] = option("fixed", "where the recording's camera was mounted")


MAX_BYTES = 1_000_000_000  # what the arrays of a recording may hold once loaded (a 640x480 frame: 2.1 MB)
MAX_SIDE = 4096  # pixels: larger than any supported camera's frame (a D435's is 1920 x 1080 at most)
MAX_ARRAYS = 16


def _check_declared_size(path: Path) -> None:
    """Read the arrays' headers before their data: a file whose rgb or depth frames are larger than any camera
    (MAX_SIDE a side), or whose arrays declare more than MAX_BYTES in all (a zip bomb or a mistake), is refused
    without being decompressed."""
    with zipfile.ZipFile(path) as zf:
        infos = zf.infolist()
        if len(infos) > MAX_ARRAYS:
            raise ValueError(f"it holds {len(infos)} arrays (at most {MAX_ARRAYS})")
        total = 0
        for info in infos:
            with zf.open(info) as f:
                version = np.lib.format.read_magic(f)
                read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
                shape, _, dtype = read(f)
            name = info.filename.removesuffix(".npy")
            if name in ("rgb", "depth") and len(shape) >= 3 and max(shape[1:3]) > MAX_SIDE:
                raise ValueError(
                    f"its {name} frames are {shape[2]} x {shape[1]} px, larger than any supported camera "
                    f"(at most {MAX_SIDE} a side)"
                )
            total += int(np.prod(shape, dtype=object)) * dtype.itemsize
        if total > MAX_BYTES:
            raise ValueError(f"its arrays declare {total / 1e9:.1f} GB (at most {MAX_BYTES / 1e9:g} GB)")


def _bad_frames(rgb: np.ndarray, depth: np.ndarray, K: np.ndarray) -> str | None:
    """Why recorded frames cannot be a camera's (None when they can): no frame, colour that is not 8-bit,
    depth that is not metres (negative or infinite; NaN and 0 are holes), intrinsics that project nothing."""
    if len(rgb) == 0:
        return "no frame in the file"
    if rgb.dtype != np.uint8:
        return f"rgb is {rgb.dtype}, not uint8"
    if not np.issubdtype(depth.dtype, np.floating):
        return f"depth is {depth.dtype}, not metres as floats"
    if np.isinf(depth).any() or (depth < 0).any():
        return "depth holds infinite or negative values (holes are NaN or 0)"
    if not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0 or K[0, 1] != 0 or list(K[2]) != [0, 0, 1]:
        return "K is not a camera matrix (finite, positive focal lengths, last row 0 0 1)"
    return None


class ReplayCamera(Camera):
    name = "replay camera"
    Options = ReplayOptions

    def __init__(self, options: dict | ReplayOptions, context: DriverContext):
        super().__init__()
        o = self.parse(options)
        self.path = context.resolve(o.frames, "[camera] frames")  # relative to the cell.toml
        self.loop = o.loop
        self.mount = o.mount
        check_regular_file(self.path, "replay frames")
        try:
            _check_declared_size(self.path)
            with np.load(self.path, allow_pickle=False) as z:
                self.rgb, self.depth, K = z["rgb"], z["depth"], np.asarray(z["K"], float)
        except FileNotFoundError:
            raise ConfigError(f"replay frames {str(self.path)!r} do not exist") from None
        except (OSError, ValueError, KeyError, zipfile.BadZipFile) as e:
            raise ConfigError(f"replay frames {self.path} are not an npz with rgb, depth and K: {e}") from None
        if self.rgb.ndim != 4 or self.rgb.shape[:3] != self.depth.shape or self.rgb.shape[-1] != 3 or K.shape != (3, 3):
            raise ConfigError(f"replay frames {self.path}: rgb must be (N, H, W, 3), depth (N, H, W), K (3, 3)")
        why = _bad_frames(self.rgb, self.depth, K)
        if why:
            raise ConfigError(f"replay frames {self.path}: {why}")
        h, w = self.depth.shape[1:]
        self._intrinsics = Intrinsics(w, h, K[0, 0], K[1, 1], K[0, 2], K[1, 2])
        self.index = 0

    @property
    def intrinsics(self) -> Intrinsics:
        return self._intrinsics

    def capture(self) -> RGBDFrame:
        self._require_connected()
        if self.index >= len(self.rgb):
            if not self.loop:
                raise DriverError(f"replay camera: all {len(self.rgb)} frames of {self.path} used")
            self.index = 0
        i, self.index = self.index, self.index + 1
        return RGBDFrame(
            self.rgb[i].copy(), self.depth[i].copy(), self._intrinsics, time.time(), extra={"replay_index": i}
        )
