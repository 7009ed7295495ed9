"""The `verifly` command: one module per subcommand, errors caught once here.

Each subcommand module exposes `add_parser(subparsers)` and `run(args) -> int`; the
table of commands is `COMMANDS`. Only the module of the command that runs is imported
(`verifly --help` and `verifly check` load neither Storm nor the simulator; the other
commands stand as their one-line help). A `VeriflyError` is printed as one line on stderr and turned into its exit code; the
traceback goes to the debug log (`--debug` prints it). Stop signals (Ctrl-C, SIGTERM,
SIGHUP) are handled from the first line on, imports included (`cli.signals`): one line,
exit 130. A reader that goes away (`verifly check demo | true`) is a quiet exit 141, as
for a tool that the shell's SIGPIPE ended.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import os
import sys
from collections.abc import Sequence
from typing import NoReturn

from verifly import __version__
from verifly.cli.signals import StopSignals
from verifly.errors import ExitCode, VeriflyError

log = logging.getLogger("verifly")


class OneLineParser(argparse.ArgumentParser):
    """argparse with its usage errors on one line (`verifly fly: error: ...`), exit 2."""

    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: error: {message} (see {self.prog} --help)", file=sys.stderr)
        sys.exit(int(ExitCode.BAD_INPUT))


# name -> (its module, the one line `verifly --help` shows for it)
COMMANDS: dict[str, tuple[str, str]] = {
    "plan": ("verifly.cli.plan", "plan a path to the goal by model checking"),
    "sim": ("verifly.cli.sim", "run the built-in AirSim-compatible simulator"),
    "fly": (
        "verifly.cli.fly",
        "fly a mission on model-checked paths, re-planning as the world changes",
    ),
    "check": ("verifly.cli.check", "validate a scenario file"),
    "sweep": (
        "verifly.cli.sweep",
        "fly a mission over many seeds and parameters on Dask; test the guarantee",
    ),
}


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The parser for `argv`: its command's module is imported and adds its options; the
    other commands are listed by name and help only. With no argv, every command's."""
    # The command's module is imported here, not at the top: the stop signals are
    # handled before anything heavy (pydantic, numpy) is imported, so a Ctrl-C during
    # start-up is one line too.
    chosen = None if argv is None else next((a for a in argv if not a.startswith("-")), "")
    parser = OneLineParser(
        prog="verifly", description="Fly drones on paths a model checker has proved safe."
    )
    parser.add_argument("--version", action="version", version=f"verifly {__version__}")
    parser.add_argument("--debug", action="store_true", help="log debug output and tracebacks")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (module, help_line) in COMMANDS.items():
        if chosen is None or chosen == name:
            importlib.import_module(module).add_parser(sub)
        else:
            sub.add_parser(name, help=help_line)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    stops = StopSignals().install()
    command = "verifly"
    try:
        argv = sys.argv[1:] if argv is None else list(argv)
        args = build_parser(argv).parse_args(argv)
        command = f"verifly {args.command}"
        args.stop_signals = stops
        logging.basicConfig(
            level=logging.DEBUG if args.debug else logging.WARNING,
            format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        )
        try:
            code = int(args.run(args))
        except VeriflyError as exc:
            log.debug("error", exc_info=True)
            print(f"{command}: error: {exc}", file=sys.stderr)
            code = int(exc.exit_code)
        sys.stdout.flush()
        return code
    except KeyboardInterrupt:
        return _interrupted(command, stops)
    except BrokenPipeError:
        # Python flushes stdout again at exit and would complain: point it at nothing.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return int(ExitCode.BROKEN_PIPE)
    except Exception:
        # A stop signal can surface as another error: a C extension whose start-up it
        # interrupts fails its import ("ImportError: initialization failed").
        if stops.received:
            log.debug("error after a stop signal", exc_info=True)
            return _interrupted(command, stops)
        raise
    finally:
        stops.restore()


def _interrupted(command: str, stops: StopSignals) -> int:
    by = f" by {stops.name}" if stops.name and stops.name != "SIGINT" else ""
    print(f"{command}: interrupted{by}", file=sys.stderr)
    return int(ExitCode.INTERRUPTED)


def entry() -> None:
    """The console script (and `python -m verifly.cli.main`): exit with `main`'s code.

    After a Ctrl-C that `main` caught during start-up, CPython can still end the process
    by SIGINT at exit (exit status -2 instead of 130, about one start-up Ctrl-C in ten
    here): a KeyboardInterrupt that crossed one of the interpreter's own code-running
    paths while modules were imported marks it "unhandled" for good. The interrupted
    exit is therefore made by hand, once everything `main` began has been ended in its
    `finally` blocks and the streams are flushed.
    """
    code = main()
    if code == int(ExitCode.INTERRUPTED):
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(OSError, ValueError):
                stream.flush()
        logging.shutdown()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    entry()
