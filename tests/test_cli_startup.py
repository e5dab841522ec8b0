"""``sb3-r2``'s start-up: a sub-command's module (and torch, SB3 with it) loads only when that sub-command runs."""

from __future__ import annotations

import subprocess
import sys

import pytest

from sb3_r2.experiments import cli

_LOADED = """
import sys
from sb3_r2.experiments.cli import main
try:
    main({argv!r})
except SystemExit:
    pass
print(sorted(m for m in ("torch", "stable_baselines3", {modules}) if m in sys.modules))
"""


@pytest.mark.parametrize("argv", [["--help"], ["generate", "--help"], ["solve", "--help"]])
def test_help_and_the_light_commands_load_no_torch(argv):
    modules = ", ".join(repr(m) for m, _ in cli.SUBCOMMANDS.values())
    code = _LOADED.format(argv=argv, modules=modules)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "[]"


@pytest.mark.parametrize("name", sorted(cli.SUBCOMMANDS))
def test_a_sub_command_s_help_loads_its_module(name, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main([name, "--help"])
    out = capsys.readouterr().out
    module = sys.modules[cli.SUBCOMMANDS[name][0]]
    assert e.value.code == 0 and out.startswith(f"usage: sb3-r2 {name} ")
    assert module.__doc__.strip().splitlines()[0] in " ".join(out.split())  # its description, from the module


def test_the_top_level_help_lists_every_sub_command(capsys):
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    out = capsys.readouterr().out
    for name, (_, help_text) in cli.SUBCOMMANDS.items():
        assert name in out and help_text.split()[0] in out


def test_a_sub_command_runs_through_its_lazily_built_parser():
    args = cli.build_parser().parse_args(["demo", "--count", "3"])
    assert args.count == 3 and args.func is sys.modules["sb3_r2.experiments.demo"].run
