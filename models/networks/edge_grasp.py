"""EdgeGraspNet and VN-EdgeGraspNet (Huang et al., ICRA 2023): a grasp is an edge from an approach point on
the surface to a contact point within 5 cm of it; a PointNet-style network embeds each approach point's ball
of neighbours (three point-convolution layers on a 16-nearest-neighbour graph, max over neighbours), a
global embedding max-pools the ball, and a classifier scores every edge from its contact point's features,
its ball's embedding and the edge's approach direction (and depth). The VN variant builds every layer from
vector neurons (3-vector channels, linear maps across channels only, a direction-wise ReLU and max pool) and
scores an invariant frame of the edge's features: rotating the cloud leaves its scores unchanged.

Plain torch on padded balls (`Balls`); attribute names and shapes are the authors' (their three files
`local_emd_model`, `global_emd_model`, `classifier_model`, and the VN variant's fourth, `std`, load strictly
into the submodules of the same names)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

K_NEIGHBOURS = 16  # the point-convolution graph
EPS = 1e-7  # the vector neurons' direction norm guard
# balls embedded at once: a ball's neighbour features (1024 x 16 x 3 x 128 floats, 25 MB) stay under glibc's
# largest mmap threshold (32 MB), so they come from the heap and are reused; all 32 of a plan at once are
# fresh mappings, faulted in page by page each time (the kernel then spends more than the arithmetic)
BALLS_AT_ONCE = 1


@dataclass
class Balls:
    """Approach points' neighbourhoods, padded to one size: `pos` (S, P, 3) each neighbour relative to its
    ball's approach point, `normals` (S, P, 3), `valid` (S, P) which slots hold a point; and the edges to
    score: `ball` (E,) and `point` (E,) the contact's slot, `approach` (E, 3) the unit vector from the
    surface out towards the hand (the hand's -z), `depth` (E,) how far the contact lies below the approach
    point along the hand's z."""

    pos: torch.Tensor
    normals: torch.Tensor
    valid: torch.Tensor
    ball: torch.Tensor
    point: torch.Tensor
    approach: torch.Tensor
    depth: torch.Tensor


def neighbours(pos: torch.Tensor, valid: torch.Tensor, k: int = K_NEIGHBOURS) -> tuple[torch.Tensor, torch.Tensor]:
    """(S, P, k) indices of each slot's k nearest valid points in its own ball (itself first) and which of
    them exist (a ball of fewer than k points has fewer neighbours)."""
    d = torch.cdist(pos, pos, compute_mode="donot_use_mm_for_euclid_dist")
    d = d.masked_fill(~valid[:, None, :], float("inf"))
    k = min(k, pos.shape[1])
    dist, idx = d.topk(k, dim=-1, largest=False)
    return idx, torch.isfinite(dist)


def _gather(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """x (S, P, ...) at idx (S, P, k) -> (S, P, k, ...)."""
    return x[torch.arange(x.shape[0], device=x.device)[:, None, None], idx]


def embed_balls(local: nn.Module, glob: nn.Module, b: Balls) -> tuple[torch.Tensor, torch.Tensor]:
    """Each ball's last point features and its embedding, `BALLS_AT_ONCE` balls at a time (each ball's
    numbers are its own: the same as all at once)."""
    h3s, embeddings = [], []
    for i in range(0, len(b.pos), BALLS_AT_ONCE):
        pos, normals, valid = (
            b.pos[i : i + BALLS_AT_ONCE],
            b.normals[i : i + BALLS_AT_ONCE],
            b.valid[i : i + BALLS_AT_ONCE],
        )
        nbr, nbr_ok = neighbours(pos, valid)
        h1, h2, h3 = local(pos, normals, nbr, nbr_ok)
        embeddings.append(glob(torch.cat([h1, h2, h3], dim=-1), valid))
        h3s.append(h3)
    return torch.cat(h3s), torch.cat(embeddings)


def _masked_max(x: torch.Tensor, mask: torch.Tensor, dim: int) -> torch.Tensor:
    """The max over `dim` of the entries where `mask` (broadcast to x) holds."""
    return x.masked_fill(~mask, float("-inf")).max(dim=dim).values


# --- EdgeGraspNet ------------------------------------------------------------------------------------------


class PointConv(nn.Module):
    """A PointNet convolution: local_nn([x_j, p_j - p_i]) for each neighbour j of i, max over j."""

    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.local_nn = nn.Sequential(nn.Linear(cin + 3, cout), nn.ReLU(), nn.Linear(cout, cout))

    def forward(self, x, pos, nbr, nbr_ok):
        # local_nn's first linear map of [x_j, p_j - p_i] is W_x x_j + W_p p_j - W_p p_i: its per-point parts are
        # mapped once and gathered, not mapped again for each of the k neighbours (the same numbers)
        first, second = self.local_nn[0], self.local_nn[2]
        w_x, w_p = first.weight[:, : x.shape[-1]], first.weight[:, x.shape[-1] :]
        at_p = pos @ w_p.T
        h = _gather(x @ w_x.T + at_p, nbr) - at_p[:, :, None] + first.bias
        return _masked_max(second(h.relu()), nbr_ok[..., None], dim=2)


class LocalEmbedding(nn.Module):
    """Three point convolutions on the ball's kNN graph from position and normal: their outputs, each ReLU'd."""

    def __init__(self, channels=(32, 64, 128)):
        super().__init__()
        self.conv1 = PointConv(6, channels[0])
        self.conv2 = PointConv(channels[0], channels[1])
        self.conv3 = PointConv(channels[1], channels[2])

    def forward(self, pos, normals, nbr, nbr_ok):
        h1 = self.conv1(torch.cat([pos, normals], dim=-1), pos, nbr, nbr_ok).relu()
        h2 = self.conv2(h1, pos, nbr, nbr_ok).relu()
        h3 = self.conv3(h2, pos, nbr, nbr_ok).relu()
        return h1, h2, h3


class GlobalEmbedding(nn.Module):
    """The ball's embedding: an MLP, max over the ball, its result beside each point, a second MLP and max."""

    def __init__(self, cin: int = 224, inter=(256, 512, 512), cout: int = 1024):
        super().__init__()
        self.mlp1 = nn.Sequential(
            nn.Linear(cin, inter[0]), nn.ReLU(), nn.Linear(inter[0], inter[1]), nn.ReLU(), nn.Linear(inter[1], inter[2])
        )
        self.mlp2 = nn.Sequential(nn.Linear(cin + inter[2], cout), nn.ReLU(), nn.Linear(cout, cout))

    def forward(self, f, valid):
        g = _masked_max(self.mlp1(f), valid[..., None], dim=1)
        g = torch.cat([f, g[:, None].expand(-1, f.shape[1], -1)], dim=-1)
        return _masked_max(self.mlp2(g), valid[..., None], dim=1)


class Classifier(nn.Module):
    def __init__(self, cin: int, hidden=(512, 256, 128)):
        super().__init__()
        a, b, c = hidden
        self.head = nn.Sequential(
            nn.Linear(cin, a), nn.ReLU(), nn.Linear(a, b), nn.ReLU(), nn.Linear(b, c), nn.ReLU(), nn.Linear(c, 1)
        )

    def forward(self, x):
        return self.head(x)


class EdgeGraspNet(nn.Module):
    """Edge logits (E,) for `Balls`: contact position, normal and features (3 + 3 + 128), the ball's
    embedding (1024), the edge's depth and approach (1 + 3)."""

    official_files = {"local_emd_model": "local_emd_model", "global_emd_model": "global_emd_model",
                      "classifier_fail": "classifier_model"}  # fmt: skip

    def __init__(self):
        super().__init__()
        self.local_emd_model = LocalEmbedding((32, 64, 128))
        self.global_emd_model = GlobalEmbedding(32 + 64 + 128, (256, 512, 512), 1024)
        self.classifier_fail = Classifier(3 + 3 + 128 + 1024 + 1 + 3, (512, 256, 128))

    def forward(self, b: Balls) -> torch.Tensor:
        h3, ball = embed_balls(self.local_emd_model, self.global_emd_model, b)
        e, p = b.ball, b.point
        x = torch.cat([b.pos[e, p], b.normals[e, p], h3[e, p], ball[e], b.depth[:, None], b.approach], dim=-1)
        return self.classifier_fail(x)[:, 0]


# --- VN-EdgeGraspNet: a feature is C vectors, stored (..., 3, C) so each channel map is one matrix product ----


def _vn_relu(p: torch.Tensor, d: torch.Tensor, slope: float = 0.0) -> torch.Tensor:
    """Each vector's component against its learned direction `d` cut where it points away (VN-ReLU)."""
    # where <p, d> >= 0 the coefficient is 0 and p passes: one product and one difference over the features
    coef = torch.linalg.vecdot(p, d, dim=-2).unsqueeze(-2).clamp(max=0.0) / ((d * d).sum(-2, keepdim=True) + EPS)
    cut = p - coef * d
    return cut if slope == 0.0 else slope * p + (1 - slope) * cut


def _vn_max(x: torch.Tensor, d: torch.Tensor, mask: torch.Tensor, dim: int) -> torch.Tensor:
    """Per channel, the vector of x (over `dim`) most aligned with its direction d; masked entries never win."""
    dot = (x * d).sum(-2).masked_fill(~mask, float("-inf"))  # (..., n, C)
    idx = dot.argmax(dim=dim, keepdim=True).unsqueeze(-2)  # (..., 1, 1, C)
    return torch.take_along_dim(x, idx, dim=dim).squeeze(dim)


class VNLinear(nn.Module):
    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.map_to_feat = nn.Linear(cin, cout, bias=False)

    def forward(self, x):
        return self.map_to_feat(x)


class VNLeakyReLU(nn.Module):
    def __init__(self, channels: int, slope: float = 0.0):
        super().__init__()
        self.map_to_dir = nn.Linear(channels, channels, bias=False)
        self.slope = slope

    def forward(self, x):
        return _vn_relu(x, self.map_to_dir(x), self.slope)


class VNLinearLeakyReLU(nn.Module):
    def __init__(self, cin: int, cout: int, slope: float = 0.0):
        super().__init__()
        self.map_to_feat = nn.Linear(cin, cout, bias=False)
        self.map_to_dir = nn.Linear(cin, cout, bias=False)
        self.slope = slope

    def forward(self, x):
        return _vn_relu(self.map_to_feat(x), self.map_to_dir(x), self.slope)


class VNPointConv(nn.Module):
    """The PointNet convolution in vector neurons: [x_j, p_j - p_i] through linear, ReLU, linear, then the
    direction-wise max over the neighbours."""

    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.vn_linear_1 = VNLinear(cin, cout)
        self.relu_1 = VNLeakyReLU(cout)
        self.vn_linear_2 = VNLinear(cout, cout)
        self.map_to_dir = VNLinear(cout, cout)

    def forward(self, x, pos, nbr, nbr_ok):
        # the first map and the ReLU's direction map are linear in [x_j, p_j - p_i]: their per-point parts are
        # mapped once and gathered (as in `PointConv`)
        w = self.vn_linear_1.map_to_feat.weight
        w_x, w_p, w_dir = w[:, : x.shape[-1]], w[:, x.shape[-1] :], self.relu_1.map_to_dir.weight
        at_p = pos @ w_p.T  # (S, P, 3, C)
        at_j = x @ w_x.T + at_p
        h = _gather(at_j, nbr) - at_p[:, :, None]
        d = _gather(at_j @ w_dir.T, nbr) - (at_p @ w_dir.T)[:, :, None]
        h = self.vn_linear_2(_vn_relu(h, d))
        return _vn_max(h, self.map_to_dir(h), nbr_ok[..., None], dim=2)


class VNLocalEmbedding(nn.Module):
    def __init__(self, channels=(32, 64, 128)):
        super().__init__()
        self.conv1, self.relu1 = VNPointConv(2 + 1, channels[0]), VNLeakyReLU(channels[0])
        self.conv2, self.relu2 = VNPointConv(channels[0] + 1, channels[1]), VNLeakyReLU(channels[1])
        self.conv3, self.relu3 = VNPointConv(channels[1] + 1, channels[2]), VNLeakyReLU(channels[2])

    def forward(self, pos, normals, nbr, nbr_ok):
        pos = pos[..., None]  # (S, P, 3, 1)
        h1 = self.relu1(self.conv1(torch.cat([pos, normals[..., None]], dim=-1), pos, nbr, nbr_ok))
        h2 = self.relu2(self.conv2(h1, pos, nbr, nbr_ok))
        h3 = self.relu3(self.conv3(h2, pos, nbr, nbr_ok))
        return h1, h2, h3


class VNGlobalEmbedding(nn.Module):
    def __init__(self, cin: int = 224, inter: int = 128, cout: int = 381):
        super().__init__()
        self.vn1, self.vn2 = VNLinearLeakyReLU(cin, inter), VNLinearLeakyReLU(inter, inter)
        self.vn3, self.map_to_dir_1 = VNLinear(inter, inter), VNLinear(inter, inter)
        self.vn4, self.vn5 = VNLinearLeakyReLU(cin + inter, cout), VNLinear(cout, cout)
        self.map_to_dir_2 = VNLinear(cout, cout)
        self.relu3, self.relu5 = VNLeakyReLU(inter), VNLeakyReLU(cout)

    def forward(self, f, valid):
        mask = valid[..., None]
        g = self.vn3(self.vn2(self.vn1(f)))
        g = self.relu3(_vn_max(g, self.map_to_dir_1(g), mask, dim=1))
        g = torch.cat([f, g[:, None].expand(-1, f.shape[1], -1, -1)], dim=-1)
        g = self.vn5(self.vn4(g))
        return self.relu5(_vn_max(g, self.map_to_dir_2(g), mask, dim=1))


class VNStdFeature(nn.Module):
    """An invariant frame learned from the features (three vectors) and the features expressed in it."""

    def __init__(self, channels: int = 512):
        super().__init__()
        self.vn1 = VNLinearLeakyReLU(channels, channels // 2)
        self.vn2 = VNLinearLeakyReLU(channels // 2, channels // 4)
        self.vn_lin = nn.Linear(channels // 4, 3, bias=False)

    def forward(self, x):
        frame = self.vn_lin(self.vn2(self.vn1(x)))  # (E, 3, 3): three vectors, as columns
        return torch.einsum("eic,eik->eck", x, frame)  # (E, C, 3): each vector's coordinates in the frame


class VNEdgeGraspNet(nn.Module):
    """Edge logits (E,) from the edge's approach, the contact's position, normal and features (1 + 1 + 1 +
    128 vectors) and the ball's embedding (381), standardised to invariant features (512 x 3)."""

    official_files = {"local_emd_model": "local_emd_model", "global_emd_model": "global_emd_model",
                      "classifier_fail": "classifier_model", "std": "std"}  # fmt: skip

    def __init__(self):
        super().__init__()
        self.local_emd_model = VNLocalEmbedding((32, 64, 128))
        self.global_emd_model = VNGlobalEmbedding(32 + 64 + 128, 128, 381)
        self.std = VNStdFeature(512)
        self.classifier_fail = Classifier(512 * 3, (256, 128, 64))

    def forward(self, b: Balls) -> torch.Tensor:
        h3, ball = embed_balls(self.local_emd_model, self.global_emd_model, b)
        e, p = b.ball, b.point
        vecs = [b.approach[..., None], b.pos[e, p][..., None], b.normals[e, p][..., None], h3[e, p], ball[e]]
        x = self.std(torch.cat(vecs, dim=-1))
        return self.classifier_fail(x.flatten(1))[:, 0]


def edge_loss(logits: torch.Tensor, label: torch.Tensor) -> torch.Tensor:
    """Class-balanced BCE over the labelled edges: positives and negatives each carry half of the loss
    (all of it where there is only one class), as the authors balance them."""
    import torch.nn.functional as F

    pos = label > 0.5
    n_pos, n_neg = int(pos.sum()), int((~pos).sum())
    if n_pos and n_neg:
        w = torch.where(pos, 0.5 / n_pos, 0.5 / n_neg)
    else:
        w = torch.full_like(label, 1.0 / max(len(label), 1))
    return (F.binary_cross_entropy_with_logits(logits, label, reduction="none") * w).sum()
