"""The planner in the loop that picks a training's best epoch: the benchmark's GSR on fixed training-object
scenes, its finished scenes kept per weights so a validation cut off is taken up where it stopped."""

import pytest
import torch

from targo.models.networks import checkpoints as ck
from targo.protocols import planner_validation as pv
from targo.protocols.offline_benchmark import SceneResult, run_benchmark


def test_a_validation_is_the_benchmark_s_gsr_and_is_taken_up_scene_by_scene(tmp_path, monkeypatch):
    torch.manual_seed(0)
    net, cache = ck.build("vgn"), tmp_path / "vgn.validation.jsonl"
    first = pv.planner_validation("vgn", 1, cache=cache)(net)
    planner = pv.planner_class("vgn")[0](net.eval(), {"model": "vgn"})
    table = run_benchmark({"vgn": planner}, 1, pv.VALIDATION_SEED, objects="train", completion=False)
    assert first == {
        "val_gsr": table["planners"]["vgn"]["all"]["gsr"],
        "val_cases": table["planners"]["vgn"]["all"]["trials"],
    }
    assert first["val_cases"] > 0 and len(cache.read_text().splitlines()) == 1

    calls = []

    def scene(planners, k, *args, **kwargs):  # what the validation runs from here on: counted, not simulated
        calls.append(k)
        return SceneResult(outcomes={"vgn": [(0.5, True), (0.7, False)]})

    monkeypatch.setattr(pv, "benchmark_scene", scene)
    with cache.open("a") as f:
        f.write('{"key": {"weights": "')  # a line torn by a kill mid-write
    assert pv.planner_validation("vgn", 1, cache=cache)(net) == first and calls == []  # all from the cache
    done = []
    more = pv.planner_validation("vgn", 2, cache=cache, progress=lambda k, n: done.append((k, n)))(net)
    assert calls == [1] and done == [(1, 2), (2, 2)]  # only the scene the cache lacks
    assert more["val_cases"] == first["val_cases"] + 2
    assert pv.planner_validation("vgn", 2, cache=cache)(net) == more and calls == [1]  # kept past the torn line
    assert "" not in cache.read_text().splitlines()  # a new line after the torn one only
    with torch.no_grad():
        next(net.parameters()).add_(1.0)  # other weights: nothing of the cache is theirs
    assert pv.planner_validation("vgn", 2, cache=cache)(net) == {"val_gsr": 0.5, "val_cases": 4} and calls == [1, 0, 1]


@pytest.mark.parametrize("text", ["not json\n", '{"key": 1}\n', "[1, 2]\n", '{"key": {}, "scene": "x"}\n'])
def test_a_damaged_cache_is_read_as_holding_nothing(tmp_path, text):
    cache = tmp_path / "c.jsonl"
    cache.write_text(text)
    assert pv._cached(cache, {}) == {}
