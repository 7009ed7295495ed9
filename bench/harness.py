"""What every benchmark script shares: one case per child process, its memory, its table.

A case runs in its own Python process (`spawn_case`) so that its peak memory is its own
and a case past its time budget can be killed and reported as timed out rather than
hanging the run. The child's process tree is sampled every 0.1 s (`tree_rss_mb`: Storm's
forkserver child and PRISM's JVM count, which the child's own `ru_maxrss` misses); the
child reports its `peak_mb()` too, and the larger of the two is kept.
"""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

NO_REPEAT_AFTER = 5.0  # a case whose first run takes longer is not repeated
SAMPLE_EVERY = 0.1  # seconds between memory samples of a running case


def peak_mb() -> float:
    """Peak resident memory of this process and of its finished children, in MB."""
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return max(own, kids) / 1024.0  # Linux reports KB


def tree_rss_mb(root: int) -> float:
    """Resident memory of a process and all its descendants now, from /proc (Linux).

    Storm solves in a forkserver grandchild and PRISM in a JVM below a shell script;
    neither is counted by the case's own `ru_maxrss`, so the tree is sampled from outside.
    """
    parent: dict[int, int] = {}
    rss: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat", encoding="ascii", errors="replace") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        pid = int(entry)
        parent[pid] = int(fields[1])
        rss[pid] = int(fields[21])
    total, todo = 0, [root]
    while todo:
        pid = todo.pop()
        total += rss.get(pid, 0)
        todo.extend(c for c, pp in parent.items() if pp == pid)
    return total * os.sysconf("SC_PAGE_SIZE") / 2**20


def timed(fn: Callable[[], Any], repeat: int) -> tuple[list[float], Any]:
    """Wall times of up to `repeat` calls (one if the first is slow) and the last result."""
    times: list[float] = []
    out = None
    for i in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
        if i == 0 and times[0] > NO_REPEAT_AFTER:
            break
    return times, out


def spawn_case(
    script: Path, world: str, method: str, repeat: int, limit: float, budget: float
) -> dict[str, Any]:
    """Run `script --case WORLD METHOD` in a child process group; kill it past `budget` s.

    The child prints its result as one JSON line; `peak_mb` becomes the larger of the
    child's own figure and the sampled tree, `process_s` the child's whole wall time.
    """
    cmd = [sys.executable, str(script), "--case", world, method,
           "--repeat", str(repeat), "--limit", str(limit)]  # fmt: skip
    t = time.perf_counter()
    with tempfile.TemporaryFile("w+") as out_f, tempfile.TemporaryFile("w+") as err_f:
        proc = subprocess.Popen(cmd, stdout=out_f, stderr=err_f, text=True, start_new_session=True)
        peak = 0.0
        try:
            while proc.poll() is None:
                if time.perf_counter() - t > budget:
                    return {"world": world, "method": method,
                            "status": f"timed out after {budget:.0f} s"}  # fmt: skip
                peak = max(peak, tree_rss_mb(proc.pid))
                time.sleep(SAMPLE_EVERY)
        finally:
            if proc.poll() is None:  # timed out, or the benchmark itself was stopped
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        wall = time.perf_counter() - t
        out_f.seek(0)
        err_f.seek(0)
        out, err = out_f.read(), err_f.read()
    for line in reversed(out.splitlines()):
        if line.startswith("{"):
            result: dict[str, Any] = json.loads(line)
            result["process_s"] = wall
            result["peak_mb"] = max(peak, result.get("peak_mb") or 0.0)
            return result
    last = (err.strip().splitlines() or ["no output"])[-1]
    if "Timeout" in err or "did not finish within" in err:
        return {"world": world, "method": method, "status": f"timed out ({last[:120]})"}
    return {"world": world, "method": method, "status": f"failed: {last[:160]}"}


def make_engine(name: str) -> Any:
    """A fresh engine by its command-line name."""
    if name == "storm":
        from verifly.engines.storm.engine import StormEngine

        return StormEngine()
    if name == "prism":
        from verifly.engines.prism.engine import PrismEngine

        return PrismEngine()
    raise ValueError(f"unknown engine {name!r}")


def fmt(v: Any, spec: str = "") -> str:
    """A table cell: `-` for None, numbers by `spec`."""
    if v is None:
        return "-"
    if spec and isinstance(v, int | float):
        return format(v, spec)
    return str(v)


def text_table(rows: Sequence[Sequence[Any]]) -> str:
    """Rows (the first is the head) as left-aligned fixed-width columns, a rule below the head."""
    widths = [max(len(str(row[i])) for row in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(str(c).ljust(w) for c, w in zip(row, widths, strict=True)) for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
