"""VGN: a fully convolutional 3D network from the scene TSDF to dense quality, rotation
(x, y, z, w) and width (in voxels) volumes. Key names are the official code's, so its state dicts load."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from targo.models.networks.train_step import TrainStep


def _conv(cin: int, cout: int, k: int, stride: int = 1) -> nn.Conv3d:
    return nn.Conv3d(cin, cout, k, stride=stride, padding=k // 2)


class Encoder(nn.Module):
    def __init__(self):
        super().__init__()
        self.conv1, self.conv2, self.conv3 = _conv(1, 16, 5, 2), _conv(16, 32, 3, 2), _conv(32, 64, 3, 2)

    def forward(self, x):
        return F.relu(self.conv3(F.relu(self.conv2(F.relu(self.conv1(x))))))


class Decoder(nn.Module):
    def __init__(self):
        super().__init__()
        self.conv1, self.conv2, self.conv3 = _conv(64, 64, 3), _conv(64, 32, 3), _conv(32, 16, 5)

    def forward(self, x):
        x = F.interpolate(F.relu(self.conv1(x)), 10)
        x = F.interpolate(F.relu(self.conv2(x)), 20)
        return F.interpolate(F.relu(self.conv3(x)), 40)


class VGN(nn.Module):
    def __init__(self):
        super().__init__()
        self.encoder, self.decoder = Encoder(), Decoder()
        self.conv_qual, self.conv_rot, self.conv_width = _conv(16, 1, 5), _conv(16, 4, 5), _conv(16, 1, 5)
        # channels-last weights and input: oneDNN's 3D convolutions on the CPU take about half the time
        self.to(memory_format=torch.channels_last_3d)

    def forward(self, tsdf: torch.Tensor):
        """(B, 40, 40, 40) -> quality (B, 40, 40, 40), rotation (B, 4, 40, 40, 40), width in voxels."""
        x = self.decoder(self.encoder(tsdf.unsqueeze(1).contiguous(memory_format=torch.channels_last_3d)))
        qual = torch.sigmoid(self.conv_qual(x)).squeeze(1)
        rot = F.normalize(self.conv_rot(x), dim=1)
        return qual, rot, self.conv_width(x).squeeze(1)

    def train_step(
        self, ins: list[dict], pos: torch.Tensor, device: str, rng: np.random.Generator | None = None, **_
    ) -> TrainStep:
        """Training: the dense volumes of each scene's TSDF (`ins[i]["grid"]`), read at the labelled voxels
        `pos` (normalised; a grasp at voxel i sits at i * voxel)."""
        grid = torch.from_numpy(np.stack([i["grid"] for i in ins])).to(device).float()
        q, r_, w = self(grid)
        R = grid.shape[-1]
        idx = ((pos + 0.5) * R).round().long().clamp(0, R - 1)
        b = torch.arange(len(ins), device=device)[:, None].expand(idx.shape[:2])
        qual = q[b, idx[..., 0], idx[..., 1], idx[..., 2]]
        rot = r_.permute(0, 2, 3, 4, 1)[b, idx[..., 0], idx[..., 1], idx[..., 2]]
        return TrainStep(qual, rot, w[b, idx[..., 0], idx[..., 1], idx[..., 2]] / R)  # VGN's width is in voxels
