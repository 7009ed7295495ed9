"""Option values checked once: the rules the command's flags and the API's keywords share.

`verifly.api` takes keyword options (`clock_speed=`, `airsim=`, `out=`) and the `verifly`
command takes the same as flags (`cli/options.py` adds them to each parser); both check
a value with the functions here, so a value the command refuses is refused by the API
too. A value a scenario file can also set (`clock_speed` and `sim.clock_speed`,
`max_states` and `planning.max_states`) is checked with the very type the file's schema
uses (`verifly.scenario.ClockSpeed`, ...), so the two can never accept different values.
Addresses and output paths are checked before anything starts or flies.

The value checks raise `argparse.ArgumentTypeError`, the error argparse turns into the
command's one-line usage error (exit 2); `verifly.api` re-raises it as an `InputError`
naming the keyword. The output-path checks raise `InputError` naming the flag.
"""

from __future__ import annotations

import argparse
import ipaddress
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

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


T = TypeVar("T")


def validated(
    annotation: Any, parse: Callable[[str], T], key: str | None = None
) -> Callable[[object], T]:
    """An argparse `type=` that parses the text, then validates it like the scenario file.

    `key` names the scenario key with the same rule, for the message. A value that is
    not text (a keyword of `verifly.api`) is validated as it is, as the file's would be.
    """
    adapter: TypeAdapter[T] = TypeAdapter(annotation)  # a type form: Annotated[T, limits]
    like = f" (as {key} in a scenario file)" if key else ""

    def convert(text: object) -> T:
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
