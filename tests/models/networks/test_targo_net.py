"""TARGO-Net: shapes, padding and point order not changing outputs, the symmetric quaternion loss, the point
operations, the completion module, checkpoints, and a simulated trial with --planner targo-net."""

import csv
import hashlib
import json

import numpy as np
import pytest
import torch
from conftest import targo
from scipy.spatial.transform import Rotation

from targo.models.networks import checkpoints as ck
from targo.models.networks.completion import COMPLETION_CONFIGS, ShapeCompletion
from targo.models.networks.point_ops import chamfer_l1, farthest_point_sample, gather, knn
from targo.models.networks.targo_net import (
    GRASP_CONFIGS,
    TargoGraspNet,
    TargoNet,
    grasp_loss,
    quantize,
    quaternion_loss,
)


def _clouds(seed=0, n_scene=1500, n_target=600):
    g = torch.Generator().manual_seed(seed)
    scene = torch.rand(1, n_scene, 3, generator=g) * 0.8 - 0.4
    target = torch.rand(1, n_target, 3, generator=g) * 0.1
    return scene, target


@pytest.mark.parametrize("config", ["lite", "faithful"])
def test_grasp_net_shapes_padding_and_order(config):
    torch.manual_seed(0)
    net = TargoGraspNet(GRASP_CONFIGS[config]).eval()
    scene, target = _clouds()
    ones = lambda x: torch.ones(x.shape[:2], dtype=torch.bool)  # noqa: E731
    q = torch.rand(1, 300, 3) - 0.5
    with torch.inference_mode():
        qual, rot, width = net(scene, ones(scene), target, ones(target), q)
        assert qual.shape == (1, 300) and rot.shape == (1, 300, 4) and width.shape == (1, 300)
        assert torch.allclose(rot.norm(dim=2), torch.ones(1, 300), atol=1e-5)
        # padding points (valid False), wherever they are, change nothing
        junk = torch.rand(1, 400, 3) - 0.5
        scene_p = torch.cat([scene[:, :700], junk, scene[:, 700:]], dim=1)
        valid_p = torch.cat(
            [
                torch.ones(1, 700, dtype=torch.bool),
                torch.zeros(1, 400, dtype=torch.bool),
                torch.ones(1, 800, dtype=torch.bool),
            ],
            dim=1,
        )
        padded = net(scene_p, valid_p, target, ones(target), q)
        # the order of the input points changes nothing
        perm_s, perm_t = torch.randperm(scene.shape[1]), torch.randperm(target.shape[1])
        shuffled = net(scene[:, perm_s], ones(scene), target[:, perm_t], ones(target), q)
        # a batch of two with different token counts (padded tokens, masked in attention) gives the same
        both = net(
            torch.cat([scene, scene_p[:, :1500]]),
            torch.cat([ones(scene), valid_p[:, :1500]]),
            torch.cat([target, target]),
            torch.cat([ones(target), ones(target)]),
            torch.cat([q, q]),
        )
    for a, b, c, d in zip((qual, rot, width), padded, shuffled, both):
        assert torch.allclose(a, b, atol=1e-5) and torch.allclose(a, c, atol=1e-5)
        assert torch.allclose(a, d[:1], atol=1e-5)


def test_quantize_means_per_voxel():
    pts = torch.tensor([[[-0.5, -0.5, -0.5], [-0.49, -0.49, -0.49], [0.49, 0.49, 0.49], [0.0, 0.0, 0.0]]])
    feats = torch.tensor([[[1.0], [3.0], [5.0], [7.0]]])
    tok, coords, pad = quantize(pts, feats, torch.tensor([[True, True, True, False]]))
    assert coords[0].tolist() == [[0, 0, 0], [39, 39, 39]] and tok[0, :, 0].tolist() == [2.0, 5.0]
    assert not pad.any()


def test_quaternion_loss_is_symmetric_under_the_jaw_turn():
    R = Rotation.random(50, random_state=1)
    q = torch.tensor(R.as_quat(), dtype=torch.float64)
    turned = torch.tensor((R * Rotation.from_euler("z", np.pi)).as_quat(), dtype=torch.float64)
    assert torch.allclose(quaternion_loss(q, q), torch.zeros(50, dtype=torch.float64), atol=1e-12)
    assert torch.allclose(quaternion_loss(turned, q), torch.zeros(50, dtype=torch.float64), atol=1e-12)
    assert torch.allclose(quaternion_loss(-q, q), torch.zeros(50, dtype=torch.float64), atol=1e-12)  # same rotation
    other = torch.tensor((R * Rotation.from_euler("z", np.pi / 2)).as_quat(), dtype=torch.float64)
    assert (quaternion_loss(other, q) > 0.2).all()  # a quarter turn is another grasp
    label = torch.tensor([1.0, 0.0], dtype=torch.float64)
    loss = grasp_loss(
        torch.tensor([0.7, 0.2], dtype=torch.float64),
        q[:2],
        torch.tensor([0.1, 0.1]).double(),
        label,
        q[:2],
        torch.tensor([0.1, 0.5]).double(),
    )
    expected = (-np.log(0.7) - np.log(0.8)) / 2  # rotation and width count only for the positive, both exact
    assert loss.item() == pytest.approx(expected, rel=1e-9)


def test_point_ops():
    g = torch.Generator().manual_seed(0)
    pts = torch.rand(2, 500, 3, generator=g)
    idx = farthest_point_sample(pts, 32)
    assert idx.shape == (2, 32) and all(len(set(i.tolist())) == 32 for i in idx)
    chosen = gather(pts, idx)
    # each FPS point is the farthest from those before it: spread exceeds a random subset's
    d_fps = torch.cdist(chosen, chosen) + torch.eye(32) * 9
    d_rand = torch.cdist(pts[:, :32], pts[:, :32]) + torch.eye(32) * 9
    assert (d_fps.min(dim=2).values.min(dim=1).values > d_rand.min(dim=2).values.min(dim=1).values).all()
    valid = torch.zeros(2, 500, dtype=torch.bool)
    valid[:, 100:200] = True
    assert ((farthest_point_sample(pts, 20, valid) >= 100) & (farthest_point_sample(pts, 20, valid) < 200)).all()
    nn_idx = knn(pts[:, :5], pts, 3)
    assert (nn_idx[:, :, 0] == torch.arange(5)).all()  # a point is its own nearest neighbour
    assert torch.allclose(chamfer_l1(pts, pts), torch.zeros(2))
    shifted = pts + torch.tensor([0.01, 0.0, 0.0])
    assert chamfer_l1(pts, shifted).max() <= 0.01 + 1e-6


@pytest.mark.parametrize("config", ["lite", "faithful"])
def test_completion_shapes_and_loss(config):
    cfg = COMPLETION_CONFIGS[config]
    torch.manual_seed(0)
    net = ShapeCompletion(cfg)
    partial = torch.rand(2, cfg.n_input, 3) * 0.1
    coarse, fine = net(partial)
    assert coarse.shape == (2, cfg.n_queries, 3) and fine.shape == (2, cfg.n_output, 3) and cfg.n_output == 2048
    loss = net.loss(partial, torch.rand(2, 2048, 3) * 0.1)
    loss.backward()
    assert loss.item() > 0 and net.fold[0].weight.grad is not None
    with torch.inference_mode():
        assert torch.isfinite(net.eval()(partial)[1]).all()


def test_targo_net_checkpoints(tmp_path):
    net = TargoNet("lite")
    ck.save_checkpoint(tmp_path / "tn.pt", "targo-net", net.state_dict(), config_name="lite")
    back, meta = ck.load_model(tmp_path / "tn.pt", "targo-net", "lite")
    assert meta["config"] == {"config": "lite"} and isinstance(back, TargoNet)
    assert {k.split(".")[0] for k in back.state_dict()} == {"completion", "grasp"}
    with pytest.raises(ck.CheckpointError, match="not 'faithful'"):
        ck.load_model(tmp_path / "tn.pt", "targo-net", "faithful")
    with pytest.raises(ck.CheckpointError, match="does not fit model targo-net/faithful"):
        doc = torch.load(tmp_path / "tn.pt", weights_only=True)
        doc["config_name"] = "faithful"  # relabelled: the weights are lite's
        torch.save(doc, tmp_path / "relabelled.pt")
        ck.load_model(tmp_path / "relabelled.pt")


def _pipeline_checkpoint(path):
    """A TARGO-Net lite file of random weights but for the heads' output layers: one quality (0.95),
    straight-down grasps and 4.5 cm widths, so grasps get through the width gate."""
    torch.manual_seed(0)
    net = TargoNet("lite")
    with torch.no_grad():
        net.grasp.decoder_width.fc_out.bias.fill_(0.15)
        net.grasp.decoder_rot.fc_out.weight.zero_()
        net.grasp.decoder_rot.fc_out.bias.copy_(torch.tensor([1.0, 0, 0, 0]))  # pi about x: pointing down
        net.grasp.decoder_qual.fc_out.weight.zero_()
        net.grasp.decoder_qual.fc_out.bias.fill_(3.0)
    ck.save_checkpoint(
        path,
        "targo-net",
        net.state_dict(),
        config_name="lite",
        training={"note": "random weights, made by the test suite"},
    )
    return path


def test_run_trial_with_targo_net(tmp_path, rerun_env):
    """End to end in the sim with a checkpoint made here: random weights, except the heads' output layers,
    set to one quality (0.95), straight-down grasps and 4.5 cm widths, so grasps get through the width gate
    and some through the hand collision check. It tests the pipeline, not grasping skill."""
    path = _pipeline_checkpoint(tmp_path / "targo-net-test.pt")
    none = dict(rerun_env, TARGO_CHECKPOINTS=str(tmp_path / "none"))
    no = targo("run-trial", "--planner", "targo-net", "--logs", tmp_path / "logs", cwd=tmp_path, env=none)
    assert no.returncode != 0 and "needs trained weights" in no.stderr
    args = (
        "--planner",
        "targo-net",
        "--checkpoint",
        path,
        "--logs",
        tmp_path / "logs",
        "--seed",
        "3",
        "--level",
        "easy",
    )
    p = targo("run-trial", *args, cwd=tmp_path, env=rerun_env)
    assert p.returncode == 0, p.stderr
    with open(tmp_path / "logs" / "default" / "trials.csv", newline="") as f:
        (row,) = list(csv.DictReader(f))
    assert row["planner"] == "targo-net" and row["failure_reason"] != "no grasp", row
    assert "plan" in json.loads(row["stage_timings"])
    # provenance: the row names the weights (path and sha256), and so does the recording
    meta = ck.load_checkpoint(path)[0]
    assert json.loads(row["checkpoint"]) == {
        "path": str(path.resolve()),
        "weights_sha256": meta["weights_sha256"],
        "file_sha256": meta["file_sha256"],
    }
    assert meta["file_sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()  # what sha256sum prints
    from rerun.chunk import RrdReader

    rrd = tmp_path / "logs" / "default" / row["recording"]
    chunks = list(RrdReader(str(rrd)).store().stream().collect().stream())
    paths = {str(c.entity_path) for c in chunks}
    assert "/world/task/completed_target" in paths and "/planner" in paths


def test_shipped_checkpoints_load_and_plan(tmp_path, rerun_env):
    """The repository's checkpoints: found without --checkpoint, their metadata say what they saw."""
    from targo.models.planning.registry import CHECKPOINT_DIRS

    shipped = CHECKPOINT_DIRS[1]
    for name, model in (("targo-net-lite.pt", "targo-net"), ("giga.pt", "giga"), ("vgn.pt", "vgn")):
        meta, _ = ck.load_checkpoint(shipped / name, model)
        assert meta["grid"] == {"size": 0.3, "table_z": 0.05, "resolution": 40}  # the sim cube they learned on
        grasp = meta["training"]["grasp"]
        # trained by the many-labels trainer, kept by the planner in the loop
        assert grasp["labels_seen"] > 100_000 and grasp["train_targets"] > 1000
        assert meta["metrics"]["grasp"]["best"]["val_gsr"] is not None
        if model == "giga":  # GIGA's occupancy decoder was trained
            assert meta["metrics"]["grasp"]["best"]["val_occupancy_iou"] > 0.3
    env = {k: v for k, v in rerun_env.items() if k != "TARGO_CHECKPOINTS"}
    for planner in ("targo-net", "giga", "vgn"):
        p = targo(
            "run-trial",
            "--planner",
            planner,
            "--logs",
            tmp_path / "logs",
            "--seed",
            "1",
            "--level",
            "easy",
            "--no-record",
            "--protocol",
            planner,
            cwd=tmp_path,
            env=env,
        )
        assert p.returncode == 0, p.stderr
        with open(tmp_path / "logs" / planner / "trials.csv", newline="") as f:
            (row,) = list(csv.DictReader(f))
        assert row["planner"] == planner and row["outcome"] in ("success", "failure")


def test_targo_net_without_shape_completion_trains_and_plans_on_the_observed_target(small_dataset, tmp_path, sim_cell):
    """The paper's w/o SC ablation (`--config lite-no-sc`): no completion module in the network or the file,
    the training reads the target's observed points where lite reads its complete surface, and the planner
    plans on the observed points and completes nothing."""
    from scenes import plan_scene

    from targo.models.learning.train_cache import target_arrays
    from targo.models.learning.training import GraspSamples, TrainConfig, train
    from targo.models.networks import checkpoints as ck
    from targo.models.perception.tsdf import normalize, resample
    from targo.models.planning.registry import make_planner

    net = ck.build("targo-net", "lite-no-sc")
    assert net.completion is None and not any(k.startswith("completion.") for k in net.state_dict())
    root, _ = small_dataset
    sid = GraspSamples(root, "targo-net", 0.5).train[0]
    a = target_arrays(root, sid)
    observed = GraspSamples(root, "targo-net", 0.5, observed_target=True).inputs(sid)["target"]
    assert np.allclose(observed, normalize(resample(a["partial"], 2048), 0.3).astype(np.float32))
    out = tmp_path / "no-sc.pt"
    cfg = TrainConfig(epochs=1, batch=2, max_steps=1, val_fraction=0.5, queries=16)
    train("grasp", root, out, model="targo-net", config_name="lite-no-sc", cfg=cfg)
    meta, _ = ck.load_checkpoint(out, "targo-net", "lite-no-sc")
    assert meta["training"]["grasp"]["train_targets"] > 0
    with pytest.raises(Exception, match="no shape completion"):
        train("completion", root, tmp_path / "c.pt", model="targo-net", config_name="lite-no-sc", cfg=cfg)
    _, obs, _ = plan_scene(sim_cell, 1)
    planner = make_planner("targo-net-no-sc", out)
    plan = planner.plan(obs)
    assert plan.completed is None and planner.name == "targo-net-no-sc"
    assert {g.info["planner"] for g in plan.grasps} <= {"targo-net-no-sc"}


def test_the_ablation_s_file_is_its_own_planner_s_never_targo_net_s(tmp_path, monkeypatch):
    """A w/o SC file beside the shipped ones is found by `targo-net-no-sc` and never by `targo-net`'s default
    (it would otherwise win as the newest TARGO-Net file); each planner refuses the other's file by name."""
    from targo.models.networks import checkpoints as ck
    from targo.models.planning.registry import NoCheckpointError, make_planner

    no_sc, lite = tmp_path / "only" / "no-sc.pt", tmp_path / "both" / "lite.pt"

    def save(path, config):
        path.parent.mkdir(exist_ok=True)
        ck.save_checkpoint(path, "targo-net", ck.build("targo-net", config).state_dict(), config_name=config)

    save(no_sc, "lite-no-sc")
    save(lite, "lite")
    monkeypatch.setenv("TARGO_CHECKPOINTS", str(no_sc.parent))
    with pytest.raises(NoCheckpointError) as e:
        make_planner("targo-net")
    assert "--official-weights" not in str(e.value)  # TARGO-Net's authors publish none
    assert make_planner("targo-net-no-sc").provenance()["path"] == str(no_sc.resolve())
    save(lite.parent / "no-sc-newer.pt", "lite-no-sc")
    monkeypatch.setenv("TARGO_CHECKPOINTS", str(lite.parent))
    assert make_planner("targo-net").provenance()["path"] == str(lite.resolve())
    with pytest.raises(
        ck.CheckpointError, match=r"lite-no-sc\) checkpoint; planner targo-net takes targo-net \(lite, faithful\)"
    ):
        make_planner("targo-net", no_sc)
    with pytest.raises(ck.CheckpointError, match="planner targo-net-no-sc takes"):
        make_planner("targo-net-no-sc", lite)
