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
