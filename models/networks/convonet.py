"""The convolutional-occupancy-network parts GIGA and TARGO-Net share: a 2D U-Net run on three feature planes,
and implicit decoders that read the planes at query points.

Attribute names, shapes and conventions follow the official GIGA code, so its state dicts load strictly:
planes are xz (rows z, columns x), xy (rows y) and yz (rows z, columns y); a query point p in [-0.5, 0.5]^3
maps to p / (1 + padding + 1e-5) + 0.5, clamped below 1, and is sampled with grid_sample(bilinear,
align_corners=True, border); the three samples are concatenated in the order xz, xy, yz.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

PLANES = ("xz", "xy", "yz")
_AXES = {"xz": (0, 2), "xy": (0, 1), "yz": (1, 2)}  # (column, row) coordinates of each plane


def conv3x3(cin: int, cout: int) -> nn.Conv2d:
    return nn.Conv2d(cin, cout, 3, padding=1)


class DownConv(nn.Module):
    def __init__(self, cin: int, cout: int, pooling: bool):
        super().__init__()
        self.conv1, self.conv2 = conv3x3(cin, cout), conv3x3(cout, cout)
        self.pooling = pooling

    def forward(self, x):
        x = F.relu(self.conv2(F.relu(self.conv1(x))))
        return (F.max_pool2d(x, 2) if self.pooling else x), x


class UpConv(nn.Module):
    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.upconv = nn.ConvTranspose2d(cin, cout, 2, stride=2)
        self.conv1, self.conv2 = conv3x3(2 * cout, cout), conv3x3(cout, cout)

    def forward(self, skip, x):
        x = torch.cat([self.upconv(x), skip], dim=1)
        return F.relu(self.conv2(F.relu(self.conv1(x))))


class UNet(nn.Module):
    """Encoder-decoder over a 40 x 40 plane: `depth` levels of two 3x3 convs (max-pool between), transposed-conv
    up, skip concatenation, a final 1x1 conv to `out_channels`."""

    def __init__(self, out_channels: int, in_channels: int, depth: int = 3, start_filts: int = 32):
        super().__init__()
        self.down_convs = nn.ModuleList()
        cout = in_channels
        for i in range(depth):
            cin, cout = (in_channels if i == 0 else cout), start_filts * 2**i
            self.down_convs.append(DownConv(cin, cout, pooling=i < depth - 1))
        self.up_convs = nn.ModuleList()
        for _ in range(depth - 1):
            cin, cout = cout, cout // 2
            self.up_convs.append(UpConv(cin, cout))
        self.conv_final = nn.Conv2d(cout, out_channels, 1)

    def forward(self, x):
        skips = []
        for down in self.down_convs:
            x, before_pool = down(x)
            skips.append(before_pool)
        for i, up in enumerate(self.up_convs):
            x = up(skips[-(i + 2)], x)
        return self.conv_final(x)


class ResnetBlockFC(nn.Module):
    """Pre-activation residual MLP block; the second layer starts at zero, so a new block is the identity."""

    def __init__(self, size: int):
        super().__init__()
        self.fc_0, self.fc_1 = nn.Linear(size, size), nn.Linear(size, size)
        nn.init.zeros_(self.fc_1.weight)

    def forward(self, x):
        return x + self.fc_1(F.relu(self.fc_0(F.relu(x))))


def plane_grid(p: torch.Tensor, plane: str, padding: float = 0.0) -> torch.Tensor:
    """(B, N, 3) points in [-0.5, 0.5] -> (B, N, 1, 2) grid_sample coordinates on `plane`."""
    a, b = _AXES[plane]
    uv = p[..., [a, b]] / (1 + padding + 1e-5) + 0.5
    uv = uv.clamp(0.0, 1 - 1e-5)
    return (2.0 * uv - 1.0).unsqueeze(2)


def sample_planes(p: torch.Tensor, planes: dict[str, torch.Tensor], padding: float = 0.0) -> torch.Tensor:
    """(B, N, sum of channels): bilinear samples of every plane at the points, concatenated xz, xy, yz."""
    out = [
        F.grid_sample(
            planes[k], plane_grid(p, k, padding), mode="bilinear", padding_mode="border", align_corners=True
        ).squeeze(-1)
        for k in PLANES
    ]
    return torch.cat(out, dim=1).transpose(1, 2)


class LocalDecoder(nn.Module):
    """Implicit decoder: the query's plane features enter each of `n_blocks` residual blocks."""

    def __init__(self, c_dim: int, hidden: int, out_dim: int = 1, n_blocks: int = 5, padding: float = 0.0):
        super().__init__()
        self.fc_p = nn.Linear(3, hidden)
        self.fc_c = nn.ModuleList([nn.Linear(c_dim, hidden) for _ in range(n_blocks)])
        self.blocks = nn.ModuleList([ResnetBlockFC(hidden) for _ in range(n_blocks)])
        self.fc_out = nn.Linear(hidden, out_dim)
        self.padding = padding
        self.out_dim = out_dim

    def run(self, p: torch.Tensor, per_block) -> torch.Tensor:
        """The decoder body given each block's feature term (B, N, hidden) from `per_block(i)`."""
        net = self.fc_p(p)
        for i, block in enumerate(self.blocks):
            net = block(net + per_block(i))
        out = self.fc_out(F.relu(net))
        return out.squeeze(-1) if self.out_dim == 1 else out

    def forward(self, p: torch.Tensor, planes: dict[str, torch.Tensor], features: torch.Tensor | None = None):
        c = sample_planes(p, planes, self.padding) if features is None else features
        return self.run(p, lambda i: self.fc_c[i](c))

    def project_planes(self, planes: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Each plane through every block's fc_c (its share of the weights), as (B, n_blocks * hidden, H, W).

        Bilinear sampling is a convex combination, so sampling these projected planes and summing over the
        planes (plus the bias) equals fc_c of the sampled features: an exact speed-up for many queries.
        """
        out, start = {}, 0
        W = torch.stack([fc.weight for fc in self.fc_c])  # (n_blocks, hidden, c_dim)
        for k in PLANES:
            C = planes[k].shape[1]
            w = W[:, :, start : start + C].reshape(-1, C)  # (n_blocks * hidden, C)
            out[k] = torch.einsum("oc,bchw->bohw", w, planes[k])
            start += C
        return out

    def forward_projected(self, p: torch.Tensor, projected: dict[str, torch.Tensor]) -> torch.Tensor:
        s = sum(
            F.grid_sample(
                projected[k], plane_grid(p, k, self.padding), mode="bilinear", padding_mode="border", align_corners=True
            ).squeeze(-1)
            for k in PLANES
        )
        s = s.transpose(1, 2)  # (B, N, n_blocks * hidden)
        hidden = self.fc_p.out_features
        bias = torch.stack([fc.bias for fc in self.fc_c])  # (n_blocks, hidden)
        return self.run(p, lambda i: s[..., i * hidden : (i + 1) * hidden] + bias[i])


def voxel_planes(features: torch.Tensor) -> dict[str, torch.Tensor]:
    """Dense (B, C, X, Y, Z) voxel features onto the three planes. Every plane cell receives exactly one
    column of voxels (GIGA's scatter-mean over voxel centres), so each plane is a mean along one axis."""
    return {
        "xz": features.mean(dim=3).transpose(2, 3),  # (B, C, Z, X)
        "xy": features.mean(dim=4).transpose(2, 3),  # (B, C, Y, X)
        "yz": features.mean(dim=2).transpose(2, 3),
    }  # (B, C, Z, Y)


def query_grid(resolution: int = 40) -> torch.Tensor:
    """(R^3, 3) voxel query centres in normalised units, i-major: -0.5 + i / R (GIGA and TARGO)."""
    c = torch.linspace(-0.5, 0.5 - 1.0 / resolution, resolution)
    return torch.stack(torch.meshgrid(c, c, c, indexing="ij"), dim=-1).reshape(-1, 3)
