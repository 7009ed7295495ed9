"""Command-line options shared by the subcommands, defined and validated once, here.

Each flag more than one command takes (`SCENARIO`, `--engine`/`--prism`, `--out`,
`--json`, `--clock-speed`) is added by one function below, so its name, type and
metavar are the same in every command; a command says only what the flag means to it.

A flag that a scenario file can also set (`--clock-speed` and `sim.clock_speed`,
`--max-states` and `planning.max_states`) is checked with the very type the file's
schema uses (`verifly.scenario.ClockSpeed`, ...), so the two can never accept different
values. Addresses and output paths are checked before anything starts or flies: a bad
value is exit 2 with one line naming the flag, never a traceback from deep inside.
"""

from __future__ import annotations

import argparse
import ipaddress
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pydantic import TypeAdapter, ValidationError

from verifly.errors import InputError
from verifly.scenario import ClockSpeed, Duration, MaxStates

DEFAULT_AIRSIM_PORT = 41451


def _reason(exc: ValidationError) -> str:
    err = exc.errors()[0]
    if err["type"] == "finite_number":
        return "must be a finite number"
    msg = str(err["msg"])
    return msg[0].lower() + msg[1:] if msg.startswith("Input should") else msg


def validated(annotation: Any, parse: Callable[[str], Any], key: str | None = None) -> Callable:
    """An argparse `type=` that parses the text, then validates it like the scenario file.

    `key` names the scenario key with the same rule, for the message. A value that is
    not text (a keyword of `verifly.api`) is validated as it is, as the file's would be.
    """
    adapter: TypeAdapter[Any] = TypeAdapter(annotation)
    like = f" (as {key} in a scenario file)" if key else ""

    def convert(text: object) -> Any:
        try:
            value = parse(text) if isinstance(text, str) else text
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        try:
            return adapter.validate_python(value)
        except ValidationError as exc:
            raise argparse.ArgumentTypeError(
                f"{text!r}: {_reason(exc).replace('input should', 'must')}{like}"
            ) from None

    return convert


clock_speed = validated(ClockSpeed, float, "sim.clock_speed")
duration = validated(Duration, float)
max_states = validated(MaxStates, int, "planning.max_states")


def port(text: str, *, allow_zero: bool = True) -> int:
    """A TCP port; 0 (any free port) only where the server picks one."""
    try:
        number = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"port {text!r} is not a number") from None
    low = 0 if allow_zero else 1
    if not low <= number <= 65535:
        raise argparse.ArgumentTypeError(f"port {text!r} must be {low}..65535")
    return number


def _no_ipv6(host: str) -> None:
    bare = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    try:
        is_v6 = ipaddress.ip_address(bare).version == 6
    except ValueError:
        is_v6 = ":" in bare or host.startswith("[")
    if is_v6:
        raise argparse.ArgumentTypeError(
            f"{host!r} is IPv6; the AirSim msgpack-rpc client and server here speak IPv4 "
            "only: use 127.0.0.1 for loopback"
        )


def host(text: str) -> str:
    """An address to bind: a name or an IPv4 literal (IPv6 is refused, with why)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("the host is empty")
    _no_ipv6(text)
    return text


def address(text: str) -> tuple[str, int]:
    """'HOST:PORT', 'HOST' or ':PORT' of a running simulator (port default 41451)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("the address is empty; give HOST:PORT")
    if text.count(":") > 1 or text.startswith("["):
        _no_ipv6(text.rpartition(":")[0] if "]:" in text else text)
    name, sep, number = text.rpartition(":")
    if not sep:
        name, number = text, str(DEFAULT_AIRSIM_PORT)
    name = host(name) if name else "127.0.0.1"
    return name, port(number, allow_zero=False)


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


# -- output paths -------------------------------------------------------------------------


def _existing_ancestor(path: Path, flag: str, shown: Path) -> Path:
    """The nearest folder of `path` (itself included) that exists; refuses a file on the way."""
    for p in (path, *path.parents):
        if p.exists():
            if not p.is_dir():
                where = (
                    "is a file, not a folder" if p == shown else f"is under {p}, which is a file"
                )
                raise InputError(f"{flag} {shown}: {where}")
            return p
    return Path.cwd()


def writable_folder(path: Path, flag: str, *, shown: Path | None = None) -> Path:
    """Make sure `path` is (or can become) a folder this process can write into.

    `os.access` answers for the permission bits, which root ignores; so the folder is
    also made and a probe file created and removed in it, which fails for root too on a
    read-only or immutable (`chattr +i`) folder. Raises `InputError` naming the flag
    and `shown` (the path the user gave, `path` by default).
    """
    shown = path if shown is None else shown
    base = _existing_ancestor(path, flag, shown)
    if not os.access(base, os.W_OK | os.X_OK):
        raise InputError(f"{flag} {shown}: cannot write in {base} (permission denied)")
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".verifly-probe-", dir=path)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise InputError(f"{flag} {shown}: cannot write in {path}: {exc.strerror or exc}") from None
    return path


def new_file(path: Path, flag: str) -> Path:
    """A file to be written later: it must not exist and its folder must be writable."""
    if path.exists() or path.is_symlink():
        raise InputError(f"{flag} {path}: file exists; refusing to overwrite it")
    writable_folder(path.parent, flag, shown=path)
    return path
