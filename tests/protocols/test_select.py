"""`targo select`: one frame, a prompt, the mask, and the occlusion estimate; recorded for rerun."""

import json
import subprocess
import textwrap

import numpy as np
from conftest import TARGO, targo


def _replay_cell(tmp_path, sim_cell, calibrated=True):
    from targo.drivers.replay_camera import save_frames
    from targo.drivers.sim.objects import TEST_OBJECTS
    from targo.models.perception.segmentation import operator_click

    world = sim_cell.sim
    world.reset(seed=21)
    objs = {o.name: o for o in TEST_OBJECTS}
    uids = world.place_packed(
        [objs[n] for n in ("juice_box", "can", "bottle", "lego", "tri_prism", "hex_tall")], np.random.default_rng(21)
    )
    frame = sim_cell.camera.capture()
    seg = frame.truth.segmentation
    from targo.drivers.sim.truth import sim_occlusion_levels

    levels = sim_occlusion_levels(world, uids, min_visible=300)
    target = max(levels, key=levels.get)  # the most occluded object that is still clickable
    click = operator_click(seg == target)
    save_frames(tmp_path / "frames.npz", [frame])
    text = '[cell]\nname = "replay"\n[camera]\ntype = "replay"\nframes = "frames.npz"\n'
    if calibrated:
        (tmp_path / "calib.json").write_text(
            json.dumps(
                {
                    "schema": 1,
                    "kind": "targo-hand-eye",
                    "mode": "eye-to-hand",
                    "transform": world.T_base_cam.tolist(),
                    "created_at": "2026-12-01T00:00:00+00:00",
                    "cell": "replay",
                }
            )
        )
        text = text.replace('name = "replay"\n', 'name = "replay"\ncalibration = "calib.json"\n')
    # the replay camera is the only real driver here; arm and gripper are plugins (see test_real_cell_checks)
    text += textwrap.dedent(f'''
        [arm]
        type = "lab-arm"
        log = "{tmp_path / "motion.jsonl"}"
        [gripper]
        type = "lab-gripper"
        log = "{tmp_path / "motion.jsonl"}"
    ''')
    (tmp_path / "cell.toml").write_text(text)
    world.reset(seed=0)
    return tmp_path / "cell.toml", click, seg == target, levels[target]


def test_select_on_recorded_frames(real_cell, tmp_path, sim_cell):
    _, _, env = real_cell
    cfg, click, truth, exact = _replay_cell(tmp_path, sim_cell)
    p = targo(
        "select",
        "--cell",
        cfg,
        "--point",
        f"{click[0]},{click[1]}",
        "--json",
        "--out",
        tmp_path / "s.rrd",
        env=env,
        cwd=tmp_path,
    )
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert d["prompt"]["point"] == list(click) and d["segmenter"] == "region-grow"
    assert abs(d["mask_area"] - int(truth.sum())) < 0.15 * truth.sum()
    assert d["occlusion_estimate"] is not None and abs(d["occlusion_estimate"] - exact) < 0.25
    assert "occlusion_exact" not in d  # not a simulated cell: no ground truth
    assert (tmp_path / "s.rrd").stat().st_size > 10_000
    env_home = dict(env, HOME=str(tmp_path))
    from targo.cmd_review import rerun_executable

    v = subprocess.run(
        [rerun_executable(), "rrd", "verify", str(tmp_path / "s.rrd")],
        capture_output=True,
        text=True,
        env=env_home,
        timeout=120,
    )
    assert v.returncode == 0, v.stderr
    # the same flow, the prompt typed: a bad one, one on the background, then the click
    typed = subprocess.run(
        [*TARGO, "select", "--cell", cfg, "--json", "--out", tmp_path / "t.rrd"],
        input=f"12,x\n3,3\n{click[0]},{click[1]}\n",
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=300,
    )
    assert typed.returncode == 0, typed.stderr
    assert "X,Y (a point)" in typed.stderr and "on the table or background" in typed.stderr
    assert json.loads(typed.stdout)["mask_area"] == d["mask_area"]


def test_select_without_calibration_gives_no_estimate(real_cell, tmp_path, sim_cell):
    _, _, env = real_cell
    cfg, click, _, _ = _replay_cell(tmp_path, sim_cell, calibrated=False)
    p = targo("select", "--cell", cfg, "--point", f"{click[0]},{click[1]}", env=env, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "no occlusion estimate: the camera pose is unknown" in p.stdout


def test_select_in_the_sim_and_bad_prompts(tmp_path):
    p = targo("select", "--level", "hard", "--seed", "3", "--point", "320,240", "--json", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert d["mask_area"] > 100 and 0 <= d["occlusion_exact"] < 1 and d["occlusion_estimate"] is not None
    assert (tmp_path / d["recording"]).exists()
    for args, msg in [
        (("--point", "700,10"), "outside the 640x480 image"),
        (("--point", "5,5"), "on the table or background"),
        (("--box", "10,10,5,20"), "X1 must exceed X0"),
        (("--point", "1,2", "--box", "1,2,3,4"), "not both"),
        (("--point", "1;2"), "X,Y (a point)"),
        (("--segmenter", "sam", "--point", "1,2"), "needs a local checkpoint"),
        (("--segmenter", "sam", "--sam-checkpoint", "nope.pth", "--point", "1,2"), "expects sam_vit_b_01ec64.pth"),
    ]:
        bad = targo("select", *args, cwd=tmp_path)
        assert bad.returncode != 0 and msg in bad.stderr, (args, bad.stderr)
        assert len(bad.stderr.strip().splitlines()) == 1
