"""Breadth-first wavefronts over the free grid points, vectorised with numpy.

Two jobs: the baseline planners are measured against (a plain BFS, no model checker),
and the distance fields the explicit Storm route uses to decide which states to give
Storm (see `verifly.engines.storm.explicit`; nothing here is trusted for a certificate).

Work happens on a *padded* copy of the free mask: one blocked layer around the grid,
flattened, so a unit move is a fixed offset on flat indices and never needs a bounds
check. The moves are the lean model's, in its order: north (+x), south (-x), east (+y),
west (-y), up (+z), down (-z) (`verifly.moves.MOVES`). Each BFS layer costs
time proportional to the layer, so a search that stops early costs only what it visits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from verifly.moves import MOVE_DELTAS
from verifly.triples import index3
from verifly.world import Index3

UNREACHED = -1
# Padded grid points from which `bfs` runs compiled: below, numpy's layers cost about as
# much as importing the compiler does (bench/run.py measures both).
COMPILED_FROM = 4_000_000


@dataclass
class FreeSpace:
    """The free grid points as a padded flat mask, with the flat offset of each move.

    `free[f]` says whether padded flat index `f` is a free grid point; the padding is
    never free. Mutable on purpose: `update` rewrites one box of points after a world
    change, without copying the rest.
    """

    shape: Index3
    free: np.ndarray
    strides: tuple[int, int, int]
    offsets: np.ndarray

    @classmethod
    def from_blocked(cls, blocked: np.ndarray) -> FreeSpace:
        w, d, h = (int(n) for n in blocked.shape)
        padded = np.zeros((w + 2, d + 2, h + 2), dtype=bool)
        np.logical_not(blocked, out=padded[1:-1, 1:-1, 1:-1])
        strides = ((d + 2) * (h + 2), h + 2, 1)
        offsets = np.array(
            [sum(s * c for s, c in zip(strides, delta, strict=True)) for delta in MOVE_DELTAS],
            dtype=np.int64,
        )
        return cls((w, d, h), padded.reshape(-1), strides, offsets)

    @property
    def padded_shape(self) -> Index3:
        w, d, h = self.shape
        return (w + 2, d + 2, h + 2)

    def flat(self, index: Index3) -> int:
        """Padded flat index of a grid point."""
        return sum((int(i) + 1) * s for i, s in zip(index, self.strides, strict=True))

    def index(self, flat: int) -> Index3:
        """Grid point of a padded flat index."""
        sx, sy, _ = self.strides
        x, r = divmod(int(flat), sx)
        y, z = divmod(r, sy)
        return (x - 1, y - 1, z - 1)

    def indices(self, flats: np.ndarray) -> np.ndarray:
        """Grid points (n, 3) of many padded flat indices."""
        sx, sy, _ = self.strides
        flats = np.asarray(flats, dtype=np.int64)
        x, r = np.divmod(flats, sx)
        y, z = np.divmod(r, sy)
        return np.stack([x - 1, y - 1, z - 1], axis=1)

    def is_free(self, index: Index3) -> bool:
        if not all(0 <= int(i) < n for i, n in zip(index, self.shape, strict=True)):
            return False
        return bool(self.free[self.flat(index)])

    def view(self) -> np.ndarray:
        """The unpadded free mask (W, D, H), a view: writing it writes `free`."""
        return self.free.reshape(self.padded_shape)[1:-1, 1:-1, 1:-1]

    def update(self, lo: Index3, blocked_box: np.ndarray) -> None:
        """Rewrite the points of one box, from its blocked mask, whose lowest corner is `lo`."""
        sl = tuple(slice(a, a + n) for a, n in zip(lo, blocked_box.shape, strict=True))
        self.view()[sl] = ~blocked_box


def bfs(
    space: FreeSpace,
    source: int,
    *,
    stop: int | None = None,
    max_depth: int | None = None,
) -> np.ndarray:
    """Unit-move distances (padded flat, int32) from flat `source`; `UNREACHED` elsewhere.

    Stops after the layer that reaches flat `stop`, or after layer `max_depth`: then
    exactly the points at distance <= that layer carry their distance. A grid of
    `COMPILED_FROM` points or more is searched by the compiled kernel
    (`verifly.compiled_bfs`), a smaller one by numpy layers; the two agree exactly.
    """
    if space.free.size >= COMPILED_FROM:
        from verifly import compiled_bfs

        return compiled_bfs.bfs(space.free, space.offsets, source, stop, max_depth)
    return bfs_layers(space, source, stop=stop, max_depth=max_depth)


def bfs_layers(
    space: FreeSpace,
    source: int,
    *,
    stop: int | None = None,
    max_depth: int | None = None,
) -> np.ndarray:
    """`bfs` in numpy, a layer at a time: each costs time in proportion to its size."""
    free, offsets = space.free, space.offsets
    dist = np.full(free.size, UNREACHED, dtype=np.int32)
    if not free[source]:
        return dist
    dist[source] = 0
    # Deduplicates a layer in linear time: a point is kept only at its last occurrence.
    owner = np.empty(free.size, dtype=np.int32)
    frontier = np.array([source], dtype=np.int64)
    depth = 0
    while frontier.size:
        if stop is not None and dist[stop] != UNREACHED:
            break
        if max_depth is not None and depth >= max_depth:
            break
        depth += 1
        nb = (frontier[:, None] + offsets).reshape(-1)
        nb = nb[free[nb]]
        nb = nb[dist[nb] == UNREACHED]
        ordinal = np.arange(nb.size, dtype=np.int32)
        owner[nb] = ordinal
        frontier = nb[owner[nb] == ordinal]
        dist[frontier] = depth
    return dist


def distance_field(blocked: np.ndarray, source: Index3) -> np.ndarray:
    """Fewest unit moves from `source` to every grid point (W, D, H); -1 where unreachable."""
    space = FreeSpace.from_blocked(blocked)
    if not space.is_free(source):
        return np.full(blocked.shape, UNREACHED, dtype=np.int32)
    dist = bfs(space, space.flat(source))
    return dist.reshape(space.padded_shape)[1:-1, 1:-1, 1:-1].copy()


def descend(space: FreeSpace, to_goal: np.ndarray, start: int) -> list[int]:
    """Flats of a shortest path from `start`, always to the first neighbour one step closer.

    `to_goal` is a distance field from the goal (padded flat) that covers every point at
    distance <= to_goal[start].
    """
    path = [start]
    here = start
    d = int(to_goal[start])
    while d > 0:
        nbs = here + space.offsets
        nxt = int(nbs[np.argmax(to_goal[nbs] == d - 1)])
        if to_goal[nxt] != d - 1:
            raise RuntimeError(f"distance field has no descent at flat {here}")
        path.append(nxt)
        here, d = nxt, d - 1
    return path


def wavefront_path(
    blocked: np.ndarray, start: Index3, goal: Index3, *, space: FreeSpace | None = None
) -> list[Index3] | None:
    """The baseline planner: a shortest path by BFS from the goal, or None if there is none.

    The wavefront stops at the layer that reaches the start, then the path walks down it.
    """
    space = space if space is not None else FreeSpace.from_blocked(blocked)
    if not (space.is_free(start) and space.is_free(goal)):
        return None
    s, g = space.flat(start), space.flat(goal)
    to_goal = bfs(space, g, stop=s)
    if to_goal[s] == UNREACHED:
        return None
    return [index3(p) for p in space.indices(np.array(descend(space, to_goal, s)))]
