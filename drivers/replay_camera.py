"""A camera that replays recorded RGB-D frames: dry runs of `targo select` and of the perception on frames
captured earlier (on the real cell, or saved from the sim with `save_frames`), with no camera attached.

    [camera]
    type = "replay"
    frames = "frames.npz"   # rgb (N, H, W, 3) uint8, depth (N, H, W) float32 metres, K (3, 3); optional mount
    loop = true             # after the last frame, start again (default: raise)
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from targo.core.errors import ConfigError, DriverError
from targo.core.options import option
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


class ReplayCamera(Camera):
    name = "replay camera"
    Options = ReplayOptions

    def __init__(self, options: dict | ReplayOptions, context: DriverContext):
        super().__init__()
        o = self.parse(options)
        self.path = context.resolve(o.frames, "[camera] frames")  # relative to the cell.toml
        self.loop = o.loop
        self.mount = o.mount
        try:
            with np.load(self.path, allow_pickle=False) as z:
                self.rgb, self.depth, K = z["rgb"], z["depth"], np.asarray(z["K"], float)
        except FileNotFoundError:
            raise ConfigError(f"replay frames {str(self.path)!r} do not exist") from None
        except (OSError, ValueError, KeyError) as e:
            raise ConfigError(f"replay frames {self.path} are not an npz with rgb, depth and K: {e}") from None
        if self.rgb.ndim != 4 or self.rgb.shape[:3] != self.depth.shape or self.rgb.shape[-1] != 3 or K.shape != (3, 3):
            raise ConfigError(f"replay frames {self.path}: rgb must be (N, H, W, 3), depth (N, H, W), K (3, 3)")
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
