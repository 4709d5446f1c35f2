"""Segment Anything behind the Segmenter interface: a local checkpoint, point or box prompts, multimask
output with the best-scoring mask kept, CPU or GPU. Nothing is ever downloaded.

SAM 1 (`segment_anything`, vit_b / vit_l / vit_h) is the default; SAM 2 (`sam2`, a Hydra config name with
`--sam-config`) is used when its package is installed. `segment_anything` imports four torchvision functions
at import time, and torchvision cannot be installed beside the CPU torch pinned here: when torchvision is
missing, `_torchvision_shim` supplies the two the predictor uses (PIL resize, to_pil_image) and makes the
two only the automatic mask generator uses (batched_nms, box_area) say so if called.
"""

from __future__ import annotations

import sys
import types
from pathlib import Path
from typing import Any

import numpy as np

from targo.core.errors import ConfigError
from targo.drivers.base import RGBDFrame
from targo.models.perception.segmentation import (
    MaskResult,
    Prompt,
    SegmentationError,
    Segmenter,
    check_mask,
    require_depth,
)

CHECKPOINTS = {"vit_b": "sam_vit_b_01ec64.pth", "vit_l": "sam_vit_l_0b3195.pth", "vit_h": "sam_vit_h_4b8939.pth"}
EMBED_DIM = {768: "vit_b", 1024: "vit_l", 1280: "vit_h"}  # image_encoder.pos_embed's last axis


def _torchvision_shim() -> None:
    """Register a minimal `torchvision` if the real one is not importable (it is never preferred over it)."""
    try:
        import torchvision  # noqa: F401

        return
    except ImportError:
        pass
    from PIL import Image

    def to_pil_image(pic):
        return Image.fromarray(np.asarray(pic))

    def resize(img, size):
        h, w = size
        return img.resize((int(w), int(h)), Image.Resampling.BILINEAR)

    def _amg_only(*args, **kwargs):
        raise RuntimeError("SAM's automatic mask generator needs the real torchvision; prompts do not")

    tv = types.ModuleType("torchvision")
    transforms = types.ModuleType("torchvision.transforms")
    functional = types.ModuleType("torchvision.transforms.functional")
    ops = types.ModuleType("torchvision.ops")
    boxes = types.ModuleType("torchvision.ops.boxes")
    vars(functional).update(resize=resize, to_pil_image=to_pil_image)
    vars(boxes).update(batched_nms=_amg_only, box_area=_amg_only)
    vars(tv).update(transforms=transforms, ops=ops, __targo_shim__=True)
    vars(transforms).update(functional=functional)
    vars(ops).update(boxes=boxes)
    sys.modules.update(
        {
            "torchvision": tv,
            "torchvision.transforms": transforms,
            "torchvision.transforms.functional": functional,
            "torchvision.ops": ops,
            "torchvision.ops.boxes": boxes,
        }
    )


def _device(device: str) -> str:
    import torch

    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(f"SAM device {device!r} asked for, but no CUDA device is available")
    return device


def load_sam(model: str, checkpoint: str | Path, device: str = "cpu"):
    """A SAM 1 model of size `model` with the weights of a local `checkpoint` (read with weights_only=True)."""
    import torch

    if model not in CHECKPOINTS:
        raise ConfigError(f"unknown SAM model {model!r} (known: {', '.join(CHECKPOINTS)}; SAM 2 takes --sam-config)")
    path = Path(checkpoint)
    expected = CHECKPOINTS[model]
    if not path.is_file():
        raise ConfigError(
            f"SAM checkpoint {str(path)!r} does not exist (a {model} model expects {expected}; "
            "weights are never downloaded)"
        )
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:
        raise ConfigError(f"SAM checkpoint {path} cannot be read as weights: {e}") from None
    if isinstance(state, dict) and "model" in state and isinstance(state["model"], dict):
        state = state["model"]
    pos = state.get("image_encoder.pos_embed") if isinstance(state, dict) else None
    if pos is None:
        raise ConfigError(
            f"{path} is not a Segment Anything checkpoint (no image_encoder.pos_embed); "
            f"a {model} model expects {expected}"
        )
    found = EMBED_DIM.get(int(pos.shape[-1]))
    if found != model:
        raise ConfigError(
            f"{path} holds a {found or 'unknown'} model, not {model}: a {model} model expects "
            f"{expected}" + (f" (use --sam-model {found})" if found else "")
        )
    _torchvision_shim()
    from segment_anything import sam_model_registry

    sam = sam_model_registry[model](checkpoint=None)
    try:
        sam.load_state_dict(state, strict=True)
    except RuntimeError as e:
        raise ConfigError(f"{path} does not match the {model} architecture: {str(e).splitlines()[0]}") from None
    return sam.to(_device(device)).eval()


class SamSegmenter(Segmenter):
    """SAM with one prompt per call; the image embedding is kept while the same frame is prompted again."""

    name = "sam"

    def __init__(
        self,
        checkpoint: str | Path,
        model: str = "vit_b",
        device: str = "cpu",
        config: str | None = None,
        max_fraction: float = 0.25,
    ):
        self.model_name = model
        self.max_fraction = max_fraction
        if config is not None:
            self.predictor = _sam2_predictor(config, checkpoint, device)
        else:
            _torchvision_shim()
            from segment_anything import SamPredictor

            self.predictor = SamPredictor(load_sam(model, checkpoint, device))
        self._frame_key: tuple[int, float] | None = None

    def segment(self, frame: RGBDFrame, prompt: Prompt, allowed: np.ndarray | None = None) -> MaskResult:
        import torch

        H, W = frame.rgb.shape[:2]
        prompt.check(W, H)
        require_depth(frame)
        if prompt.point is not None and allowed is not None and not allowed[prompt.point[1], prompt.point[0]]:
            raise SegmentationError(f"prompt {prompt.describe()} is on the table or background, not on an object")
        key = (id(frame), frame.timestamp)
        with torch.inference_mode():
            if key != self._frame_key:
                self.predictor.set_image(np.ascontiguousarray(frame.rgb), image_format="RGB")
                self._frame_key = key
            kwargs: dict[str, Any] = {"multimask_output": True}
            if prompt.point is not None:
                kwargs.update(point_coords=np.array([prompt.point], float), point_labels=np.array([1]))
            else:
                kwargs.update(box=np.array(prompt.box, float))
            masks, scores, _ = self.predictor.predict(**kwargs)
        best = int(np.argmax(scores))
        mask = np.asarray(masks[best], bool)
        check_mask(mask, allowed, self.max_fraction, f"SAM's mask for the {prompt.describe()}")
        return MaskResult(mask, float(scores[best]), f"sam-{self.model_name}")


def _sam2_predictor(config: str, checkpoint: str | Path, device: str):
    """SAM 2 / 2.1 from a local checkpoint and a Hydra config name (never from_pretrained: no downloads)."""
    try:
        from sam2.build_sam import build_sam2
        from sam2.sam2_image_predictor import SAM2ImagePredictor
    except ImportError:
        raise ConfigError("SAM 2 needs the `sam2` package, which is not installed") from None
    if not Path(checkpoint).is_file():
        raise ConfigError(
            f"SAM 2 checkpoint {str(checkpoint)!r} does not exist (for {config}, e.g. "
            "sam2.1_hiera_tiny.pt; weights are never downloaded)"
        )
    return SAM2ImagePredictor(build_sam2(config, str(checkpoint), device=_device(device), mode="eval"))
