"""A lab's own planner as a plugin (entry-point group `targo.planners`): listed, benchmarked and run in a
trial by name with its checkpoint; a plugin that fails to build, or builds something else, is one line."""

import json

from conftest import plugin_site, targo

ENTRIES = (
    "top-down = top_down_planner:make\nbroken = top_down_planner:broken\n"
    "not-a-planner = top_down_planner:not_a_planner\nmissing = no_such_module:make\n"
)


def test_a_planner_plugin_is_listed_benchmarked_and_run(tmp_path):
    _, env = plugin_site(tmp_path, "lab-planners", ENTRIES, group="targo.planners")
    listed = targo("models", "planners", "--json", env=env)
    assert listed.returncode == 0, listed.stderr
    rows = {r["name"]: r for r in json.loads(listed.stdout)}
    assert rows["top-down"]["source"] == "plugin top_down_planner:make" and rows["antipodal"]["source"].startswith(
        "built-in"
    )

    settings = tmp_path / "top-down.json"
    settings.write_text(json.dumps({"max_tilt_deg": 10}))
    out = tmp_path / "bench"
    p = targo(
        "benchmark", "--planner", "top-down", "--checkpoint", f"top-down={settings}", "--planner", "antipodal",
        "--scenes", "1", "--out", out, "--json", env=env,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    result = json.loads((out / "benchmark.json").read_text())
    ours, analytic = result["planners"]["top-down"]["all"], result["planners"]["antipodal"]["all"]
    assert ours["trials"] == analytic["trials"] > 0  # the same cases for both
    assert ours["successes"] <= ours["trials"]

    t = targo("run-trial", "--planner", "top-down", "--seed", "3", "--logs", tmp_path / "logs", "--no-record", env=env)
    assert t.returncode == 0, t.stderr
    assert t.stdout.startswith("planner: top-down (") and "succeeded" in t.stdout


def test_a_broken_planner_plugin_is_one_line(tmp_path):
    _, env = plugin_site(tmp_path, "lab-planners", ENTRIES, group="targo.planners")
    for name, why in (
        ("broken", "planner broken (plugin top_down_planner:broken) failed to build: RuntimeError: the weights"),
        ("not-a-planner", "planner not-a-planner (plugin top_down_planner:not_a_planner) returned a ndarray"),
        ("missing", "planner 'missing' failed to load from no_such_module:make: ModuleNotFoundError"),
    ):
        p = targo("run-trial", "--planner", name, "--logs", tmp_path / "logs", "--no-record", env=env)
        assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
        assert why in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "logs").exists()
