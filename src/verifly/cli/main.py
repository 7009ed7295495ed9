"""The `verifly` command: one module per subcommand, errors caught once here.

Each subcommand module exposes `add_parser(subparsers)` and `run(args) -> int`. A
`VeriflyError` is printed as one line on stderr and turned into its exit code; the
traceback goes to the debug log (`--debug` prints it).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

from verifly import __version__
from verifly.errors import ExitCode, VeriflyError

SUBCOMMANDS = ("plan", "sim", "fly", "check", "bench", "sweep")

log = logging.getLogger("verifly")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="verifly", description="Fly drones on paths a model checker has proved safe."
    )
    parser.add_argument("--version", action="version", version=f"verifly {__version__}")
    parser.add_argument("--debug", action="store_true", help="log debug output and tracebacks")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in SUBCOMMANDS:
        try:
            module = importlib.import_module(f"verifly.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"verifly.cli.{name}":
                continue
            raise
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.debug else logging.WARNING,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    try:
        return int(args.run(args))
    except VeriflyError as exc:
        log.debug("error", exc_info=True)
        print(f"verifly {args.command}: error: {exc}", file=sys.stderr)
        return int(exc.exit_code)
    except KeyboardInterrupt:
        print(f"verifly {args.command}: interrupted", file=sys.stderr)
        return int(ExitCode.INTERRUPTED)


if __name__ == "__main__":
    sys.exit(main())
