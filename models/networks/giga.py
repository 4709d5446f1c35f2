"""GIGA and GIGA-Aff: a scene TSDF through a 3D conv, onto three planes, a shared 2D U-Net,
and implicit decoders for grasp quality, rotation (quaternion x, y, z, w), width (/ 0.3 m) and, for GIGA,
occupancy. Key names and shapes are the official code's, so its `.pt` state dicts load strictly."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from targo.models.networks.convonet import LocalDecoder, UNet, voxel_planes
from targo.models.networks.train_step import TrainStep


class VoxelEncoder(nn.Module):
    def __init__(self, c_dim: int = 32, unet_depth: int = 3, start_filts: int = 32):
        super().__init__()
        self.conv_in = nn.Conv3d(1, c_dim, 3, padding=1)
        self.unet = UNet(c_dim, in_channels=c_dim, depth=unet_depth, start_filts=start_filts)

    def forward(self, tsdf: torch.Tensor) -> dict[str, torch.Tensor]:
        """(B, 40, 40, 40) grid -> planes {xz, xy, yz}: (B, c_dim, 40, 40) each, after the shared U-Net."""
        x = F.relu(self.conv_in(tsdf.unsqueeze(1)))
        return {k: self.unet(v) for k, v in voxel_planes(x).items()}


class GIGA(nn.Module):
    """`affordance_only=True` is GIGA-Aff (no occupancy decoder)."""

    def __init__(self, c_dim: int = 32, hidden: int = 32, affordance_only: bool = False):
        super().__init__()
        self.encoder = VoxelEncoder(c_dim)
        c = 3 * c_dim
        self.decoder_qual = LocalDecoder(c, hidden, 1)
        self.decoder_rot = LocalDecoder(c, hidden, 4)
        self.decoder_width = LocalDecoder(c, hidden, 1)
        self.decoder_tsdf = None if affordance_only else LocalDecoder(c, hidden, 1)

    def grasp_heads(self):
        return self.decoder_qual, self.decoder_rot, self.decoder_width

    def forward(self, tsdf: torch.Tensor, p: torch.Tensor, p_occ: torch.Tensor | None = None):
        """Quality (B, N) in [0, 1], rotation (B, N, 4) unit quaternions, width (B, N), and occupancy logits
        at `p_occ` (GIGA only). Points in normalised units."""
        planes = self.encoder(tsdf)
        qual = torch.sigmoid(self.decoder_qual(p, planes))
        rot = F.normalize(self.decoder_rot(p, planes), dim=2)
        width = self.decoder_width(p, planes)
        if p_occ is not None and self.decoder_tsdf is not None:
            return qual, rot, width, self.decoder_tsdf(p_occ, planes)
        return qual, rot, width

    def train_step(
        self,
        ins: list[dict],
        pos: torch.Tensor,
        device: str,
        rng: np.random.Generator | None = None,
        occupancy_points: int = 2048,
        **_,
    ) -> TrainStep:
        """Training: the grasp decoders at the labelled points `pos` of each scene's TSDF; GIGA (not GIGA-Aff)
        adds the occupancy BCE at `occupancy_points` of the scene's samples (the first ones when `rng` is
        None, for a validation that does not change)."""
        grid = torch.from_numpy(np.stack([i["grid"] for i in ins])).to(device).float()
        if self.decoder_tsdf is None:
            return TrainStep(*self(grid, pos))
        picks = [
            (
                rng.choice(len(i["occ"]), occupancy_points, replace=len(i["occ"]) < occupancy_points)
                if rng is not None
                else np.arange(occupancy_points) % len(i["occ"])
            )
            for i in ins
        ]
        p_occ = torch.from_numpy(np.stack([i["occ_points"][k] for i, k in zip(ins, picks)])).to(device)
        occ = torch.from_numpy(np.stack([i["occ"][k] for i, k in zip(ins, picks)])).float().to(device)
        qual, rot, width, logits = self(grid, pos, p_occ)
        return TrainStep(
            qual,
            rot,
            width,
            F.binary_cross_entropy_with_logits(logits, occ),
            (logits > 0).cpu().numpy().ravel(),
            occ.cpu().numpy().ravel() > 0.5,
        )
