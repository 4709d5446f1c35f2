"""scripts/ship_round.py: what a training round ships (a file holding a trained epoch, the faithful TARGO-Net
only above lite), and that it copies those files and no others."""

import importlib.util
import json
import sys
from pathlib import Path

import pytest
import torch

from targo.models.networks import checkpoints as ck

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "ship_round.py"


def ship(monkeypatch, capsys, *args) -> tuple[int, dict]:
    """The script's main in this process (its argv, its printed JSON)."""
    spec = importlib.util.spec_from_file_location("ship_round", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    monkeypatch.setattr(sys, "argv", ["ship_round.py", *map(str, args)])
    code = module.main()
    return code, json.loads(capsys.readouterr().out)


@pytest.fixture(scope="module")
def vgn_weights():
    torch.manual_seed(0)
    return ck.build("vgn").state_dict()


def _trained(out: Path, name: str, weights: dict, held: int, gsr: float, finished: bool = True) -> None:
    best = {"epoch": held, "val_gsr": gsr, "val_cases": 307}
    ck.save_checkpoint(out / f"{name}.pt", "vgn", weights, metrics={"grasp": {"best": best, "history": [best]}})
    (out / f"{name}.grasp.metrics.csv").write_text("epoch,val_gsr\n0,0.5\n")
    if finished:
        (out / f"{name}.done-1").touch()


def test_a_round_ships_the_files_that_beat_their_start(tmp_path, vgn_weights, monkeypatch, capsys):
    out, shipped = tmp_path / "round", tmp_path / "repo"
    out.mkdir()
    _trained(out, "giga", vgn_weights, held=1, gsr=0.75)  # beat its start
    _trained(out, "vgn", vgn_weights, held=0, gsr=0.62)  # no epoch beat it
    _trained(out, "edge-grasp", vgn_weights, held=2, gsr=0.70, finished=False)  # a pass cut off
    _trained(out, "targo-net-lite", vgn_weights, held=1, gsr=0.76)
    _trained(out, "targo-net-faithful", vgn_weights, held=1, gsr=0.74)  # trained, but below lite
    shipped.mkdir()
    code, decisions = ship(monkeypatch, capsys, out, "--into", shipped)
    assert code == 0
    ships = {name: d["ship"] for name, d in decisions.items()}
    assert ships == {
        "targo-net-lite": True, "targo-net-no-sc": False, "giga": True, "giga-hr": False, "vgn": False,
        "edge-grasp": False, "vn-edge-grasp": False, "targo-net-faithful": False,
    }  # fmt: skip
    assert "its start" in decisions["vgn"]["why"] and "lite" in decisions["targo-net-faithful"]["why"]
    assert decisions["giga"]["files"] == ["giga.pt", "giga.grasp.metrics.csv"]
    assert sorted(f.name for f in shipped.iterdir()) == [
        "giga.grasp.metrics.csv", "giga.pt", "targo-net-lite.grasp.metrics.csv", "targo-net-lite.pt",
    ]  # fmt: skip
    code, again = ship(monkeypatch, capsys, out, "--into", tmp_path, "--dry-run")
    assert code == 0 and again == decisions and not list(tmp_path.glob("*.pt"))
