"""The planner boundary: whatever a planner (a plugin here) returns, nothing but a finite rigid grasp within
the cell's stroke reaches the arm or the trial's row; a planner that raises or returns no Plan aborts that
trial in one line (run-trial) or fails that case (the benchmark), never the run."""

import csv
import json

import numpy as np
import pytest
from conftest import plugin_site, targo

from targo.core.errors import PlannerError
from targo.core.geometry import pose
from targo.core.gripper import GRIPPER_MODELS, PANDA_HAND
from targo.models.planning.grasp import Grasp
from targo.models.planning.interface import Plan, Planner
from targo.models.planning.validation import (
    BEYOND_STROKE,
    INVALID_POSE,
    INVALID_SCORE,
    INVALID_WIDTH,
    checked_plan,
    grasp_problem,
)

ENTRIES = "".join(
    f"{name} = hostile_planner:{fn}\n"
    for name, fn in (
        ("wide", "wide"),
        ("negative", "negative"),
        ("nan-pose", "nan_pose"),
        ("mirrored", "mirrored"),
        ("raising", "raising"),
        ("returns-none", "returns_none"),
    )
)


def _grasp(**kw):
    g = Grasp(pose(translation=(0.1, 0.1, 0.1)), 0.04, 0.9)
    for k, v in kw.items():
        setattr(g, k, v)
    return g


@pytest.mark.parametrize(
    "grasp, why",
    [
        (_grasp(), None),
        (_grasp(width=0.0), None),
        (_grasp(width=0.0801), BEYOND_STROKE),
        (_grasp(width=5.0), BEYOND_STROKE),
        (_grasp(width=-1.0), INVALID_WIDTH),
        (_grasp(width=float("nan")), INVALID_WIDTH),
        (_grasp(width="0.04"), INVALID_WIDTH),
        (_grasp(score=float("inf")), INVALID_SCORE),
        (_grasp(T_task_grasp=np.diag([1.0, 1.0, -1.0, 1.0])), INVALID_POSE),  # a reflection
        (_grasp(T_task_grasp=np.diag([2.0, 2.0, 2.0, 1.0])), INVALID_POSE),  # a scaling
        (_grasp(T_task_grasp=np.full((4, 4), np.nan)), INVALID_POSE),
        (_grasp(T_task_grasp=np.eye(3)), INVALID_POSE),
        (_grasp(T_task_grasp=[[1e308] * 4] * 4), INVALID_POSE),
    ],
)
def test_each_bad_grasp_has_its_reason(grasp, why):
    assert grasp_problem(grasp, PANDA_HAND) == why


def test_the_stroke_is_the_cells_hand():
    g = _grasp(width=0.12)
    assert grasp_problem(g, PANDA_HAND) == BEYOND_STROKE
    assert grasp_problem(g, GRIPPER_MODELS["robotiq-2f-140"]) is None
    assert grasp_problem(_grasp(width=0.15), GRIPPER_MODELS["robotiq-2f-140"]) == BEYOND_STROKE


class _Fixed(Planner):
    name = "fixed"

    def __init__(self, out):
        self.out = out

    def plan(self, obs):
        if isinstance(self.out, BaseException):
            raise self.out
        return self.out


class _Obs:
    hand = PANDA_HAND


def test_bad_grasps_are_dropped_and_counted_good_ones_kept_in_order():
    good = [_grasp(score=0.8), _grasp(score=0.5)]
    plan = checked_plan(_Fixed(Plan([_grasp(width=5.0), good[0], "junk", good[1]], {"too wide": 2})), _Obs())
    assert plan.grasps == good
    assert plan.rejections == {"too wide": 2, BEYOND_STROKE: 1, "not a Grasp from the planner": 1}


@pytest.mark.parametrize(
    "out, message",
    [
        (RuntimeError("boom\nsecond line"), "planner 'fixed' failed: RuntimeError: boom second line"),
        (None, "planner 'fixed' returned NoneType, not a Plan"),
        ([_grasp()], "planner 'fixed' returned list, not a Plan"),
        (Plan(grasps=None), "planner 'fixed': its plan's grasps are a NoneType, not a list"),  # type: ignore[arg-type]
    ],
)
def test_a_planner_that_fails_is_one_planner_error(out, message):
    with pytest.raises(PlannerError) as e:
        checked_plan(_Fixed(out), _Obs())
    assert str(e.value) == message


def test_an_interrupt_in_a_planner_is_not_caught():
    with pytest.raises(KeyboardInterrupt):
        checked_plan(_Fixed(KeyboardInterrupt()), _Obs())


def test_hostile_plugins_in_run_trial(tmp_path):
    _, env = plugin_site(tmp_path, "hostile-planners", ENTRIES, group="targo.planners")
    logs = tmp_path / "logs"
    codes = {}
    for name in ("wide", "negative", "nan-pose", "mirrored", "raising", "returns-none"):
        p = targo("run-trial", "--planner", name, "--seed", "3", "--logs", logs, "--no-record", env=env)
        codes[name] = p.returncode
        assert "Traceback" not in p.stderr + p.stdout, p.stderr
    rows = {r["planner"]: r for r in csv.DictReader(open(logs / "default" / "trials.csv"))}
    for name in ("wide", "negative", "nan-pose", "mirrored"):  # the one grasp refused: nothing moved
        assert codes[name] == 0
        assert (rows[name]["outcome"], rows[name]["failure_reason"]) == ("failure", "no grasp")
        assert rows[name]["grasp_width"] == "" and rows[name]["grasp_pose"] == ""
    assert codes["raising"] == codes["returns-none"] == 3  # a trial ended aborted
    assert rows["raising"]["outcome"] == "aborted"
    assert rows["raising"]["failure_reason"] == (
        "PlannerError: planner 'raising' failed: ZeroDivisionError: the lab's planner divided by zero"
    )
    assert (
        rows["returns-none"]["failure_reason"] == "PlannerError: planner 'returns-none' returned NoneType, not a Plan"
    )


def test_a_failing_planner_fails_its_cases_and_the_benchmark_goes_on(tmp_path):
    _, env = plugin_site(tmp_path, "hostile-planners", ENTRIES, group="targo.planners")
    out = tmp_path / "bench"
    b = targo(
        "benchmark", "--planner", "raising", "--planner", "wide", "--planner", "antipodal", "--scenes", "1",
        "--out", out, "--json", env=env,
    )  # fmt: skip
    assert b.returncode == 0 and "Traceback" not in b.stderr, b.stderr
    assert "raising: 5 case(s) failed in the planner" in b.stderr
    result = json.loads((out / "benchmark.json").read_text())["planners"]
    assert result["raising"]["planner_errors"]["cases"] == result["raising"]["all"]["trials"] == 5
    assert result["raising"]["all"]["successes"] == result["wide"]["all"]["successes"] == 0
    assert result["antipodal"]["all"]["successes"] > 0  # the run went on past the failing planner
