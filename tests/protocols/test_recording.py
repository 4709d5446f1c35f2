"""Each trial's .rrd: a valid rerun file (`rerun rrd verify`) holding the trial's data on both timelines."""

import subprocess
from pathlib import Path

import numpy as np

from targo.drivers.sim.objects import catalog
from targo.models.perception.segmentation import RegionGrowSegmenter
from targo.models.planning.antipodal import AntipodalPlanner
from targo.protocols.sim_operator import SimOperator
from targo.protocols.trial import TrialOptions, run_trial


def _entities(path):
    from rerun.chunk import RrdReader

    found = {}
    for chunk in RrdReader(str(path)).store().stream().collect().stream():
        batch = chunk.to_record_batch()
        found.setdefault(str(chunk.entity_path), set()).update(batch.schema.names)
    return found


def test_trial_recording_verifies_and_holds_the_trial(sim_cell, tmp_path, rerun_env):
    rrd = tmp_path / "recordings" / "t-0001.rrd"
    result = run_trial(
        sim_cell,
        SimOperator(catalog()),
        AntipodalPlanner(),
        RegionGrowSegmenter(),
        TrialOptions(level="easy"),
        trial_id="t-0001",
        seed=5,
        recording_path=rrd,
        protocol_dir=tmp_path,
    )
    assert result.row.outcome == "success", result.row  # this seed's trial grasps and places its target
    assert result.row.recording == "recordings/t-0001.rrd" and rrd.exists()
    assert not rrd.with_name("t-0001.rrd.partial").exists()
    rerun = Path(__import__("sys").executable).with_name("rerun")
    verify = subprocess.run(
        [str(rerun), "rrd", "verify", str(rrd)], capture_output=True, text=True, env=rerun_env, timeout=120
    )
    assert verify.returncode == 0, verify.stderr
    assert "verified without error" in verify.stdout + verify.stderr

    ents = _entities(rrd)
    for path in (
        "/world/camera",
        "/world/camera/image",
        "/world/camera/image/rgb",
        "/depth",
        "/world/camera/image/prompt",
        "/world/camera/image/target_mask",
        "/world/camera/image/target_label",
        "/summary",
        "/world/task/scene_cloud",
        "/world/task/target_cloud",
        "/world/task/workspace",
        "/world/task/grasps/candidates",
        "/world/task/grasps/chosen",
        "/world/tcp/path",
        "/world/tcp/gripper",
        "/world/container",
        "/world/sim_truth/objects",
        "/events",
    ):
        assert path in ents, f"{path} missing from the recording"
    assert "Pinhole:image_from_camera" in ents["/world/camera/image"]
    # the depth image is not under the pinhole: the 3D view cannot back-project it over the clouds
    assert not any(p.startswith("/world") and "depth" in p for p in ents)
    assert "/world/task/planning_grid" not in ents  # the antipodal planner has no grid
    assert {"stage", "trial_time"} <= ents["/world/tcp/path"]
    assert "LineStrips3D:strips" in ents["/world/task/grasps/chosen"]


def test_trial_text_log_has_the_outcome(sim_cell, tmp_path):
    from rerun.chunk import RrdReader

    rrd = tmp_path / "r.rrd"
    row = run_trial(
        sim_cell,
        SimOperator(catalog()),
        AntipodalPlanner(),
        RegionGrowSegmenter(),
        TrialOptions(),
        trial_id="x-0001",
        seed=3,
        recording_path=rrd,
        protocol_dir=tmp_path,
    ).row
    texts = []
    for chunk in RrdReader(str(rrd)).store().stream().collect().stream():
        if str(chunk.entity_path) == "/events":
            col = chunk.to_record_batch().column("TextLog:text").to_pylist()
            texts += [t for cell in col for t in (cell if isinstance(cell, list) else [cell])]
    assert any(f"outcome: {row.outcome}" in t for t in texts), texts


def _views(container):
    """Every view in a blueprint container, depth first."""
    for item in container.contents:
        if hasattr(item, "origin"):
            yield item
        else:
            yield from _views(item)


def test_the_blueprint_shows_what_a_reviewer_reads():
    from targo.core.workspace import Workspace
    from targo.protocols.recording import blueprint

    ws = Workspace().resized(0.7)
    views = {
        type(v).__name__ + ":" + str(v.origin): v for v in _views(blueprint(ws.T_base_task, ws.size).root_container)
    }
    cell = views["Spatial3DView:world"]
    assert "+ /world/**" in cell.contents and "- /world/camera/image/**" in cell.contents  # no image data in 3D
    eye = cell.properties["EyeControls3D"]
    assert eye is not None
    camera = views["Spatial2DView:world/camera/image"]
    assert {
        "+ /world/camera/image/rgb",
        "+ /world/camera/image/target_mask",
        "+ /world/camera/image/prompt",
        "+ /world/camera/image/target_label",
    } <= set(camera.contents)
    assert not any("depth" in c for c in camera.contents)
    assert "Spatial2DView:depth" in views and "TextDocumentView:summary" in views and "TextLogView:events" in views
    assert len(views) == 5


def test_eye_is_above_and_in_front_of_the_workspace():
    from targo.core.workspace import Workspace
    from targo.protocols.recording import review_eye

    for ws in (Workspace(), Workspace().resized(0.7)):
        eye, target = review_eye(ws.T_base_task, ws.size)
        lo, hi = ws.corners_base().min(axis=0), ws.corners_base().max(axis=0)
        assert eye[2] > hi[2] and eye[1] < lo[1]  # above the cube, on the camera's side of it
        assert np.all(target >= lo - 1e-9) and np.all(target <= hi + 1e-9)


def test_a_learned_planner_trial_records_its_grid_and_summary(sim_cell, tmp_path):
    from rerun.chunk import RrdReader

    from targo.models.planning.registry import make_planner

    rrd = tmp_path / "g.rrd"
    row = run_trial(
        sim_cell,
        SimOperator(catalog()),
        make_planner("targo-net"),
        RegionGrowSegmenter(),
        TrialOptions(level="easy", planner="targo-net"),
        trial_id="g-0001",
        seed=5,
        recording_path=rrd,
        protocol_dir=tmp_path,
    ).row
    docs = []
    ents = set()
    for chunk in RrdReader(str(rrd)).store().stream().collect().stream():
        ents.add(str(chunk.entity_path))
        if str(chunk.entity_path) == "/summary":
            col = chunk.to_record_batch().column("TextDocument:text").to_pylist()
            docs += [t for cell in col for t in (cell if isinstance(cell, list) else [cell])]
    assert {"/world/task/planning_grid", "/world/task/grasps/chosen_hand", "/world/task/completed_target"} <= ents
    last = docs[-1]
    for fact in (
        "planner | targo-net",
        f"target | {row.target}",
        f"outcome | {row.outcome.upper()}",
        "checkpoint | ",
        "true OL | ",
        "estimated OL | ",
    ):
        assert fact in last, last


def test_the_crash_benchmark_tells_an_empty_recording_from_a_trials(sim_cell, tmp_path):
    """`rerun rrd verify` passes an empty .rrd: the crash-safety benchmark reads what each one holds."""
    import importlib.util

    import rerun as rr
    from conftest import REPO

    spec = importlib.util.spec_from_file_location("crash_safety", REPO / "benchmarks" / "crash_safety.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    empty = tmp_path / "empty.rrd"
    stream = rr.RecordingStream("targo", recording_id="empty")
    stream.save(str(empty))
    stream.flush()
    stream.disconnect()
    assert "holds no /world/camera/image/rgb" in bench.lacks_data(empty)
    full = tmp_path / "t.rrd"
    run_trial(
        sim_cell,
        SimOperator(catalog()),
        AntipodalPlanner(),
        RegionGrowSegmenter(),
        TrialOptions(),
        trial_id="t-0001",
        seed=3,
        recording_path=full,
        protocol_dir=tmp_path,
    )
    assert bench.lacks_data(full) is None
