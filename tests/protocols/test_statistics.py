"""The benchmark's paired statistics: exact McNemar, Newcombe's paired interval, the comparison table."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from targo.protocols.statistics import mcnemar_exact, paired_comparison, paired_difference_interval, wilson_interval


def _binomial_two_sided(b: int, c: int) -> float:
    """The exact two-sided sign test by hand: twice the smaller tail of Binomial(b + c, 1/2), at most 1."""
    n = b + c
    k = min(b, c)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2**n
    return min(1.0, 2 * tail)


@settings(deadline=None)  # the first case imports scipy.stats
@given(st.integers(0, 60), st.integers(0, 60))
def test_mcnemar_is_the_exact_sign_test_of_the_discordant_pairs(b, c):
    expected = 1.0 if b + c == 0 else _binomial_two_sided(b, c)
    assert math.isclose(mcnemar_exact(b, c), expected, rel_tol=1e-9, abs_tol=1e-12)
    assert mcnemar_exact(b, c) == mcnemar_exact(c, b)


def test_mcnemar_separates_a_clear_difference_from_noise():
    assert mcnemar_exact(15, 2) < 0.01  # 15 cases won, 2 lost: a real difference
    assert mcnemar_exact(6, 4) > 0.5  # 6 against 4: nothing shown


@given(st.integers(0, 30), st.integers(0, 30), st.integers(0, 30), st.integers(0, 30))
def test_the_paired_interval_holds_the_difference_and_mirrors(a, b, c, d):
    n = a + b + c + d
    lo, hi = paired_difference_interval(a, b, c, d)
    assert -1.0 <= lo <= hi <= 1.0
    if n:
        diff = (b - c) / n
        assert lo - 1e-12 <= diff <= hi + 1e-12
        mlo, mhi = paired_difference_interval(a, c, b, d)  # the planners swapped
        assert math.isclose(mlo, -hi, abs_tol=1e-12) and math.isclose(mhi, -lo, abs_tol=1e-12)


def test_the_paired_interval_covers_the_true_difference_about_95_percent_of_the_time():
    """Coverage by simulation: 3,000 benchmarks of 60 paired cases where the first planner succeeds 70% of
    the time and the second 55%, correlated (the same hard cases fail both)."""
    rng = np.random.default_rng(0)
    # joint probabilities of (first, second): both 0.5, first only 0.2, second only 0.05, neither 0.25
    probs = [0.5, 0.2, 0.05, 0.25]
    truth = 0.2 - 0.05
    covered = 0
    runs = 3000
    for _ in range(runs):
        a, b, c, d = rng.multinomial(60, probs)
        lo, hi = paired_difference_interval(int(a), int(b), int(c), int(d))
        covered += lo <= truth <= hi
    assert 0.93 <= covered / runs <= 0.975
    # an unpaired interval (ignoring the correlation) would be wider: the paired one is the sharper test
    lo, hi = paired_difference_interval(30, 12, 3, 15)
    w1, w2 = wilson_interval(42, 60), wilson_interval(33, 60)
    unpaired = math.sqrt((42 / 60 - w1[0]) ** 2 + (w2[1] - 33 / 60) ** 2)
    assert (42 - 33) / 60 - lo < unpaired


def test_paired_comparison_counts_the_pairs():
    first = [True, True, False, True, False, True]
    second = [True, False, False, False, True, True]
    r = paired_comparison(first, second)
    assert (r.cases, r.only_first, r.only_second) == (6, 2, 1)
    assert r.gsr_first == round(4 / 6, 4) and r.gsr_second == 0.5 and r.difference == round(1 / 6, 4)
    assert r.mcnemar_p == 1.0
    empty = paired_comparison([], [])
    assert empty.cases == 0 and empty.difference is None and empty.mcnemar_p == 1.0
