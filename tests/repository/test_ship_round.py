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


def _trained(
    out: Path, name: str, weights: dict, held: int, gsr: float, finished: bool = True, start: float | None = None
) -> None:
    """A round's file as the trainer writes it: the best trained epoch, the start's mark as the history's
    epoch 0 where the run began from weights (`start`: its val GSR)."""
    best = {"epoch": held, "val_gsr": gsr, "val_loss": 0.2, "val_cases": 307}
    history = [{"epoch": 0, "val_gsr": start, "val_loss": 0.25, "val_cases": 307}] if start is not None else []
    history += [best] if held else []
    metrics = {"grasp": {"best": best, "history": history}}
    ck.save_checkpoint(out / f"{name}.pt", "vgn", weights, metrics=metrics)
    (out / f"{name}.grasp.metrics.csv").write_text("epoch,val_gsr\n0,0.5\n")
    if finished:
        (out / f"{name}.done-1").touch()


def test_a_round_ships_the_files_that_beat_their_start(tmp_path, vgn_weights, monkeypatch, capsys):
    out, shipped = tmp_path / "round", tmp_path / "repo"
    out.mkdir()
    _trained(out, "giga", vgn_weights, held=1, gsr=0.75, start=0.70)  # beat its start
    _trained(out, "vgn", vgn_weights, held=1, gsr=0.62, start=0.65)  # its best epoch is below its start
    _trained(out, "giga-hr", vgn_weights, held=0, gsr=0.62)  # a file that holds the start itself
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
    assert decisions["vgn"]["why"] == "holds epoch 1, val GSR 0.62, not above its start's 0.65"
    assert "(its start)" in decisions["giga-hr"]["why"] and "lite" in decisions["targo-net-faithful"]["why"]
    assert decisions["giga"]["files"] == ["giga.pt", "giga.grasp.metrics.csv"]
    assert sorted(f.name for f in shipped.iterdir()) == [
        "giga.grasp.metrics.csv", "giga.pt", "targo-net-lite.grasp.metrics.csv", "targo-net-lite.pt",
    ]  # fmt: skip
    code, again = ship(monkeypatch, capsys, out, "--into", tmp_path, "--dry-run")
    assert code == 0 and again == decisions and not list(tmp_path.glob("*.pt"))
