"""`targo train`: completion and grasp training, checkpoints per epoch, resume, and the split by scene."""

import csv
import json

import numpy as np
import pytest
import torch
from conftest import targo

from targo.models.learning.training import TrainConfig, beats, completion_pairs, is_validation, train
from targo.models.networks import checkpoints as ck


def test_split_is_by_scene_and_stable():
    names = [f"{i:010d}" for i in range(2000)]
    val = [n for n in names if is_validation(n, 0.1)]
    assert 150 < len(val) < 250 and val == [n for n in names if is_validation(n, 0.1)]


@pytest.mark.slow  # the completion also trains, and resumes, in test_train_completion_then_grasp_then_resume
def test_completion_learns_on_one_batch(small_dataset):
    from targo.models.networks.completion import COMPLETION_CONFIGS, ShapeCompletion

    root, _ = small_dataset
    pairs, _ = completion_pairs(root, 1024, 0.0)
    torch.manual_seed(0)
    net = ShapeCompletion(COMPLETION_CONFIGS["lite"])
    part = torch.from_numpy(np.stack([p for p, _ in pairs[:4]]))
    comp = torch.from_numpy(np.stack([c for _, c in pairs[:4]]))
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    first = None
    for _ in range(25):
        loss = net.loss(part, comp)
        opt.zero_grad()
        loss.backward()
        opt.step()
        first = first if first is not None else loss.item()
    assert loss.item() < 0.6 * first


def test_train_completion_then_grasp_then_resume(small_dataset, tmp_path):
    root, _ = small_dataset
    out = tmp_path / "tn.pt"
    cfg = TrainConfig(epochs=1, batch=4, max_steps=2, val_fraction=0.5)
    r = train("completion", root, out, cfg=cfg)
    meta, sd = ck.load_checkpoint(out, "targo-net", "lite")
    assert r["epochs"] == 1 and meta["training"]["completion"]["train_samples"] > 0
    completion_before = {k: v.clone() for k, v in sd.items() if k.startswith("completion.")}
    r = train("grasp", root, out, model="targo-net", cfg=cfg)
    meta, sd = ck.load_checkpoint(out, "targo-net", "lite")
    assert set(meta["training"]) == {"completion", "grasp"} and set(meta["metrics"]) == {"completion", "grasp"}
    assert all(torch.equal(sd[k], v) for k, v in completion_before.items())  # the completion travels along
    # resume: a second epoch continues from the resume file and extends the history
    r = train(
        "grasp",
        root,
        out,
        model="targo-net",
        cfg=TrainConfig(epochs=2, batch=4, max_steps=2, val_fraction=0.5),
        resume=True,
    )
    meta, _ = ck.load_checkpoint(out)
    assert r["epochs"] == 2 and meta["metrics"]["grasp"]["best"]["epoch"] in (1, 2)
    assert len(meta["metrics"]["completion"]["history"]) == 1
    rows = list(csv.DictReader(open(tmp_path / "tn.grasp.metrics.csv")))
    assert all(float(x["labels_per_s"]) > 0 and int(x["labels"]) > int(x["steps"]) for x in rows)
    assert [int(x["epoch"]) for x in rows] == [1, 2] and (tmp_path / "tn.grasp.metrics.rrd").exists()
    assert len(list(csv.DictReader(open(tmp_path / "tn.completion.metrics.csv")))) == 1
    from targo.models.planning.registry import make_planner

    assert make_planner("targo-net", out).meta["model"] == "targo-net"
    with pytest.raises(Exception, match="nothing to resume"):
        train("grasp", root, tmp_path / "other.pt", model="vgn", cfg=cfg, resume=True)


def test_an_epoch_cut_off_is_taken_up_where_it_was_saved(small_dataset, tmp_path):
    """A run killed mid-epoch (here: interrupted after its second step of three, saving after every step) goes on with
    --resume from the partial save, from its first epoch and from a later one, and ends with the very
    weights and history of a run never cut off; the epoch's end removes the partial file."""
    root, _ = small_dataset
    cfg = TrainConfig(epochs=2, batch=2, max_steps=3, val_fraction=0.5, queries=16, save_every_s=0)
    whole = train("grasp", root, tmp_path / "whole.pt", model="vgn", cfg=cfg)

    class Cut(Exception):
        pass

    def cut_at(epoch: int, step: int):
        def progress(e, s, _loss):
            if (e, s) == (epoch, step):
                raise Cut

        return progress

    for epoch in (0, 1):
        out = tmp_path / f"cut{epoch}.pt"
        with pytest.raises(Cut):
            train("grasp", root, out, model="vgn", cfg=cfg, progress=cut_at(epoch, 2))
        assert out.with_name(out.stem + ".partial.pt").exists()
        again = train("grasp", root, out, model="vgn", cfg=cfg, resume=True)
        assert not out.with_name(out.stem + ".partial.pt").exists() and again["epochs"] == whole["epochs"] == 2
        (ma, a), (mb, b) = ck.load_checkpoint(tmp_path / "whole.pt"), ck.load_checkpoint(out)
        assert all(torch.equal(a[k], b[k]) for k in a), f"cut in epoch {epoch}"

        def rows(meta):
            return [
                {k: v for k, v in r.items() if k not in ("seconds", "labels_per_s")}
                for r in meta["metrics"]["grasp"]["history"]
            ]

        assert rows(mb) == rows(ma)


# The GIGA cases through the CLI take 90 s and 16 s: slow, so the default suite stays under 10 minutes (VGN's
# keeps the command tested; GIGA's occupancy training is tested on one batch, test_giga_learns_occupancy_on_one_batch)
@pytest.mark.parametrize(
    "model, ck_model",
    [
        pytest.param("giga", "giga", marks=pytest.mark.slow),
        pytest.param("giga-aff", "giga-aff", marks=pytest.mark.slow),
        pytest.param("vgn", "vgn", marks=pytest.mark.slow),  # the CLI trains TARGO-Net in the default suite
    ],
)
def test_train_baselines_through_the_cli(small_dataset, tmp_path, model, ck_model):
    root, _ = small_dataset
    out = tmp_path / f"{model}.pt"
    p = targo(
        "train",
        "grasp",
        "--model",
        model,
        "--data",
        root,
        "--out",
        out,
        "--epochs",
        "1",
        "--max-steps",
        "1",
        "--batch",
        "4",
        "--validation-scenes",
        "2",  # the planner in the loop runs; its size is not under test
    )
    assert p.returncode == 0, p.stderr
    meta, _ = ck.load_checkpoint(out, ck_model)
    assert set(meta["training"]) == {"grasp"}
    assert meta["grid"] == {"size": 0.3, "table_z": 0.05, "resolution": 40}  # the cube the planner places
    from targo.models.planning.registry import make_planner

    assert make_planner("giga" if model.startswith("giga") else model, out).meta["model"] == ck_model
    bad = targo("train", "grasp", "--model", "giga", "--data", tmp_path, "--out", tmp_path / "new.pt")
    assert bad.returncode != 0 and "setup.json is missing" in bad.stderr
    other = "vgn" if model.startswith("giga") else "giga"  # another model's file is not overwritten
    bad = targo("train", "grasp", "--model", other, "--data", root, "--out", out)
    assert bad.returncode != 0 and f"is a {ck_model} checkpoint, not {other}" in bad.stderr
    assert ck.load_checkpoint(out, ck_model)[0]["training"] == meta["training"]
    # a round started from that file keeps its record: the chain of rounds travels in the metadata
    nxt = tmp_path / "round2.pt"
    args = ("--data", root, "--epochs", "1", "--max-steps", "1", "--batch", "4", "--validation-scenes", "2")
    p = targo("train", "grasp", "--model", model, *args, "--init", out, "--out", nxt)
    assert p.returncode == 0, p.stderr
    record = ck.load_checkpoint(nxt, ck_model)[0]["training"]["grasp"]
    assert record["init"] == str(out) and record["before"] == meta["training"]["grasp"]
    # the same root trained on again counts once: its targets are not learned twice
    assert record["train_targets_over_rounds"] == record["train_targets"] == record["before"]["train_targets"]


@pytest.mark.slow
def test_giga_learns_occupancy_on_one_batch(small_dataset):
    """The occupancy branch: BCE over the scene's occupancy samples falls when one batch is fitted, and the
    predicted occupancy overlaps the true one far better than a constant guess."""
    from targo.models.learning.training import GraspSamples, _grasp_batch_loss

    root, _ = small_dataset
    data = GraspSamples(root, "giga", 0.0)
    rows = [(sid, data.pick(sid, 8, None)) for sid in data.train if "_c_" in sid][:4]
    torch.manual_seed(0)
    net = ck.build("giga")
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    first = None
    for _ in range(110):  # the prior (all empty) comes first, the shapes after about 80 steps
        step = _grasp_batch_loss(net, data, rows, occupancy_points=512)
        opt.zero_grad()
        step.loss.backward()
        opt.step()
        first = first if first is not None else step.loss.item()
    step = _grasp_batch_loss(net, data, rows, occupancy_points=2048)
    iou = (step.occ_pred & step.occ_true).sum() / (step.occ_pred | step.occ_true).sum()
    # twice the IoU of guessing every sample occupied (the all-empty prior scores 0): 0.38 against 0.16 with
    # the default labeller's data
    assert step.loss.item() < 0.3 * first and iou > 2 * step.occ_true.mean()


def test_giga_needs_occupancy_samples(small_dataset, tmp_path):
    import shutil

    root, _ = small_dataset
    shutil.copytree(root, tmp_path / "d", ignore=shutil.ignore_patterns("occ"))
    p = targo(
        "train",
        "grasp",
        "--model",
        "giga",
        "--data",
        tmp_path / "d",
        "--out",
        tmp_path / "g.pt",
        "--epochs",
        "1",
        "--max-steps",
        "1",
    )
    assert p.returncode != 0 and "no occupancy samples" in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "g.pt").exists()


def test_train_through_the_cli_reports_its_steps_and_validations_off_a_terminal(small_dataset, tmp_path, monkeypatch):
    """`targo train` under nohup or CI is not silent for the hours of a pass: its steps and each validation
    scene are lines on stderr (here every one: the clock moves a minute per reading), its epochs JSON rows."""
    from targo import progress

    clock = iter(range(0, 10**6, 60))
    monkeypatch.setattr(progress.time, "monotonic", lambda: float(next(clock)))
    root, _ = small_dataset
    out = tmp_path / "v.pt"
    args = ("--data", root, "--out", out, "--epochs", "1", "--max-steps", "2", "--batch", "2", "--queries", "16")
    p = targo("train", "grasp", "--model", "vgn", *args, "--validation-scenes", "1")
    assert p.returncode == 0, p.stderr
    lines = [ln.split(" (")[0] + " " + ln.split(") ", 1)[-1] for ln in p.stderr.splitlines() if ln.startswith("targo:")]
    assert lines[0] == "targo: grasp training: step 0 the start: validation scene 1/1"
    assert [ln.split(" loss ")[0] for ln in lines[1:3]] == [
        "targo: grasp training: step 1 epoch 1/1",
        "targo: grasp training: step 2 epoch 1/1",
    ]
    assert lines[3] == "targo: grasp training: step 2 epoch 1/1: validation scene 1/1" and len(lines) == 4
    rows = [json.loads(ln) for ln in p.stdout.splitlines() if ln.startswith("{")]
    assert [r["epoch"] for r in rows] == [0, 1] and all(r["val_cases"] > 0 for r in rows)


def test_unavailable_cuda_is_an_error():
    from targo.models.learning.training import TrainingError, resolve_device

    assert resolve_device("cpu") == "cpu"
    if not torch.cuda.is_available():
        assert resolve_device("auto") == "cpu"
        with pytest.raises(TrainingError, match="no CUDA"):
            resolve_device("cuda")
    with pytest.raises(TrainingError, match="unknown device"):
        resolve_device("tpu")


def test_faithful_targo_net_trains_with_its_table_tokens(small_dataset):
    """A config with table tokens sees them at training as the planner gives them at run time."""
    from targo.models.learning.training import GraspSamples

    root, _ = small_dataset
    sid = GraspSamples(root, "targo-net", 0.0).train[0]
    plain = GraspSamples(root, "targo-net", 0.0).inputs(sid)["scene"]
    with_table = GraspSamples(root, "targo-net", 0.0, table_tokens=True).inputs(sid)["scene"]
    assert len(with_table) == len(plain) + 40 * 40
    table = with_table[len(plain) :]
    assert np.allclose(table[:, 2], 0.05 / 0.3 - 0.5)  # on the table top, normalised


def test_the_best_epoch_by_the_planner_in_the_loop_is_kept(small_dataset, tmp_path):
    """The checkpoint holds the epoch whose planner-in-the-loop GSR was highest, not the last one; the
    resume file holds the last, and the metrics CSV every epoch's figure, after the untrained start's mark."""
    root, _ = small_dataset
    out = tmp_path / "v.pt"
    scores = iter([0.05, 0.5, 0.2, 0.1])
    weights = []

    def evaluate(net):
        weights.append({k: v.detach().clone() for k, v in net.state_dict().items()})
        return {"val_gsr": next(scores), "val_cases": 3}

    cfg = TrainConfig(epochs=3, batch=2, max_steps=2, val_fraction=0.5, queries=16)
    r = train("grasp", root, out, model="vgn", cfg=cfg, evaluate=evaluate)
    assert r["best"]["epoch"] == 1 and r["start"]["val_gsr"] == 0.05 and beats(r["best"], r["start"])
    _, sd = ck.load_checkpoint(out, "vgn")
    assert all(torch.equal(sd[k], v) for k, v in weights[1].items())
    assert not all(torch.equal(sd[k], v) for k, v in weights[3].items())
    last = torch.load(out.with_name("v.resume.pt"), weights_only=True)
    assert last["epoch"] == 3 and all(torch.equal(last["state_dict"][k], v) for k, v in weights[3].items())
    rows = list(csv.DictReader(open(tmp_path / "v.grasp.metrics.csv")))
    assert [float(x["val_gsr"]) for x in rows] == [0.05, 0.5, 0.2, 0.1]


def test_a_run_from_trained_weights_validates_them_first_and_never_keeps_them(small_dataset, tmp_path):
    """From `init`, epoch 0 is the starting weights on the same validation (a row of the CSV, the mark the
    run's epochs are compared with); the file holds a trained epoch even when the mark scored higher."""
    root, _ = small_dataset
    first = tmp_path / "first.pt"
    cfg = TrainConfig(epochs=1, batch=2, max_steps=1, val_fraction=0.5, queries=16)
    train("grasp", root, first, model="vgn", cfg=cfg)
    _, start_sd = ck.load_checkpoint(first, "vgn")
    scores, weights = iter([0.9, 0.4]), []

    def evaluate(net):
        weights.append({k: v.detach().clone() for k, v in net.state_dict().items()})
        return {"val_gsr": next(scores), "val_cases": 3}

    out = tmp_path / "next.pt"
    r = train("grasp", root, out, model="vgn", cfg=cfg, evaluate=evaluate, init=first)
    assert all(torch.equal(start_sd[k], v) for k, v in weights[0].items())  # epoch 0 saw the start
    assert r["start"]["val_gsr"] == 0.9 and r["start"]["steps"] == 0
    assert r["best"]["epoch"] == 1 and r["epochs"] == 1
    _, sd = ck.load_checkpoint(out, "vgn")
    assert all(torch.equal(sd[k], v) for k, v in weights[1].items())
    assert not all(torch.equal(sd[k], start_sd[k]) for k in sd)
    rows = list(csv.DictReader(open(tmp_path / "next.grasp.metrics.csv")))
    assert [(x["epoch"], float(x["val_gsr"])) for x in rows] == [("0", 0.9), ("1", 0.4)]
    assert rows[0]["train_loss"] == "" and rows[1]["train_loss"] != ""
    resumed = train(
        "grasp",
        root,
        out,
        model="vgn",
        cfg=TrainConfig(**{**vars(cfg), "epochs": 2}),
        resume=True,
        evaluate=lambda net: {"val_gsr": 0.5, "val_cases": 3},
    )
    assert resumed["start"]["val_gsr"] == 0.9 and resumed["epochs"] == 2  # no second mark on resume
    assert not beats(resumed["best"], resumed["start"])


def test_an_epoch_beats_the_start_by_the_rule_that_keeps_epochs():
    """A higher val GSR, or the same and a lower val loss; a lower GSR never, whatever its loss."""
    mark = {"epoch": 0, "val_gsr": 0.6, "val_loss": 0.27}
    assert beats({"epoch": 1, "val_gsr": 0.61, "val_loss": 0.3}, mark)
    assert beats({"epoch": 1, "val_gsr": 0.6, "val_loss": 0.23}, mark)
    assert not beats({"epoch": 1, "val_gsr": 0.6, "val_loss": 0.27}, mark)
    assert not beats({"epoch": 1, "val_gsr": 0.59, "val_loss": 0.1}, mark)
    assert not beats(None, mark) and beats({"epoch": 1, "val_gsr": 0.1}, None)


@pytest.mark.parametrize("model", ["targo-net", "giga", "vgn"])
def test_many_labels_per_pass_match_one_label_per_pass(small_dataset, model):
    """Decoding a target's rows together from one encoding gives each row the same prediction as decoding it
    alone (so the cheaper trainer learns the same function)."""
    from targo.models.learning.training import GraspSamples, _grasp_batch_loss

    root, _ = small_dataset
    data = GraspSamples(root, model, 0.0)
    sid = next(s for s in data.train if len(data.labels[s]["label"]) >= 6)
    torch.manual_seed(0)
    net = ck.build(model, "lite" if model == "targo-net" else "default").eval()
    idx = np.arange(6)
    with torch.no_grad():
        together = _grasp_batch_loss(net, data, [(sid, idx)], occupancy_points=64).qual
        alone = [_grasp_batch_loss(net, data, [(sid, idx[i : i + 1])], occupancy_points=64).qual[0] for i in range(6)]
    assert np.allclose(together, alone, atol=1e-5)


@pytest.mark.parametrize("model", ["giga", "vgn"])
def test_bf16_steps_track_the_float32_loss_and_keep_float32_weights(small_dataset, model, tmp_path):
    """`precision="bf16"`: the forward runs under bfloat16 autocast, the loss and the weights stay float32,
    and the loss is the float32 one to bf16's precision (an unknown precision is refused)."""
    from targo.models.learning.training import GraspSamples, TrainingError, _grasp_batch_loss

    root, _ = small_dataset
    data = GraspSamples(root, model, 0.0)
    rows = [(sid, data.pick(sid, 16, None)) for sid in data.train][:4]
    torch.manual_seed(0)
    net = ck.build(model)
    exact = _grasp_batch_loss(net, data, rows, occupancy_points=256)
    half = _grasp_batch_loss(net, data, rows, occupancy_points=256, precision="bf16")
    assert half.loss.dtype == torch.float32 and half.loss.requires_grad
    assert abs(half.loss.item() - exact.loss.item()) < 0.02 * exact.loss.item()
    half.loss.backward()
    assert all(
        p.dtype == torch.float32 and p.grad.dtype == torch.float32 for p in net.parameters() if p.grad is not None
    )
    with pytest.raises(TrainingError, match="unknown precision"):
        _grasp_batch_loss(net, data, rows, occupancy_points=256, precision="fp8")
    out = tmp_path / "x.pt"
    p = targo("train", "grasp", "--model", model, "--data", root, "--out", out, "--precision", "fp8")
    assert p.returncode == 2 and p.stderr.strip() == "targo: error: unknown precision 'fp8' (known: fp32, bf16)"
    assert not out.exists()


def test_class_balanced_loss_weighs_each_class_half():
    from targo.models.networks.targo_net import grasp_loss_masked

    label = torch.tensor([[1.0, 0, 0, 0, 0, 0]])
    valid = torch.tensor([[True, True, True, True, True, False]])
    rot = torch.tensor([[0.0, 0, 0, 1]]).repeat(1, 6, 1)
    width = torch.zeros(1, 6)
    # the one positive predicted at 0.5 and the negatives perfectly: half the weight on log 2
    qual = torch.tensor([[0.5, 1e-7, 1e-7, 1e-7, 1e-7, 0.9]])
    loss = grasp_loss_masked(qual, rot, width, label, rot, width, valid)
    assert abs(loss.item() - 0.5 * np.log(2)) < 1e-3  # the padded row (0.9 on a negative) counts for nothing
    qual2 = qual.clone()
    qual2[0, 1:5] = 0.5
    assert abs(grasp_loss_masked(qual2, rot, width, label, rot, width, valid).item() - np.log(2)) < 1e-3


def test_occlusion_balance_evens_out_the_bins():
    from targo.models.learning.training import _batches, occlusion_weights

    # 900 targets in [0, 0.1), 90 in [0.5, 0.6), 10 in [0.8, 0.9): drawn by bin, each bin equally often at 1
    levels = [0.05] * 900 + [0.55] * 90 + [0.85] * 10
    assert occlusion_weights(levels, 0.0) is None
    rng = np.random.default_rng(0)
    for balance, expected in ((1.0, (1 / 3, 1 / 3, 1 / 3)), (0.5, np.array([30, 9.49, 3.16]) / 42.65)):
        w = occlusion_weights(levels, balance)
        drawn = np.concatenate([b for _ in range(20) for b in _batches(list(range(1000)), 50, rng, w)])
        share = [np.mean(drawn < 900), np.mean((drawn >= 900) & (drawn < 990)), np.mean(drawn >= 990)]
        assert len(drawn) == 20 * 1000 and np.allclose(share, expected, atol=0.02), (balance, share)
    plain = np.concatenate(list(_batches(list(range(1000)), 64, rng)))
    assert sorted(plain) == list(range(1000))  # without weights: every target once per epoch


def test_grasp_samples_read_each_targets_occlusion(small_dataset):
    from targo.models.learning.training import GraspSamples

    root, _ = small_dataset
    data = GraspSamples(root, "vgn", 0.0)
    levels = {s: data.occlusion(s) for s in data.train}
    assert all(v == 0.0 for s, v in levels.items() if "_s_" in s)
    clutter = [v for s, v in levels.items() if "_c_" in s]
    assert clutter and all(0.0 <= v <= 1.0 for v in clutter) and any(v > 0 for v in clutter)


def test_a_slim_root_gives_the_trainers_the_same_inputs(small_dataset, tmp_path):
    from targo.models.learning.training import GraspSamples

    root, _ = small_dataset
    slim = tmp_path / "slim"
    p = targo("dataset", "slim", root, "--out", slim)
    assert p.returncode == 0, p.stderr
    report = json_of(p.stdout)
    assert report["written"] == report["targets"] > 0 and not (slim / "scenes").exists()
    assert report["cache_bytes"] * 4 < report["scene_bytes"]
    again = targo("dataset", "slim", root, "--out", slim)  # resumes: nothing left to write
    assert again.returncode == 0 and json_of(again.stdout)["written"] == 0
    for model in ("targo-net", "giga", "vgn"):
        full, cached = GraspSamples(root, model, 0.5), GraspSamples(slim, model, 0.5)
        assert full.train == cached.train and full.val == cached.val
        for sid in full.train + full.val:
            a, b = full.inputs(sid), cached.inputs(sid)
            assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a), (model, sid)
            assert full.occlusion(sid) == cached.occlusion(sid)
    pairs_full, pairs_slim = completion_pairs(root, 1024, 0.5), completion_pairs(slim, 1024, 0.5)
    for x, y in zip(pairs_full, pairs_slim):
        assert len(x) == len(y) > 0 and all(np.array_equal(u, v) for pu, pv in zip(x, y) for u, v in zip(pu, pv))
    bad = targo("dataset", "slim", slim, "--out", tmp_path / "again")
    assert bad.returncode != 0 and "already a slim root" in bad.stderr and "Traceback" not in bad.stderr
    full_info, slim_info = (json.loads(targo("dataset", "info", r, "--json").stdout) for r in (root, slim))
    assert slim_info["format"] == "slim" and slim_info["sources"] == [str(root)]
    for key in ("grasps", "positives", "grasps_by_kind", "size", "image", "occupancy_files"):
        assert slim_info[key] == full_info[key], key
    assert 0 < slim_info["targets"] <= full_info["targets"] and sum(slim_info["occlusion_histogram"].values()) > 0
    table = targo("dataset", "info", slim)
    assert table.returncode == 0 and "a slim training root" in table.stdout, table.stderr
    twice = targo("dataset", "slim", root, root, "--out", tmp_path / "twice")
    assert twice.returncode != 0 and "named twice" in twice.stderr and "Traceback" not in twice.stderr


@pytest.mark.slow  # generates a scene of its own (about 40 s); the slim root's inputs are tested above
def test_a_slim_root_joins_datagen_runs(small_dataset, tmp_path):
    from targo.models.learning.datagen import DatagenConfig, generate
    from targo.models.learning.training import GraspSamples

    root, _ = small_dataset
    other = tmp_path / "seed2"
    generate(other, 1, seed=2, workers=1, cfg=DatagenConfig(candidates=6, antipodal_candidates=2))
    p = targo("dataset", "slim", root, other, "--out", tmp_path / "joined")
    assert p.returncode == 0, p.stderr
    joined = GraspSamples(tmp_path / "joined", "vgn", 0.0)
    parts = [GraspSamples(r, "vgn", 0.0) for r in (root, other)]
    assert sorted(joined.train) == sorted(parts[0].train + parts[1].train)
    assert joined.rows["train"] == parts[0].rows["train"] + parts[1].rows["train"]
    sid = parts[1].train[0]
    assert np.array_equal(joined.inputs(sid)["grid"], parts[1].inputs(sid)["grid"])


def json_of(text: str) -> dict:
    import json

    return json.loads(text)
