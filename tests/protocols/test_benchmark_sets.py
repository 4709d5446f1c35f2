"""Balanced benchmark sets: drawn bin by bin, saved once with their hash, refused when damaged, and run case
for case by the benchmark."""

import json

import pytest
from conftest import targo
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from targo.core.errors import StorageError
from targo.core.levels import bin_of
from targo.protocols.benchmark_sets import BIN_NAMES, BenchmarkSet, SetCase, draw_set, load_set, save_set


def _fake_scenes(k: int) -> list[tuple[int, str, float]]:
    """Scene k's targets in a made-up world: three a scene, OLs spread by a fixed rule, high bins rare."""
    return [(uid, f"obj{uid}", ((k * 0.137 + uid * 0.29) % 1.0) ** 1.6 * 0.95) for uid in (3, 5, 9)]


def _batched(indices):
    return [_fake_scenes(k) for k in indices]


def test_a_draw_fills_every_bin_to_the_same_count_whatever_the_batch():
    seen = []
    one = draw_set(4, 7, 0.3, "test", _batched, batch=1, progress=lambda k, n: seen.append((k, n)))
    many = draw_set(4, 7, 0.3, "test", _batched, batch=7)
    assert one == many and one.sha256() == many.sha256()
    per_bin = {b: sum(1 for c in one.cases if bin_of(c.occlusion) == b) for b in BIN_NAMES}
    assert set(per_bin.values()) == {4} and len(one.cases) == 36
    # in scene and uid order; a target whose bin was full was skipped, and the draw stopped at the last bin
    assert [(c.scene, c.uid) for c in one.cases] == sorted((c.scene, c.uid) for c in one.cases)
    drawn = [t for k in range(one.scenes_drawn) for t in _fake_scenes(k) if t[2] < 0.9]
    assert len(drawn) > len(one.cases)
    assert any(c.scene == one.scenes_drawn - 1 for c in one.cases)
    assert seen[-1] == (36, 36) and all(k <= n for k, n in seen)


def test_a_draw_that_cannot_fill_the_bins_says_which_are_short():
    def low(indices):
        return [[(1, "a", 0.05), (2, "b", 0.15)] for _ in indices]

    with pytest.raises(StorageError, match=r"30 scenes did not fill every bin to 2 targets \(short: \[0\.2, 0\.3\) 0"):
        draw_set(2, 0, 0.3, "test", low, max_scenes=30)


def test_a_saved_set_loads_equal_and_a_changed_one_is_refused(tmp_path):
    s = draw_set(2, 7, 0.3, "test", _batched)
    path = tmp_path / "set.json"
    save_set(s, path)
    assert load_set(path) == s and not (tmp_path / "set.json.tmp").exists()
    data = json.loads(path.read_text())
    assert data["sha256"] == s.sha256() and len(data["cases"]) == 18
    data["cases"][0]["occlusion"] += 0.01
    path.write_text(json.dumps(data))
    with pytest.raises(StorageError, match="does not match its sha256"):
        load_set(path)
    path.write_bytes(b"{" + b" " * (9 * 1024 * 1024))
    with pytest.raises(StorageError, match="larger than a benchmark set can be"):
        load_set(path)
    with pytest.raises(StorageError, match="cannot read the benchmark set"):
        load_set(tmp_path / "none.json")


@settings(max_examples=60, suppress_health_check=[HealthCheck.function_scoped_fixture], deadline=None)
@given(
    st.recursive(
        st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True) | st.text(max_size=8),
        lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=12), inner, max_size=6),
        max_leaves=20,
    ),
    st.sampled_from(["kind", "version", "seed", "cases", "per_bin", "objects", None]),
)
def test_any_damaged_set_file_is_one_storage_error(tmp_path, junk, key):
    good = BenchmarkSet(1, 0.3, "test", 1, 3, (SetCase(0, 4, "mug", 0.45),)).body()
    data = junk if key is None else {**good, key: junk}
    path = tmp_path / "fuzz.json"
    path.write_text(json.dumps(data))
    with pytest.raises(StorageError):
        load_set(path)


def _small_set(tmp_path):
    """A hand-made set of the benchmark's first two scenes (seed 12345), two targets each."""
    from targo.protocols.offline_benchmark import scene_targets

    cases = tuple(SetCase(k, uid, name, ol) for k in (0, 1) for uid, name, ol in scene_targets(k, 12345)[:2])
    s = BenchmarkSet(12345, 0.3, "test", 1, 2, cases)
    save_set(s, tmp_path / "small.json")
    return s


def test_the_benchmark_runs_a_set_s_cases_and_compares_its_planners(tmp_path):
    s = _small_set(tmp_path)
    out = tmp_path / "out"
    p = targo(
        "benchmark", "--planner", "antipodal", "--planner", "targo-net", "--set", tmp_path / "small.json",
        "--out", out, "--json", cwd=tmp_path,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert d["set"]["sha256"] == s.sha256() and d["set"]["cases"] == 4 == d["cases"]
    assert [(c["scene"], c["uid"]) for c in d["case_outcomes"]] == [(c.scene, c.uid) for c in s.cases]
    comp = d["comparisons"]
    assert comp["reference"] == "targo-net" and list(comp["against"]) == ["antipodal"]
    pair = comp["against"]["antipodal"]["all"]
    ref = [c["success"]["targo-net"] for c in d["case_outcomes"]]
    other = [c["success"]["antipodal"] for c in d["case_outcomes"]]
    assert pair["only_first"] == sum(x and not y for x, y in zip(ref, other))
    assert pair["gsr_first"] == d["planners"]["targo-net"]["all"]["gsr"]
    assert sum(comp["against"]["antipodal"][lvl]["cases"] for lvl in ("easy", "medium", "hard")) == 4
    for fmt in ("png", "pdf", "svg"):
        assert (out / f"gsr_vs_occlusion.{fmt}").stat().st_size > 3000
    # the set's seed is the run's: another --seed is one line, and so is a set this version does not draw
    clash = targo("benchmark", "--planner", "antipodal", "--set", tmp_path / "small.json", "--seed", "1", cwd=tmp_path)
    assert clash.returncode == 2 and "holds a set with --seed 12345, not 1" in clash.stderr
    wrong = BenchmarkSet(12345, 0.3, "test", 1, 1, (SetCase(0, s.cases[0].uid, s.cases[0].target, 0.123456),))
    save_set(wrong, tmp_path / "wrong.json")
    p = targo("benchmark", "--planner", "antipodal", "--set", tmp_path / "wrong.json", "--out", out, cwd=tmp_path)
    assert p.returncode != 0 and "drawn by another version" in p.stderr and "Traceback" not in p.stderr
    none = targo("benchmark", "--planner", "antipodal", "--set", tmp_path / "absent.json", cwd=tmp_path)
    assert none.returncode != 0 and "--per-bin N draws one there" in none.stderr


def test_contradicting_benchmark_options_are_one_line_each(tmp_path):
    s = BenchmarkSet(12345, 0.3, "test", 3, 1, (SetCase(0, 4, "mug", 0.45),))
    save_set(s, tmp_path / "set.json")
    for args, words in (
        (("--scenes", "2", "--per-bin", "3"), "--scenes counts scenes of a plain run"),
        (("--set", tmp_path / "set.json", "--per-bin", "5"), "holds a set with --per-bin 3, not 5"),
        (("--set", tmp_path / "set.json", "--reference", "vgn"), "--reference vgn is not one of the planners"),
        (("--set", tmp_path), "cannot read the benchmark set"),
    ):
        p = targo("benchmark", "--planner", "antipodal", *args, "--out", tmp_path / "out", cwd=tmp_path)
        assert p.returncode in (2, 3) and words in p.stderr, (args, p.stderr)
        assert len(p.stderr.strip().splitlines()) == 1 and not (tmp_path / "out").exists()
