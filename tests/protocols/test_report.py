"""Protocol status and report arithmetic."""

import json

import pytest

from targo.protocols.report import report, status
from targo.protocols.statistics import Comparisons, wilson_interval
from targo.protocols.tracker import TrialRow


def test_wilson_interval_known_values():
    lo, hi = wilson_interval(8, 10)
    assert lo == pytest.approx(0.4902, abs=1e-4) and hi == pytest.approx(0.9433, abs=1e-4)
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)
    lo, hi = wilson_interval(10, 10)
    assert hi == pytest.approx(1.0) and lo == pytest.approx(0.7225, abs=1e-4)
    assert wilson_interval(0, 0) == (0.0, 1.0)


def _r(level, planner, outcome, ol, reason=""):
    return TrialRow(level=level, planner=planner, outcome=outcome, occlusion_level=ol, failure_reason=reason)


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


def _t(planner, level, seed, outcome):
    return TrialRow(planner=planner, level=level, seed=seed, outcome=outcome, occlusion_level=0.5)


def test_compare_pairs_the_trials_of_the_same_level_and_seed():
    from targo.protocols.report import compare_trials

    rows = []
    for seed in range(10):  # hard: targo-net wins seeds 0-6, both fail 7-9
        rows.append(_t("targo-net", "hard", seed, "success" if seed < 7 else "failure"))
        rows.append(_t("antipodal", "hard", seed, "failure"))
    rows.append(_t("antipodal", "hard", 99, "success"))  # no targo-net trial of seed 99: no pair
    rows.append(_t("targo-net", "easy", 3, "success"))
    rows.append(_t("antipodal", "easy", 3, "aborted"))  # aborted: no pair
    rows.append(_t("antipodal", "hard", 0, "success"))  # a second trial of the same scene: left out
    comp = compare_trials(rows)
    assert comp.reference == "targo-net" and comp.repeated == {"antipodal": 1}
    hard = comp.against["antipodal"]["hard"]
    assert (hard.cases, hard.only_first, hard.only_second, hard.difference) == (10, 7, 0, 0.7)
    assert hard.mcnemar_p == pytest.approx(2 / 2**7, rel=1e-3) and hard.difference_ci95[0] > 0.25
    assert comp.against["antipodal"]["easy"].cases == 0
    assert comp.against["antipodal"]["all"].cases == 10
    assert Comparisons.from_dict(comp.to_dict()) == comp  # as a result file holds it, and back
    flipped = compare_trials(rows, reference="antipodal").against["targo-net"]["hard"]
    assert flipped.difference == -0.7 and flipped.mcnemar_p == hard.mcnemar_p
    with pytest.raises(ValueError, match="has no judged trials"):
        compare_trials(rows, reference="vgn")


def test_protocol_report_compare_reads_several_protocols(tmp_path):
    from dataclasses import replace

    from conftest import targo

    from targo.protocols.tracker import Tracker

    for planner, wins in (("targo-net", 8), ("giga", 3)):
        t = Tracker(tmp_path / f"sim-{planner}").open()
        for seed in range(10):
            outcome = "success" if seed < wins else "failure"
            t.append(replace(_t(planner, "medium", 1000 + seed, outcome), trial_id=f"sim-{planner}-{seed:04d}"))
    args = ("protocol", "report", "--logs", tmp_path, "--protocol", "sim-targo-net", "--protocol", "sim-giga")
    p = targo(*args, "--compare", "--json")
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    medium = d["comparisons"]["against"]["giga"]["medium"]
    assert (medium["cases"], medium["only_first"], medium["only_second"]) == (10, 5, 0)
    table = targo(*args, "--compare")
    assert table.returncode == 0 and "targo-net against each planner" in table.stdout and "+50.0" in table.stdout
    bad = targo(*args, "--compare", "--reference", "vgn")
    assert bad.returncode == 2 and "--reference" in bad.stderr and "Traceback" not in bad.stderr
