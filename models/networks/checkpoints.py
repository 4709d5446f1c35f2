"""Model checkpoints: one file format with the metadata needed to trust and reproduce it.

    {"format": "targo-checkpoint", "version": 1, "model": "giga", "config_name": "default", "config": {...},
     "training": {...}, "metrics": {...}, "code_version": "...", "created_at": "...",
     "sha256": "<of the weights>", "state_dict": {name: tensor}}

Files are read with `torch.load(weights_only=True)`: tensors and plain containers only, never code. The
sha256 covers every tensor's name, dtype, shape and bytes, so a changed weight is caught. Official GIGA and
VGN `.pt` files (a bare state dict) load too, through `load_official`.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import importlib
import os
from dataclasses import dataclass
from pathlib import Path

from targo.core.errors import TargoError
from targo.core.storage import check_regular_file

FORMAT = "targo-checkpoint"
VERSION = 1


class CheckpointError(TargoError):
    """A checkpoint that is missing, unreadable, tampered with, or for another model or config."""


@dataclass(frozen=True)
class ModelSpec:
    """A network the toolkit builds: where its class is, its named configs, and what its training reads of a
    target beside the scene TSDF (`grid`): "occupancy" (the scene's occupancy samples, GIGA's second loss),
    "points" (the occluders' and the target's clouds, TARGO-Net's inputs). Its loss is its own `train_step`."""

    builder: str  # module:attr
    configs: dict  # config name -> constructor keyword arguments
    reads: frozenset = frozenset({"grid"})
    resolution: int = 40  # voxels a side of the grid it reads (GIGA-HR: 60)


MODELS = {
    "giga": ModelSpec("targo.models.networks.giga:GIGA", {"default": {}}, frozenset({"grid", "occupancy"})),
    "giga-hr": ModelSpec(
        "targo.models.networks.giga:GIGA", {"default": {}}, frozenset({"grid", "occupancy"}), resolution=60
    ),
    "giga-aff": ModelSpec("targo.models.networks.giga:GIGA", {"default": {"affordance_only": True}}),
    "vgn": ModelSpec("targo.models.networks.vgn:VGN", {"default": {}}),
    "targo-net": ModelSpec(
        "targo.models.networks.targo_net:TargoNet",
        {"lite": {"config": "lite"}, "faithful": {"config": "faithful"}, "lite-no-sc": {"config": "lite-no-sc"}},
        frozenset({"grid", "points"}),
    ),
    "edge-grasp": ModelSpec("targo.models.networks.edge_grasp:EdgeGraspNet", {"default": {}}, frozenset({"edges"})),
    "vn-edge-grasp": ModelSpec(
        "targo.models.networks.edge_grasp:VNEdgeGraspNet", {"default": {}}, frozenset({"edges"})
    ),
}
# models whose authors publish one state dict per submodule, in a folder: `<file>-ckpt-<epoch>.pt`
SPLIT_OFFICIAL = ("edge-grasp", "vn-edge-grasp")


def build(model: str, config_name: str = "default"):
    """An untrained network of `model` in `config_name`."""

    if model not in MODELS:
        raise CheckpointError(f"unknown model {model!r} (known: {', '.join(sorted(MODELS))})")
    spec = MODELS[model]
    if config_name not in spec.configs:
        raise CheckpointError(f"model {model} has no config {config_name!r} (known: {', '.join(spec.configs)})")
    module, _, attr = spec.builder.partition(":")
    return getattr(importlib.import_module(module), attr)(**spec.configs[config_name])


def weights_sha256(state_dict: dict) -> str:
    """Over every tensor's name, dtype, shape and raw bytes, in name order."""
    import torch

    h = hashlib.sha256()
    bad = [k for k in state_dict if not isinstance(k, str)]
    if bad:
        raise CheckpointError(f"state dict key {bad[0]!r} is a {type(bad[0]).__name__}, not a parameter name")
    for name in sorted(state_dict):
        t = state_dict[name]
        if not isinstance(t, torch.Tensor):
            raise CheckpointError(f"state dict entry {name!r} is a {type(t).__name__}, not a tensor")
        if t.layout != torch.strided or t.is_quantized:
            raise CheckpointError(f"state dict entry {name!r} is a {t.layout} tensor, not a dense one")
        t = t.detach().cpu().contiguous().reshape(-1)
        h.update(f"{name}|{t.dtype}|{tuple(state_dict[name].shape)}|".encode())
        h.update(t.view(torch.uint8).numpy().tobytes())
    return h.hexdigest()


def code_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("targo")
    except PackageNotFoundError:  # run from a source tree that was never installed
        return "unknown"


def save_checkpoint(
    path: str | Path,
    model: str,
    state_dict: dict,
    *,
    config_name: str = "default",
    training: dict | None = None,
    metrics: dict | None = None,
    grid: dict | None = None,
) -> dict:
    """Write a checkpoint (to a temporary name, then renamed); returns its metadata. `grid` is the cube the
    network was trained on ({"size", "table_z", "resolution"}: `PlanningGrid`), which the planner places
    around the target in any cell."""

    import torch

    spec = MODELS.get(model)
    if spec is None or config_name not in spec.configs:
        raise CheckpointError(f"unknown model/config {model}/{config_name}")
    sd = {k: v.detach().cpu().clone() for k, v in state_dict.items()}
    meta = {
        "format": FORMAT,
        "version": VERSION,
        "model": model,
        "config_name": config_name,
        "config": dict(spec.configs[config_name]),
        "training": training or {},
        "metrics": metrics or {},
        **({"grid": dict(grid)} if grid else {}),
        "code_version": code_version(),
        "created_at": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "sha256": weights_sha256(sd),
    }
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save({**meta, "state_dict": sd}, tmp)
    os.replace(tmp, path)
    return _public(meta, path)


def _read(path: Path) -> dict:
    import torch

    if not path.exists():
        raise CheckpointError(f"checkpoint {str(path)!r} does not exist")
    check_regular_file(path, "checkpoint")  # a FIFO would block torch.load forever
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # a file from outside: whatever the unpickler makes of its bytes is one line
        first = str(e).strip().splitlines()[0] if str(e).strip() else ""
        raise CheckpointError(f"{path} is not a readable weights file ({type(e).__name__}: {first})") from None


def load_checkpoint(path: str | Path, model: str | None = None, config_name: str | None = None) -> tuple[dict, dict]:
    """(metadata, state dict) of a targo checkpoint, checked against its sha256 and, when given, the expected
    model and config."""
    path = Path(path)
    doc = _read(path)
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise CheckpointError(
            f"{path} is not a targo checkpoint (for an official GIGA or VGN state dict, pass --official-weights)"
        )
    if doc.get("version") != VERSION:
        raise CheckpointError(f"{path} is a targo checkpoint of version {doc.get('version')}, this reads {VERSION}")
    sd = doc.get("state_dict")
    if not isinstance(sd, dict):
        raise CheckpointError(f"{path} holds no state_dict")
    if weights_sha256(sd) != doc.get("sha256"):
        raise CheckpointError(
            f"{path}: the weights do not match their sha256: the file was changed after it was written"
        )
    name, config = doc.get("model"), doc.get("config_name")
    if not isinstance(name, str) or name not in MODELS or not isinstance(config, str):
        raise CheckpointError(
            f"{path} names model {doc.get('model')!r} / config {doc.get('config_name')!r}; known "
            f"models: {', '.join(sorted(MODELS))}"
        )
    if model is not None and doc.get("model") != model:
        raise CheckpointError(f"{path} is a {doc.get('model')} checkpoint, not {model}")
    if config_name is not None and doc.get("config_name") != config_name:
        raise CheckpointError(f"{path} is for config {doc.get('config_name')!r}, not {config_name!r}")
    if config not in MODELS[name].configs:
        raise CheckpointError(
            f"{path}: model {name} has no config {config!r} (known: {', '.join(sorted(MODELS[name].configs))})"
        )
    for key in ("training", "metrics"):
        if not isinstance(doc.get(key, {}), dict):
            raise CheckpointError(f"{path}: its {key!r} record is a {type(doc[key]).__name__}, not a table")
    return _public(doc, path), sd


def _public(doc: dict, path: Path) -> dict:
    """A checkpoint's metadata as callers read it, with one name per hash: `weights_sha256` (of the tensors,
    what the file stores as "sha256") and `file_sha256` (of the file, what sha256sum prints)."""
    meta = {k: v for k, v in doc.items() if k not in ("state_dict", "sha256")}
    return {**meta, "weights_sha256": doc["sha256"], "file_sha256": file_sha256(path)}


def file_sha256(path: Path) -> str:
    """The file's own sha256 (`sha256sum`'s), read in 1 MB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def load_model(path: str | Path, model: str | None = None, config_name: str | None = None):
    """The network of a checkpoint with its weights (strict), in eval mode, and the metadata."""
    meta, sd = load_checkpoint(path, model, config_name)
    net = build(meta["model"], meta["config_name"])
    try:
        net.load_state_dict(sd, strict=True)
    except RuntimeError as e:
        raise CheckpointError(
            f"{path} does not fit model {meta['model']}/{meta['config_name']}: {str(e).splitlines()[0]}"
        ) from None
    return net.eval(), meta


def _bare_state_dict(path: Path) -> dict:
    """A bare state dict of tensors from an outside file, DataParallel's `module.` prefix dropped."""
    import torch

    sd = _read(path)
    if (
        not isinstance(sd, dict)
        or not sd
        or not all(isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in sd.items())
    ):
        raise CheckpointError(f"{path} is not a bare state dict of tensors (parameter name -> tensor)")
    return {k[len("module.") :] if k.startswith("module.") else k: v for k, v in sd.items()}


def official_split_files(folder: Path, files: dict[str, str]) -> tuple[int, dict[str, Path]]:
    """The newest epoch in `folder` (or its `checkpoints/`) with every file of `files` (submodule -> file
    stem), as `<stem>-ckpt-<epoch>.pt`: (epoch, submodule -> path)."""
    if not folder.is_dir():
        raise CheckpointError(f"{folder} is not a folder (the authors' weights are one .pt per submodule)")
    sets: dict[int, dict[str, Path]] = {}
    for d in (folder, folder / "checkpoints"):
        for p in sorted(d.glob("*-ckpt-*.pt")) if d.is_dir() else []:
            stem, _, epoch = p.stem.rpartition("-ckpt-")
            sub = next((k for k, v in files.items() if v == stem), None)
            if sub is not None and epoch.isdigit():
                sets.setdefault(int(epoch), {})[sub] = p
    complete = [e for e, found in sets.items() if len(found) == len(files)]
    if not complete:
        names = ", ".join(f"{v}-ckpt-N.pt" for v in files.values())
        raise CheckpointError(f"{folder} holds no complete set of {names}")
    return max(complete), sets[max(complete)]


def _load_split_official(folder: Path, model: str):
    """An official EdgeGraspNet / VN-EdgeGraspNet folder: each submodule's file loaded strictly."""
    net = build(model)
    epoch, paths = official_split_files(folder, type(net).official_files)
    whole = {}
    for sub, path in paths.items():
        sd = _bare_state_dict(path)
        module = getattr(net, sub)
        why = key_mismatch(module.state_dict(), sd)
        if why:
            raise CheckpointError(f"{path} is not a {model} {sub} state dict: {why}")
        module.load_state_dict(sd, strict=True)
        whole.update({f"{sub}.{k}": v for k, v in sd.items()})
    return net.eval(), {
        "model": model,
        "config_name": "default",
        "source": f"official state dicts (epoch {epoch})",
        "weights_sha256": weights_sha256(whole),
    }


def load_official(path: str | Path, model: str):
    """An official GIGA / GIGA-Aff / VGN `.pt` (a bare state dict, strict keys), or an official EdgeGraspNet
    / VN-EdgeGraspNet folder (one state dict per submodule), as a network in eval mode."""
    path = Path(path)
    if model in SPLIT_OFFICIAL:
        return _load_split_official(path, model)
    sd = _bare_state_dict(path)
    net = build(model)
    why = key_mismatch(net.state_dict(), sd)
    if why:
        raise CheckpointError(f"{path} is not a {model} state dict: {why}")
    try:
        net.load_state_dict(sd, strict=True)
    except RuntimeError as e:
        raise CheckpointError(f"{path} is not a {model} state dict: {str(e).splitlines()[0]}") from None
    return net.eval(), {
        "model": model,
        "config_name": "default",
        "source": "official state dict",
        "weights_sha256": weights_sha256(sd),
        "file_sha256": file_sha256(path),
        # the authors trained in the 0.3 m sim cell, on the model's grid
        "grid": {"size": 0.30, "table_z": 0.05, "resolution": MODELS[model].resolution},
    }


def key_mismatch(expected: dict, given: dict) -> str:
    """What keeps `given` from loading strictly where `expected` would (empty when nothing does): missing and
    unexpected keys and wrong shapes, counted, with the first of each."""
    missing = [k for k in expected if k not in given]
    extra = [k for k in given if k not in expected]
    shapes = [k for k in expected if k in given and tuple(given[k].shape) != tuple(expected[k].shape)]
    parts = []
    if missing:
        parts.append(f"{len(missing)} missing key(s) (e.g. {missing[0]})")
    if extra:
        parts.append(f"{len(extra)} unexpected key(s) (e.g. {extra[0]})")
    if shapes:
        k = shapes[0]
        parts.append(
            f"{len(shapes)} of another shape (e.g. {k}: {list(given[k].shape)}, expected {list(expected[k].shape)})"
        )
    return ", ".join(parts)


def load_covering(net, state_dict: dict, source: str | Path) -> list[str]:
    """Load into `net` the tensors of another checkpoint that holds every one of its parameters under the
    same name and shape (GIGA's file into GIGA-HR, whose weights do not depend on the grid; TARGO-Net lite's
    into its w/o SC ablation, which lacks the completion module); returns the source's names it ignored.
    Anything short of that is one line naming the first tensor that does not fit."""
    own = net.state_dict()
    for name, tensor in own.items():
        got = state_dict.get(name)
        if got is None or tuple(got.shape) != tuple(tensor.shape):
            shape = "missing" if got is None else f"of shape {tuple(got.shape)}"
            raise CheckpointError(
                f"{source} cannot start this network: its tensor {name} is {shape}, the network's is "
                f"{tuple(tensor.shape)}"
            )
    net.load_state_dict({name: state_dict[name] for name in own})
    return sorted(set(state_dict) - set(own))


def find_checkpoints(dirs: list[Path]) -> list[tuple[Path, dict | None, str]]:
    """Every .pt / .pth under `dirs`: (path, metadata or None, note)."""
    found: list[tuple[Path, dict | None, str]] = []
    for d in dirs:
        for p in sorted(Path(d).glob("**/*.pt*")) if Path(d).is_dir() else []:
            if p.suffix not in (".pt", ".pth"):
                continue
            try:
                meta, _ = load_checkpoint(p)
                found.append((p, meta, "ok"))
            except CheckpointError as e:
                found.append((p, None, str(e)))
            except Exception as e:  # a listing reports a file it cannot read and goes on to the next
                found.append(
                    (p, None, f"{p} cannot be read: {type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}")
                )
    return found


def targets_over_rounds(record: dict | None) -> int:
    """The training targets in the data of a network's recorded rounds: each round's `train_targets`, a
    data root met in several rounds (a folder grown and trained on again) counted once, at its largest. An
    epoch draws from them with replacement (one cut short by `max_steps`, steps x batch times). A record's
    chain is its `before` entries (the round each started from)."""
    largest: dict[str, int] = {}
    for _ in range(1000):  # a file from outside may chain without end (a pickle can refer to itself)
        if not isinstance(record, dict):
            break
        n = record.get("train_targets")
        key = str(record.get("data"))
        largest[key] = max(largest.get(key, 0), n if isinstance(n, int) and n > 0 else 0)
        record = record.get("before")
    return sum(largest.values())
