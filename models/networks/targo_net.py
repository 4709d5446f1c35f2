"""TARGO-Net's grasp network, in plain torch: no MinkowskiEngine, no scatter extension.

    scene points, target points (normalised) -> one shared point-wise Conv1d -> voxel quantisation (mean per
    occupied voxel of the 40^3 grid) -> tokens + position embedding -> two parallel cross-attention
    transformers (scene queries target, target queries scene; optional self-attention first) with padding
    masks -> back to two dense 40^3 grids, concatenated -> three planes (axis means) -> shared 2D U-Net ->
    implicit decoders for quality, rotation (x, y, z, w) and width (/ workspace size).

Open questions of the paper vs the released code stay switches in `GraspNetConfig`: which target feeds the
target stream (completed or partial), shared CAT weights, scene self-attention, table tokens. Two configs:
`faithful` (the official sizes) and `lite` (CPU-trainable).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from targo.models.networks.completion import COMPLETION_CONFIGS, ShapeCompletion
from targo.models.networks.convonet import LocalDecoder, UNet, voxel_planes
from targo.models.networks.train_step import TrainStep


@dataclass(frozen=True)
class GraspNetConfig:
    d: int = 16
    heads: int = 2
    ff: int = 64
    layers: int = 2
    share_weights: bool = True
    self_attention: bool = False
    table_tokens: bool = False
    target_stream: str = "completed"  # or "partial" (the released inference code)
    # False: TARGO-Net w/o SC, the paper's ablation: no completion module; the scene holds the occluders and
    # the target's observed points, the target stream the observed points, the shell their hull's
    shape_completion: bool = True
    unet_start: int = 16
    hidden: int = 32
    resolution: int = 40

    def to_dict(self) -> dict:
        return asdict(self)


GRASP_CONFIGS = {
    "lite": GraspNetConfig(),
    "faithful": GraspNetConfig(d=32, self_attention=True, table_tokens=True, unet_start=32, hidden=64),
    "lite-no-sc": GraspNetConfig(target_stream="partial", shape_completion=False),
}


def quantize(points: torch.Tensor, feats: torch.Tensor, valid: torch.Tensor, resolution: int = 40):
    """Mean feature per occupied voxel, per sample, padded to the batch's most tokens.

    points (B, N, 3) normalised, feats (B, N, C), valid (B, N) bool (False = padding, ignored).
    Returns tokens (B, M, C), integer voxel coords (B, M, 3), and pad (B, M) bool (True = padding).
    Tokens come in voxel order (sorted keys), so the result does not depend on the order of the points.
    """
    B, _, C = feats.shape
    v = ((points + 0.5) * resolution).floor().long().clamp(0, resolution - 1)
    keys = (v[..., 0] * resolution + v[..., 1]) * resolution + v[..., 2]
    toks, coords = [], []
    for b in range(B):
        k = keys[b][valid[b]]
        f = feats[b][valid[b]]
        uniq, inv = torch.unique(k, return_inverse=True)  # sorted
        s = torch.zeros(len(uniq), C, dtype=feats.dtype, device=feats.device).index_add_(0, inv, f)
        n = torch.zeros(len(uniq), dtype=feats.dtype, device=feats.device).index_add_(
            0, inv, torch.ones_like(inv, dtype=feats.dtype)
        )
        toks.append(s / n.clamp(min=1)[:, None])
        coords.append(torch.stack([uniq // resolution**2, (uniq // resolution) % resolution, uniq % resolution], -1))
    M = max(1, max(len(t) for t in toks))
    tokens = torch.zeros(B, M, C, dtype=feats.dtype, device=feats.device)
    out_coords = torch.zeros(B, M, 3, dtype=torch.long, device=feats.device)
    pad = torch.ones(B, M, dtype=torch.bool, device=feats.device)
    for b, (t, c) in enumerate(zip(toks, coords)):
        tokens[b, : len(t)], out_coords[b, : len(c)], pad[b, : len(t)] = t, c, False
    return tokens, out_coords, pad


class CATLayer(nn.Module):
    """One pre-norm layer: [self-attention per stream], then the two cross-attentions computed in parallel
    from the same inputs, then a feed-forward per stream. Positions are added to queries, keys and values."""

    def __init__(self, d: int, heads: int, ff: int, self_attention: bool, share: bool):
        super().__init__()

        def stream():
            m = nn.ModuleDict(
                {
                    "norm2": nn.LayerNorm(d),
                    "cross": nn.MultiheadAttention(d, heads, batch_first=True),
                    "norm3": nn.LayerNorm(d),
                    "ffn": nn.Sequential(nn.Linear(d, ff), nn.ReLU(), nn.Linear(ff, d)),
                }
            )
            if self_attention:
                m["norm1"] = nn.LayerNorm(d)
                m["self"] = nn.MultiheadAttention(d, heads, batch_first=True)
            return m

        self.scene = stream()
        self.target = self.scene if share else stream()
        self.self_attention = self_attention

    @staticmethod
    def _attend(mha, q, kv, pad):
        return mha(q, kv, kv, key_padding_mask=pad, need_weights=False)[0]

    def forward(self, a, pa, mask_a, b, pb, mask_b):
        S, T = self.scene, self.target
        if self.self_attention:
            ha, hb = S["norm1"](a) + pa, T["norm1"](b) + pb
            a = a + self._attend(S["self"], ha, ha, mask_a)
            b = b + self._attend(T["self"], hb, hb, mask_b)
        ta, tb = S["norm2"](a) + pa, T["norm2"](b) + pb
        a, b = a + self._attend(S["cross"], ta, tb, mask_b), b + self._attend(T["cross"], tb, ta, mask_a)
        a = a + S["ffn"](S["norm3"](a))
        b = b + T["ffn"](T["norm3"](b))
        return a, b


class TargoGraspNet(nn.Module):
    def __init__(self, cfg: GraspNetConfig = GraspNetConfig()):
        super().__init__()
        self.cfg = cfg
        d = cfg.d
        self.point_conv = nn.Conv1d(3, d, 1)
        self.pos_embed = nn.Sequential(
            nn.Linear(3, 32), nn.ReLU(), nn.Linear(32, 64), nn.ReLU(), nn.Linear(64, 128), nn.ReLU(), nn.Linear(128, d)
        )
        self.layers = nn.ModuleList(
            [CATLayer(d, cfg.heads, cfg.ff, cfg.self_attention, cfg.share_weights) for _ in range(cfg.layers)]
        )
        self.norm_scene, self.norm_target = nn.LayerNorm(d), nn.LayerNorm(d)
        self.unet = UNet(2 * d, in_channels=2 * d, depth=3, start_filts=cfg.unet_start)
        c = 3 * 2 * d
        self.decoder_qual = LocalDecoder(c, cfg.hidden, 1)
        self.decoder_rot = LocalDecoder(c, cfg.hidden, 4)
        self.decoder_width = LocalDecoder(c, cfg.hidden, 1)

    def grasp_heads(self):
        return self.decoder_qual, self.decoder_rot, self.decoder_width

    def _tokens(self, pts, valid):
        f = F.relu(self.point_conv(pts.transpose(1, 2))).transpose(1, 2)
        tok, coords, pad = quantize(pts, f, valid, self.cfg.resolution)
        pos = self.pos_embed((coords.float() + 0.5) / self.cfg.resolution - 0.5)
        return tok, coords, pad, pos

    def _dense(self, tok, coords, pad):
        B, M, C = tok.shape
        R = self.cfg.resolution
        grid = torch.zeros(B, C, R, R, R, dtype=tok.dtype, device=tok.device)
        bi, mi = torch.nonzero(~pad, as_tuple=True)
        c = coords[bi, mi]
        grid[bi, :, c[:, 0], c[:, 1], c[:, 2]] = tok[bi, mi]
        return grid

    def encode(self, scene, scene_valid, target, target_valid) -> dict[str, torch.Tensor]:
        """The three feature planes (B, 2d, 40, 40) after the U-Net."""
        a, ca, mask_a, pa = self._tokens(scene, scene_valid)
        b, cb, mask_b, pb = self._tokens(target, target_valid)
        for layer in self.layers:
            a, b = layer(a, pa, mask_a, b, pb, mask_b)
        a, b = self.norm_scene(a), self.norm_target(b)
        grid = F.relu(torch.cat([self._dense(a, ca, mask_a), self._dense(b, cb, mask_b)], dim=1))
        return {k: self.unet(v) for k, v in voxel_planes(grid).items()}

    def forward(self, scene, scene_valid, target, target_valid, queries):
        planes = self.encode(scene, scene_valid, target, target_valid)
        qual = torch.sigmoid(self.decoder_qual(queries, planes))
        rot = F.normalize(self.decoder_rot(queries, planes), dim=2)
        return qual, rot, self.decoder_width(queries, planes)


def quaternion_loss(pred: torch.Tensor, truth: torch.Tensor) -> torch.Tensor:
    """1 - |<q_pred, q>|, the smaller over the grasp and its pi-turn about the approach axis (the parallel
    jaw is symmetric), per sample. Quaternions (x, y, z, w)."""
    rz = torch.tensor([0.0, 0.0, 1.0, 0.0], dtype=truth.dtype, device=truth.device)  # pi about z
    x1, y1, z1, w1 = truth.unbind(-1)
    x2, y2, z2, w2 = rz.unbind(-1)
    turned = torch.stack(
        [
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        ],
        dim=-1,
    )
    l1 = 1 - (pred * truth).sum(-1).abs()
    l2 = 1 - (pred * turned).sum(-1).abs()
    return torch.minimum(l1, l2)


def grasp_loss(qual, rot, width, label, rot_truth, width_truth):
    """BCE(quality) + label * (quaternion loss + 0.01 * MSE(40 w, 40 w_true)), the GIGA/VGN/TARGO loss."""
    bce = F.binary_cross_entropy(qual, label, reduction="none")
    w = 0.01 * F.mse_loss(40 * width, 40 * width_truth, reduction="none")
    return (bce + label * (quaternion_loss(rot, rot_truth) + w)).mean()


def grasp_loss_masked(qual, rot, width, label, rot_truth, width_truth, valid):
    """`grasp_loss` over (B, Q) rows with a mask of real rows, the classes weighed equally: positives and
    negatives each carry half of the BCE (the paper balances its data 1:1 by dropping negatives; weighing
    keeps every labelled negative). Rotation and width are averaged over the positives."""
    v = valid.to(qual.dtype)
    pos, neg = label * v, (1 - label) * v
    n_pos, n_neg = pos.sum(), neg.sum()
    weight = 0.5 * pos / n_pos.clamp(min=1) + 0.5 * neg / n_neg.clamp(min=1)
    bce = F.binary_cross_entropy(qual.clamp(1e-6, 1 - 1e-6), label, reduction="none")
    loss = (bce * weight).sum() / weight.sum().clamp(min=1e-9)
    reg = quaternion_loss(rot, rot_truth) + 0.01 * F.mse_loss(40 * width, 40 * width_truth, reduction="none")
    return loss + (reg * pos).sum() / n_pos.clamp(min=1)


class TargoNet(nn.Module):
    """Shape completion and the grasp network, one checkpoint: `completion.*` and `grasp.*` weights."""

    def __init__(self, config: str = "lite"):
        super().__init__()

        if config not in GRASP_CONFIGS:
            raise ValueError(f"unknown TARGO-Net config {config!r} (known: {', '.join(GRASP_CONFIGS)})")
        self.config_name = config
        cfg = GRASP_CONFIGS[config]
        self.completion = ShapeCompletion(COMPLETION_CONFIGS[config]) if cfg.shape_completion else None
        self.grasp = TargoGraspNet(cfg)

    def train_step(
        self,
        ins: list[dict],
        pos: torch.Tensor,
        device: str,
        rng: np.random.Generator | None = None,
        completed_fraction: float = 0.5,
        **_,
    ) -> TrainStep:
        """Training the grasp network: the scene and target clouds of each target, the completed target (the
        completion's output, where the inputs hold one) in `completed_fraction` of them (all of them when `rng`
        is None, a validation), the ground truth in the others."""
        done = [
            ("target_completed" in i and (rng.random() < completed_fraction if rng is not None else True)) for i in ins
        ]
        scenes = [i["scene_completed" if d else "scene"] for i, d in zip(ins, done)]
        scene = torch.nn.utils.rnn.pad_sequence([torch.from_numpy(x) for x in scenes], batch_first=True)
        svalid = torch.nn.utils.rnn.pad_sequence(
            [torch.ones(len(x), dtype=torch.bool) for x in scenes], batch_first=True
        )
        target = torch.from_numpy(np.stack([i["target_completed" if d else "target"] for i, d in zip(ins, done)]))
        return TrainStep(
            *self.grasp(
                scene.to(device),
                svalid.to(device),
                target.to(device),
                torch.ones(target.shape[:2], dtype=torch.bool, device=device),
                pos,
            )
        )
