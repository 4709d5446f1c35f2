"""The segmenters by name: the region grower (no weights) and SAM (a local checkpoint)."""

from __future__ import annotations

from targo.core.errors import TargoError
from targo.core.registry import Registry
from targo.models.perception.segmentation import Segmenter

REGISTRY = Registry(
    "segmenter",
    {
        "region-grow": "targo.models.perception.segmentation:RegionGrowSegmenter",
        "sam": "targo.models.perception.sam:SamSegmenter",
    },
)
SEGMENTERS = tuple(REGISTRY.builtin)


def make_segmenter(name: str, **options) -> Segmenter:
    """`region-grow` (no weights, no options) or `sam` (options: checkpoint, model, device, config)."""
    cls = REGISTRY.load(name)
    if name == "sam" and not options.get("checkpoint"):
        raise TargoError(
            "the sam segmenter needs a local checkpoint (--sam-checkpoint or [perception] "
            "sam_checkpoint), e.g. sam_vit_b_01ec64.pth"
        )
    return cls(**options) if name == "sam" else cls()
