"""Target selection: a prompt (a point or a box on the image) becomes the target's mask.

`RegionGrowSegmenter` needs no weights: it grows a region from the prompt over pixels joined without a depth
discontinuity or a change of chromaticity, within the pixels where objects can be. SAM plugs in behind the
same `Segmenter` interface (`targo.models.perception.sam`).
"""

from __future__ import annotations

import abc
from dataclasses import dataclass

import numpy as np

from targo.core.errors import TargoError
from targo.drivers.base import RGBDFrame


class SegmentationError(TargoError):
    """The prompt gave no usable mask (outside the image, on the table, or a table-sized region)."""


@dataclass(frozen=True)
class Prompt:
    """A click `point` (x, y) in pixels, or a `box` (x0, y0, x1, y1); an operator gives one of them."""

    point: tuple[int, int] | None = None
    box: tuple[int, int, int, int] | None = None

    def seed(self) -> tuple[int, int]:
        if self.point is not None:
            return int(self.point[0]), int(self.point[1])
        if self.box is None:
            raise SegmentationError("a prompt needs a point or a box")
        x0, y0, x1, y1 = self.box
        return int((x0 + x1) // 2), int((y0 + y1) // 2)

    def check(self, width: int, height: int) -> None:
        if self.point is not None:
            xs, ys = [self.point[0]], [self.point[1]]
        elif self.box is not None:
            xs, ys = [self.box[0], self.box[2]], [self.box[1], self.box[3]]
        else:
            raise SegmentationError("a prompt needs a point or a box")
        if min(xs) < 0 or min(ys) < 0 or max(xs) >= width or max(ys) >= height:
            raise SegmentationError(f"prompt {self.describe()} is outside the {width}x{height} image")

    def describe(self) -> str:
        return f"point {tuple(self.point)}" if self.point is not None else f"box {tuple(self.box or ())}"


@dataclass
class MaskResult:
    mask: np.ndarray  # (H, W) bool
    score: float  # 0..1, the segmenter's own confidence
    method: str


class Segmenter(abc.ABC):
    name = "segmenter"

    @abc.abstractmethod
    def segment(self, frame: RGBDFrame, prompt: Prompt, allowed: np.ndarray | None = None) -> MaskResult:
        """Mask of the prompted object. `allowed` (H, W) bool marks where objects can be (not table, not
        background); a segmenter may use it or not."""


class RegionGrowSegmenter(Segmenter):
    """Region growing over depth discontinuities and chromaticity from the prompt.

    depth_step: the smallest depth jump (metres, at 1 m; scaled with depth) that separates two surfaces.
    chroma_step: the smallest change of normalised r, g between neighbours that separates two objects.
    """

    name = "region-grow"

    def __init__(self, depth_step: float = 0.008, chroma_step: float = 0.035, max_fraction: float = 0.25):
        self.depth_step = depth_step
        self.chroma_step = chroma_step
        self.max_fraction = max_fraction

    def edges(self, frame: RGBDFrame) -> np.ndarray:
        import cv2

        depth = np.nan_to_num(frame.depth.astype(np.float32), nan=0.0)
        smooth: np.ndarray = cv2.medianBlur(depth, 5)
        rgb = frame.rgb.astype(np.float32)
        s = rgb.sum(axis=2, keepdims=True) + 1.0
        chroma: np.ndarray = cv2.GaussianBlur(rgb[..., :2] / s, (3, 3), 0)
        edge: np.ndarray = np.zeros(depth.shape, bool)
        for dy, dx in ((0, 1), (1, 0)):
            d0 = smooth[: smooth.shape[0] - dy, : smooth.shape[1] - dx]
            d1 = smooth[dy:, dx:]
            jump = np.abs(d0 - d1) > self.depth_step * np.maximum(np.minimum(d0, d1), 0.3)
            c = np.abs(chroma[: chroma.shape[0] - dy, : chroma.shape[1] - dx] - chroma[dy:, dx:]).max(axis=2)
            e = jump | (c > self.chroma_step) | (d0 <= 0) | (d1 <= 0)
            edge[: edge.shape[0] - dy, : edge.shape[1] - dx] |= e
            edge[dy:, dx:] |= e
        return edge

    def _reclaim_edges(self, frame: RGBDFrame, region: np.ndarray, allowed: np.ndarray, rounds: int = 4) -> np.ndarray:
        """The edge pixels along the region's outline are lost to it: take back, ring by ring, those whose
        depth and chromaticity match the region pixels next to them."""
        import cv2

        depth = np.nan_to_num(frame.depth.astype(np.float32), nan=0.0)
        rgb = frame.rgb.astype(np.float32)
        chroma = rgb[..., :2] / (rgb.sum(axis=2, keepdims=True) + 1.0)
        kernel = np.ones((3, 3), np.uint8)
        mask = region.copy()
        for _ in range(rounds):
            ring = cv2.dilate(mask.astype(np.uint8), kernel).astype(bool) & allowed & ~mask
            if not ring.any():
                break
            m = mask.astype(np.float32)
            weight = cv2.boxFilter(m, -1, (5, 5), normalize=False) + 1e-6
            local_d = cv2.boxFilter(depth * m, -1, (5, 5), normalize=False) / weight
            ok = np.abs(depth - local_d) < 2 * self.depth_step * np.maximum(local_d, 0.3)
            for c in range(2):
                local_c = cv2.boxFilter(chroma[..., c] * m, -1, (5, 5), normalize=False) / weight
                ok &= np.abs(chroma[..., c] - local_c) < 1.5 * self.chroma_step
            grow = ring & ok
            if not grow.any():
                break
            mask |= grow
        return mask

    def segment(self, frame: RGBDFrame, prompt: Prompt, allowed: np.ndarray | None = None) -> MaskResult:
        import cv2

        H, W = frame.depth.shape
        prompt.check(W, H)
        require_depth(frame)
        allowed = np.ones((H, W), bool) if allowed is None else allowed.astype(bool)
        if prompt.box is not None:
            x0, y0, x1, y1 = prompt.box
            inside = np.zeros((H, W), bool)
            inside[max(0, y0) : y1 + 1, max(0, x0) : x1 + 1] = True
            allowed = allowed & inside
        x, y = prompt.seed()
        if not allowed[y, x]:
            raise SegmentationError(f"prompt ({x}, {y}) is on the table or background, not on an object")
        free = allowed & ~self.edges(frame)
        n, labels = cv2.connectedComponents(free.astype(np.uint8), connectivity=4)
        label = labels[y, x]
        if label == 0:  # the click fell on an edge pixel: take the nearest region within 6 px
            ys, xs = np.nonzero(labels[max(0, y - 6) : y + 7, max(0, x - 6) : x + 7])
            if len(ys) == 0:
                raise SegmentationError(f"no object surface near prompt ({x}, {y})")
            k = np.argmin((ys - min(y, 6)) ** 2 + (xs - min(x, 6)) ** 2)
            label = labels[max(0, y - 6) + ys[k], max(0, x - 6) + xs[k]]
        mask = self._reclaim_edges(frame, labels == label, allowed)
        check_mask(mask, None, self.max_fraction, f"the region at prompt ({x}, {y})")
        # confidence: how much of the outline lies on real boundaries (edges or non-object pixels)
        ring = cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) & ~mask
        boundary = ~free | ~allowed
        score = float(boundary[ring].mean()) if ring.any() else 0.0
        return MaskResult(mask, score, self.name)


def require_depth(frame: RGBDFrame) -> None:
    """A frame without a single depth reading (every pixel NaN or 0: a camera whose depth stream failed, a
    recording without depth) is said to be that, not a prompt on the background."""
    depth = np.asarray(frame.depth)
    if not np.any(np.isfinite(depth) & (depth > 0)):
        raise SegmentationError(
            f"the frame has no depth readings (all {depth.size} pixels NaN or 0): check the camera's depth stream"
        )


def check_mask(mask: np.ndarray, allowed: np.ndarray | None, max_fraction: float, what: str) -> None:
    """Refuse a mask no target can have: empty, table-sized, or mostly on the table or background."""
    area = int(mask.sum())
    if area == 0:
        raise SegmentationError(f"{what} is empty")
    if area > max_fraction * mask.size:
        raise SegmentationError(f"{what} is table-sized ({area} px)")
    if allowed is not None and (mask & allowed).sum() < 0.5 * area:
        raise SegmentationError(f"{what} lies mostly on the table or background")


def operator_click(visible_mask: np.ndarray) -> tuple[int, int]:
    """Where an operator would click on a target they see: the visible pixel deepest inside its outline."""
    import cv2

    if not visible_mask.any():
        raise SegmentationError("the target is not visible")
    dist = cv2.distanceTransform(visible_mask.astype(np.uint8), cv2.DIST_L2, 5)
    y, x = np.unravel_index(int(np.argmax(dist)), dist.shape)
    return int(x), int(y)
