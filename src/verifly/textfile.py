"""Reading a text file the user named, without trusting what the path points at.

A path in a scenario or on the command line may name `/dev/zero`, a FIFO nobody writes
to, or a 1 GB file. So the file is opened without blocking (a FIFO would otherwise wait
for a writer forever), must be a regular file, and is read only up to a size cap: the
process never holds more than `limit` bytes of it. A UTF-8 byte-order mark (Windows
editors write one) is dropped rather than handed to the TOML parser.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

SCENARIO_LIMIT = 4 * 1024 * 1024  # bytes; the bundled scenarios are about 2 kB
OBJECT_FILE_LIMIT = 16 * 1024 * 1024  # bytes; about 250,000 boxes, more than a grid can hold


class UnreadableFile(ValueError):
    """The path cannot be read as a text file; the message says why (one line)."""


def _kind(mode: int) -> str:
    for test, name in (
        (stat.S_ISDIR, "a folder"),
        (stat.S_ISFIFO, "a FIFO (named pipe)"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return name
    return "not a regular file"


def _size(n: int) -> str:
    return f"{n / 1024 / 1024:,.1f} MiB" if n >= 1024 * 1024 else f"{n:,} bytes"


def read_text(path: str | Path, *, limit: int) -> str:
    """The UTF-8 text of a regular file of at most `limit` bytes (a leading BOM dropped).

    Raises `FileNotFoundError` when there is no such file and `UnreadableFile` for
    anything else that is wrong with it.
    """
    p = Path(path)
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise
    except IsADirectoryError:
        raise UnreadableFile("is a folder, not a file") from None
    except OSError as exc:
        raise UnreadableFile(f"cannot open: {exc.strerror or exc}") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise UnreadableFile(f"is {_kind(info.st_mode)}, not a regular file")
        if info.st_size > limit:
            raise UnreadableFile(
                f"is {_size(info.st_size)}, larger than the {_size(limit)} this file may be"
            )
        chunks: list[bytes] = []
        total = 0
        while True:  # the file may grow after fstat: never read past the cap
            chunk = os.read(fd, min(1 << 20, limit + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
            if total > limit:
                raise UnreadableFile(f"grew past the {_size(limit)} this file may be")
    except OSError as exc:
        raise UnreadableFile(f"cannot read: {exc.strerror or exc}") from None
    finally:
        os.close(fd)
    data = b"".join(chunks)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise UnreadableFile(f"is not UTF-8 text (byte {exc.start})") from None
