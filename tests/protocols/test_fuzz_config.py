"""Fuzzing the cell config: any table a cell.toml can hold is either a config or one typed error
(`TargoError`, one line), never a traceback; each driver table is checked against its driver's Options and
[safety] against the motion limits, when the config is read. The default suite runs 300 examples; `make test-slow` runs 10,000 and
prints how many ended as a config, a refusal, a traceback or a hang (over 60 s)."""

import math
import time
from pathlib import Path

import pytest
from fuzz_tally import Tally
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from targo.core.errors import TargoError
from targo.core.geometry import pose
from targo.core.options import describe
from targo.core.workspace import Container, Workspace
from targo.drivers.registry import all_drivers, driver_options
from targo.drivers.safety import limits_for
from targo.protocols.cell_config import SECTION_TYPES, SECTIONS, config_from_table

KNOWN_KEYS = sorted(
    {o["name"] for k, t, _ in all_drivers() for o in driver_options(k, t)}
    | {o["name"] for cls in SECTION_TYPES.values() for o in describe(cls)}
    | {"type"}
)
TYPES = sorted({t for _, t, _ in all_drivers()} | {"sim", "nope", ""})

# what TOML can hold: strings (unicode too), integers (huge ones), floats (nan, inf), booleans, datetimes,
# arrays and nested tables
scalars = st.one_of(
    st.text(max_size=12),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
    st.datetimes(),
    st.sampled_from(TYPES),
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=3)),
    max_leaves=8,
)
# mostly known names and plausible numbers, so that most documents get past the first check and the deeper
# ones (each section's types and ranges, each driver's Options, the motion limits) are reached too
numbers = st.one_of(st.floats(-2.0, 2.0), st.integers(-5, 300), st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3))
tables = st.dictionaries(
    st.one_of(*[st.sampled_from(KNOWN_KEYS)] * 9, st.text(max_size=8)), st.one_of(numbers, numbers, values), max_size=4
)
documents = st.dictionaries(
    st.one_of(*[st.sampled_from(SECTIONS)] * 9, st.text(max_size=8)), st.one_of(*[tables] * 9, values), max_size=4
)


def check_document(raw: dict) -> str:
    """ "config" or "refused", or the traceback's first line (a bug)."""
    try:
        config = config_from_table(raw, Path("/tmp/fuzz/cell.toml"))
        limits_for(Workspace(), Container(), pose(translation=(0.3, 0.0, 0.5)), config.safety)
        return "config"
    except TargoError as e:
        return "refused" if "\n" not in str(e) else f"a multi-line error: {e!r}"
    except Exception as e:  # what the fuzz is for
        return f"traceback: {type(e).__name__}: {e}"


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(documents)
def test_any_cell_table_is_a_config_or_one_typed_error(raw):
    assert check_document(raw) in ("config", "refused")


def test_the_fuzz_finds_configs_and_refusals():
    """The oracle can tell them apart (the fuzz is not vacuous)."""
    assert check_document({}) == "config"
    assert check_document({"camera": {"type": "realsense", "width": 640}}) == "config"
    assert check_document({"camera": {"type": "realsense", "width": math.nan}}) == "refused"
    assert check_document({"safety": {"max_speed": math.inf}}) == "refused"
    assert check_document({"sim": {"depth_noise": [1, {"a": 2}]}}) == "refused"


@pytest.mark.slow
def test_ten_thousand_cell_tables(capsys):
    tally = Tally("cell.toml")

    @settings(
        max_examples=10_000,
        deadline=None,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
    )
    @given(documents)
    def run(raw):
        t = time.perf_counter()
        outcome = check_document(raw)
        tally.add(outcome if outcome in ("config", "refused") else "traceback", t)

    run()
    tally.report(capsys)
    assert tally.total >= 10_000 and tally.get("traceback") == 0 and not tally.hangs
