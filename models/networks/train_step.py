"""What a grasp network hands its trainer for one batch."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # torch loads only where a network runs
    from torch import Tensor


@dataclass
class TrainStep:
    """What a grasp network gives the trainer for one batch: quality, rotation and width at the labelled
    points (B, N, ...), an extra loss of its own (GIGA's occupancy BCE) or None, and the occupancy predictions
    and truth (flat bool arrays) for the validation's IoU, or None."""

    qual: Tensor
    rot: Tensor
    width: Tensor
    extra_loss: Tensor | None = None
    occ_pred: np.ndarray | None = None
    occ_true: np.ndarray | None = None
