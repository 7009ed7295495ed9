"""Cost areas on the explicit grid model: integer weights on entering moves.

In the mission model (`verifly.model.costs`) a move into point q is one time step and
then `wait(q)` `[noop]` steps (the largest `wait_steps` of the areas holding q), during
which nothing else can happen; arriving at the goal ends the mission, so no wait is owed
there. Without other drones nothing depends on when those steps are spent, so the
fewest time steps to the goal is a shortest path on the lean grid MDP whose move into q
costs `cost(q) = 1 + wait(q)` (1 into the goal): the same explicit model as the plain
route (`verifly.model.explicit.grid`) with weights on its choices.

Here: the weights (`entry_costs`), exact weighted distances by a bucketed Dijkstra
(Dial's algorithm) vectorised per bucket with numpy (`weighted_distances`), which only
*choose* the corridor Storm checks, and the numpy check of a lower bound that does not
trust them (`weighted_potential_ok`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from verifly.model.costs import CostArea
from verifly.wavefront import UNREACHED, FreeSpace


def entry_costs(space: FreeSpace, areas: Sequence[CostArea], goal: int) -> np.ndarray:
    """Time steps of a move into each point (padded flat int32): 1 + its wait steps.

    The largest area's wait wins where areas overlap; the goal (padded flat `goal`)
    costs 1, since the mission ends on arriving there.
    """
    cost = np.ones(space.free.size, dtype=np.int32)
    grid = cost.reshape(space.padded_shape)
    for area in sorted(areas, key=lambda a: a.wait_steps):
        sl = tuple(slice(a + 1, b + 2) for a, b in zip(area.points.lo, area.points.hi, strict=True))
        grid[sl] = np.maximum(grid[sl], 1 + int(area.wait_steps))
    cost[goal] = 1
    return cost


def weighted_distances(
    space: FreeSpace,
    source: int,
    cost: np.ndarray,
    *,
    backward: bool = False,
    stop: int | None = None,
) -> np.ndarray:
    """Least total cost (padded flat, int64) between `source` and every free point.

    Forward: from `source` to x, each move into y costing `cost[y]`. `backward=True`:
    from x to `source` (a move from x into y still costs `cost[y]`). Buckets by
    distance (costs are integers >= 1), one numpy step per non-empty bucket; stops after
    the bucket that settles flat `stop`. Unsettled points are `UNREACHED`.
    """
    free, offsets = space.free, space.offsets
    dist = np.full(free.size, np.iinfo(np.int64).max, dtype=np.int64)
    done = np.zeros(free.size, dtype=bool)
    if not free[source]:
        return np.full(free.size, UNREACHED, dtype=np.int64)
    dist[source] = 0
    buckets: dict[int, list[np.ndarray]] = {0: [np.array([source], dtype=np.int64)]}
    level = 0
    while buckets:
        level = min(buckets)
        items = np.concatenate(buckets.pop(level))
        items = np.unique(items[(dist[items] == level) & ~done[items]])
        if items.size == 0:
            continue
        done[items] = True
        if stop is not None and done[stop]:
            break
        if backward:
            # x -> y costs cost[y]: the predecessors x of the settled y pay cost[y].
            nb = (items[:, None] - offsets).reshape(-1)
            new = np.repeat(level + cost[items].astype(np.int64), offsets.size)
        else:
            nb = (items[:, None] + offsets).reshape(-1)
            new = level + cost[nb].astype(np.int64)
        keep = free[nb] & ~done[nb]
        nb, new = nb[keep], new[keep]
        better = new < dist[nb]
        nb, new = nb[better], new[better]
        if nb.size == 0:
            continue
        np.minimum.at(dist, nb, new)
        for value in np.unique(new).tolist():
            buckets.setdefault(int(value), []).append(nb[new == value])
    out = np.where(done, dist, UNREACHED)
    return out


def weighted_potential_ok(
    space: FreeSpace, cost: np.ndarray, to_goal: np.ndarray, start: int, goal: int, d: int
) -> bool:
    """Whether phi = min(to_goal, d) (d where unknown) proves every path start->goal costs >= d.

    Checks phi(goal) = 0, phi(start) = d and phi(x) <= phi(y) + cost[y] for every move
    x -> y between free points (both directions of every neighbour pair), with plain
    slices of the padded flat arrays. Then along any path x0 = start .. xL = goal,
    d = phi(x0) - phi(xL) <= the path's cost. Nothing of the search that made
    `to_goal` is trusted.
    """
    phi = np.where(to_goal == UNREACHED, d, np.minimum(to_goal, d)).astype(np.int64)
    if phi[goal] != 0 or phi[start] != d:
        return False
    free, n = space.free, space.free.size
    c = cost.astype(np.int64)
    for off in (int(o) for o in space.offsets if o > 0):
        a, b = slice(0, n - off), slice(off, n)
        both = free[a] & free[b]
        # a -> b costs c[b]; b -> a costs c[a].
        if np.any(both & (phi[a] > phi[b] + c[b])) or np.any(both & (phi[b] > phi[a] + c[a])):
            return False
    return True
