"""Each trial's .rrd: a valid rerun file (`rerun rrd verify`) holding the trial's data on both timelines."""

import subprocess
from pathlib import Path

from targo.drivers.sim.objects import catalog
from targo.models.antipodal import AntipodalPlanner
from targo.models.segmentation import RegionGrowSegmenter
from targo.protocols.trial import SimOperator, TrialOptions, run_trial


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
    assert result.row["outcome"] == "success", result.row  # this seed's trial grasps and places its target
    assert result.row["recording"] == "recordings/t-0001.rrd" and rrd.exists()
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
        "/world/camera/image/depth",
        "/world/camera/image/prompt",
        "/world/camera/image/target_mask",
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
    assert any(f"outcome: {row['outcome']}" in t for t in texts), texts
