"""The simulated cell: camera geometry, packed scenes, the catalog, and trials reproducible from their seed."""

import numpy as np
import pytest

from targo.core.geometry import invert, transform_points
from targo.drivers.sim.objects import TEST_OBJECTS, ObjectSpec, catalog, is_test_object, training_objects
from targo.models.perception.segmentation import RegionGrowSegmenter
from targo.models.planning.antipodal import AntipodalPlanner
from targo.protocols.scenes import draw_scene
from targo.protocols.sim_operator import SimOperator
from targo.protocols.trial import TrialOptions, run_trial


def test_catalog_has_18_graspable_test_objects():
    objs = catalog()
    assert len(objs) == 18 and len(TEST_OBJECTS) == 18
    shapes = {o.shape for o in TEST_OBJECTS}
    assert {"box", "cylinder", "prism", "urdf"} <= shapes
    assert any(o.shape == "prism" and o.dims[0] == 6 for o in TEST_OBJECTS)  # hexagonal prisms


def test_training_objects_are_never_test_objects():
    rng = np.random.default_rng(0)
    train = training_objects(rng, 300)
    assert len(train) == 300
    assert not any(is_test_object(o) for o in train)
    assert not {o.name for o in train} & set(catalog())
    # the check itself recognises a test object under another name
    cube = catalog()["cube"]
    assert is_test_object(ObjectSpec("renamed", cube.shape, tuple(d * 1.05 for d in cube.dims)))


def test_camera_matches_its_intrinsics(sim_cell):
    """A small sphere rendered at a known point lands where K and T_base_cam project it (sub-pixel)."""
    world = sim_cell.sim
    world.reset(seed=0)
    ws = world.workspace
    for p_task in ([0.15, 0.15, 0.12], [0.05, 0.25, 0.08], [0.25, 0.05, 0.15]):
        p_base = transform_points(ws.T_base_task, [p_task])[0]
        uid = world.spawn(ObjectSpec("s", "cylinder", (0.006, 0.012), mass=0.0), p_base)
        _, depth, seg = world.render()
        ys, xs = np.nonzero(seg == uid)
        p_cam = transform_points(invert(world.T_base_cam), [p_base])[0]
        K = world.intrinsics
        u, v = K.fx * p_cam[0] / p_cam[2] + K.cx, K.fy * p_cam[1] / p_cam[2] + K.cy
        assert abs(xs.mean() - u) < 0.6 and abs(ys.mean() - v) < 0.6
        assert depth[seg == uid].min() == pytest.approx(p_cam[2] - 0.006, abs=0.004)
        world.remove(uid)


def test_side_view_camera_pose(sim_cell):
    T_task_cam = invert(sim_cell.workspace.T_base_task) @ sim_cell.T_base_cam
    assert np.allclose(
        T_task_cam[:3, 3], [0.15, 0.15 - 0.6 * np.sin(np.pi / 3), 0.1 + 0.6 * np.cos(np.pi / 3)], atol=1e-9
    )
    forward = T_task_cam[:3, 2]
    assert np.degrees(np.arccos(-forward[2])) == pytest.approx(60.0)  # optical axis 60 deg from vertical


def test_packed_scenes_are_upright_and_separate(sim_cell):
    world = sim_cell.sim
    for seed in range(3):
        world.reset(seed=seed)
        setup = draw_scene(world, catalog(), np.random.default_rng(seed), (0.0, 0.9))
        uids = list(world.bodies)
        assert len(uids) >= 5 and len(setup.object_names) == len(uids)
        world.p.performCollisionDetection()
        for a in uids:
            assert world.is_upright(a)
            for b in uids:
                if a < b:
                    assert all(c[8] > -0.003 for c in world.p.getClosestPoints(a, b, 0.0))


def test_noise_has_the_configured_sigma(sim_cell):
    world = sim_cell.sim
    world.reset(seed=1)
    _, clean, _ = world.render()
    noisy = world.noisy_depth(clean)
    d = (noisy - clean)[clean > 0]
    assert d.std() == pytest.approx(0.002, rel=0.05) and abs(d.mean()) < 1e-4
    assert (noisy[clean == 0] == 0).all()


def test_same_seed_same_trial(sim_cell, tmp_path):
    def once(seed):
        r = run_trial(
            sim_cell,
            SimOperator(catalog()),
            AntipodalPlanner(),
            RegionGrowSegmenter(),
            TrialOptions(level="medium"),
            trial_id="t",
            seed=seed,
            recording_path=None,
            protocol_dir=tmp_path,
        )
        row = r.row
        return (
            row.objects,
            row.target,
            row.occlusion_level,
            row.outcome,
            row.failure_reason,
            row.grasp_pose,
        )

    a = once(21)
    once(4)  # something else in between
    assert once(21) == a
    assert 0.3 <= a[2] < 0.6


def test_analytic_solids_match_bullet(sim_cell):
    """`contains` (GIGA's occupancy labels) agrees with Bullet's own penetration test on every primitive,
    away from the last 1.5 mm where Bullet's convex margin decides."""
    from targo.core.geometry import invert, transform_points
    from targo.drivers.sim.objects import contains, training_objects

    world = sim_cell.sim
    world.reset(seed=5)
    rng = np.random.default_rng(3)
    specs = training_objects(rng, 8)
    assert {s.shape for s in specs} == {"box", "cylinder", "prism"}
    uids = world.place_packed(specs, rng)
    probe = world.p.createMultiBody(
        0, world.p.createCollisionShape(world.p.GEOM_SPHERE, radius=1e-4), basePosition=[5, 5, 5]
    )
    for uid in uids:
        lo, hi = (np.array(v) for v in world.p.getAABB(uid))
        pts = rng.uniform(lo - 0.01, hi + 0.01, (150, 3))
        ours = contains(world.bodies[uid].spec, transform_points(invert(world.object_pose(uid)), pts))
        for q, inside in zip(pts, ours):
            world.p.resetBasePositionAndOrientation(probe, q.tolist(), [0, 0, 0, 1])
            d = min((c[8] for c in world.p.getClosestPoints(probe, uid, distance=0.01)), default=1.0)
            if abs(d) > 0.0015:
                assert inside == (d < 0), (world.bodies[uid].spec, q, d)
        assert 0.05 < ours.mean() < 0.9
    world.p.removeBody(probe)


def test_the_ground_truth_answers_for_the_world(sim_cell):
    """SimTruth and a frame's truth: the side camera's frame carries the true segmentation (a real camera's
    would carry None), the boxes name the scene's objects, and an object set into the container is found there."""
    from targo.drivers.sim.truth import SimTruth

    world = sim_cell.sim
    world.reset(seed=3)
    setup = draw_scene(world, catalog(), np.random.default_rng(3), (0.0, 0.9))
    truth = SimTruth(world)
    frame = sim_cell.camera.capture()
    assert frame.truth is not None
    assert np.array_equal(frame.truth.segmentation, truth.frame().segmentation)
    assert frame.truth.visible(setup.target_uid).sum() > 80
    valid = frame.truth.depth > 0
    noise = frame.depth[valid] - frame.truth.depth[valid]
    assert 0.001 < noise.std() < 0.003  # the camera's depth is the true depth plus TARGO's 2 mm noise
    assert truth.occlusion_levels([setup.target_uid])[setup.target_uid] == pytest.approx(setup.occlusion_level)
    assert sorted(name for name, _, _ in truth.boxes()) == sorted(setup.object_names)
    assert truth.inside(sim_cell.container) == []
    uid = setup.target_uid
    c = np.array(sim_cell.container.center)
    world.set_pose(uid, np.block([[np.eye(3), (c + [0, 0, 0.05])[:, None]], [np.zeros((1, 3)), np.ones((1, 1))]]))
    truth.settle()
    assert truth.inside(sim_cell.container) == [uid]
