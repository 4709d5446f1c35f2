"""GIGA and VGN (official key names and shapes), the exact speed-ups, grasp sampling on hand-built volumes,
checkpoints, and the learned planners in a simulated trial."""

import csv
import json

import numpy as np
import pytest
import torch
from conftest import targo

from targo.core.workspace import Workspace
from targo.models.networks import checkpoints as ck
from targo.models.networks.convonet import query_grid
from targo.models.networks.giga import GIGA
from targo.models.networks.vgn import VGN
from targo.models.planning.grasp_sampling import SamplingConfig, query_mask, select_grasps, target_shell
from targo.models.planning.learned import giga_volumes


def official_giga_keys(affordance_only=False) -> dict:
    """GIGA's state-dict names and shapes as the official code has them, written out independently."""
    keys = {"encoder.conv_in.weight": (32, 1, 3, 3, 3), "encoder.conv_in.bias": (32,)}
    down = [((32, 32), (32, 32)), ((64, 32), (64, 64)), ((128, 64), (128, 128))]
    for i, (c1, c2) in enumerate(down):
        keys[f"encoder.unet.down_convs.{i}.conv1.weight"] = (*c1, 3, 3)
        keys[f"encoder.unet.down_convs.{i}.conv1.bias"] = (c1[0],)
        keys[f"encoder.unet.down_convs.{i}.conv2.weight"] = (*c2, 3, 3)
        keys[f"encoder.unet.down_convs.{i}.conv2.bias"] = (c2[0],)
    for i, (up, c1, c2) in enumerate([((128, 64), (64, 128), (64, 64)), ((64, 32), (32, 64), (32, 32))]):
        keys[f"encoder.unet.up_convs.{i}.upconv.weight"] = (*up, 2, 2)
        keys[f"encoder.unet.up_convs.{i}.upconv.bias"] = (up[1],)
        keys[f"encoder.unet.up_convs.{i}.conv1.weight"] = (*c1, 3, 3)
        keys[f"encoder.unet.up_convs.{i}.conv1.bias"] = (c1[0],)
        keys[f"encoder.unet.up_convs.{i}.conv2.weight"] = (*c2, 3, 3)
        keys[f"encoder.unet.up_convs.{i}.conv2.bias"] = (c2[0],)
    keys["encoder.unet.conv_final.weight"] = (32, 32, 1, 1)
    keys["encoder.unet.conv_final.bias"] = (32,)
    decoders = {"decoder_qual": 1, "decoder_rot": 4, "decoder_width": 1}
    if not affordance_only:
        decoders["decoder_tsdf"] = 1
    for d, out in decoders.items():
        keys[f"{d}.fc_p.weight"], keys[f"{d}.fc_p.bias"] = (32, 3), (32,)
        for i in range(5):
            keys[f"{d}.fc_c.{i}.weight"], keys[f"{d}.fc_c.{i}.bias"] = (32, 96), (32,)
            for fc in ("fc_0", "fc_1"):
                keys[f"{d}.blocks.{i}.{fc}.weight"], keys[f"{d}.blocks.{i}.{fc}.bias"] = (32, 32), (32,)
        keys[f"{d}.fc_out.weight"], keys[f"{d}.fc_out.bias"] = (out, 32), (out,)
    return keys


def official_vgn_keys() -> dict:
    shapes = {
        "encoder.conv1": (16, 1, 5),
        "encoder.conv2": (32, 16, 3),
        "encoder.conv3": (64, 32, 3),
        "decoder.conv1": (64, 64, 3),
        "decoder.conv2": (32, 64, 3),
        "decoder.conv3": (16, 32, 5),
        "conv_qual": (1, 16, 5),
        "conv_rot": (4, 16, 5),
        "conv_width": (1, 16, 5),
    }
    keys = {}
    for name, (o, i, k) in shapes.items():
        keys[f"{name}.weight"], keys[f"{name}.bias"] = (o, i, k, k, k), (o,)
    return keys


@pytest.mark.parametrize(
    "model, keys",
    [("giga", official_giga_keys()), ("giga-aff", official_giga_keys(True)), ("vgn", official_vgn_keys())],
)
def test_official_state_dicts_load_strictly(tmp_path, model, keys):
    assert len(keys) == {"giga": 164, "giga-aff": 130, "vgn": 18}[model]
    g = torch.Generator().manual_seed(0)
    sd = {k: torch.randn(shape, generator=g) for k, shape in keys.items()}
    torch.save(sd, tmp_path / f"{model}.pt")
    net, meta = ck.load_official(tmp_path / f"{model}.pt", model)
    assert {k: tuple(v.shape) for k, v in net.state_dict().items()} == keys
    assert all(torch.equal(net.state_dict()[k], v) for k, v in sd.items())
    sd.pop(next(iter(sd)))
    torch.save(sd, tmp_path / "short.pt")
    with pytest.raises(ck.CheckpointError, match=f"not a {model} state dict"):
        ck.load_official(tmp_path / "short.pt", model)


def test_output_shapes_and_ranges():
    torch.manual_seed(0)
    tsdf = torch.rand(2, 40, 40, 40)
    p = torch.rand(2, 100, 3) - 0.5
    q, r, w, occ = GIGA()(tsdf, p, p[:, :7])
    assert q.shape == (2, 100) and r.shape == (2, 100, 4) and w.shape == (2, 100) and occ.shape == (2, 7)
    assert (q >= 0).all() and (q <= 1).all() and torch.allclose(r.norm(dim=2), torch.ones(2, 100))
    assert len(GIGA(affordance_only=True)(tsdf, p, p)) == 3
    q, r, w = VGN()(tsdf)
    assert q.shape == (2, 40, 40, 40) and r.shape == (2, 4, 40, 40, 40) and w.shape == (2, 40, 40, 40)
    grid = query_grid()
    assert grid.shape == (64000, 3) and grid[0].tolist() == [-0.5, -0.5, -0.5]
    assert grid[1].tolist() == pytest.approx([-0.5, -0.5, -0.5 + 1 / 40])


def test_vgn_in_channels_last_layout_computes_what_the_plain_layout_does():
    """VGN keeps its weights and input channels-last (oneDNN's fast layout); the outputs equal the same
    weights' in the plain contiguous layout, and its state dict still loads into a fresh VGN."""
    net = _trained_looking(VGN())
    assert net.conv_qual.weight.is_contiguous(memory_format=torch.channels_last_3d)
    plain = VGN().eval()
    plain.load_state_dict(net.state_dict())
    plain.to(memory_format=torch.contiguous_format)
    assert plain.conv_qual.weight.is_contiguous()
    tsdf = torch.rand(2, 40, 40, 40)
    with torch.no_grad():
        for a, b in zip(net(tsdf), plain(tsdf)):  # float32 sums in another order: equal to rounding
            assert torch.allclose(a, b, atol=1e-4)


def _trained_looking(net):
    """Random weights, with the zero-initialised residual layers made nonzero so every path is exercised."""
    torch.manual_seed(1)
    with torch.no_grad():
        for prm in net.parameters():
            prm.copy_(torch.randn_like(prm) * 0.05)
    return net.eval()


def test_speed_ups_give_identical_grasps():
    net = _trained_looking(GIGA(affordance_only=True))
    rng = np.random.default_rng(0)
    tsdf = rng.random((40, 40, 40)).astype(np.float32)
    plain = giga_volumes(net, tsdf, fast=False)
    target = np.zeros((40, 40, 40))
    target[15:25, 15:25, 8:20] = 0.9  # an observed target block
    valid = target > 0
    from scipy import ndimage

    valid = ndimage.binary_dilation(valid, iterations=2)
    mask = query_mask(valid)
    assert mask.sum() < 0.3 * mask.size  # far fewer queries
    fast = giga_volumes(net, tsdf, mask, fast=True)
    for a, b in zip(plain, fast):
        assert np.allclose(a[mask], b[mask], atol=1e-5)
    from targo.models.planning.grasp_sampling import prepare_quality

    loose = SamplingConfig(width_range=(-10.0, 10.0))  # random weights: any width
    th = float(np.quantile(prepare_quality(plain[0], plain[2], valid, loose)[valid], 0.9))
    for cfg in (
        SamplingConfig(width_range=(-10.0, 10.0), threshold=th, force_best=False),
        SamplingConfig(width_range=(-10.0, 10.0), threshold=th, nms_size=1, max_grasps=10_000, force_best=False),
    ):
        ga = select_grasps(*plain, Workspace(), valid, cfg)
        gb = select_grasps(*fast, Workspace(), valid, cfg)
        assert [g.info["voxel"] for g in ga] == [g.info["voxel"] for g in gb]
        assert np.allclose([g.score for g in ga], [g.score for g in gb], atol=1e-6)
        assert all(np.allclose(a.T_task_grasp, b.T_task_grasp, atol=1e-5) for a, b in zip(ga, gb))
    assert len(ga) > 100  # without NMS: every voxel above the threshold


def test_sampling_on_hand_built_volumes():
    R = 40
    qual = np.zeros((R, R, R))
    rot = np.tile([0.0, 0.0, 0.0, 1.0], (R, R, R, 1))
    width = np.full((R, R, R), 0.1)  # 3 cm
    qual[20, 20, 15] = 1.0  # a peak: after sigma = 1 smoothing 0.063, below 0.9
    cfg = SamplingConfig()
    (g,) = select_grasps(qual, rot, width, Workspace(), None, cfg)  # nothing above 0.9: force the best
    assert g.info["voxel"] == (20, 20, 15) and np.allclose(g.T_task_grasp[:3, 3], np.array([20, 20, 15]) * 0.0075)
    assert g.width == pytest.approx(0.03)
    assert select_grasps(qual, rot, width, Workspace(), None, SamplingConfig(force_best=False)) == []
    # two broad plateaus above the threshold, 10 voxels apart: NMS keeps one grasp each, best first
    qual[:] = 0
    qual[8:13, 8:13, 10:15] = 0.95
    qual[22:27, 22:27, 10:15] = 0.99
    qual[24, 24, 12] = 1.0
    gs = select_grasps(qual, rot, width, Workspace(), None, cfg)
    assert [g.info["voxel"] for g in gs] == [(24, 24, 12), (10, 10, 12)]  # one per plateau, its centre
    assert gs[0].score > gs[1].score > 0.9
    # the width gate, the border and the table bound
    qual[:] = 0.99
    narrow = np.full((R, R, R), 0.02)  # 6 mm
    assert select_grasps(qual, rot, narrow, Workspace(), None, SamplingConfig(force_best=False)) == []
    gs = select_grasps(qual, rot, width, Workspace(), None, SamplingConfig(max_grasps=10000))
    v = np.array([g.info["voxel"] for g in gs])
    assert v[:, :2].min() >= 2 and v[:, :2].max() <= 37 and v[:, 2].min() >= 7
    assert all(g.width == pytest.approx(0.03) for g in gs)
    # the completed target's shell: from a little inside its surface to 6 voxels out, never deep inside
    from targo.models.planning.grasp_sampling import hull_tsdf

    lo, hi = np.array([15, 15, 7]) * 0.0075, np.array([25, 25, 20]) * 0.0075  # a 7.5 x 7.5 x 9.75 cm box
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    tsdf = hull_tsdf(corners, 0.3)
    centre = (np.arange(R) + 0.5) * 0.0075
    assert tsdf[20, 20, 13] == 0.0 and tsdf[0, 0, 30] == 0.0  # deep inside and far outside: beyond truncation
    assert tsdf[20, 20, 20] == pytest.approx((1 + (centre[20] - hi[2]) / 0.03) / 2, abs=1e-5)  # above the top
    assert tsdf[20, 20, 18] < 0.5 < tsdf[20, 20, 20]
    shell = target_shell(tsdf)
    gs = select_grasps(qual, rot, width, Workspace(), shell, SamplingConfig(max_grasps=10000, nms_size=1))
    v = np.array([g.info["voxel"] for g in gs])
    inner = lambda a, b, c: 18 <= a < 22 and 18 <= b < 22 and 10 <= c < 17  # noqa: E731  (4+ voxels inside)
    assert len(v) > 100 and not any(inner(a, b, c) for a, b, c in v)
    assert all(8 <= a < 32 and 8 <= b < 32 and c < 27 for a, b, c in v)


def test_checkpoint_round_trip_and_rejections(tmp_path):
    net = GIGA()
    meta = ck.save_checkpoint(
        tmp_path / "giga.pt",
        "giga",
        net.state_dict(),
        training={"scenes": 0, "note": "untrained, for tests"},
        metrics={},
    )
    assert meta["format"] == "targo-checkpoint" and len(meta["weights_sha256"]) == 64
    back, meta2 = ck.load_model(tmp_path / "giga.pt", "giga")
    assert meta2["weights_sha256"] == meta["weights_sha256"] and meta2["training"]["note"] == "untrained, for tests"
    assert all(torch.equal(a, b) for a, b in zip(back.state_dict().values(), net.state_dict().values()))
    with pytest.raises(ck.CheckpointError, match="is a giga checkpoint, not vgn"):
        ck.load_checkpoint(tmp_path / "giga.pt", "vgn")
    with pytest.raises(ck.CheckpointError, match="not 'faithful'"):
        ck.load_checkpoint(tmp_path / "giga.pt", "giga", "faithful")
    # one weight changed after writing: the sha256 no longer matches
    doc = torch.load(tmp_path / "giga.pt", weights_only=True)
    doc["state_dict"]["decoder_qual.fc_out.bias"] += 0.01
    torch.save(doc, tmp_path / "tampered.pt")
    with pytest.raises(ck.CheckpointError, match="do not match their sha256"):
        ck.load_checkpoint(tmp_path / "tampered.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ck.CheckpointError, match="not a readable weights file"):
        ck.load_checkpoint(tmp_path / "junk.pt")
    torch.save({"state_dict": {}}, tmp_path / "other.pt")
    with pytest.raises(ck.CheckpointError, match="not a targo checkpoint"):
        ck.load_checkpoint(tmp_path / "other.pt")
    listed = json.loads(targo("models", "list", tmp_path, "--json").stdout)
    by_name = {r["path"].rsplit("/", 1)[-1]: r for r in listed}
    assert by_name["giga.pt"]["ok"] and by_name["giga.pt"]["model"] == "giga"
    assert not by_name["tampered.pt"]["ok"] and "sha256" in by_name["tampered.pt"]["note"]


def test_a_network_starts_from_any_file_whose_tensors_cover_its_own():
    """`--init` takes GIGA's weights for GIGA-HR (the same tensors: the grid size is not in them) and TARGO-Net
    lite's for its w/o SC ablation (lite's completion tensors left out), and refuses a file that lacks a
    tensor or holds one of another shape, naming it."""
    from targo.models.networks.targo_net import TargoNet

    giga = GIGA()
    hr = ck.build("giga-hr")
    assert ck.load_covering(hr, giga.state_dict(), "giga.pt") == []
    assert all(torch.equal(a, b) for a, b in zip(hr.state_dict().values(), giga.state_dict().values()))
    lite, no_sc = TargoNet("lite"), TargoNet("lite-no-sc")
    ignored = ck.load_covering(no_sc, lite.state_dict(), "lite.pt")
    assert ignored and all(k.startswith("completion.") for k in ignored)
    assert all(torch.equal(v, lite.state_dict()[k]) for k, v in no_sc.state_dict().items())
    with pytest.raises(
        ck.CheckpointError, match=r"no-sc.pt cannot start this network: its tensor completion\.\S+ is missing"
    ):
        ck.load_covering(TargoNet("lite"), no_sc.state_dict(), "no-sc.pt")
    with pytest.raises(
        ck.CheckpointError, match="vgn.pt cannot start this network: its tensor .* is (missing|of shape)"
    ):
        ck.load_covering(GIGA(), VGN().state_dict(), "vgn.pt")


def _no_checkpoints(tmp_path):
    import os

    return dict(os.environ, TARGO_CHECKPOINTS=str(tmp_path / "no-checkpoints"))


def test_learned_planners_in_a_sim_trial(tmp_path):
    no = targo(
        "run-trial", "--planner", "giga", "--logs", tmp_path / "logs", cwd=tmp_path, env=_no_checkpoints(tmp_path)
    )
    assert no.returncode != 0 and "needs trained weights" in no.stderr and not (tmp_path / "logs").exists()
    for model, cls in (("giga", GIGA), ("vgn", VGN)):
        path = tmp_path / f"{model}-untrained.pt"
        ck.save_checkpoint(
            path,
            model,
            _trained_looking(cls()).state_dict(),
            training={"note": "random weights, made by the test suite"},
        )
        p = targo(
            "run-trial",
            "--planner",
            model,
            "--checkpoint",
            path,
            "--logs",
            tmp_path / "logs",
            "--protocol",
            model,
            "--seed",
            "4",
            "--level",
            "easy",
            "--no-record",
            cwd=tmp_path,
        )
        assert p.returncode == 0, p.stderr
        with open(tmp_path / "logs" / model / "trials.csv", newline="") as f:
            (row,) = list(csv.DictReader(f))
        assert row["planner"] == model and row["outcome"] in ("success", "failure"), row
        assert "plan" in json.loads(row["stage_timings"])
    wrong = targo(
        "run-trial",
        "--planner",
        "vgn",
        "--checkpoint",
        tmp_path / "giga-untrained.pt",
        "--logs",
        tmp_path / "logs",
        cwd=tmp_path,
    )
    assert wrong.returncode != 0 and "is a giga checkpoint; planner vgn takes vgn" in wrong.stderr


def test_giga_planner_takes_an_official_giga_aff_file(tmp_path):
    from targo.models.planning.registry import make_planner

    g = torch.Generator().manual_seed(0)
    torch.save({k: torch.randn(s, generator=g) for k, s in official_giga_keys(True).items()}, tmp_path / "aff.pt")
    planner = make_planner("giga", tmp_path / "aff.pt", official=True)
    assert planner.meta["model"] == "giga-aff" and planner.net.decoder_tsdf is None  # no occupancy decoder
    assert not any(k.startswith("decoder_tsdf") for k in planner.net.state_dict())
    torch.save({k: torch.randn(s, generator=g) for k, s in official_vgn_keys().items()}, tmp_path / "vgn.pt")
    with pytest.raises(ck.CheckpointError, match="neither a GIGA state dict .* nor a GIGA-Aff one"):
        make_planner("giga", tmp_path / "vgn.pt", official=True)


def test_targets_over_rounds_count_each_data_root_once_at_its_largest():
    chain = {"data": "/d/s5", "train_targets": 6000}
    chain = {
        **chain,
        "before": {"data": "/d/s4", "train_targets": 2192, "before": {"data": "/d/s4", "train_targets": 1048}},
    }
    assert ck.targets_over_rounds(chain) == 6000 + 2192
    assert ck.targets_over_rounds({"data": "/d/s4", "train_targets": 900, "before": chain["before"]}) == 2192
    assert ck.targets_over_rounds(None) == 0 and ck.targets_over_rounds({"data": "x"}) == 0
    looped: dict = {"data": "/d/x", "train_targets": "many"}
    looped["before"] = looped  # a crafted file's record that refers to itself
    assert ck.targets_over_rounds(looped) == 0


def test_damaged_checkpoints_are_refused_and_listed_not_fatal(tmp_path):
    """Checkpoint reproductions: mixed-type keys, a sparse tensor, no model name; a listing of a
    folder holding them reports each and goes on; --official-weights names the real reasons."""
    net = GIGA()
    good = ck.save_checkpoint(tmp_path / "giga.pt", "giga", net.state_dict(), training={}, metrics={})
    doc = torch.load(tmp_path / "giga.pt", weights_only=True)
    torch.save({**doc, "state_dict": {**doc["state_dict"], 3: torch.zeros(1)}}, tmp_path / "mixed.pt")
    torch.save({**doc, "state_dict": {"w": torch.eye(3).to_sparse()}}, tmp_path / "sparse.pt")
    torch.save({k: v for k, v in doc.items() if k != "model"}, tmp_path / "nomodel.pt")
    for name, why in (("mixed", "key 3 is a int"), ("sparse", "not a dense one"), ("nomodel", "names model None")):
        with pytest.raises(ck.CheckpointError, match=why):
            ck.load_checkpoint(tmp_path / f"{name}.pt")
    p = targo("models", "list", tmp_path, "--json")
    assert p.returncode == 0 and "Traceback" not in p.stderr, p.stderr
    by_name = {r["path"].rsplit("/", 1)[-1]: r for r in json.loads(p.stdout)}
    assert by_name["giga.pt"]["ok"] and by_name["giga.pt"]["weights_sha256"] == good["weights_sha256"]
    assert all(not by_name[f"{n}.pt"]["ok"] for n in ("mixed", "sparse", "nomodel"))
    table = targo("models", "list", tmp_path)
    assert table.returncode == 0 and "Traceback" not in table.stderr
    p = targo("run-trial", "--planner", "giga", "--checkpoint", tmp_path / "nomodel.pt", "--logs", tmp_path / "l")
    assert p.returncode != 0 and "names model None" in p.stderr and len(p.stderr.strip().splitlines()) == 1
    torch.save({"encoder.weight": torch.zeros(2)}, tmp_path / "partial.pt")  # an official-style file of neither
    p = targo(
        "run-trial",
        "--planner",
        "giga",
        "--checkpoint",
        tmp_path / "partial.pt",
        "--official-weights",
        "--logs",
        tmp_path / "l",
    )
    assert p.returncode != 0 and "neither a GIGA state dict (" in p.stderr and p.stderr.count("missing key(s)") == 2
    assert "unexpected key(s) (e.g. encoder.weight)" in p.stderr and len(p.stderr.strip().splitlines()) == 1
    missing = targo("models", "list", tmp_path / "nonexistent")
    assert missing.returncode != 0 and "is not a folder" in missing.stderr


@pytest.mark.parametrize("size", [0.3, 0.7])
def test_sampling_bounds_are_in_metres(size):
    """The same gripper widths, border and table clearance in the 0.3 m sim and the paper's 0.7 m cell: a
    network's width (units of the workspace size) is gated in metres, the x/y border is 1.5 cm and no grasp
    centre is below 2.5 mm above the table, whatever the voxel size."""
    R, ws = 40, Workspace(size=size, table_z=0.05)
    voxel = size / R
    qual = np.full((R, R, R), 0.99)
    rot = np.tile([0.0, 0.0, 0.0, 1.0], (R, R, R, 1))
    for width_m, taken in ((0.03, True), (0.123, False), (0.005, False)):
        width = np.full((R, R, R), width_m / size)
        gs = select_grasps(qual, rot, width, ws, None, SamplingConfig(max_grasps=100_000))
        assert bool(gs) == taken, width_m
        if taken:
            assert all(g.width == pytest.approx(width_m) for g in gs)
            p = np.array([g.T_task_grasp[:3, 3] for g in gs])
            assert p[:, 2].min() >= 0.05 + 0.0025 - 1e-9 and p[:, 2].min() < 0.05 + 0.0025 + voxel
            assert p[:, :2].min() >= 0.015 - voxel / 2 and p[:, :2].max() <= size - 0.015 + voxel / 2
    from targo.models.planning.grasp_sampling import voxel_steps

    assert voxel_steps(0.015, voxel) == (2 if size == 0.3 else 1)
