"""Typed config tables (targo.core.options) and every driver's options: a wrong key, type or range is one
line naming the key, nothing is coerced silently, and the manual's table is the code's."""

import dataclasses
import math
import re
from typing import Literal

import pytest
from conftest import REPO as REPO_ROOT
from conftest import targo

from targo.core.errors import ConfigError
from targo.core.options import describe, option, parse_options
from targo.drivers import registry
from targo.drivers.context import DriverContext

ROOT = REPO_ROOT


@dataclasses.dataclass(frozen=True, kw_only=True)
class Example:
    name: str = option(help="required", required=True)
    width: int = option(640, min=1, max=4096)
    gain: float = option(1.0, min=0.0)
    live: bool = option(False)
    mode: Literal["a", "b"] = option("a")
    port: str | int | None = option(None)
    tags: list[str] = option([])

    def __post_init__(self):
        if self.name == "bad":
            raise ValueError("name may not be bad")


@pytest.mark.parametrize(
    "table, message",
    [
        ({}, "[t] name: required"),
        ({"name": "x", "colour": 1}, "[t]: unknown option(s) colour (known: name, width"),
        ({"name": "x", "width": "wide"}, '[t] width: expected an integer, got "wide"'),
        ({"name": "x", "width": 30.5}, "[t] width: expected an integer, got 30.5"),
        ({"name": "x", "width": True}, "[t] width: expected an integer, got True"),
        ({"name": "x", "width": 0}, "[t] width: expected from 1 to 4096, got 0"),
        ({"name": "x", "gain": math.nan}, "[t] gain: expected a finite number, got nan"),
        ({"name": "x", "gain": -math.inf}, "[t] gain: expected a finite number, got -inf"),
        ({"name": "x", "gain": -1}, "[t] gain: expected >= 0.0, got -1.0"),
        ({"name": "x", "gain": "1"}, '[t] gain: expected a number, got "1"'),
        ({"name": "x", "live": 1}, "[t] live: expected true or false, got 1"),
        ({"name": "x", "mode": "c"}, '[t] mode: expected one of "a", "b", got "c"'),
        ({"name": "x", "port": 1.5}, "[t] port: expected string or integer (optional), got 1.5"),
        ({"name": "x", "tags": "a"}, '[t] tags: expected a list of string, got "a"'),
        ({"name": "x", "tags": ["a", 2]}, "[t] tags[1]: expected a string, got 2"),
        ({"name": "bad"}, "[t]: name may not be bad"),
        ([1, 2], "[t]: expected a table, got [1, 2]"),
    ],
)
def test_bad_tables_are_one_line_naming_the_key(table, message):
    with pytest.raises(ConfigError) as e:
        parse_options(Example, table, "[t]")
    assert str(e.value).startswith(message), str(e.value)
    assert "\n" not in str(e.value)


def build_driver(kind: str, table: dict, context: DriverContext):
    """A driver from a config table, as a cell config builds it: the table checked, then the driver made."""
    return registry.make_driver(registry.driver_section(kind, table), context)


def test_good_tables_keep_their_values_and_defaults():
    o = parse_options(Example, {"name": "x", "gain": 2, "port": 502, "tags": ["a"]}, "[t]")
    assert (o.name, o.width, o.gain, o.live, o.mode, o.port, o.tags) == ("x", 640, 2.0, False, "a", 502, ["a"])
    assert isinstance(o.gain, float)
    assert parse_options(Example, {"name": "y"}, "[t]").tags == [] and Example(name="z").tags is not o.tags
    assert parse_options(Example, o, "[t]") is o  # an Options instance passes through
    described = {d["name"]: d for d in describe(Example)}
    assert described["name"]["required"] and described["width"]["default"] == 640 and described["width"]["max"] == 4096


# a value of the wrong type for each kind of option (the described type's name decides)
WRONG = {"integer": "wide", "number": "fast", "true or false": "yes", "string": 5}
# the least each driver needs to be built, so that the option under test is the only thing wrong
BASE = {
    ("arm", "ur-rtde"): {"host": "10.0.0.2"},
    ("gripper", "onrobot-rg"): {"host": "10.0.0.3"},
    ("gripper", "robotiq-2f"): {"port": "/dev/ttyUSB0"},
    ("camera", "replay"): {"frames": "f.npz"},
    ("camera", "realsense-bag"): {"path": "s.bag"},
}


def _wrong(type_name: str):
    if type_name.startswith("list of"):
        return "not-a-list"
    if '"' in type_name:  # a choice
        return "bogus-choice"
    return WRONG.get(type_name.removesuffix(" (optional)"), [[1]])


BUILT_IN = [(k, t) for k, t, s in registry.all_drivers() if s.startswith("built-in")]


@pytest.mark.parametrize("kind, type_name", BUILT_IN)
def test_every_driver_refuses_a_wrongly_typed_value_for_each_option(kind, type_name):
    options = registry.driver_options(kind, type_name)
    assert options, f"{kind} {type_name} declares no options"
    for o in options:
        table = {"type": type_name, **BASE.get((kind, type_name), {}), o["name"]: _wrong(o["type"])}
        with pytest.raises(ConfigError) as e:
            build_driver(kind, table, DriverContext())
        assert str(e.value).startswith(f"[{kind}] {o['name']}: expected"), (o, str(e.value))
        assert "\n" not in str(e.value)
    with pytest.raises(ConfigError, match=re.escape(f"[{kind}]: unknown option(s) colour")):
        build_driver(kind, {"type": type_name, **BASE.get((kind, type_name), {}), "colour": 1}, DriverContext())


def test_the_manual_table_is_the_code():
    manual = (ROOT / "docs" / "cells.md").read_text()
    table = re.search(r"<!-- driver-options -->\n(.*?)<!-- /driver-options -->", manual, re.S).group(1)
    assert table == targo("drivers", "list", "--markdown").stdout


def test_a_wrongly_typed_camera_option_in_a_cell_config_is_one_line(tmp_path):
    cfg = tmp_path / "cell.toml"
    cfg.write_text('[cell]\nname = "lab"\n[camera]\ntype = "realsense"\nwidth = "wide"\n')
    p = targo("run-trial", "--cell", cfg, "--logs", tmp_path / "logs")
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr.strip() == 'targo: error: [camera] width: expected an integer, got "wide"'


def test_every_cell_section_refuses_a_wrongly_typed_value_for_each_key(tmp_path):
    from targo.protocols.cell_config import (
        CalibrationSection,
        CellSection,
        ContainerSection,
        PerceptionSection,
        SimSection,
        WorkspaceSection,
        load_config,
    )

    cfg = tmp_path / "cell.toml"
    for section, cls in (
        ("cell", CellSection),
        ("sim", SimSection),
        ("workspace", WorkspaceSection),
        ("container", ContainerSection),
        ("calibration", CalibrationSection),
        ("perception", PerceptionSection),
    ):
        for o in describe(cls):
            bad = _wrong(o["type"])
            value = f'"{bad}"' if isinstance(bad, str) else str(bad).lower()
            cfg.write_text(f"[{section}]\n{o['name']} = {value}\n")
            with pytest.raises(ConfigError) as e:
                load_config(cfg)
            assert str(e.value).startswith(f"[{section}] {o['name']}: expected"), (section, o, str(e.value))
