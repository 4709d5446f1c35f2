"""The segmenters by name: the region grower (no weights) and SAM (a local checkpoint)."""

from __future__ import annotations

from targo.core.errors import TargoError, UnknownNameError
from targo.models.perception.sam import SamSegmenter
from targo.models.perception.segmentation import RegionGrowSegmenter, Segmenter

SEGMENTERS = ("region-grow", "sam")


def make_segmenter(name: str, **options) -> Segmenter:
    """`region-grow` (no weights) or `sam` (options: checkpoint, model, device, config)."""
    if name == "region-grow":
        return RegionGrowSegmenter()
    if name == "sam":
        if not options.get("checkpoint"):
            raise TargoError(
                "the sam segmenter needs a local checkpoint (--sam-checkpoint or [perception] "
                "sam_checkpoint), e.g. sam_vit_b_01ec64.pth"
            )
        return SamSegmenter(**options)
    raise UnknownNameError("segmenter", name, list(SEGMENTERS))
