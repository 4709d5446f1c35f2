"""Target shape completion, AdaPoinTr-style, in plain torch.

    partial cloud -> point proxies (FPS centres, kNN groups through a mini-PointNet, + position embedding)
    -> geometry-aware encoder (block 0 adds a kNN graph branch to attention) -> adaptive queries (coarse
    centres predicted from the global feature plus FPS input points, ranked, top n kept) -> decoder (self-
    attention over queries, cross-attention to the proxies) -> rebuild head (offsets around each coarse
    centre) -> coarse and fine clouds.

Inputs and outputs are in the workspace's normalised units (p / size - 0.5), as TARGO feeds it; with
`centre=True` the partial cloud's centroid is subtracted and the scale multiplied by `scale` before the
network, and undone after. Two configs: `faithful` (AdaPoinTr's 384-d sizes,
2048 points out as TARGO uses) and `lite` (the S config: trainable on a CPU).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import nn

from targo.models.networks.point_ops import chamfer_l1, farthest_point_sample, gather, knn


@dataclass(frozen=True)
class CompletionConfig:
    n_input: int = 1024
    n_proxies: int = 128
    group_k: int = 16
    dim: int = 128
    heads: int = 4
    mlp_ratio: float = 2.0
    encoder_depth: int = 3
    decoder_depth: int = 3
    graph_k: int = 8
    global_dim: int = 256
    n_queries: int = 128
    step: int = 16  # points per query: n_queries * step points out
    centre: bool = True
    scale: float = 3.0

    @property
    def n_output(self) -> int:
        return self.n_queries * self.step

    def to_dict(self) -> dict:
        return asdict(self)


COMPLETION_CONFIGS = {
    "lite": CompletionConfig(),
    "faithful": CompletionConfig(
        n_input=2048,
        n_proxies=256,
        dim=384,
        heads=6,
        encoder_depth=6,
        decoder_depth=8,
        global_dim=1024,
        n_queries=512,
        step=4,
    ),
}


def _mlp(*sizes: int, act=nn.GELU) -> nn.Sequential:
    layers = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(act())
    return nn.Sequential(*layers)


class Grouper(nn.Module):
    """FPS centres; each centre's k nearest points, relative to it, through a shared MLP, max-pooled."""

    def __init__(self, cfg: CompletionConfig):
        super().__init__()
        self.cfg = cfg
        self.first = _mlp(6, 64, 128, act=nn.ReLU)
        self.second = _mlp(256, 256, cfg.dim, act=nn.ReLU)

    def forward(self, pts: torch.Tensor):
        c = gather(pts, farthest_point_sample(pts, self.cfg.n_proxies))  # (B, P, 3)
        nb = gather(pts, knn(c, pts, self.cfg.group_k))  # (B, P, k, 3)
        x = torch.cat([nb - c[:, :, None], c[:, :, None].expand_as(nb)], dim=-1)
        f = self.first(x)
        f = torch.cat([f, f.max(dim=2, keepdim=True).values.expand_as(f)], dim=-1)
        return c, self.second(f).max(dim=2).values  # (B, P, 3), (B, P, dim)


class Block(nn.Module):
    """Pre-norm transformer block; with `graph`, a kNN edge branch joins the self-attention (block 0)."""

    def __init__(self, dim: int, heads: int, mlp_ratio: float, graph: bool = False, cross: bool = False):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim)
        self.attn = nn.MultiheadAttention(dim, heads, batch_first=True)
        self.graph = nn.Sequential(nn.Linear(2 * dim, dim), nn.LeakyReLU(0.2)) if graph else None
        self.merge = nn.Linear(2 * dim, dim) if graph else None
        if cross:
            self.norm_q, self.norm_kv = nn.LayerNorm(dim), nn.LayerNorm(dim)
            self.cross = nn.MultiheadAttention(dim, heads, batch_first=True)
        else:
            self.cross = None
        self.norm2 = nn.LayerNorm(dim)
        self.mlp = _mlp(dim, int(dim * mlp_ratio), dim)

    def forward(self, x, knn_idx=None, memory=None):
        h = self.norm1(x)
        a = self.attn(h, h, h, need_weights=False)[0]
        if self.graph is not None and self.merge is not None:
            nb = gather(h, knn_idx)  # (B, N, k, dim)
            g = self.graph(torch.cat([nb - h[:, :, None], h[:, :, None].expand_as(nb)], dim=-1)).max(dim=2).values
            a = self.merge(torch.cat([a, g], dim=-1))
        x = x + a
        if self.cross is not None:
            m = self.norm_kv(memory)
            x = x + self.cross(self.norm_q(x), m, m, need_weights=False)[0]
        return x + self.mlp(self.norm2(x))


class ShapeCompletion(nn.Module):
    def __init__(self, cfg: CompletionConfig = CompletionConfig()):
        super().__init__()
        self.cfg = cfg
        d = cfg.dim
        self.grouper = Grouper(cfg)
        self.pos_embed = _mlp(3, 128, d)
        self.input_proj = _mlp(d, 2 * d, d)
        self.encoder = nn.ModuleList(
            [Block(d, cfg.heads, cfg.mlp_ratio, graph=i == 0) for i in range(cfg.encoder_depth)]
        )
        self.increase_dim = _mlp(d, cfg.global_dim, cfg.global_dim)
        self.coarse_pred = _mlp(cfg.global_dim, cfg.global_dim, 3 * cfg.n_queries)
        self.query_ranking = nn.Sequential(_mlp(3, 256, 256, 1, act=nn.GELU), nn.Sigmoid())
        self.mlp_query = _mlp(cfg.global_dim + 3, cfg.global_dim, d)
        self.decoder = nn.ModuleList(
            [Block(d, cfg.heads, cfg.mlp_ratio, graph=i == 0, cross=True) for i in range(cfg.decoder_depth)]
        )
        self.reduce_map = nn.Linear(2 * d + 3, d)
        self.fold = _mlp(d, 2 * d, 3 * cfg.step)

    def _normalise(self, partial):
        if not self.cfg.centre:
            return partial, torch.zeros_like(partial[:, :1]), 1.0
        mu = partial.mean(dim=1, keepdim=True)
        return (partial - mu) * self.cfg.scale, mu, self.cfg.scale

    def forward(self, partial: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, n_input, 3) partial target, normalised units -> coarse (B, n_queries, 3), fine (B, n_output, 3)."""
        cfg = self.cfg
        x, mu, s = self._normalise(partial)
        centres, f = self.grouper(x)
        tokens = self.input_proj(f) + self.pos_embed(centres)
        nb = knn(centres, centres, cfg.graph_k)
        for i, blk in enumerate(self.encoder):
            tokens = blk(tokens, nb if i == 0 else None)
        g = self.increase_dim(tokens).max(dim=1).values  # (B, global)
        predicted = self.coarse_pred(g).reshape(-1, cfg.n_queries, 3)
        seen = gather(x, farthest_point_sample(x, cfg.n_queries // 2))
        candidates = torch.cat([predicted, seen], dim=1)
        rank = self.query_ranking(candidates).squeeze(-1)
        top = rank.topk(cfg.n_queries, dim=1).indices
        coarse = gather(candidates, top)
        q = self.mlp_query(torch.cat([g[:, None].expand(-1, cfg.n_queries, -1), coarse], dim=-1))
        qnb = knn(coarse, coarse, cfg.graph_k)
        for i, blk in enumerate(self.decoder):
            q = blk(q, qnb if i == 0 else None, memory=tokens)
        h = self.reduce_map(torch.cat([q, q.max(dim=1, keepdim=True).values.expand_as(q), coarse], dim=-1))
        offsets = self.fold(F.gelu(h)).reshape(-1, cfg.n_queries, cfg.step, 3)
        fine = (coarse[:, :, None] + offsets).reshape(-1, cfg.n_output, 3)
        return coarse / s + mu, fine / s + mu

    def loss(self, partial: torch.Tensor, complete: torch.Tensor) -> torch.Tensor:
        """CD-L1(coarse, gt) + CD-L1(fine, gt), mean over the batch (the denoising task is not used)."""
        coarse, fine = self(partial)
        return (chamfer_l1(coarse, complete) + chamfer_l1(fine, complete)).mean()
