"""The antipodal planner: its chosen grasps are collision-free against the simulator's true geometry, and
its collision test rejects what it should."""

import numpy as np
import pytest
from scenes import box_surface, plan_scene, synthetic_obs

from targo.core.gripper import PANDA_HAND
from targo.core.workspace import Workspace
from targo.drivers.base import RGBDFrame
from targo.drivers.sim.objects import catalog
from targo.drivers.sim.panda import FINGER_JOINTS, HAND_LINK
from targo.models.perception.clouds import observe
from targo.models.planning.antipodal import AntipodalPlanner
from targo.models.planning.grasp import gripper_boxes, points_in_boxes
from targo.protocols.cell_config import MotionSection
from targo.protocols.trial import choose_executable


def _penetration(world, T_base_tcp):
    """Deepest penetration (m, positive = inside) of the open hand at T_base_tcp into any object or the table."""
    q = world.kin.ik(T_base_tcp, world.home_joints)
    assert q is not None
    state = world.p.saveState()
    try:
        world.set_joints(q)
        for j in FINGER_JOINTS:
            world.p.resetJointState(world.robot, j, 0.04)
        world.p.performCollisionDetection()
        worst = 0.0
        for body in [*world.bodies, world.table]:
            for link in (HAND_LINK, *FINGER_JOINTS):
                for c in world.p.getClosestPoints(world.robot, body, 0.0, linkIndexA=link):
                    worst = max(worst, -c[8])
        return worst
    finally:
        world.p.restoreState(state)
        world.p.removeState(state)


def test_chosen_grasps_are_collision_free_in_the_true_scene(sim_cell):
    """Over eight seeded packed scenes: every grasp the runner would execute leaves the open gripper, at the
    pre-grasp and at the grasp, clear of every object and the table (PyBullet's exact geometry)."""
    from targo.core.geometry import invert, transform_points

    checked = 0
    for seed in range(1, 9):
        world, obs, grasps = plan_scene(sim_cell, seed)
        chosen, waypoints = choose_executable(sim_cell, grasps, MotionSection())
        if chosen is None:
            continue
        checked += 1
        for name in ("pre", "grasp"):
            depth = _penetration(world, getattr(waypoints, name))
            assert depth < 0.002, f"seed {seed}: the open gripper at {name} is {depth * 1000:.1f} mm inside the scene"
        # and against the planner's own model: no scene point inside the gripper's swept volume
        pts = transform_points(invert(chosen.T_task_grasp), obs.scene_cloud)
        assert points_in_boxes(pts, gripper_boxes(PANDA_HAND, 0.05)).sum() <= AntipodalPlanner().cfg.max_hits
    assert checked >= 6, f"only {checked} of 8 scenes had an executable grasp"


def test_grasp_on_a_lone_box_closes_across_its_narrow_side():
    target = box_surface((0.15, 0.15, 0.09), (0.04, 0.10, 0.08))
    grasps = AntipodalPlanner().plan(synthetic_obs(target, target)).grasps
    assert grasps
    best = grasps[0]
    closing = best.T_task_grasp[:3, 1]
    assert abs(closing[0]) > 0.95  # fingers close along x, across the 4 cm side
    assert best.width == pytest.approx(0.04, abs=0.008)
    assert best.info["antipodal"] > 0.9


def test_a_neighbour_where_the_fingers_go_is_avoided():
    target = box_surface((0.15, 0.15, 0.09), (0.04, 0.04, 0.08))
    alone = AntipodalPlanner().plan(synthetic_obs(target, target)).grasps
    # tall walls on both x sides, 2 cm away: closing along x would put a finger inside them
    wall = np.array(
        [
            [x, y, z]
            for x in (0.15 - 0.047, 0.15 + 0.047)
            for y in np.arange(0.10, 0.20, 0.003)
            for z in np.arange(0.05, 0.17, 0.003)
        ]
    )
    scene = np.concatenate([target, wall])
    crowded = AntipodalPlanner().plan(synthetic_obs(target, scene)).grasps
    assert any(abs(g.T_task_grasp[0, 1]) > 0.9 for g in alone)
    for g in crowded:
        assert abs(g.T_task_grasp[0, 1]) < 0.9, "a grasp closing along x would put a finger in the wall"
        from targo.core.geometry import invert, transform_points

        inside = points_in_boxes(transform_points(invert(g.T_task_grasp), wall), gripper_boxes(PANDA_HAND, 0.05))
        assert inside.sum() <= 2


def test_no_grasp_for_a_target_wider_than_the_gripper():
    target = box_surface((0.15, 0.15, 0.09), (0.10, 0.10, 0.08))
    planner = AntipodalPlanner()
    plan = planner.plan(synthetic_obs(target, target))
    assert plan.grasps == [] and plan.rejections.get("too wide", 0) > 0


def test_zero_dilation_means_no_dilation():
    """scipy's iterations=0 dilates to convergence; a shell of 0 dilations is the band itself."""
    from targo.models.planning.grasp_sampling import hull_tsdf, observed_target_shell, target_shell

    g = np.zeros((40, 40, 40), np.float32)
    g[18:22, 18:22, 7:12] = 1.0
    assert (observed_target_shell(g, 0) == (g > 0)).all()
    assert observed_target_shell(g, 1).sum() > (g > 0).sum()
    rng = np.random.default_rng(0)
    cube = rng.uniform([0.13, 0.13, 0.05], [0.17, 0.17, 0.10], (500, 3))
    t = hull_tsdf(cube, 0.3, trunc_voxels=2)
    shells = [target_shell(t, 0.15, k).sum() for k in (0, 1, 2)]
    assert 0 < shells[0] < shells[1] < shells[2] < 40**3 // 20


def test_hand_collision_against_the_scene_and_the_table():
    from targo.core.geometry import pose
    from targo.models.planning.grasp import hand_collision

    down = np.diag([1.0, -1.0, -1.0])  # approach along -z
    scene = np.random.default_rng(0).uniform([0.13, 0.13, 0.05], [0.17, 0.17, 0.10], (400, 3))
    assert hand_collision(pose(down, (0.15, 0.15, 0.13)), scene, 0.05, PANDA_HAND) is None  # fingers either side of it
    assert (
        hand_collision(pose(down, (0.15, 0.15, 0.08)), scene, 0.05, PANDA_HAND) == "collides with the scene"
    )  # palm in it
    assert hand_collision(pose(down, (0.25, 0.25, 0.08)), scene, 0.05, PANDA_HAND) == "collides with the table"


def test_a_colliding_grasp_gives_way_to_the_next():
    """collision_free: a refused grasp is skipped for the next best (even its neighbour), the NMS spacing
    applies only around grasps kept, and every refusal is counted."""
    from types import SimpleNamespace

    from targo.core.geometry import pose
    from targo.core.workspace import Workspace
    from targo.models.planning.grasp import Grasp
    from targo.models.planning.learned import collision_free

    ws = Workspace()
    down = np.diag([1.0, -1.0, -1.0])
    scene = np.random.default_rng(0).uniform([0.13, 0.13, 0.05], [0.17, 0.17, 0.10], (400, 3))
    obs = SimpleNamespace(scene_cloud=scene, workspace=ws, hand=PANDA_HAND)

    def g(z, voxel, score):
        return Grasp(pose(down, (0.15, 0.15, z)), 0.04, score, {"voxel": voxel})

    ranked = [
        g(0.08, (20, 20, 10), 0.99),
        g(0.13, (20, 20, 12), 0.98),
        g(0.135, (20, 20, 13), 0.97),
        g(0.16, (20, 20, 20), 0.96),
    ]
    rejections = {}
    kept = collision_free(ranked, obs, rejections, limit=10, spacing=4)
    assert [k.info["voxel"] for k in kept] == [(20, 20, 12), (20, 20, 20)]
    assert rejections == {"collides with the scene": 1}
    assert len(collision_free(ranked, obs, {}, limit=1, spacing=4)) == 1


def test_every_planner_implements_the_interface_and_a_plan_carries_its_record(sim_cell):
    import importlib

    from targo.models.networks import checkpoints as ck
    from targo.models.planning.interface import Plan, Planner
    from targo.models.planning.learned import GigaPlanner, TargoNetPlanner
    from targo.models.planning.registry import PLANNERS

    for entry in PLANNERS.values():
        module, _, attr = entry.target.partition(":")
        assert issubclass(getattr(importlib.import_module(module), attr), Planner), entry.target
    _, obs, _ = plan_scene(sim_cell, 1)
    plan = TargoNetPlanner(ck.build("targo-net", "lite").eval(), {}).plan(obs)
    assert isinstance(plan, Plan) and plan.completed is not None and plan.completed.shape[1] == 3
    assert {"completion", "encoder", "decoders"} <= set(plan.timings)
    giga = GigaPlanner(ck.build("giga").eval(), {})
    g = giga.plan(obs)
    assert g.completed is None and g.occupancy is not None and g.occupancy().shape == (40, 40, 40)
    assert g.queries > 0 and vars(giga).keys() == {"net", "meta", "sampling", "name", "grid"}  # nothing kept
    assert GigaPlanner(ck.build("giga-aff").eval(), {}).plan(obs).occupancy is None  # GIGA-Aff completes nothing
    a = AntipodalPlanner().plan(obs)
    assert a.completed is None and "plan" in a.timings


def test_a_flat_or_degenerate_completed_cloud_gives_a_shell_or_none_not_a_crash():
    from targo.models.planning.grasp_sampling import hull_tsdf

    flat = np.c_[np.random.default_rng(0).uniform(0.1, 0.2, (200, 2)), np.full(200, 0.1)]  # one plane
    assert hull_tsdf(flat, 0.3).any()
    point = np.argwhere(hull_tsdf(np.full((50, 3), 0.15), 0.3) > 0)  # one point repeated: joggled, a small shell
    assert len(point) and point.min() >= 20 - 4 and point.max() <= 20 + 4
    assert not hull_tsdf(np.array([[0.1, 0.1, 0.1], [0.2, 0.2, 0.2]]), 0.3).any()


@pytest.mark.parametrize("planner", ["antipodal", "giga", "targo-net"])
def test_a_0_7_m_cell_gets_grasps_the_gripper_can_take(planner):
    """The paper's 0.7 m workspace: every planner grasps the target, opening at most the gate's 7 cm (the
    gripper opens 8), inside the border and above the table; a learned planner's 0.3 m grid lies around the
    target, inside the cell."""
    from targo.core.geometry import invert, pose
    from targo.drivers.sim.truth import sim_occlusion_levels
    from targo.drivers.sim.world import SimConfig, SimWorld
    from targo.models.planning.registry import make_planner

    ws = Workspace(T_base_task=pose(translation=(0.10, -0.35, -0.05)), size=0.7, table_z=0.05)
    world = SimWorld(SimConfig(workspace=ws, seed=7))
    try:
        uids = world.place_packed([catalog()[n] for n in ("cube", "can", "puck")], np.random.default_rng(7))
        levels = sim_occlusion_levels(world, uids, min_visible=80)
        assert levels, "no target in view"
        rgb, depth, seg = world.render()
        frame = RGBDFrame(rgb, world.noisy_depth(depth), world.intrinsics, 0.0)
        obs = observe(frame, invert(ws.T_base_task) @ world.T_base_cam, ws, seg == min(levels), hand=world.hand)
        plan = make_planner(planner).plan(obs)
    finally:
        world.close()
    grasps = plan.grasps
    assert grasps, plan.rejections  # the learned ones plan on their 0.3 m grid around the target
    if planner != "antipodal":
        corner = plan.T_task_grid[:3, 3]
        assert plan.grid_size == 0.3 and np.allclose(plan.T_task_grid[:3, :3], np.eye(3))
        assert np.all(corner[:2] >= 0) and np.all(corner[:2] + 0.3 <= ws.size) and corner[2] == 0.0
        target = obs.target_cloud[:, :2]
        assert np.all(target.min(axis=0) >= corner[:2]) and np.all(target.max(axis=0) <= corner[:2] + 0.3)
    for g in grasps:
        p = g.T_task_grasp[:3, 3]
        if planner == "antipodal":
            assert 0.0 < g.width <= 0.08
        else:
            assert 0.0099 - 1e-9 <= g.width <= 0.0699 + 1e-9
            assert p[2] >= ws.table_z + 0.0025 - 1e-9 and np.all((p[:2] >= 0.0175) & (p[:2] <= ws.size - 0.0175))
        assert ws.table_z < p[2] < ws.size
