"""`targo drivers check` as the pre-flight: beside connecting each driver it refuses, each with one line that
says what to change, a real cell whose calibration or SAM file is missing or whose container the arm cannot
reach; it warns (and lets the run go) when the planner was trained for another hand. A cell that passes
passes."""

import json
import shutil
import textwrap
from pathlib import Path

from conftest import REPO as REPO_ROOT
from conftest import targo

EXAMPLE = REPO_ROOT / "examples" / "replay-0.7"


def _cell(tmp_path, **changes) -> Path:
    """The replay example's cell (recorded frames, the UR5e rehearsal arm) with the fake plugin gripper and the
    given replacements of its lines."""
    shutil.copy(EXAMPLE / "frames.npz", tmp_path / "frames.npz")
    shutil.copy(EXAMPLE / "calibration.json", tmp_path / "calibration.json")
    text = textwrap.dedent(f'''
        [cell]
        name = "replay-0.7"
        calibration = "calibration.json"
        max_calibration_age_days = 36500
        [workspace]
        origin = [0.10, -0.35, -0.05]
        size = 0.70
        table_z = 0.05
        [container]
        center = [0.45, 0.53, 0.0]
        [perception]
        segmenter = "region-grow"
        [camera]
        type = "replay"
        frames = "frames.npz"
        loop = true
        [arm]
        type = "kinematic"
        [gripper]
        type = "lab-gripper"
        log = "{tmp_path / "motion.jsonl"}"
    ''')
    for old, new in changes.items():
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / "cell.toml"
    path.write_text(text)
    return path


def _check(cfg, env):
    p = targo("drivers", "check", "--cell", cfg, "--planner", "antipodal", "--json", env=env)
    assert "Traceback" not in p.stderr, p.stderr
    return p.returncode, [r for r in json.loads(p.stdout) if r["kind"] == "preflight"]


def test_a_cell_that_can_run_passes(real_cell, tmp_path):
    _, _, env = real_cell
    code, rows = _check(_cell(tmp_path), env)
    assert code == 0, rows
    assert {r["type"] for r in rows} == {"calibration", "reach", "hand"} and all(r["ok"] for r in rows)
    assert sum(r["detail"].startswith("workspace corner") for r in rows) == 4
    assert any(r["detail"].startswith("container drop") for r in rows) and any(
        r["detail"].startswith("home") for r in rows
    )


def test_each_blocker_is_one_line_that_says_what_to_change(real_cell, tmp_path):
    _, _, env = real_cell
    cfg = _cell(
        tmp_path,
        **{
            'calibration = "calibration.json"': 'calibration = "missing.json"',
            'segmenter = "region-grow"': 'segmenter = "sam"\nsam_checkpoint = "weights/sam_vit_b.pth"',
            "center = [0.45, 0.53, 0.0]": "center = [1.20, 0.53, 0.0]",
        },
    )
    code, rows = _check(cfg, env)
    assert code == 3
    failed = {r["type"]: r["detail"] for r in rows if not r["ok"]}
    assert "missing.json does not exist; run `targo calibrate" in failed["calibration"]
    assert "sam_vit_b.pth does not exist: put the vit_b weights there" in failed["sam weights"]
    assert failed["reach"].startswith("container drop at [1.2, 0.53, 0.22]: out of the ur5e's reach")
    assert "[container] center" in failed["reach"]
    assert all("\n" not in d for d in failed.values())


def test_a_pose_outside_the_safety_box_names_the_limit(real_cell, tmp_path):
    _, _, env = real_cell
    cfg = _cell(tmp_path, **{"[perception]": "[safety]\nbox_max = [0.7, 0.7, 0.8]\n[perception]"})
    code, rows = _check(cfg, env)
    assert code == 3
    (corner,) = [r["detail"] for r in rows if not r["ok"] and "[0.8, -0.35]" in r["detail"]]
    assert "outside the [safety] tool box" in corner and "widen [safety]" in corner


def test_a_planner_trained_for_another_hand_is_a_warning(real_cell, tmp_path):
    _, _, env = real_cell
    same = targo("drivers", "check", "--cell", _cell(tmp_path), "--json", env=env)  # the default: TARGO-Net
    rows = [r for r in json.loads(same.stdout) if r["type"] == "hand"]
    assert same.returncode == 0 and [(r["ok"], r["detail"]) for r in rows] == [
        (True, "targo-net plans for panda (trained for panda)")
    ]
    other = _cell(tmp_path, **{"[gripper]\n": '[gripper]\nmodel = "robotiq-2f-140"\n'})
    p = targo("drivers", "check", "--cell", other, "--json", env=env)
    (row,) = [r for r in json.loads(p.stdout) if r["type"] == "hand"]
    assert p.returncode == 0 and (row["ok"], row["severity"]) == (False, "warn")
    assert "trained for the panda hand, this cell's is robotiq-2f-140" in row["detail"]
    assert "targo datagen --gripper robotiq-2f-140" in row["detail"]
