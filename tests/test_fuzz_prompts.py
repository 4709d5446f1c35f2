"""Fuzzing the prompts an operator types or passes as --point / --box (issue 14): a prompt inside the image,
or one line saying why not; never a traceback."""

from hypothesis import given, settings
from hypothesis import strategies as st

from targo.core.errors import TargoError
from targo.protocols.selection import parse_prompt, parse_typed

numbers = st.from_regex(r"\s*-?\d{1,25}(\s*,\s*-?\d{1,25}){0,5}\s*", fullmatch=True)
texts = st.one_of(numbers, st.text(max_size=40))


def check(make) -> str:
    try:
        prompt = make()
        prompt.check(640, 480)
        return "prompt"
    except TargoError as e:
        assert "\n" not in str(e), str(e)
        return "refused"


@settings(max_examples=400, deadline=None)
@given(texts)
def test_any_typed_prompt_is_a_prompt_in_the_image_or_one_line(text):
    assert check(lambda: parse_typed(text)) in ("prompt", "refused")
    assert check(lambda: parse_prompt(point=text)) in ("prompt", "refused")
    assert check(lambda: parse_prompt(box=text)) in ("prompt", "refused")


def test_the_prompt_oracle_tells_them_apart():
    assert check(lambda: parse_typed("320,240")) == "prompt"
    assert check(lambda: parse_typed("10,10,20,30")) == "prompt"
    assert check(lambda: parse_typed("640,10")) == "refused"
    assert check(lambda: parse_typed("1,2\n3")) == "refused"
