"""The paper's whole real-world protocol in the sim: 10 rounds per level, then status says done (slow)."""

import json

import pytest
from conftest import targo


@pytest.mark.slow
def test_full_protocol_of_ten_rounds_per_level(tmp_path):
    logs = tmp_path / "logs"
    for k, level in enumerate(("easy", "medium", "hard")):
        run = targo(
            "run-trial",
            "--level",
            level,
            "--trials",
            "10",
            "--protocol",
            "paper",
            "--logs",
            logs,
            "--seed",
            500 + 100 * k,
            "--no-record",
            timeout=900,
        )
        assert run.returncode == 0, run.stderr
    status = json.loads(targo("protocol", "status", "--protocol", "paper", "--logs", logs, "--json").stdout)
    by_level = {r["level"]: r for r in status["status"]}
    for level in ("easy", "medium", "hard"):
        assert by_level[level]["trials"] == 10 and by_level[level]["remaining"] == 0
    report = json.loads(targo("protocol", "report", "--protocol", "paper", "--logs", logs, "--json").stdout)
    assert [r["level"] for r in report["levels"]] == ["easy", "medium", "hard"]
    assert sum(b["trials"] for b in report["bins"]) == 30
    for r in report["levels"]:
        lo, hi = r["ci95"]
        assert lo <= r["success_rate"] <= hi
