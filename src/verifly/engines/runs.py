"""The likeliest run of a policy's induced chain, as every engine reads it off."""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable, Iterable


def likeliest_run(
    start: int,
    successors: Callable[[int], Iterable[tuple[int, float]]],
    is_goal: Callable[[int], bool],
) -> list[int] | None:
    """The most probable run from `start` to a state where `is_goal` holds (Dijkstra on
    -log p) over the edges `successors(s)` gives as (state, probability), edges of
    probability 0 left out; None when no goal state is reachable."""
    best = {start: 0.0}
    prev: dict[int, int] = {}
    heap = [(0.0, start)]
    while heap:
        cost, s = heapq.heappop(heap)
        if cost > best.get(s, math.inf):
            continue
        if is_goal(s):
            run = [s]
            while run[-1] != start:
                run.append(prev[run[-1]])
            run.reverse()
            return run
        for t, p in successors(s):
            if p <= 0:
                continue
            c = cost - math.log(p)
            if c < best.get(t, math.inf):
                best[t], prev[t] = c, s
                heapq.heappush(heap, (c, t))
    return None
