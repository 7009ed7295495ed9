"""The known-drone mission model (time-expanded) built with numpy, restricted soundly.

The text model (`verifly.model.known_drone`) is the grid times the clock t (stopping at
the other drones' horizon T, after which they hover at their routes' ends). Here the
same states are layers k = t - start_step = 0..K (K = T - start_step; layer K stands
for every t >= T), each layer only the points x with

    ds(x) <= k   and   k + dg(x) <= U        (layer K: max(K, ds(x)) + dg(x) <= U)

where ds, dg are unit-move distances from the start and to the goal among free points
(lower bounds on the steps between them whatever the other drones do: they only forbid
steps, and a wait does not move) and U a bound chosen by the caller. Every run of the
full model that reaches the goal within U steps stays inside, so if the restricted
model's optimum V is <= U it is the full model's optimum (it is at least the full one,
being a sub-model). `distances_ok` checks ds and dg without trusting the search.

Choices of (x, k): the six unit moves and a wait, to (y, min(k+1, K)), where y is among
that layer's points, is not within a drone's safety distance (Chebyshev) of its point
at the next step, and (safety 0) does not swap places with it. The goal is absorbing
(self-loop, reward 0), as is a state without a choice. Reward 1 per step.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from verifly.model import csr
from verifly.model.explicit.sparse import SparseMdp
from verifly.model.known_drone import KnownDrone
from verifly.moves import WAIT_CODE
from verifly.wavefront import UNREACHED, FreeSpace

GOAL = "goal"


def distances_ok(space: FreeSpace, dist: np.ndarray, source: int) -> bool:
    """Whether `dist` is a lower bound on unit-move distances from/to flat `source`.

    dist(source) = 0 and |dist(a) - dist(b)| <= 1 for every two free neighbours, and no
    free neighbour of a reached point is unreached: then along any path the distance
    grows by at most 1 a move, and an unreached point cannot be reached at all.
    """
    if dist[source] != 0:
        return False
    free, n = space.free, space.free.size
    reached = dist != UNREACHED
    for off in (int(o) for o in space.offsets if o > 0):
        a, b = slice(0, n - off), slice(off, n)
        both = free[a] & free[b]
        if np.any(both & (reached[a] != reached[b])):
            return False
        ok = both & reached[a] & reached[b]
        if np.any(ok & (np.abs(dist[a] - dist[b]) > 1)):
            return False
    return True


def _near(points: np.ndarray, drones: Sequence[KnownDrone], step: int) -> np.ndarray:
    """Points (n, 3) within some drone's safety distance of its point at `step`."""
    out = np.zeros(points.shape[0], dtype=bool)
    for d in drones:
        at = np.asarray(d.at(step), dtype=np.int64)
        out |= np.max(np.abs(points - at), axis=1) <= d.safety_distance
    return out


def _layers(
    space: FreeSpace,
    ds: np.ndarray,
    dg: np.ndarray,
    start: int,
    drones: Sequence[KnownDrone],
    start_step: int,
    bound: int,
    last: int,
) -> list[np.ndarray]:
    """The padded flat cells of each time layer 0..`last` that a run within `bound`
    steps can be at, clear of the drones (the last layer: every later step)."""
    known = space.free & (ds != UNREACHED) & (dg != UNREACHED)
    layers: list[np.ndarray] = []
    for k in range(last + 1):
        if k < last:
            keep = known & (ds <= k) & (k + dg <= bound)
        else:
            keep = known & (np.maximum(ds, last) + dg <= bound)
        cells = np.flatnonzero(keep)
        if k > 0:  # a step into layer k may not end near a drone at step start_step + k
            cells = cells[~_near(space.indices(cells), drones, start_step + k)]
        layers.append(cells)
    if last > 0:
        layers[0] = np.array([start], dtype=np.int64)  # layer 0 is the start alone
    elif not np.any(layers[0] == start):
        layers[0] = np.sort(np.append(layers[0], start))
    return layers


def build_timed_mdp(
    space: FreeSpace,
    ds: np.ndarray,
    dg: np.ndarray,
    start: int,
    goal: int,
    drones: Sequence[KnownDrone],
    start_step: int,
    bound: int,
) -> tuple[SparseMdp, list[np.ndarray]]:
    """(the restricted time-expanded MDP, the padded flat cells of each layer)."""
    horizon = max(len(d.route) for d in drones) - 1
    last = max(0, horizon - start_step)
    layers = _layers(space, ds, dg, start, drones, start_step, bound, last)
    base = np.cumsum([0] + [c.size for c in layers])
    total = int(base[-1])
    offsets = np.append(space.offsets, 0)
    rows = []
    for k, cells in enumerate(layers):
        if cells.size == 0:
            continue
        nk = min(k + 1, last)
        nxt = layers[nk]
        step = start_step + k
        now_pts = space.indices(cells)
        for code, off in enumerate(offsets):
            y = cells + off
            pos = np.searchsorted(nxt, y)
            pos_c = np.minimum(pos, max(nxt.size - 1, 0))
            ok = (nxt.size > 0) & (nxt[pos_c] == y) if nxt.size else np.zeros(y.size, bool)
            ok &= cells != goal
            if code < WAIT_CODE:  # no swapping places with a drone of safety 0
                for d in drones:
                    if d.safety_distance == 0:
                        here_then = np.asarray(d.at(step + 1))
                        there_now = np.asarray(d.at(step))
                        swap = np.all(now_pts == here_then, axis=1) & np.all(
                            space.indices(y) == there_now, axis=1
                        )
                        ok &= ~swap
            src = np.flatnonzero(ok)
            rows.append(np.stack([base[k] + src, np.full(src.size, code),
                                  base[nk] + pos_c[src]], axis=1))  # fmt: skip
    choices = np.concatenate(rows) if rows else np.zeros((0, 3), dtype=np.int64)
    goal_states = np.concatenate(
        [base[k] + np.flatnonzero(c == goal) for k, c in enumerate(layers)]
    ).astype(np.int64)
    has = np.zeros(total, dtype=bool)
    has[choices[:, 0]] = True
    loops = np.flatnonzero(~has)  # the goal, and states without a step: self-loops
    loop_rows = np.stack([loops, np.full(loops.size, WAIT_CODE + 1), loops], axis=1)
    allc = np.concatenate([choices, loop_rows])
    allc = allc[np.lexsort((allc[:, 1], allc[:, 0]))]
    counts = np.bincount(allc[:, 0], minlength=total)
    choice_start = csr.starts(counts)
    c = allc.shape[0]
    mdp = SparseMdp(
        choice_start,
        np.arange(c + 1, dtype=np.int64),
        allc[:, 2].astype(np.int64),
        np.ones(c, dtype=np.float64),
        (allc[:, 1] <= WAIT_CODE).astype(np.float64),
        allc[:, 1].astype(np.int8),
        {"init": np.array([0], dtype=np.int64), GOAL: goal_states},
    )
    return mdp, layers
