"""Protocol status and report arithmetic."""

import pytest

from targo.protocols.report import report, status, wilson_interval


def test_wilson_interval_known_values():
    lo, hi = wilson_interval(8, 10)
    assert lo == pytest.approx(0.4902, abs=1e-4) and hi == pytest.approx(0.9433, abs=1e-4)
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)
    lo, hi = wilson_interval(10, 10)
    assert hi == pytest.approx(1.0) and lo == pytest.approx(0.7225, abs=1e-4)
    assert wilson_interval(0, 0) == (0.0, 1.0)


def _r(level, planner, outcome, ol, reason=""):
    return {
        "level": level,
        "planner": planner,
        "outcome": outcome,
        "occlusion_level": str(ol),
        "failure_reason": reason,
    }


def test_status_and_report():
    rows = [_r("hard", "antipodal", "success", 0.65)] * 3 + [_r("hard", "antipodal", "failure", 0.71, "no grasp")]
    rows += [_r("easy", "antipodal", "success", 0.05), _r("easy", "antipodal", "aborted", 0.1, "DriverError: x")]
    st = {(s["level"], s["planner"]): s for s in status(rows)}
    assert st[("hard", "antipodal")]["trials"] == 4 and st[("hard", "antipodal")]["remaining"] == 6
    assert st[("easy", "antipodal")]["trials"] == 1 and st[("easy", "antipodal")]["aborted"] == 1
    assert st[("medium", "antipodal")]["trials"] == 0
    rep = report(rows)
    hard = [r for r in rep["levels"] if r["level"] == "hard"][0]
    assert hard["trials"] == 4 and hard["successes"] == 3 and hard["success_rate"] == 0.75
    assert rep["failure_reasons"] == {"antipodal": {"no grasp": 1}} and rep["aborted"] == {"antipodal": 1}
    bins = {b["bin"]: b for b in rep["bins"]}
    assert bins["[0.6, 0.7)"]["trials"] == 3 and bins["[0.7, 0.8)"]["successes"] == 0
