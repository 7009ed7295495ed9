"""The `verifly` command table: exactly the commands that exist, each with its own help."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

import verifly.cli
from verifly.cli.main import build_parser, main

COMMANDS = {"plan", "sim", "fly", "check", "sweep"}


def _commands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def test_every_command_module_is_listed_and_nothing_else() -> None:
    listed = _commands(build_parser())
    assert set(listed) == COMMANDS  # no `bench` (it is `bash run bench`, not a command)
    # Every module in verifly/cli/ that defines a command is in the table.
    here = Path(verifly.cli.__file__).parent
    defining = {
        f.stem for f in here.glob("*.py") if "def add_parser(" in f.read_text(encoding="utf-8")
    }
    assert defining == COMMANDS


def test_bench_is_not_a_command(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["bench"])
    assert exc.value.code == 2
    assert "invalid choice: 'bench'" in capsys.readouterr().err


def test_the_help_line_of_each_command_is_its_own() -> None:
    """`verifly --help` lists the commands without importing them: each line it shows is
    the one the command's module gives its parser."""
    from verifly.cli.main import COMMANDS as TABLE

    full = build_parser()
    sub = next(a for a in full._actions if isinstance(a, argparse._SubParsersAction))
    own = {a.dest: a.help for a in sub._choices_actions}
    assert own == {name: help_line for name, (_, help_line) in TABLE.items()}
    light = build_parser(["--help"])
    sub = next(a for a in light._actions if isinstance(a, argparse._SubParsersAction))
    assert {a.dest: a.help for a in sub._choices_actions} == own
