"""Fuzzing the prompts an operator types or passes as --point / --box: a prompt inside the image,
or one line saying why not; never a traceback. The default suite runs 400 texts; `make test-slow` 10,000 and
prints the counts."""

import time

import pytest
from fuzz_tally import Tally
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from targo.core.errors import TargoError
from targo.protocols.selection import parse_prompt, parse_typed

numbers = st.from_regex(r"\s*-?\d{1,25}(\s*,\s*-?\d{1,25}){0,5}\s*", fullmatch=True)
# mostly in or near a 640 x 480 image, so that the range and box-order checks are reached too
plausible = st.lists(st.integers(-50, 700), min_size=1, max_size=5).flatmap(
    lambda xs: st.sampled_from([",", ", ", " ,"]).map(lambda sep: sep.join(map(str, xs)))
)
texts = st.one_of(numbers, plausible, plausible, st.text(max_size=40))


def check(make) -> str:
    """The prompt's outcome: "prompt", "refused" (a one-line TargoError) or "traceback" (anything else)."""
    try:
        prompt = make()
        prompt.check(640, 480)
        return "prompt"
    except TargoError as e:
        return "refused" if "\n" not in str(e) else "traceback"
    except Exception:
        return "traceback"


def outcomes(text: str) -> list[str]:
    """The text typed at the terminal, passed as --point and as --box."""
    return [
        check(lambda: parse_typed(text)),
        check(lambda: parse_prompt(point=text)),
        check(lambda: parse_prompt(box=text)),
    ]


@settings(max_examples=400, deadline=None)
@given(texts)
def test_any_typed_prompt_is_a_prompt_in_the_image_or_one_line(text):
    assert "traceback" not in outcomes(text), repr(text)


def test_the_prompt_oracle_tells_them_apart():
    assert check(lambda: parse_typed("320,240")) == "prompt"
    assert check(lambda: parse_typed("10,10,20,30")) == "prompt"
    assert check(lambda: parse_typed("640,10")) == "refused"
    assert check(lambda: parse_typed("1,2\n3")) == "refused"
    assert check(lambda: parse_typed(None)) == "traceback"  # not a string: the oracle sees a crash as one


@pytest.mark.slow
def test_ten_thousand_prompts(capsys):
    tally = Tally("prompts")  # each text three ways: typed, passed and the terminal's

    @settings(max_examples=10_000, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
    @given(texts)
    def run(text):
        t = time.perf_counter()
        for outcome in outcomes(text):
            tally.add(outcome, t)

    run()
    tally.report(capsys)
    assert tally.total >= 30_000 and tally.get("traceback") == 0 and not tally.hangs
