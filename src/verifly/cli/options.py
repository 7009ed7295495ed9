"""Command-line options shared by the subcommands, defined once, here.

Each flag more than one command takes (`SCENARIO`, `--engine`/`--prism`, `--out`, `--airsim`,
`--discovery`, `--json`, `--clock-speed`) is added by one function below, so its name, type and
metavar are the same in every command; a command says only what the flag means to it.

The values are checked by `verifly.options`, which `verifly.api` checks its keywords
with too: a flag a scenario file can also set (`--clock-speed` and `sim.clock_speed`)
is checked with the very type the file's schema uses, and addresses and output paths
before anything starts or flies. A bad value is exit 2 with one line naming the flag,
never a traceback from deep inside.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from verifly.options import address, clock_speed

# -- flags shared by several commands -----------------------------------------------------


def add_scenario(p: argparse.ArgumentParser, example: str) -> None:
    """The SCENARIO argument: a file or a bundled scenario's name (`example` shown)."""
    p.add_argument(
        "scenario", metavar="SCENARIO", help=f"scenario file or bundled name ({example})"
    )


def add_engine(p: argparse.ArgumentParser) -> None:
    """`--engine` and `--prism`: which model checker, and where PRISM is."""
    from verifly.engines.resolve import ENGINE_NAMES

    p.add_argument("--engine", choices=ENGINE_NAMES, help="model checker (default: see docs)")
    p.add_argument("--prism", metavar="PATH", help="PRISM executable (for --engine prism)")


def add_out(p: argparse.ArgumentParser, help: str, default: Path | None = None) -> None:
    """`--out DIR`: the command's output folder."""
    p.add_argument("--out", type=Path, default=default, metavar="DIR", help=help)


def add_json(p: argparse.ArgumentParser, what: str = "the result") -> None:
    """`--json`: print `what` as one JSON object on stdout."""
    p.add_argument("--json", action="store_true", help=f"print {what} as one JSON object on stdout")


def add_clock_speed(p: argparse.ArgumentParser, help: str) -> None:
    """`--clock-speed X`, checked like the scenario's `sim.clock_speed` (None: the file's)."""
    p.add_argument("--clock-speed", type=clock_speed, default=None, metavar="X", help=help)


def add_airsim(p: argparse.ArgumentParser, help: str) -> None:
    """`--airsim HOST:PORT`: a running simulator to talk to instead of the built-in one."""
    p.add_argument("--airsim", type=address, metavar="HOST:PORT", help=help)


def add_discovery(p: argparse.ArgumentParser) -> None:
    """`--discovery`: where the obstacles come from (the scenario's `fly.discovery`)."""
    from verifly.discovery import SOURCES

    p.add_argument(
        "--discovery",
        choices=SOURCES,
        help="where obstacles come from (default: the scenario's fly.discovery)",
    )
