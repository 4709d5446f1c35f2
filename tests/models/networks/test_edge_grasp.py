"""EdgeGraspNet and VN-EdgeGraspNet: the authors' files load strictly, the VN variant is rotation
invariant, and the planner's edges make the grasps the edge representation defines."""

import numpy as np
import pytest
import torch
from scenes import plan_scene
from scipy.spatial.transform import Rotation

from targo.core.gripper import GRIPPER_MODELS, PANDA_HAND
from targo.models.networks.checkpoints import CheckpointError, load_official
from targo.models.networks.edge_grasp import Balls, EdgeGraspNet, VNEdgeGraspNet
from targo.models.planning.edge import EdgeCloud, EdgeConfig, candidate_edges, edge_balls, edge_poses
from targo.models.planning.registry import make_planner


def _linear(out, inp, bias=True):
    return {"weight": (out, inp), **({"bias": (out,)} if bias else {})}


def _mlp(prefix, sizes):
    """A Sequential of Linear / ReLU: Linear layers at the even indices."""
    shapes = {}
    for i, (inp, out) in enumerate(zip(sizes[:-1], sizes[1:])):
        shapes.update({f"{prefix}.{2 * i}.{k}": s for k, s in _linear(out, inp).items()})
    return shapes


# The authors' parameter names and shapes (github HaojHuang/Edge-Grasp-Network, models/edge_grasp_network.py
# and vn_edge_grasp_network.py), written out here from their constructors, not from our modules.
EDGE_FILES = {
    "local_emd_model": {
        **_mlp("conv1.local_nn", [9, 32, 32]),
        **_mlp("conv2.local_nn", [35, 64, 64]),
        **_mlp("conv3.local_nn", [67, 128, 128]),
    },
    "global_emd_model": {**_mlp("mlp1", [224, 256, 512, 512]), **_mlp("mlp2", [736, 1024, 1024])},
    "classifier_model": _mlp("head", [1162, 512, 256, 128, 1]),
}


def _vn_conv(prefix, inp, out):
    return {
        f"{prefix}.vn_linear_1.map_to_feat.weight": (out, inp),
        f"{prefix}.relu_1.map_to_dir.weight": (out, out),
        f"{prefix}.vn_linear_2.map_to_feat.weight": (out, out),
        f"{prefix}.map_to_dir.map_to_feat.weight": (out, out),
    }


VN_FILES = {
    "local_emd_model": {
        **_vn_conv("conv1", 3, 32),
        "relu1.map_to_dir.weight": (32, 32),
        **_vn_conv("conv2", 33, 64),
        "relu2.map_to_dir.weight": (64, 64),
        **_vn_conv("conv3", 65, 128),
        "relu3.map_to_dir.weight": (128, 128),
    },
    "global_emd_model": {
        "vn1.map_to_feat.weight": (128, 224),
        "vn1.map_to_dir.weight": (128, 224),
        "vn2.map_to_feat.weight": (128, 128),
        "vn2.map_to_dir.weight": (128, 128),
        "vn3.map_to_feat.weight": (128, 128),
        "map_to_dir_1.map_to_feat.weight": (128, 128),
        "vn4.map_to_feat.weight": (381, 352),
        "vn4.map_to_dir.weight": (381, 352),
        "vn5.map_to_feat.weight": (381, 381),
        "map_to_dir_2.map_to_feat.weight": (381, 381),
        "relu3.map_to_dir.weight": (128, 128),
        "relu5.map_to_dir.weight": (381, 381),
    },
    "classifier_model": _mlp("head", [1536, 256, 128, 64, 1]),
    "std": {
        "vn1.map_to_feat.weight": (256, 512),
        "vn1.map_to_dir.weight": (256, 512),
        "vn2.map_to_feat.weight": (128, 256),
        "vn2.map_to_dir.weight": (128, 256),
        "vn_lin.weight": (3, 128),
    },
}


def _write_official(folder, files, epoch, seed=0):
    """The authors' layout: `<folder>/checkpoints/<file>-ckpt-<epoch>.pt`, each a bare state dict."""
    g = torch.Generator().manual_seed(seed)
    (folder / "checkpoints").mkdir(parents=True, exist_ok=True)
    written = {}
    for stem, shapes in files.items():
        sd = {k: torch.randn(s, generator=g) * 0.05 for k, s in shapes.items()}
        torch.save(sd, folder / "checkpoints" / f"{stem}-ckpt-{epoch}.pt")
        written[stem] = sd
    return written


@pytest.mark.parametrize("model, files, epoch", [("edge-grasp", EDGE_FILES, 180), ("vn-edge-grasp", VN_FILES, 105)])
def test_the_authors_files_load_strictly(tmp_path, model, files, epoch):
    written = _write_official(tmp_path, files, epoch)
    _write_official(tmp_path, {k: v for k, v in list(files.items())[:1]}, epoch + 5)  # an incomplete later set
    net, meta = load_official(tmp_path, model)
    assert meta["source"] == f"official state dicts (epoch {epoch})"
    sub = {"classifier_model": "classifier_fail"}
    for stem, sd in written.items():
        mine = getattr(net, sub.get(stem, stem)).state_dict()
        assert set(mine) == set(sd)
        for k, v in sd.items():
            assert torch.equal(mine[k], v), k
    planner = make_planner(model, tmp_path, official=True)
    assert planner.name == model and planner.provenance()["weights_sha256"] == meta["weights_sha256"]


def test_a_file_of_another_shape_or_a_missing_one_is_one_line(tmp_path):
    written = _write_official(tmp_path, EDGE_FILES, 7)
    bad = dict(written["global_emd_model"])
    bad["mlp2.0.weight"] = torch.zeros(1024, 700)
    torch.save(bad, tmp_path / "checkpoints" / "global_emd_model-ckpt-7.pt")
    with pytest.raises(CheckpointError, match=r"global_emd_model.*1 of another shape .*mlp2\.0\.weight"):
        load_official(tmp_path, "edge-grasp")
    (tmp_path / "checkpoints" / "classifier_model-ckpt-7.pt").unlink()
    with pytest.raises(CheckpointError, match="no complete set"):
        load_official(tmp_path, "edge-grasp")
    with pytest.raises(CheckpointError, match="not a folder"):
        load_official(tmp_path / "checkpoints" / "local_emd_model-ckpt-7.pt", "edge-grasp")


def _random_balls(seed=0, S=6, P=60, E=80):
    g = torch.Generator().manual_seed(seed)
    pos = torch.randn(S, P, 3, generator=g) * 0.02
    normals = torch.nn.functional.normalize(torch.randn(S, P, 3, generator=g), dim=-1)
    valid = torch.rand(S, P, generator=g) > 0.3
    valid[:, 0] = True
    ball, point = torch.randint(0, S, (E,), generator=g), torch.randint(0, P, (E,), generator=g)
    keep = valid[ball, point]
    approach = torch.nn.functional.normalize(torch.randn(int(keep.sum()), 3, generator=g), dim=-1)
    return Balls(
        pos, normals, valid, ball[keep], point[keep], approach, torch.rand(int(keep.sum()), generator=g) * 0.04
    )


def _rotated(b: Balls, R: torch.Tensor) -> Balls:
    return Balls(b.pos @ R.T, b.normals @ R.T, b.valid, b.ball, b.point, b.approach @ R.T, b.depth)


def test_vn_edge_grasp_scores_do_not_change_when_the_scene_turns():
    torch.manual_seed(0)
    b = _random_balls()
    R = torch.tensor(Rotation.random(random_state=3).as_matrix(), dtype=torch.float32)
    vn, plain = VNEdgeGraspNet().eval(), EdgeGraspNet().eval()
    with torch.no_grad():
        assert torch.allclose(vn(b), vn(_rotated(b, R)), atol=1e-5)
        assert not torch.allclose(plain(b), plain(_rotated(b, R)), atol=1e-5)  # the plain network sees the turn


@pytest.mark.parametrize("cls", [EdgeGraspNet, VNEdgeGraspNet])
def test_padding_slots_never_reach_the_scores(cls):
    torch.manual_seed(0)
    b = _random_balls(1)
    net = cls().eval()
    junk = Balls(b.pos.masked_fill(~b.valid[..., None], 7.0), b.normals, b.valid, b.ball, b.point, b.approach, b.depth)
    with torch.no_grad():
        assert torch.equal(net(b), net(junk))


@pytest.mark.parametrize("cls", [EdgeGraspNet, VNEdgeGraspNet])
def test_balls_embedded_one_at_a_time_score_as_all_at_once(cls, monkeypatch):
    """The embedding runs ball by ball (its buffers then fit glibc's heap); each ball's numbers are its own."""
    import targo.models.networks.edge_grasp as edge_grasp

    torch.manual_seed(0)
    b = _random_balls(2)
    net = cls().eval()
    with torch.no_grad():
        monkeypatch.setattr(edge_grasp, "BALLS_AT_ONCE", len(b.pos))
        whole = net(b)
        monkeypatch.setattr(edge_grasp, "BALLS_AT_ONCE", 1)
        assert torch.allclose(net(b), whole, atol=1e-6)


def _box_cloud(half=(0.02, 0.03, 0.04), step=0.003):
    """A box's top and its four sides (no bottom), normals out, 5 cm above the table, as the target."""
    hx, hy, hz = half
    pts, nrm = [], []
    for axis, sign in [(0, 1), (0, -1), (1, 1), (1, -1), (2, 1)]:
        u, v = [a for a in range(3) if a != axis]
        g = np.stack(
            np.meshgrid(np.arange(-half[u], half[u] + 1e-9, step), np.arange(-half[v], half[v] + 1e-9, step)), -1
        ).reshape(-1, 2)
        p = np.zeros((len(g), 3))
        p[:, u], p[:, v], p[:, axis] = g[:, 0], g[:, 1], sign * half[axis]
        n = np.zeros(3)
        n[axis] = sign
        pts.append(p)
        nrm.append(np.tile(n, (len(p), 1)))
    pts = np.concatenate(pts) + [0.15, 0.15, 0.05 + hz]
    return EdgeCloud(pts, np.concatenate(nrm), np.ones(len(pts), bool))


@pytest.mark.parametrize("hand", [PANDA_HAND, GRIPPER_MODELS["robotiq-2f-140"]])
def test_an_edge_makes_the_grasp_its_representation_defines(hand):
    cloud = _box_cloud()
    cfg = EdgeConfig()
    top = np.flatnonzero(np.isclose(cloud.normals[:, 2], 1.0))
    a_idx = top[np.argsort(np.linalg.norm(cloud.points[top, :2] - [0.15, 0.15], axis=1))[:4]]
    edges = candidate_edges(cloud, a_idx, cfg)
    assert len(edges.ball) > 0
    rel = cloud.points[edges.contact] - cloud.points[a_idx[edges.ball]]
    n = cloud.normals[edges.contact]
    assert np.allclose((edges.approach * n).sum(1), 0.0, atol=1e-9)  # the hand approaches across the normal
    assert (edges.depth > 0).all() and (edges.depth < cfg.max_depth).all()
    assert (np.linalg.norm(rel, axis=1) < cfg.max_edge).all() and (edges.approach[:, 2] > cfg.min_up).all()
    T, width = edge_poses(cloud, edges, hand, cfg)
    assert np.allclose(T[:, :3, :3].transpose(0, 2, 1) @ T[:, :3, :3], np.eye(3), atol=1e-9)
    assert np.allclose(np.linalg.det(T[:, :3, :3]), 1.0)
    assert np.allclose(np.abs((T[:, :3, 1] * n).sum(1)), 1.0)  # the fingers close along the contact's normal
    tips = T[:, :3, 3] + hand.finger_depth * T[:, :3, 2]
    reach = ((tips - cloud.points[a_idx[edges.ball]]) * T[:, :3, 2]).sum(1)
    assert np.allclose(reach, edges.depth + cfg.tip_margin)  # the fingertips reach just past the contact
    assert (width <= hand.max_opening).all()
    # the approach lies in the plane of the normal and the edge, pointing away from the contact's depth
    assert np.allclose((edges.approach * np.cross(n, rel)).sum(1), 0.0, atol=1e-9)
    # to a contact straight below the approach point across a side face the hand comes down vertically
    side = (np.abs(n[:, 2]) < 0.5) & (np.abs((rel * np.cross(n, [0, 0, 1])).sum(1)) < 1e-9)
    assert side.any() and np.allclose(edges.approach[side], [0, 0, 1], atol=1e-9)


def test_balls_hold_each_neighbourhood_relative_to_its_approach_point():
    cloud = _box_cloud()
    edges = candidate_edges(cloud, np.array([0, 200]), EdgeConfig())
    b = edge_balls(cloud, edges)
    for i, members in enumerate(edges.balls):
        got = b.pos[i, : len(members)].numpy()
        assert np.allclose(got, cloud.points[members] - cloud.points[edges.approach_idx[i]], atol=1e-6)
        assert b.valid[i, : len(members)].all() and not b.valid[i, len(members) :].any()
        assert (np.linalg.norm(got, axis=1) <= EdgeConfig().ball_radius + 1e-6).all()


def test_edge_grasp_trains_on_the_labelled_edges_of_each_view_and_plans(small_dataset, tmp_path):
    """`targo train grasp --model edge-grasp`: each target's stored view gives the planner's own candidate
    edges, those matching a labelled grasp carry its label; a step lowers the loss on them, and the
    checkpoint plans through the registry."""
    from targo.models.learning.edge_data import EdgeSamples
    from targo.models.learning.training import TrainConfig, train
    from targo.models.networks import checkpoints as ck

    root, _ = small_dataset
    data = EdgeSamples(root)
    samples = [data.sample(t) for t in data.rows]
    kept = [s for s in samples if s is not None]
    assert kept and all(set(np.unique(s.label)) <= {0.0, 1.0} for s in kept)
    assert all(s.pos.shape[0] <= data.match.balls and s.valid.any(axis=1).all() for s in kept)
    assert sum((s.label > 0.5).sum() for s in kept) > 0 and sum((s.label < 0.5).sum() for s in kept) > 0
    out = tmp_path / "edge.pt"
    cfg = TrainConfig(epochs=1, batch=2, max_steps=2, val_fraction=0.5, queries=16)
    r = train("grasp", root, out, model="edge-grasp", cfg=cfg)
    assert r["epochs"] == 1 and r["metrics"]["labels"] > 0 and r["metrics"]["val_loss"] is not None
    meta, _ = ck.load_checkpoint(out, "edge-grasp")
    assert meta["training"]["grasp"]["train_targets"] > 0
    planner = make_planner("edge-grasp", out)
    assert planner.name == "edge-grasp" and planner.provenance()["weights_sha256"] == meta["weights_sha256"]


def test_giga_hr_trains_and_plans_on_a_60_cubed_grid(small_dataset, tmp_path, sim_cell):
    """GIGA-HR: its training integrates each view at 60^3 from the depth image (the stored grids are 40^3),
    its checkpoint records the 60^3 grid, and its planner decodes 60^3 volumes."""
    from targo.models.learning.train_cache import scene_grid
    from targo.models.learning.training import GraspSamples, TrainConfig, train
    from targo.models.networks import checkpoints as ck

    root, _ = small_dataset
    data = GraspSamples(root, "giga-hr", 0.5)
    sid = data.train[0]
    assert data.inputs(sid)["grid"].shape == (60, 60, 60)
    assert np.array_equal(data.inputs(sid)["grid"], scene_grid(root, sid, 60).astype(np.float16))
    out = tmp_path / "giga-hr.pt"
    train("grasp", root, out, model="giga-hr", cfg=TrainConfig(epochs=1, batch=2, max_steps=1, val_fraction=0.5))
    meta, _ = ck.load_checkpoint(out, "giga-hr")
    assert meta["grid"]["resolution"] == 60
    planner = make_planner("giga-hr", out)
    assert planner.name == "giga-hr" and planner.grid.resolution == 60
    _, obs, _ = plan_scene(sim_cell, 1)
    assert planner.plan(obs).occupancy().shape == (60, 60, 60)
    ck.save_checkpoint(tmp_path / "giga.pt", "giga", ck.build("giga").state_dict())
    assert make_planner("giga", tmp_path / "giga.pt").grid.resolution == 40  # GIGA keeps its 40^3


def test_a_target_without_points_gives_no_edges_not_a_crash():
    cloud = _box_cloud()
    cloud.is_target[:] = False
    edges = candidate_edges(cloud, np.zeros(0, int), EdgeConfig())
    assert len(edges.ball) == 0 and edges.balls == []
