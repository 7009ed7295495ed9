"""The breadth-first search as one compiled pass (numba), for grids too big for numpy.

`wavefront.bfs` calls it on grids of `COMPILED_FROM` points and more; below that the
vectorised numpy layers are as fast and cost no compiler. The kernel is a FIFO queue over
the padded flat grid, a layer at a time, with the free mask folded into the distances
(one read a neighbour), and it stops exactly where the numpy search stops (after the layer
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
BLOCKED = -2  # inside the kernel only


@njit(cache=True, nogil=True)
def _search(
    dist: np.ndarray,
    offsets: np.ndarray,
    source: int,
    stop: int,
    max_depth: int,
    queue: np.ndarray,
) -> None:
    """A layer at a time, as the numpy search: `dist` is -1 where free and unreached and
    BLOCKED where not free, so each neighbour costs one read."""
    o0, o1, o2, o3, o4, o5 = offsets[0], offsets[1], offsets[2], offsets[3], offsets[4], offsets[5]
    dist[source] = 0
    queue[0] = source
    head, tail, depth = 0, 1, 0
    while head < tail:  # layer `depth` is complete here: queue[head:tail]
        if depth >= max_depth or (stop >= 0 and dist[stop] >= 0):
            break
        depth += 1
        layer_end = tail
        while head < layer_end:
            here = queue[head]
            head += 1
            for nb in (here + o0, here + o1, here + o2, here + o3, here + o4, here + o5):
                if dist[nb] == UNREACHED:
                    dist[nb] = depth
                    queue[tail] = nb
                    tail += 1


@njit(cache=True, nogil=True)
def _unblock(dist: np.ndarray) -> None:
    for i in range(dist.size):
        if dist[i] == BLOCKED:
            dist[i] = UNREACHED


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
    dist = np.where(free, np.int32(UNREACHED), np.int32(BLOCKED))
    if not free[source]:
        dist[:] = UNREACHED
        return dist
    queue = np.empty(free.size, dtype=np.int32 if free.size < 2**31 else np.int64)
    depth = np.iinfo(np.int32).max if max_depth is None else max_depth
    _search(dist, offsets, source, -1 if stop is None else stop, depth, queue)
    _unblock(dist)
    return dist
