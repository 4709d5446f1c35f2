"""Point-cloud operations in plain torch (no CUDA extensions): farthest-point sampling, k nearest neighbours,
gathering, and the Chamfer distances the completion module trains and is measured with."""

from __future__ import annotations

import torch


def farthest_point_sample(points: torch.Tensor, n: int, valid: torch.Tensor | None = None) -> torch.Tensor:
    """(B, N, 3) -> (B, n) indices, batch-vectorised; the first index is the first valid point. Points
    where `valid` (B, N) is False are never chosen (unless a sample has fewer valid points than n)."""
    B, N, _ = points.shape
    idx = torch.zeros(B, n, dtype=torch.long, device=points.device)
    dist = torch.full((B, N), float("inf"), device=points.device)
    if valid is not None:
        dist = dist.masked_fill(~valid, -1.0)
        far = valid.float().argmax(dim=1)
    else:
        far = torch.zeros(B, dtype=torch.long, device=points.device)
    batch = torch.arange(B, device=points.device)
    for i in range(n):
        idx[:, i] = far
        d = ((points - points[batch, far][:, None]) ** 2).sum(-1)
        dist = torch.where(dist >= 0, torch.minimum(dist, d), dist)
        far = dist.argmax(dim=1)
    return idx


def gather(points: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """(B, N, C) gathered at (B, ...) indices -> (B, ..., C)."""
    B = points.shape[0]
    flat = idx.reshape(B, -1)
    out = torch.gather(points, 1, flat[..., None].expand(-1, -1, points.shape[-1]))
    return out.reshape(*idx.shape, points.shape[-1])


def knn(query: torch.Tensor, ref: torch.Tensor, k: int) -> torch.Tensor:
    """(B, M, 3), (B, N, 3) -> (B, M, k) indices of the k nearest reference points."""
    return torch.cdist(query, ref).topk(k, dim=-1, largest=False).indices


def chamfer_l1(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """PoinTr's CD-L1 per sample: (mean nearest distance a->b + b->a) / 2, Euclidean (not squared)."""
    d = torch.cdist(a, b, compute_mode="donot_use_mm_for_euclid_dist")  # exact: no |a|^2 - 2ab + |b|^2 noise
    return 0.5 * (d.min(dim=2).values.mean(dim=1) + d.min(dim=1).values.mean(dim=1))
