"""How much memory a grid needs to plan on, and how much this process may use.

Checked when a scenario is validated, so a grid too big for the machine is bad input
(exit 2, naming the memory it would take) before any array is allocated, instead of a
`MemoryError` from deep inside the wavefront or the OOM killer.
"""

from __future__ import annotations

import resource
from pathlib import Path

# Bytes per grid point while planning: the world's cover counts (uint16) and blocked
# mask (1), the padded free mask (1), two int32 distance fields (start and goal sides,
# 8), the BFS layer's owner array (4) and its int64 frontier temporaries (about 8).
BYTES_PER_GRID_POINT = 24


def available_bytes() -> int | None:
    """The least of the memory the kernel says is available, the cgroup's limit and
    this process's address-space limit; None when none of them is known."""
    limits: list[int] = []
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                limits.append(int(line.split()[1]) * 1024)
    except (OSError, ValueError, IndexError):
        pass
    try:
        text = Path("/sys/fs/cgroup/memory.max").read_text().strip()
        if text != "max":
            limits.append(int(text))
    except (OSError, ValueError):
        pass
    soft, _hard = resource.getrlimit(resource.RLIMIT_AS)
    if soft != resource.RLIM_INFINITY:
        limits.append(soft)
    return min(limits) if limits else None


def gigabytes(n: float) -> str:
    return f"{n / 1e9:,.1f} GB"


def grid_memory_problem(points: int) -> str | None:
    """Why a grid of `points` points cannot be planned on here, or None if it fits."""
    need = points * BYTES_PER_GRID_POINT
    have = available_bytes()
    if have is None or need <= have:
        return None
    return (
        f"the grid's {points:,} points need about {gigabytes(need)} of memory to plan on, "
        f"more than the {gigabytes(have)} available; coarsen discretization_factor"
    )
