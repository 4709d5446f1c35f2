"""Every command's --help reads whole on an 80-column terminal: no option name, default or choice is cut
(no `…`) and no line is wider than the terminal."""

from typer.core import TyperGroup
from typer.testing import CliRunner

from targo.app import COMMANDS, app, load_command


def _paths() -> list[list[str]]:
    """Every command and sub-command as its argument path, e.g. ["train", "grasp"]."""
    paths = []

    def walk(cmd, path: list[str]) -> None:
        paths.append(path)
        if isinstance(cmd, TyperGroup):
            for name, sub in cmd.commands.items():
                walk(sub, [*path, name])

    for name in COMMANDS:
        walk(load_command(name), [name])
    return paths


def test_every_help_is_whole_at_80_columns():
    runner = CliRunner()
    paths = [[], *_paths()]
    assert ["train", "grasp"] in paths and ["run-trial"] in paths
    for path in paths:
        r = runner.invoke(app, [*path, "--help"], env={"COLUMNS": "80"}, terminal_width=80)
        assert r.exit_code == 0, (path, r.output)
        assert "…" not in r.output, (path, [line for line in r.output.splitlines() if "…" in line])
        wide = [line for line in r.output.splitlines() if len(line) > 80]
        assert not wide, (path, wide)


def test_a_flag_that_is_off_by_default_has_no_negative_twin():
    out = CliRunner().invoke(app, ["run-trial", "--help"], env={"COLUMNS": "80"}, terminal_width=80).output
    for flag in ("--dry-run", "--official-weights", "--accept-level-mismatch", "--repeat"):
        assert flag in out and f"--no-{flag[2:]}" not in out
