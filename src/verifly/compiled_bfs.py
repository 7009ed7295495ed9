"""The breadth-first search as one compiled pass (numba), for grids too big for numpy.

`wavefront.bfs` calls it on grids of `COMPILED_FROM` points and more; below that the
vectorised numpy layers are as fast and cost no compiler. The kernel is a FIFO queue over
the padded flat mask, and it stops exactly where the numpy search stops (after the layer
that reaches `stop`, or after layer `max_depth`), so the two give the same distances
point for point (`tests/test_compiled_bfs.py`). Why numba: wheels for every platform
users have, no compiler at install time, and `cache=True` keeps the compiled kernel on
disk, so a process pays the compilation once per machine, not once per run.

Imported only when a big grid needs it: numba costs about half a second to import.
"""

from __future__ import annotations

import numpy as np
from numba import njit

UNREACHED = -1


@njit(cache=True, nogil=True)
def _search(
    free: np.ndarray,
    offsets: np.ndarray,
    source: int,
    stop: int,
    max_depth: int,
    dist: np.ndarray,
    queue: np.ndarray,
) -> None:
    dist[source] = 0
    queue[0] = source
    head, tail = 0, 1
    while head < tail:
        here = queue[head]
        d = dist[here]
        if d >= max_depth:
            break
        if stop >= 0 and dist[stop] != UNREACHED and d >= dist[stop]:
            break  # the layer that reached `stop` is complete
        head += 1
        for k in range(offsets.size):
            nb = here + offsets[k]
            if free[nb] and dist[nb] == UNREACHED:
                dist[nb] = d + 1
                queue[tail] = nb
                tail += 1


def bfs(
    free: np.ndarray,
    offsets: np.ndarray,
    source: int,
    stop: int | None,
    max_depth: int | None,
) -> np.ndarray:
    """Unit-move distances (int32, padded flat) from `source`, as `wavefront.bfs` defines.

    Memory: the distances (4 bytes a point) and a queue of 4 bytes a point (8 past 2**31
    points); nothing per point in Python objects.
    """
    dist = np.full(free.size, UNREACHED, dtype=np.int32)
    if not free[source]:
        return dist
    queue = np.empty(free.size, dtype=np.int32 if free.size < 2**31 else np.int64)
    depth = np.iinfo(np.int32).max if max_depth is None else max_depth
    _search(free, offsets, source, -1 if stop is None else stop, depth, dist, queue)
    return dist
