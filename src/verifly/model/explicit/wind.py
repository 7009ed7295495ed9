"""The wind model (`verifly.model.stochastic.build_wind_model`) built with numpy.

The same MDP as the PRISM text, over a chosen set S of free points (padded flat mask,
see `verifly.wavefront.FreeSpace`): one state per point of S, then `crash` and `out`.
A point's choices are the unit moves (lean order, only along axes with more than one
grid point) into a free point; a move succeeds with `success`, else drifts from where
the drone is (`perpendicular`: evenly over the moves at right angles, along axes with
more than one point; `downwind`: one point along `direction`). A drift into an obstacle
or out of the grid goes to `crash`; any branch to a free point outside S goes to `out`.
Goal, crash and out are absorbing (one self-loop, reward 0); so is a point without a
move (the text model's deadlock, which Storm closes with a self-loop). Reward `moves`:
1 per move.

With S = every free point reachable from the start, `out` is unreachable and the model
is the text model's (a test checks both in Storm). With a smaller S it brackets the
full model: counting `out` as failure gives a lower bound on Pmax (its policies are
policies of the full model), counting it as success an upper bound (a run of the full
model reaches the goal within S or leaves S first). Built per move direction, never per
state; duplicate targets of a choice (two drifts off the grid) are merged.
"""

from __future__ import annotations

import numpy as np

from verifly.model import csr
from verifly.model.explicit.sparse import SparseMdp
from verifly.moves import MOVE_DELTAS
from verifly.moves import WAIT_CODE as STAY
from verifly.triples import index3
from verifly.wavefront import FreeSpace
from verifly.world import Index3

GOAL, CRASH, OUT, FAIL = "goal", "crash", "out", "fail"


def drift_codes(k: int, shape: Index3, drift: str, direction: Index3 | None) -> list[int]:
    """Move codes a failed move `k` drifts along (see the module doc)."""
    if drift == "downwind":
        assert direction is not None
        return [MOVE_DELTAS.index(index3(direction))]
    return [j for j in range(6) if j // 2 != k // 2 and shape[j // 2] > 1]


def region_labels(
    init: int, crash: int, out: int, goal: np.ndarray | None
) -> dict[str, np.ndarray]:
    """The labels of a model over a region: its initial state, `crash`, `out` and the
    goal's states (None: the goal lies outside the region)."""
    labels = {
        "init": np.array([init], dtype=np.int64),
        CRASH: np.array([crash], dtype=np.int64),
        OUT: np.array([out], dtype=np.int64),
    }
    if goal is not None:
        labels[GOAL] = goal
    return labels


def _branches(
    space: FreeSpace,
    cells: np.ndarray,
    rows: np.ndarray,
    ks: np.ndarray,
    state_of: np.ndarray,
    success: float,
    drift: str,
    direction: Index3 | None,
) -> tuple[np.ndarray, np.ndarray]:
    """(targets, probabilities) of each choice (state `rows`, the i-th point at padded
    flat `cells[i]`, move `ks`), sorted by target with equal targets (crash, out) merged; a row is padded
    with probability 0."""
    shape = space.shape
    rest = 1.0 - float(success)
    width = 1 + max(len(drift_codes(k, shape, drift, direction)) for k in range(6))
    tgt = np.full((rows.size, width), np.iinfo(np.int64).max, dtype=np.int64)
    prob = np.zeros((rows.size, width), dtype=np.float64)
    stay = ks == STAY
    tgt[stay, 0] = rows[stay]
    prob[stay, 0] = 1.0
    offsets = space.offsets
    for k in range(6):
        sel = np.flatnonzero(ks == k)
        if sel.size == 0:
            continue
        at = cells[rows[sel]]
        drifts = drift_codes(k, shape, drift, direction) if rest > 0 else []
        p_ok = float(success) if drifts else 1.0
        share = rest / len(drifts) if drifts else 0.0
        tgt[sel, 0] = state_of[at + offsets[k]]
        prob[sel, 0] = p_ok
        slot = 1
        for j in drifts:
            if j == k:  # downwind along the intended move: it just succeeds
                prob[sel, 0] += share
                continue
            tgt[sel, slot] = state_of[at + offsets[j]]
            prob[sel, slot] = share
            slot += 1
    order = np.argsort(tgt, axis=1, kind="stable")
    tgt = np.take_along_axis(tgt, order, axis=1)
    prob = np.take_along_axis(prob, order, axis=1)
    for j in range(width - 1, 0, -1):
        dup = (tgt[:, j] == tgt[:, j - 1]) & (prob[:, j] > 0)
        prob[dup, j - 1] += prob[dup, j]
        prob[dup, j] = 0.0
    return tgt, prob


def build_wind_mdp(
    space: FreeSpace,
    mask: np.ndarray,
    start: int,
    goal: int,
    *,
    success: float,
    drift: str = "perpendicular",
    direction: Index3 | None = None,
) -> tuple[SparseMdp, np.ndarray]:
    """(the wind MDP over the points of padded flat `mask`, their padded flat cells)."""
    free = space.free
    mask = mask & free
    if not mask[start]:
        raise ValueError("the start is not among the model's points")
    cells = np.flatnonzero(mask)
    n = cells.size
    crash, out = n, n + 1
    state_of = np.full(free.size, out, dtype=np.int64)  # free points outside S: out
    state_of[~free] = crash
    state_of[cells] = np.arange(n, dtype=np.int64)
    goal_state = int(state_of[goal]) if mask[goal] else None

    shape = space.shape
    allowed = [shape[k // 2] > 1 for k in range(6)]
    on = np.zeros((n + 2, STAY + 1), dtype=bool)
    for k, off in enumerate(space.offsets):
        if allowed[k]:
            on[:n, k] = free[cells + off]
    if goal_state is not None:
        on[goal_state, :STAY] = False
    on[:, STAY] = ~on[:, :STAY].any(axis=1)  # goal, crash, out and points without a move

    rows, ks = np.nonzero(on)  # choices in state order, then move order
    stay = ks == STAY
    tgt, prob = _branches(space, cells, rows, ks, state_of, success, drift, direction)
    valid = prob > 0
    branch_start = csr.starts(valid.sum(axis=1))
    choice_start = csr.starts(on.sum(axis=1))
    goals = None if goal_state is None else np.array([goal_state], dtype=np.int64)
    labels = region_labels(int(state_of[start]), crash, out, goals)
    # Failing: crash, out, or a point without a move (stuck there for good).
    stuck = np.flatnonzero(on[:n, STAY])
    if goal_state is not None:
        stuck = stuck[stuck != goal_state]
    labels[FAIL] = np.concatenate([stuck, [crash, out]]).astype(np.int64)
    mdp = SparseMdp(
        choice_start,
        branch_start,
        tgt[valid],
        prob[valid],
        (~stay).astype(np.float64),
        ks.astype(np.int8),
        labels,
    )
    return mdp, cells
