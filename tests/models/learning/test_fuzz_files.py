"""Fuzzing the files a lab hands targo from outside: a damaged calibration samples folder
(`targo calibrate --from-samples`) and a checkpoint with damaged metadata (`targo models list`, then a planner
loading it) either work or end with one typed error line, never a traceback. Each mutation starts from a valid
file and replaces, adds or deletes one to three entries with any JSON / metadata value (NaN, inf, huge and
negative numbers, unicode, nesting). The default suite runs 150 examples of each; `make test-slow` 10,000 of
each and prints the counts."""

from __future__ import annotations

import copy
import json
import math
import time
from pathlib import Path

import numpy as np
import pytest
from fuzz_tally import Tally
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from targo.app import main
from targo.core.geometry import invert, pose

# ------------------------------------------------------------------------------------------------- values
scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=10),
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=5), st.dictionaries(st.text(max_size=6), inner, max_size=3)),
    max_leaves=10,
)
# mostly plausible numbers and shapes, so that the deeper checks (rigidity, counts, OpenCV) are reached too
numbers = st.one_of(
    st.floats(-2.0, 2.0),
    st.integers(-3, 12),
    st.lists(st.floats(-1.0, 1.0), min_size=2, max_size=4),
    st.lists(st.lists(st.floats(-1.0, 600.0), min_size=2, max_size=4), min_size=1, max_size=5),
)
anything = st.one_of(values, numbers, numbers)


def mutations(paths: list[tuple], values=anything):
    """One to three (path, value or DELETE) edits at known places of a document."""
    return st.lists(st.tuples(st.sampled_from(paths), st.one_of(values, st.just(DELETE))), min_size=1, max_size=3)


DELETE = "<delete>"


def apply(doc, edits):
    doc = copy.deepcopy(doc)
    for path, value in edits:
        node = doc
        try:
            for key in path[:-1]:
                node = node[key]
            if value == DELETE:
                del node[path[-1]]
            else:
                node[path[-1]] = value
        except (KeyError, IndexError, TypeError):
            continue  # an earlier edit replaced the parent: the later one has nowhere to go
    return doc


def outcome(argv: list[str]) -> str:
    """ "ok", "refused" (a non-zero exit after one line) or "traceback: ..." (what the fuzz is for)."""
    try:
        code = main(argv)
    except SystemExit as e:
        code = e.code
    except Exception as e:
        return f"traceback: {type(e).__name__}: {e}"
    return "ok" if code == 0 else "refused"


# ----------------------------------------------------------------------------------- calibration samples
def samples_doc() -> dict:
    """A valid eye-to-hand samples file: a 4 x 3 corner board on the gripper seen by a fixed camera from 8
    poses, image points projected exactly."""
    import cv2

    K = np.array([[540.0, 0, 320], [0, 540.0, 240], [0, 0, 1]])
    obj = np.array([[x * 0.03, y * 0.03, 0.0] for y in range(3) for x in range(4)])
    T_base_cam = pose(translation=(0.5, 0.0, 0.6)) @ pose(np.diag([1.0, -1.0, -1.0]))
    T_gripper_board = pose(translation=(0.0, -0.04, 0.08))
    rng = np.random.default_rng(0)
    from scipy.spatial.transform import Rotation

    views = []
    for _ in range(8):
        T_bg = pose(
            Rotation.from_rotvec(rng.normal(0, 0.25, 3)) * Rotation.from_euler("x", 180, degrees=True),
            (0.45 + rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), 0.25 + rng.uniform(-0.03, 0.03)),
        )
        T_cb = invert(T_base_cam) @ T_bg @ T_gripper_board
        rvec, _ = cv2.Rodrigues(T_cb[:3, :3])
        img, _ = cv2.projectPoints(obj, rvec, T_cb[:3, 3], K, np.zeros(5))
        views.append(
            {
                "image": "none.png",
                "T_base_gripper": T_bg.tolist(),
                "ids": list(range(len(obj))),
                "image_points": img.reshape(-1, 2).tolist(),
                "object_points": obj.tolist(),
            }
        )
    return {
        "schema": 1,
        "kind": "targo-hand-eye-samples",
        "mode": "eye-to-hand",
        "intrinsics": {"width": 640, "height": 480, "K": K.tolist()},
        "board": {
            "dictionary": "DICT_4X4_50",
            "squares_x": 5,
            "squares_y": 7,
            "square_length": 0.03,
            "marker_length": 0.022,
            "margin": 0.01,
        },
        "views": views,
    }


SAMPLES = samples_doc()
SAMPLE_PATHS = (
    [
        ("mode",),
        ("schema",),
        ("kind",),
        ("intrinsics",),
        ("intrinsics", "K"),
        ("intrinsics", "K", 0),
        ("intrinsics", "K", 1, 1),
        ("board",),
        ("views",),
        ("views", 0),
        ("views", 3),
        ("extra",),
    ]
    + [("views", i, key) for i in (0, 2, 7) for key in ("T_base_gripper", "ids", "image_points", "object_points")]
    + [
        ("views", 1, "T_base_gripper", 3),
        ("views", 1, "T_base_gripper", 0, 0),
        ("views", 4, "image_points", 2),
        ("views", 4, "object_points", 0, 2),
        ("views", 5, "ids", 0),
    ]
)


def check_samples(doc: dict, folder: Path) -> str:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "samples.json").write_text(json.dumps(doc))  # NaN and Infinity as JSON's extension writes them
    return outcome(["calibrate", "--from-samples", str(folder), "--out", str(folder.parent / "out.json")])


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture]
)
@given(mutations(SAMPLE_PATHS))
def test_any_damaged_samples_folder_is_solved_or_refused_in_one_line(tmp_path, edits):
    assert check_samples(apply(SAMPLES, edits), tmp_path / "s") in ("ok", "refused")


def test_the_samples_oracle_tells_them_apart(tmp_path):
    """The valid file solves, and damage the readers must catch is refused (the fuzz is not vacuous)."""
    assert check_samples(SAMPLES, tmp_path / "a") == "ok"
    assert (
        check_samples(apply(SAMPLES, [(("views", 0, "T_base_gripper", 3), [5, 5, 5, 0])]), tmp_path / "b") == "refused"
    )
    assert check_samples(apply(SAMPLES, [(("intrinsics", "K"), "abc")]), tmp_path / "c") == "refused"
    assert (
        check_samples(apply(SAMPLES, [(("views", 2, "image_points", 1), [math.nan, 3.0])]), tmp_path / "d") == "refused"
    )


# ---------------------------------------------------------------------------------- checkpoint metadata
@pytest.fixture(scope="module")
def vgn_file(tmp_path_factory) -> dict:
    """A valid VGN checkpoint's contents (untrained weights: the fuzz is about the metadata)."""
    import torch

    from targo.models.networks import checkpoints as ck

    path = tmp_path_factory.mktemp("ck") / "vgn.pt"
    torch.manual_seed(0)
    ck.save_checkpoint(
        path,
        "vgn",
        ck.build("vgn").state_dict(),
        training={"samples": 10, "steps": 2},
        metrics={"grasp": {"best_epoch": 1, "history": [{"epoch": 1, "val_gsr": 0.5}]}},
    )
    return torch.load(path, weights_only=True)


META_PATHS = [
    ("format",),
    ("version",),
    ("model",),
    ("config_name",),
    ("config",),
    ("training",),
    ("training", "samples"),
    ("training", "steps"),
    ("metrics",),
    ("metrics", "grasp"),
    ("metrics", "grasp", "best_epoch"),
    ("metrics", "grasp", "history"),
    ("metrics", "grasp", "history", 0),
    ("metrics", "grasp", "history", 0, "val_gsr"),
    ("code_version",),
    ("created_at",),
    ("sha256",),
    ("extra",),
]
meta_values = st.one_of(anything, st.sampled_from(["vgn", "giga", "targo-net", "default", "lite", "targo-ckpt"]))


def check_checkpoint(contents: dict, folder: Path) -> str:
    """`targo models list` over the folder, then a VGN planner from the file: both one line or working."""
    import torch

    folder.mkdir(parents=True, exist_ok=True)
    torch.save(contents, folder / "vgn.pt")
    listing = outcome(["models", "list", str(folder), "--json"])
    if listing.startswith("traceback"):
        return listing
    from targo.core.errors import TargoError
    from targo.models.planning.registry import make_planner

    try:
        make_planner("vgn", folder / "vgn.pt")
        return "ok"
    except TargoError as e:
        return "refused" if "\n" not in str(e) else f"a multi-line error: {e!r}"
    except Exception as e:
        return f"traceback: {type(e).__name__}: {e}"


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture]
)
@given(mutations(META_PATHS, meta_values))
def test_any_damaged_checkpoint_metadata_is_listed_and_loaded_or_refused(vgn_file, tmp_path, edits):
    assert check_checkpoint(apply(vgn_file, edits), tmp_path / "m") in ("ok", "refused")


def test_the_checkpoint_oracle_tells_them_apart(vgn_file, tmp_path):
    assert check_checkpoint(vgn_file, tmp_path / "a") == "ok"
    assert check_checkpoint(apply(vgn_file, [(("model",), "giga")]), tmp_path / "b") == "refused"
    assert check_checkpoint(apply(vgn_file, [(("sha256",), "0" * 64)]), tmp_path / "c") == "refused"


# ------------------------------------------------------------------------------------------ 10,000 each
@pytest.mark.slow
def test_ten_thousand_damaged_files(vgn_file, tmp_path, capsys):
    tallies = {"samples": Tally("calibration-samples"), "checkpoint": Tally("checkpoint-metadata")}

    def tally(kind, result, t0):
        tallies[kind].add(result if result in ("ok", "refused") else "traceback", t0)

    common = dict(
        max_examples=10_000,
        deadline=None,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
    )

    @settings(**common)
    @given(mutations(SAMPLE_PATHS))
    def samples(edits):
        t0 = time.perf_counter()
        tally("samples", check_samples(apply(SAMPLES, edits), tmp_path / "s"), t0)

    @settings(**common)
    @given(mutations(META_PATHS, meta_values))
    def metadata(edits):
        t0 = time.perf_counter()
        tally("checkpoint", check_checkpoint(apply(vgn_file, edits), tmp_path / "m"), t0)

    samples()
    tallies["samples"].report(capsys)
    tallies["checkpoint"].restart()
    metadata()
    tallies["checkpoint"].report(capsys)
    assert all(t.total >= 10_000 and not t.get("traceback") and not t.hangs for t in tallies.values())
