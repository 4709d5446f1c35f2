"""Training the completion module and the grasp networks on a TARGO-layout dataset (`targo datagen`).

- completion: (partial target cloud, complete target surface) pairs; each target's partial cloud from its
  cluttered view and from its single view, against the single scene's `complete_target_pc`. Loss CD-L1 on
  the coarse and fine outputs.
- grasp: the labelled grasps of grasps.csv grouped by target (cluttered and single scenes, as the paper
  trains); each step encodes `batch` targets' scenes once and decodes `queries` labelled rows of each (up to
  half positives) from that one encoding. Loss: class-balanced BCE(quality) + over the positives
  (pi-symmetric quaternion loss + 0.01 MSE of the width in voxels). TARGO-Net reads
  the occluders' back-projected points plus the complete target (the ground truth stands in for the
  completion at training); GIGA, GIGA-Aff and VGN read the scene TSDF. GIGA adds its
  occupancy loss: BCE over 2048 of the scene's occupancy samples (`occ/`) per target.

The split is by scene (a stable hash of its name), so no scene is in both. Each epoch writes a row of
<out>.<kind>.metrics.csv (and .rrd) and a resume file (weights and optimiser); the checkpoint (the models
issue's format, metrics in its metadata) holds the best epoch so far, by the planner-in-the-loop validation
where the caller gives one. `resume=True` continues from the resume file.
"""

from __future__ import annotations

import csv
import hashlib
import logging
import os
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from targo.core.errors import TargoError
from targo.core.storage import check_output_file
from targo.models.learning.dataset import (
    SCENE_NAME,
    load_scene,
    read_grasps,
    read_occupancy,
    read_setup,
    scene_files,
    scene_occlusion,
)
from targo.models.learning.edge_data import EdgeSamples, edge_batch
from targo.models.learning.epoch_state import EpochState, load_state, partial_path, save_state
from targo.models.learning.train_cache import cache_path, is_slim, read_cached, scene_grid, target_arrays
from targo.models.networks import checkpoints as ck
from targo.models.networks.edge_grasp import Balls, edge_loss
from targo.models.networks.point_ops import chamfer_l1
from targo.models.networks.targo_net import grasp_loss_masked
from targo.models.perception.tsdf import normalize, resample
from targo.models.planning.learned import complete_target, table_points

logger = logging.getLogger(__name__)


class TrainingError(TargoError):
    """A dataset that cannot train this model, or a resume file that does not fit."""


@dataclass
class TrainConfig:
    epochs: int = 10
    batch: int = 16
    lr: float = 2e-4
    val_fraction: float = 0.1
    max_steps: int | None = None  # per epoch, for short runs
    seed: int = 0
    device: str = "cpu"  # "cuda" where there is one; checkpoints are written on the CPU either way
    occupancy_points: int = 2048  # GIGA: occupancy queries per target
    queries: int = 64  # grasp: labelled rows decoded per target from one encoding (`batch` is targets per step)
    completed_fraction: float = 0.5  # TARGO-Net: targets that read the completion's output instead of the truth
    # targets drawn with weight (targets in their 0.1 occlusion bin)^-occlusion_balance: 0 every target once
    # per epoch, 1 every bin equally often (the paper balances per bin); in between, the rare high bins are
    # oversampled without repeating their few targets as often
    occlusion_balance: float = 0.0
    # "bf16": the networks' forward and backward under bfloat16 autocast (the loss in float32); on a CPU with
    # AMX (or a CUDA GPU) about 2-3x faster steps. "fp32" is exact float32.
    precision: str = "fp32"
    # seconds between saves of the epoch in progress (`epoch_state`), so a cut-off run loses minutes, not
    # the epoch; 0 saves after every step, None never
    save_every_s: float | None = 600.0

    def __post_init__(self):
        check_precision(self.precision)


PRECISIONS = ("fp32", "bf16")


def check_precision(precision: str) -> None:
    if precision not in PRECISIONS:
        raise TrainingError(f"unknown precision {precision!r} (known: {', '.join(PRECISIONS)})")


def is_validation(scene: str, fraction: float) -> bool:
    return int(hashlib.sha256(scene.encode()).hexdigest()[:8], 16) / 0xFFFFFFFF < fraction


def _scene_of(name: str) -> str:
    return name.split("_")[0]


# ------------------------------------------------------------------------------------------- datasets
def completion_pairs(root: Path, n_input: int, val_fraction: float):
    """(train, val) lists of (partial (n_input, 3), complete (2048, 3)) in normalised units."""

    root = Path(root)
    size = read_setup(root).size
    if is_slim(root):
        return _cached_completion_pairs(root, size, n_input, val_fraction)
    by_target: dict[str, dict] = {}
    for f in scene_files(root):
        scene, kind, tid = f.stem.rsplit("_", 2)
        by_target.setdefault(f"{scene}_{tid}", {})[kind] = f
    train: list[tuple[np.ndarray, np.ndarray]] = []
    val: list[tuple[np.ndarray, np.ndarray]] = []
    for key, files in sorted(by_target.items()):
        if "s" not in files:
            continue
        single = load_scene(files["s"])
        if "complete_target_pc" not in single:
            continue
        complete = normalize(single["complete_target_pc"], size).astype(np.float32)
        for kind in ("c", "s"):
            if kind not in files:
                continue
            partial = (single if kind == "s" else load_scene(files[kind]))["pc_depth_targ"]
            part = normalize(resample(partial, n_input), size).astype(np.float32)
            (val if is_validation(_scene_of(key), val_fraction) else train).append((part, complete))
    if not train:
        raise TrainingError(f"{root}: no completion pairs (single scenes with complete_target_pc)")
    return train, val


def _cached_completion_pairs(root: Path, size: float, n_input: int, val_fraction: float):
    """`completion_pairs` of a slim root: the same pairs, from cache/."""

    ids = {r["scene_id"] for r in read_grasps(root)}
    keys = sorted({(m["scene"], m["target"]) for m in map(SCENE_NAME.match, ids) if m})
    train: list[tuple[np.ndarray, np.ndarray]] = []
    val: list[tuple[np.ndarray, np.ndarray]] = []
    for scene, tid in keys:
        for kind in ("c", "s"):
            sid = f"{scene}_{kind}_{tid}"
            if sid not in ids:
                continue
            a = read_cached(root, sid)
            if not bool(a["has_complete"]):
                continue
            part = normalize(resample(a["partial"], n_input), size).astype(np.float32)
            complete = normalize(a["complete"], size).astype(np.float32)
            (val if is_validation(scene, val_fraction) else train).append((part, complete))
    if not train:
        raise TrainingError(f"{root}: no completion pairs (targets with a complete_target_pc)")
    return train, val


class GraspSamples:
    """The labelled grasps grouped by target scene (cluttered and single, as the paper trains), with each
    scene's inputs loaded once. Every row of a target is decoded from one encoding of its scene."""

    def __init__(
        self,
        root: Path,
        model: str,
        val_fraction: float,
        table_tokens: bool = False,
        resolution: int = 40,
        completion=None,
        observed_target: bool = False,
    ):

        self.root, self.model = Path(root), model
        self.reads = ck.MODELS[model].reads  # what this model's training reads beside the grid
        # TARGO-Net: the completion module whose output on each target's partial cloud is the second input
        # variant (the planner's hand-off), computed once per target when first read
        self.completion = completion
        # TARGO-Net w/o SC reads the target's observed points where the others read its complete surface
        self.observed_target = observed_target
        # TARGO-Net configs with table tokens see them at training as at run time
        self.table_tokens, self.resolution = table_tokens, resolution
        self.grid_resolution = ck.MODELS[model].resolution  # the stored grids are 40^3; GIGA-HR reads 60^3
        self.setup = read_setup(self.root)
        rows = read_grasps(self.root)
        if not any("_c_" in r["scene_id"] for r in rows):
            raise TrainingError(f"{root}/grasps.csv has no grasps in cluttered scenes")
        size = self.setup.size
        by_scene: dict[str, list[dict]] = {}
        for r in rows:
            by_scene.setdefault(r["scene_id"], []).append(r)
        self.labels: dict[str, dict[str, np.ndarray]] = {}
        for sid, rs in sorted(by_scene.items()):
            self.labels[sid] = {
                "pos": (np.array([[float(r[k]) for k in ("x", "y", "z")] for r in rs]) / size - 0.5).astype(np.float32),
                "rot": np.array([[float(r[k]) for k in ("qx", "qy", "qz", "qw")] for r in rs], np.float32),
                "width": (np.array([float(r["width"]) for r in rs]) / size).astype(np.float32),
                "label": np.array([float(r["label"]) for r in rs], np.float32),
            }
        self.train = [s for s in self.labels if not is_validation(_scene_of(s), val_fraction)]
        self.val = [s for s in self.labels if is_validation(_scene_of(s), val_fraction)]
        self.rows = {
            "train": sum(len(self.labels[s]["label"]) for s in self.train),
            "val": sum(len(self.labels[s]["label"]) for s in self.val),
        }
        self._cache: dict[str, dict] = {}
        self._occlusion: dict[str, float] = {}

    def occlusion(self, scene_id: str) -> float:
        """The target's occlusion level (0 for a single scene), read from its scene file once."""
        if scene_id not in self._occlusion:
            path = cache_path(self.root, scene_id) if is_slim(self.root) else self.root / "scenes" / f"{scene_id}.npz"
            self._occlusion[scene_id] = 0.0 if "_s_" in scene_id else scene_occlusion(path)
        return self._occlusion[scene_id]

    def pick(self, scene_id: str, n: int, rng: np.random.Generator | None) -> np.ndarray:
        """Up to `n` row indices of a target: its positives first (up to half, drawn when there are more),
        negatives for the rest; the first `n` rows when `rng` is None (a validation that does not change)."""
        lab = self.labels[scene_id]["label"]
        if rng is None:
            return np.arange(min(n, len(lab)))
        pos, neg = np.flatnonzero(lab > 0.5), np.flatnonzero(lab <= 0.5)
        k = min(len(pos), n // 2)
        pos = rng.choice(pos, k, replace=False) if k else pos[:0]
        neg = rng.choice(neg, min(len(neg), n - k), replace=False)
        return np.concatenate([pos, neg])

    def inputs(self, scene_id: str) -> dict:
        if scene_id in self._cache:
            return self._cache[scene_id]

        a = (
            read_cached(self.root, scene_id)
            if is_slim(self.root)
            else target_arrays(self.root, scene_id, points="points" in self.reads)
        )
        grid = a["grid"]
        if grid.shape[0] != self.grid_resolution:
            grid = scene_grid(self.root, scene_id, self.grid_resolution)
        # kept as float16 (a TSDF in [-1, 1] needs no more; the networks read it as float32): a round's
        # 20k targets hold 2.6 GB of 40^3 grids, 8.6 GB of GIGA-HR's 60^3 ones, half of float32's
        out = {"grid": grid.astype(np.float16)}
        if "occupancy" in self.reads:
            occ = read_occupancy(self.root, scene_id)
            if occ is None:
                raise TrainingError(
                    f"{self.root}: {scene_id} has no occupancy samples under occ/ (generate the "
                    "data with this version's `targo datagen`, or train --model giga-aff)"
                )
            out["occ_points"], out["occ"] = normalize(occ[0], self.setup.size).astype(np.float32), occ[1]
        if "points" in self.reads:
            size = self.setup.size
            target = resample(a["partial" if self.observed_target else "complete"], 2048)
            parts = [a["occluders"], target]
            if self.table_tokens:
                # VGN's layout puts the table at the finger depth (setup.json), as perceive_scene reads it
                parts.append(table_points(size, self.setup.table_z, self.resolution))
            out["scene"] = normalize(np.concatenate(parts), size).astype(np.float32)
            out["target"] = normalize(target, size).astype(np.float32)
            if self.completion is not None:
                done = complete_target(self.completion, a["partial"], size, self.setup.table_z)
                out["scene_completed"] = normalize(np.concatenate([parts[0], done, *parts[2:]]), size).astype(
                    np.float32
                )
                out["target_completed"] = normalize(done, size).astype(np.float32)
        self._cache[scene_id] = out
        return out


def _stack_labels(data: GraspSamples, batch: list[tuple[str, np.ndarray]], device: str):
    """(B, Q, ...) tensors of the picked rows, padded, and the (B, Q) mask of real rows."""
    import torch

    Q = max(1, max(len(idx) for _, idx in batch))
    out = {
        k: np.zeros((len(batch), Q) + data.labels[batch[0][0]][k].shape[1:], np.float32)
        for k in ("pos", "rot", "width", "label")
    }
    out["rot"][..., 3] = 1.0
    valid = np.zeros((len(batch), Q), bool)
    for b, (sid, idx) in enumerate(batch):
        for k in ("pos", "rot", "width", "label"):
            out[k][b, : len(idx)] = data.labels[sid][k][idx]
        valid[b, : len(idx)] = True
    t = {k: torch.from_numpy(v).to(device) for k, v in out.items()}
    return t["pos"], t["rot"], t["width"], t["label"], torch.from_numpy(valid).to(device)


# ------------------------------------------------------------------------------------------- steps
EDGE_MODELS = ("edge-grasp", "vn-edge-grasp")
EDGE_VAL_TARGETS = 400  # the edge networks' loss validation: each target's sample is built once, ~0.2 s
# also the checkpoint model each one writes
GRASP_MODELS = ("targo-net", "giga", "giga-hr", "giga-aff", "vgn", *EDGE_MODELS)


@dataclass
class StepOut:
    loss: Any  # the batch's loss tensor (torch loads inside the functions that use it)
    qual: np.ndarray  # predicted quality per real row
    label: np.ndarray  # its label
    occ_pred: np.ndarray | None = None  # GIGA: occupied (logit > 0) per query point
    occ_true: np.ndarray | None = None


def _grasp_batch_loss(
    net,
    data: GraspSamples,
    batch: list[tuple[str, np.ndarray]],
    device: str = "cpu",
    rng: np.random.Generator | None = None,
    occupancy_points: int = 2048,
    completed_fraction: float = 0.5,
    precision: str = "fp32",
) -> StepOut:
    """The loss of a batch of targets, each with its picked rows, all decoded from one encoding of its scene
    (class-balanced BCE, see `grasp_loss_masked`); GIGA's occupancy queries are drawn from each scene's
    samples (the first `occupancy_points` when `rng` is None, for a validation that does not change). What
    each network reads and predicts is its own `train_step`."""
    pos, rot, width, label, valid = _stack_labels(data, batch, device)
    with _autocast(device, precision):
        out = net.train_step(
            [data.inputs(sid) for sid, _ in batch],
            pos,
            device,
            rng,
            occupancy_points=occupancy_points,
            completed_fraction=completed_fraction,
        )
    loss = grasp_loss_masked(out.qual.float(), out.rot.float(), out.width.float(), label, rot, width, valid)
    if out.extra_loss is not None:
        loss = loss + out.extra_loss.float()
    v = valid.cpu().numpy()
    return StepOut(loss, out.qual.detach().float().cpu().numpy()[v], label.cpu().numpy()[v], out.occ_pred, out.occ_true)


def _autocast(device: str, precision: str):
    """bfloat16 autocast for `precision` "bf16" (matrix products and convolutions in bf16, reductions and
    the loss in float32), else a no-op context."""
    import torch

    check_precision(precision)
    return torch.autocast(device.split(":")[0], dtype=torch.bfloat16, enabled=precision == "bf16")


def occlusion_weights(levels: list[float], balance: float) -> np.ndarray | None:
    """Sampling probabilities per target: (targets in its 0.1 occlusion bin)^-balance, normalised; None for
    balance 0 (a plain permutation)."""
    if balance <= 0 or not levels:
        return None
    bins = np.minimum((np.asarray(levels, float) * 10).astype(int), 9)
    counts = np.bincount(bins, minlength=10)
    w = counts[bins].astype(float) ** -balance
    return w / w.sum()


def _batches(items: list, batch: int, rng: np.random.Generator | None, weights: np.ndarray | None = None):
    """Batches of an epoch: every item once in a random order, or (with `weights`) len(items) draws with
    replacement by those probabilities; in order when `rng` is None."""
    if rng is None:
        order = np.arange(len(items))
    elif weights is not None:
        order = rng.choice(len(items), size=len(items), replace=True, p=weights)
    else:
        order = rng.permutation(len(items))
    for i in range(0, len(items), batch):
        yield [items[j] for j in order[i : i + batch]]


def model_grid(setup, model: str) -> dict:
    """The cube a network learns on: the data's workspace, its table where the data's setup puts it, at the
    model's resolution."""
    spec = ck.MODELS.get(model)
    return {"size": setup.size, "table_z": setup.table_z, "resolution": spec.resolution if spec else 40}


class _Completion:
    """Training TARGO-Net's completion module on (partial, complete) pairs: CD-L1 on coarse and fine."""

    kind = "completion"

    def __init__(self, root: Path, net, model: str, cfg: TrainConfig):
        if net.completion is None:
            raise TrainingError(f"TARGO-Net {net.config_name} has no shape completion to train")
        self.module = net.completion
        self.train_set, self.val_set = completion_pairs(root, self.module.cfg.n_input, cfg.val_fraction)
        self.counts = {"train_samples": len(self.train_set), "val_samples": len(self.val_set)}
        self.weights = None
        self.net, self.model, self.cfg = net, model, cfg

    def loss(self, batch: list, rng: np.random.Generator, device: str):
        import torch

        part = torch.from_numpy(np.stack([b[0] for b in batch])).to(device)
        comp = torch.from_numpy(np.stack([b[1] for b in batch])).to(device)
        return self.module.loss(part, comp), len(batch)

    def validate(self, device: str) -> dict:
        return _validate("completion", self.net, self.module, self.model, self.val_set, None, self.cfg, device)


class _Grasp:
    """Training a grasp network on grasps.csv, many labels per encoding (`_grasp_batch_loss`), the epoch's
    targets drawn with the occlusion balance."""

    kind = "grasp"

    def __init__(self, root: Path, net, model: str, cfg: TrainConfig):
        grasp_cfg = net.grasp.cfg if model == "targo-net" else None
        with_completion = model == "targo-net" and net.completion is not None and cfg.completed_fraction > 0
        completion = net.completion.eval() if with_completion else None
        self.data = GraspSamples(
            root,
            model,
            cfg.val_fraction,
            table_tokens=bool(grasp_cfg and grasp_cfg.table_tokens),
            resolution=grasp_cfg.resolution if grasp_cfg else 40,
            completion=completion,
            observed_target=bool(grasp_cfg and not grasp_cfg.shape_completion),
        )
        self.train_set, self.val_set = self.data.train, self.data.val
        self.module = net.grasp if model == "targo-net" else net
        self.counts = {
            "train_targets": len(self.train_set),
            "val_targets": len(self.val_set),
            "train_samples": self.data.rows["train"],
            "val_samples": self.data.rows["val"],
        }
        self.weights = None
        if cfg.occlusion_balance > 0:
            self.weights = occlusion_weights([self.data.occlusion(t) for t in self.train_set], cfg.occlusion_balance)
        self.net, self.model, self.cfg = net, model, cfg

    def loss(self, batch: list, rng: np.random.Generator, device: str):
        cfg = self.cfg
        picked = [(sid, self.data.pick(sid, cfg.queries, rng)) for sid in batch]
        step = _grasp_batch_loss(
            self.net, self.data, picked, device, rng, cfg.occupancy_points, cfg.completed_fraction, cfg.precision
        )
        return step.loss, sum(len(i) for _, i in picked)

    def validate(self, device: str) -> dict:
        return _validate("grasp", self.net, self.module, self.model, self.val_set, self.data, self.cfg, device)


class _EdgeGrasp:
    """Training EdgeGraspNet or VN-EdgeGraspNet on the labelled edges of each target's stored view
    (`edge_data`): `batch` targets a step, up to `queries` edges of each (up to half positives)."""

    kind = "grasp"

    def __init__(self, root: Path, net, model: str, cfg: TrainConfig):
        self.data = EdgeSamples(root)
        targets = list(self.data.rows)
        self.train_set = [s for s in targets if not is_validation(_scene_of(s), cfg.val_fraction)]
        self.val_set = [s for s in targets if is_validation(_scene_of(s), cfg.val_fraction)][:EDGE_VAL_TARGETS]
        rows = {
            k: sum(len(self.data.rows[s][1]) for s in v) for k, v in (("train", self.train_set), ("val", self.val_set))
        }
        self.counts = {
            "train_targets": len(self.train_set),
            "val_targets": len(self.val_set),
            "train_samples": rows["train"],
            "val_samples": rows["val"],
        }
        self.weights = None
        if cfg.occlusion_balance > 0:
            levels = [0.0 if "_s_" in t else scene_occlusion(root / "scenes" / f"{t}.npz") for t in self.train_set]
            self.weights = occlusion_weights(levels, cfg.occlusion_balance)
        self.net, self.module, self.model, self.cfg = net, net, model, cfg

    def _step(self, batch: list, n: int, rng: np.random.Generator | None, device: str):
        """(loss, logits, labels) of the targets' picked edges; None when none of them has one."""
        import torch

        samples = [s for s in (self.data.sample(t) for t in batch) if s is not None]
        if not samples:
            return None
        picks = [_pick(s.label, n, rng) for s in samples]
        balls, label = edge_batch(samples, picks)
        balls = Balls(*(getattr(balls, f.name).to(device) for f in fields(balls)))
        with _autocast(device, self.cfg.precision):
            logits = self.net(balls).float()
        y = torch.as_tensor(label, device=device)
        return edge_loss(logits, y), logits, label

    def loss(self, batch: list, rng: np.random.Generator, device: str):
        import torch

        out = self._step(batch, self.cfg.queries, rng, device)
        if out is None:  # no labelled edge in these targets: a step that changes nothing
            return torch.zeros((), requires_grad=True, device=device), 0
        return out[0], len(out[2])

    def validate(self, device: str) -> dict:
        import torch

        losses, quals, labels = [], [], []
        with torch.no_grad():
            for b in _batches(self.val_set, self.cfg.batch, None):
                out = self._step(b, 4 * self.cfg.queries, None, device)
                if out is not None:
                    losses.append(float(out[0]) * len(b))
                    quals.append(torch.sigmoid(out[1]).cpu().numpy())
                    labels.append(out[2])
        if not labels:
            return {"val_loss": None}
        q, y = np.concatenate(quals), np.concatenate(labels) > 0.5
        recall = [float(((q > 0.5) == c)[y == c].mean()) for c in (True, False) if (y == c).any()]
        return {
            "val_loss": round(sum(losses) / len(self.val_set), 5),
            "val_accuracy": round(float(((q > 0.5) == y).mean()), 4),
            "val_balanced_accuracy": round(float(np.mean(recall)), 4),
        }


def _pick(label: np.ndarray, n: int, rng: np.random.Generator | None) -> np.ndarray:
    """Up to `n` edges: up to half positives (drawn), negatives for the rest; the first `n` without `rng`."""
    if rng is None:
        return np.arange(min(n, len(label)))
    pos, neg = np.flatnonzero(label > 0.5), np.flatnonzero(label <= 0.5)
    k = min(len(pos), max(n // 2, n - len(neg)))
    return np.concatenate([rng.choice(pos, k, replace=False), rng.choice(neg, min(len(neg), n - k), replace=False)])


@dataclass
class _Start:
    """What a training run starts from: the weights' earlier record, the other part's record (a TARGO-Net
    file keeps the part not trained now), and the metric history to go on with."""

    before: dict | None = None
    other_training: dict = field(default_factory=dict)
    other_metrics: dict = field(default_factory=dict)
    history: list = field(default_factory=list)
    trained: bool = False  # the weights are a trained network's (validated before the first epoch)


def _start(
    net, kind: str, model: str, ck_model: str, config_name: str, out: Path, resume: bool, init: Path | None
) -> _Start:
    """Load the weights the run starts from: `out`'s own (resume, completion, TARGO-Net) or `init`'s."""
    start = _Start()
    check_output_file(out, "the checkpoint")  # before any work, not after the first epoch
    if out.exists():  # a file there must be a checkpoint of this model: it is replaced, never a stranger's file
        meta, sd = ck.load_checkpoint(out, ck_model, config_name)
    if out.exists() and (resume or kind == "completion" or model == "targo-net"):
        net.load_state_dict(sd)
        old_training, old_metrics = meta.get("training", {}), meta.get("metrics", {})
        start.other_training = {k: v for k, v in old_training.items() if k in ("completion", "grasp") and k != kind}
        start.other_metrics = {k: v for k, v in old_metrics.items() if k in ("completion", "grasp") and k != kind}
        own = old_training.get(kind)
        start.before = own.get("before") if resume and isinstance(own, dict) else own
        start.trained = own is not None
        if resume:
            start.history = list(old_metrics.get(kind, {}).get("history", []))
    if init is not None and not resume:  # any checkpoint whose tensors cover the network's (load_covering)
        init_meta, sd = ck.load_checkpoint(init)
        ignored = ck.load_covering(net, sd, init)
        if ignored:
            logger.info("%s: %d tensors not in this network left out (%s ...)", init, len(ignored), ignored[0])
        start.before = init_meta.get("training", {}).get(kind)
        start.trained = True
    return start


def _take_up(out: Path, kind: str, ck_model: str, net, opt, start: _Start) -> tuple[int, int, EpochState | None]:
    """(epochs done, labels seen, the epoch in progress or None) of a run taken up with --resume: the last
    whole epoch from the resume file, then the epoch after it from its partial save where there is one."""
    resume_path = out.with_name(out.stem + ".resume.pt")
    partial = load_state(partial_path(out), kind, ck_model)
    epochs, labels_seen = 0, 0
    if resume_path.exists() or partial is None:
        epochs, labels_seen = _resume(resume_path, kind, ck_model, net, opt, start)
    if partial is None or partial.epoch != epochs:  # none, or an epoch the resume file already holds
        return epochs, labels_seen, None
    net.load_state_dict(partial.state_dict)
    opt.load_state_dict(partial.optimizer)
    start.history, start.before = list(partial.history), partial.before
    return epochs, partial.labels_seen, partial


def _resume(resume_path: Path, kind: str, ck_model: str, net, opt, start: _Start) -> tuple[int, int]:
    """Continue from the resume file: the last epoch's weights and optimiser; (epochs done, labels seen)."""
    import torch

    if not resume_path.exists():
        raise TrainingError(f"nothing to resume: {resume_path} does not exist")
    state = torch.load(resume_path, map_location="cpu", weights_only=True)
    if state.get("kind") != kind or state.get("model") != ck_model:
        raise TrainingError(f"{resume_path} is a {state.get('kind')} run of {state.get('model')}")
    if "state_dict" in state:  # the last epoch's weights (`out` holds the best epoch's)
        net.load_state_dict(state["state_dict"])
    opt.load_state_dict(state["optimizer"])
    start.history = list(state.get("history", start.history))
    return int(state["epoch"]), int(state.get("labels_seen", 0))


def train(
    kind: str,
    root: Path,
    out: Path,
    model: str = "targo-net",
    config_name: str = "lite",
    cfg: TrainConfig | None = None,
    resume: bool = False,
    progress=None,
    log=None,
    evaluate=None,
    init: Path | None = None,
) -> dict:
    """Train `kind` ("completion" or "grasp"). After every epoch: validation, a row of the metrics CSV and
    .rrd, and the resume file (weights and optimiser); `out` (a checkpoint whose metadata holds, per kind,
    the data, sample counts, settings and the metric history) is written when the epoch is the best so far.

    `init`: a checkpoint to start from instead of `out`'s or random weights (`checkpoints.load_covering`).
    `evaluate(net) -> dict` (grasp only) is the planner in the loop: its "val_gsr" decides the best epoch
    (ties: the lower val_loss); without it the lowest val_loss does. For completion the checkpoint is a
    targo-net one whose grasp part is whatever `out` held before (or untrained): the completion module
    trains alone and then travels with the grasp network.
    """
    import torch

    cfg = cfg or TrainConfig()
    torch.manual_seed(cfg.seed)
    rng, out = np.random.default_rng(cfg.seed), Path(out)
    ck_model = _checkpoint_model(kind, model)
    device = resolve_device(cfg.device)
    config_name = config_name if ck_model == "targo-net" else "default"
    net = ck.build(ck_model, config_name)
    start = _start(net, kind, model, ck_model, config_name, out, resume, init)
    job = _job(kind, model)(root, net, model, cfg)
    opt = torch.optim.Adam(job.module.parameters(), lr=cfg.lr)
    start_epoch, labels_seen, partial = _take_up(out, kind, ck_model, net, opt, start) if resume else (0, 0, None)
    if resume:
        rng = np.random.default_rng([cfg.seed, start_epoch])
    _to_device(net, opt, device)
    history, started = start.history, time.time()
    if evaluate is not None and kind == "grasp" and not resume:  # the mark: the start, trained or not
        _record_row(out, kind, history, _start_mark(job, net, evaluate, device, started), log)
    run = _EpochRun(kind, ck_model, out, net, opt, history, start.before)
    for epoch in range(start_epoch, cfg.epochs):
        run.labels_seen = labels_seen
        row = _epoch(job, epoch, rng, device, progress, started, run, partial)
        partial = None
        if evaluate is not None and kind == "grasp":
            row.update(evaluate(net))
        row["seconds"] = round(time.time() - started, 1)  # after the planner in the loop, as the epoch's end
        labels_seen += row["labels"]
        _record_row(out, kind, history, row, log)
        best = _best_epoch(history)
        if best is history[-1] or not out.exists():
            record = {"data": str(root), **job.counts, "epochs": epoch + 1, **({"init": str(init)} if init else {})}
            record.update(labels_seen=labels_seen, config=asdict(cfg), device=device, gripper=read_setup(root).gripper)
            metrics = {"last": row, "best": best, "history": history}
            _save_best(out, (kind, ck_model, config_name), net, start, record, metrics, root)
        run.end(epoch, labels_seen)
    return _result(out, history)


def _job(kind: str, model: str) -> type:
    """What trains: the completion module, an edge network, or a grid or point network's grasp heads."""
    return {"completion": _Completion, "grasp": _EdgeGrasp if model in EDGE_MODELS else _Grasp}[kind]


def _checkpoint_model(kind: str, model: str) -> str:
    """The checkpoint model a training writes: TARGO-Net's for completion, the grasp network's own."""
    if kind == "completion":
        return "targo-net"
    if model not in GRASP_MODELS:
        raise TrainingError(f"unknown model {model!r} (known: {', '.join(GRASP_MODELS)})")
    return model


def _save_best(out: Path, what: tuple[str, str, str], net, start, record: dict, metrics: dict, root: Path) -> None:
    """The best epoch's checkpoint (`what`: the part trained, the checkpoint's model and config): its
    training record (beside the other part's, and the record of the file it started from), its metrics, and
    the data's cube, which the planner rebuilds around the target."""
    kind, ck_model, config_name = what
    if start.before:
        record["before"] = start.before
    record["train_targets_over_rounds"] = ck.targets_over_rounds(record)
    ck.save_checkpoint(
        out,
        ck_model,
        _cpu_state(net),
        config_name=config_name,
        training={**start.other_training, kind: record},
        metrics={**start.other_metrics, kind: metrics},
        grid=model_grid(read_setup(root), ck_model),
    )


def _result(out: Path, history: list[dict]) -> dict:
    """What `train` returns: the file, the last row, the best epoch, the epochs trained and the start's mark."""
    marks = [row for row in history if row["epoch"] == 0]
    return {
        "checkpoint": str(out),
        "metrics": history[-1] if history else {},
        "best": _best_epoch(history),
        "epochs": len(history) - len(marks),
        "start": marks[-1] if marks else None,
    }


def _start_mark(job, net, evaluate, device: str, started: float) -> dict:
    """Epoch 0: the starting weights on the same validation as every epoch, the mark the run is to beat."""
    job.module.eval()
    row = {"epoch": 0, "steps": 0, "labels": 0, "labels_per_s": None, "train_loss": None, **job.validate(device)}
    return {**row, **evaluate(net), "seconds": round(time.time() - started, 1)}


def _record_row(out: Path, kind: str, history: list[dict], row: dict, log) -> None:
    """An epoch's row into the history, the log, the metrics CSV and the .rrd."""
    history.append(row)
    logger.info("%s epoch %d: %s", kind, row["epoch"], row)
    _append_metrics(out.with_name(f"{out.stem}.{kind}.metrics.csv"), row)
    _write_rrd(out.with_name(f"{out.stem}.{kind}.metrics.rrd"), history)
    if log:
        log(row)


def _to_device(net, opt, device: str) -> None:
    """The network and the optimiser's moments on `device`."""
    import torch

    net.to(device)
    for group in opt.state.values():
        for k, v in group.items():
            if torch.is_tensor(v):
                group[k] = v.to(device)


@dataclass
class _EpochRun:
    """What an epoch's saves of itself hold beside the steps (`epoch_state`): the run's network, optimiser,
    history and record, where to save, and when it last did."""

    kind: str
    model: str
    out: Path
    net: Any
    opt: Any
    history: list
    before: dict | None
    labels_seen: int = 0
    last_save: float = field(default_factory=time.time)

    def save(self, epoch: int, steps: int, labels: int, losses: list, rng_start: dict, rng) -> None:
        import torch

        state = EpochState(
            kind=self.kind,
            model=self.model,
            epoch=epoch,
            steps=steps,
            labels=labels,
            losses=list(losses),
            rng_start=rng_start,
            rng_now=rng.bit_generator.state,
            torch_rng=torch.get_rng_state(),
            state_dict=_cpu_state(self.net),
            optimizer=self.opt.state_dict(),
            history=list(self.history),
            labels_seen=self.labels_seen,
            before=self.before,
        )
        save_state(partial_path(self.out), state)
        self.last_save = time.time()

    def end(self, epoch: int, labels_seen: int) -> None:
        """The epoch is whole: the resume file takes the last weights and the optimiser, the partial goes."""
        import torch

        state = {"kind": self.kind, "model": self.model, "epoch": epoch + 1, "labels_seen": labels_seen}
        state |= {"history": self.history, "state_dict": _cpu_state(self.net), "optimizer": self.opt.state_dict()}
        torch.save(state, self.out.with_name(self.out.stem + ".resume.pt"))
        partial_path(self.out).unlink(missing_ok=True)


def _epoch(job, epoch: int, rng, device: str, progress, started: float, run: _EpochRun, partial) -> dict:
    """One epoch of `job` (a `_Completion` or `_Grasp`), then its validation: the metrics row. It saves
    itself every `save_every_s` (`run.save`); from a `partial` it redraws the epoch's order from the state
    the epoch began with, skips the steps done and goes on with the generators where they were."""
    import torch

    job.module.train()
    losses: list[float] = []
    steps, labels, t0 = 0, 0, time.time()
    if partial is not None:
        rng.bit_generator.state = partial.rng_start
    rng_start = rng.bit_generator.state
    batches = _batches(job.train_set, job.cfg.batch, rng, job.weights)
    if partial is not None:
        for _ in range(partial.steps):
            next(batches)
        steps, labels, losses = partial.steps, partial.labels, list(partial.losses)
        rng.bit_generator.state = partial.rng_now
        torch.set_rng_state(partial.torch_rng)
    every = job.cfg.save_every_s
    for batch in batches:
        if job.cfg.max_steps and steps >= job.cfg.max_steps:
            break
        loss, n = job.loss(batch, rng, device)
        labels += n
        run.opt.zero_grad()
        loss.backward()
        run.opt.step()
        losses.append(float(loss.detach()))
        steps += 1
        if every is not None and time.time() - run.last_save >= every:
            run.save(epoch, steps, labels, losses, rng_start, rng)
        if progress:
            progress(epoch, steps, losses[-1])
    train_s = time.time() - t0
    job.module.eval()
    return {
        "epoch": epoch + 1,
        "steps": steps,
        "labels": labels,
        "labels_per_s": round((labels - (partial.labels if partial else 0)) / max(train_s, 1e-9), 1),
        "train_loss": float(np.mean(losses)) if losses else None,
        **job.validate(device),
    }


def _cpu_state(net) -> dict:
    return {k: v.detach().cpu() for k, v in net.state_dict().items()}


def _best_epoch(history: list[dict]) -> dict | None:
    """The epoch kept in the checkpoint: the highest planner-in-the-loop val_gsr where there is one (ties:
    the lower val_loss), else the lowest val_loss (completion: the lowest CD), else the last. Epoch 0 (the
    starting weights' validation) is a mark, never kept: the file holds what this run trained."""
    history = [row for row in history if row["epoch"] > 0]
    if not history:
        return None
    return min(history, key=lambda row: (*_rank(row), -row["epoch"]))


def _rank(row: dict) -> tuple[float, float]:
    """The order of epochs, lower first: the higher val_gsr, then the lower validation loss (or CD)."""
    gsr = row.get("val_gsr")
    loss = row.get("val_loss", row.get("val_cd_l1_x1000_normalised"))
    return (-(gsr if gsr is not None else -1.0), loss if loss is not None else float("inf"))


def beats(row: dict | None, mark: dict | None) -> bool:
    """Whether epoch `row` ranks above the starting weights' `mark` by the rule that picks the kept epoch
    (a higher val GSR, or the same and a lower validation loss). True without a mark."""
    if not mark:
        return True
    return row is not None and _rank(row) < _rank(mark)


def resolve_device(device: str) -> str:
    """ "auto" is CUDA where torch sees a GPU, else the CPU; an unavailable CUDA is an error, not a fallback."""
    import torch

    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise TrainingError(f"--device {device}: torch sees no CUDA device here (use cpu or auto)")
    if device != "cpu" and not device.startswith("cuda"):
        raise TrainingError(f"unknown device {device!r} (cpu, cuda, cuda:N or auto)")
    return device


def _validate(kind, net, module, model, val_set, data, cfg: TrainConfig, device: str) -> dict:
    import torch

    if not val_set:
        return {"val_loss": None}
    with torch.no_grad():
        if kind == "completion":
            cds = []
            for b in _batches(val_set, cfg.batch, None):
                part = torch.from_numpy(np.stack([x[0] for x in b])).to(device)
                comp = torch.from_numpy(np.stack([x[1] for x in b])).to(device)
                cds += chamfer_l1(module(part)[1], comp).cpu().tolist()
            return {"val_cd_l1_x1000_normalised": round(1000 * float(np.mean(cds)), 4)}
        losses, quals, labels, inter, union = [], [], [], 0, 0
        for b in _batches(val_set, cfg.batch, None):
            picked = [(sid, data.pick(sid, 4 * cfg.queries, None)) for sid in b]
            step = _grasp_batch_loss(net, data, picked, device, None, cfg.occupancy_points)
            losses.append(float(step.loss) * len(b))
            quals.append(step.qual)
            labels.append(step.label)
            if step.occ_pred is not None:
                inter += int((step.occ_pred & step.occ_true).sum())
                union += int((step.occ_pred | step.occ_true).sum())
        q, y = np.concatenate(quals), np.concatenate(labels) > 0.5
        recall = [float(((q > 0.5) == c)[y == c].mean()) for c in (True, False) if (y == c).any()]
        out: dict[str, float | None] = {
            "val_loss": round(sum(losses) / len(val_set), 5),
            "val_accuracy": round(float(((q > 0.5) == y).mean()), 4),
            "val_balanced_accuracy": round(float(np.mean(recall)), 4),
        }
        if "occupancy" in data.reads:
            out["val_occupancy_iou"] = round(inter / union, 4) if union else None
        return out


def _write_rrd(path: Path, history: list[dict]) -> None:
    """Every epoch's numbers as rerun scalars on an `epoch` timeline (rewritten whole, then renamed)."""

    import rerun as rr

    tmp = path.with_name(path.name + ".partial")
    rec = rr.RecordingStream("targo-train")
    rec.save(str(tmp))
    for row in history:
        rec.set_time("epoch", sequence=int(row["epoch"]))
        for k, v in row.items():
            if k not in ("epoch", "steps", "seconds") and isinstance(v, (int, float)):
                rec.log(f"metrics/{k}", rr.Scalars(float(v)))
    rec.flush()
    rec.disconnect()
    os.replace(tmp, path)


def _append_metrics(path: Path, row: dict) -> None:
    new = not path.exists()
    with open(path, "a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(row))
        if new:
            w.writeheader()
        w.writerow(row)
