"""Driving the real `verifly` command in a subprocess, as a hostile user would.

Every run is bounded in time (`timeout`), may be bounded in memory (`memory`, an
address-space limit, so a regression that reads /dev/zero fails fast instead of taking
the machine down), and talks to loopback only.
"""

from __future__ import annotations

import contextlib
import os
import queue
import re
import resource
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from verifly.scenarios import bundled_dir

VERIFLY = [sys.executable, "-m", "verifly.cli.main"]
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "COLUMNS": "200"}


def _limit(memory: int | None) -> Any:
    if memory is None:
        return None

    def apply() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (memory, memory))

    return apply


def cli(
    *args: str, timeout: float = 60, memory: int | None = None, cwd: Path | None = None
) -> subprocess.CompletedProcess[str]:
    """Run `verifly ARGS` to the end (at most `timeout` wall seconds)."""
    return subprocess.run(
        [*VERIFLY, *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=ENV,
        cwd=cwd,
        preexec_fn=_limit(memory),
    )


def assert_one_line(r: subprocess.CompletedProcess[str], code: int, *needles: str) -> str:
    """Exit `code`, one line on stderr (naming every needle), no traceback."""
    lines = r.stderr.strip().splitlines()
    assert r.returncode == code, (r.returncode, r.stderr[-3000:])
    assert "Traceback" not in r.stderr, r.stderr[-3000:]
    assert len(lines) == 1, r.stderr[-3000:]
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def demo_text(name: str = "demo") -> str:
    return (bundled_dir() / f"{name}.toml").read_text(encoding="utf-8")


def scenario_file(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


class Spawned:
    """A `verifly` process whose stderr is read line by line as it runs.

    Started in its own session, so a signal sent to its process group (as a terminal's
    Ctrl-C is) reaches its children but never the test runner.
    """

    def __init__(self, *args: str, cwd: Path | None = None) -> None:
        self.proc = subprocess.Popen(
            [*VERIFLY, *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=ENV,
            cwd=cwd,
            start_new_session=True,
        )
        self.lines: list[str] = []
        self._q: queue.Queue[str | None] = queue.Queue()
        self._out: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._out_reader = threading.Thread(target=self._read_out, daemon=True)
        self._reader.start()
        self._out_reader.start()

    def _read_out(self) -> None:
        assert self.proc.stdout is not None
        self._out.append(self.proc.stdout.read())

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self._q.put(line.rstrip("\n"))
        self._q.put(None)

    def wait_line(self, pattern: str, timeout: float = 120) -> str:
        """The first new stderr line matching `pattern` (fails on exit or time-out)."""
        deadline = time.monotonic() + timeout
        rx = re.compile(pattern)
        while True:
            left = deadline - time.monotonic()
            assert left > 0, f"no line matching {pattern!r} in {timeout} s: {self.lines[-20:]}"
            try:
                line = self._q.get(timeout=left)
            except queue.Empty:
                continue
            assert line is not None, f"exited before {pattern!r}: {self.lines[-20:]}"
            self.lines.append(line)
            if rx.search(line):
                return line

    def printed(self) -> bool:
        """True once any stderr line has arrived."""
        return bool(self.lines) or not self._q.empty()

    def signal(self, sig: int, *, group: bool = False) -> None:
        if group:
            os.killpg(self.proc.pid, sig)
        else:
            self.proc.send_signal(sig)

    def finish(self, timeout: float = 120) -> tuple[int, str, str]:
        """Wait for the exit; (code, stdout, the whole of stderr)."""
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            raise
        self._reader.join(10)
        self._out_reader.join(10)
        out = "".join(self._out)
        while True:
            try:
                line = self._q.get_nowait()
            except queue.Empty:
                break
            if line is not None:
                self.lines.append(line)
        return self.proc.returncode, out, "\n".join(self.lines)

    def kill(self) -> None:
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(10)


def children(pid: int) -> list[int]:
    """Every live descendant of `pid`, from /proc."""
    parent_of: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        parent_of[int(entry.name)] = int(fields[1])
    out: list[int] = []
    frontier = [pid]
    while frontier:
        p = frontier.pop()
        kids = [c for c, pp in parent_of.items() if pp == p]
        out += kids
        frontier += kids
    return out


def running(pid: int) -> bool:
    """True while `pid` exists and is not a zombie."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"
