"""The probabilistic other drone (progress encoding) built with numpy, over a region.

The same MDP as `verifly.model.stochastic.build_prob_drone_model(encoding="progress")`:
state (our point x, their progress k), then `crash` and `out`. Our choices: the six unit
moves into a free grid point and `[wait]` (code 6); their step from k is
`verifly.model.stochastic.drone_chain`'s outcomes (probability, new progress, where they
are for that step). After the step, our point within the safety distance (Chebyshev) of
theirs is a crash; otherwise we are at (q, k'), or `out` if q lies outside the region
(the bracket of `verifly.model.explicit.wind`'s doc). The goal (any k) is absorbing.
States are numbered point-major: state i * K + k for the region's i-th point.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from verifly.model import csr
from verifly.model.explicit.sparse import SparseMdp
from verifly.model.explicit.wind import region_labels
from verifly.model.stochastic import Outcome
from verifly.moves import MOVE_DELTAS, WAIT_CODE
from verifly.wavefront import FreeSpace

HALT_CODE = 7


def _step_sums(
    q_pts: np.ndarray,
    shape: tuple[int, int, int],
    at: np.ndarray,
    p: np.ndarray,
    adv: np.ndarray,
    safety: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(n, K) probabilities that their step keeps k / advances k and is safe, and that
    it is a crash, for our points `q_pts` after the move, against their outcomes at
    `at[k, j]` with probability `p[k, j]` (advancing where `adv`).

    Only the few (point, k) pairs with an outcome within `safety` can differ from the
    step's plain sums: the boxes around their outcomes are looked up in a grid of our
    points (one gather of K x width x (2 safety + 1)^3 cells, not a test of every
    point against every outcome), and those rows are summed exactly as the rest.
    """
    n, kk, width = q_pts.shape[0], at.shape[0], at.shape[1]
    keep_p, adv_p = p * ~adv, p * adv
    p_stay = np.broadcast_to(keep_p.sum(axis=1), (n, kk)).copy()
    p_adv = np.broadcast_to(adv_p.sum(axis=1), (n, kk)).copy()
    p_hit = np.zeros((n, kk))
    # Our points by coordinate (moves may leave the grid by one: a margin of 1 + safety).
    m = 1 + safety
    grid = np.full(tuple(c + 2 * m for c in shape), -1, dtype=np.int64)
    grid[tuple((q_pts + m).T)] = np.arange(n)
    r = np.arange(-safety, safety + 1)
    box = np.stack(np.meshgrid(r, r, r, indexing="ij"), axis=-1).reshape(-1, 3)
    near = at[:, :, None, :] + box[None, None] + m  # (K, width, box, 3)
    inside = np.all((near >= 0) & (near < np.asarray(grid.shape)), axis=-1)
    kj = np.broadcast_to(np.arange(kk * width).reshape(kk, width, 1), inside.shape)
    i = grid[tuple(near[inside].T)]
    kj = kj[inside][i >= 0]
    i = i[i >= 0]
    if i.size == 0:
        return p_stay, p_adv, p_hit
    rows, inv = np.unique(i * kk + kj // width, return_inverse=True)
    hit = np.zeros((rows.size, width), dtype=bool)
    hit[inv, kj % width] = True
    ri, rk = rows // kk, rows % kk
    safe = np.where(hit, 0.0, 1.0)
    p_stay[ri, rk] = (keep_p[rk] * safe).sum(axis=1)
    p_adv[ri, rk] = (adv_p[rk] * safe).sum(axis=1)
    p_hit[ri, rk] = np.where(hit, p[rk], 0.0).sum(axis=1)
    return p_stay, p_adv, p_hit


def build_drone_mdp(
    space: FreeSpace,
    mask: np.ndarray,
    start: int,
    goal: int,
    chain: Sequence[Sequence[Outcome]],
    safety: int,
) -> tuple[SparseMdp, np.ndarray]:
    """(the MDP over the region's points times the progress, the points' padded flats).

    Each choice has at most four branches, in the order of their targets: (q, k),
    (q, k + 1), crash, out; their step's outcomes are summed into them (hovering and
    every drift keep the progress k), so no branch list needs sorting or merging.
    """
    free = space.free
    mask = mask & free
    cells = np.flatnonzero(mask)
    n, kk = cells.size, len(chain)
    total = n * kk
    crash, out = total, total + 1
    index = np.full(free.size, -1, dtype=np.int64)
    index[cells] = np.arange(n)
    pts = space.indices(cells)
    at, p, adv = _step_tables(chain)
    goal_i = int(index[goal]) if mask[goal] else -1
    codes = HALT_CODE + 1
    tgt = np.zeros((n, kk, codes, 4), dtype=np.int64)
    prob = np.zeros((n, kk, codes, 4))
    on = np.zeros((n, kk, codes), dtype=bool)
    ks = np.arange(kk, dtype=np.int64)
    for code in range(HALT_CODE):
        off = space.offsets[code] if code < WAIT_CODE else 0
        delta = np.asarray(MOVE_DELTAS[code] if code < WAIT_CODE else (0, 0, 0))
        ok = free[cells + off]
        if goal_i >= 0:
            ok[goal_i] = False
        q_idx = index[cells + off]
        q_pts = pts + delta
        p_stay, p_adv, p_hit = _step_sums(q_pts, space.shape, at, p, adv, safety)
        inside = (q_idx >= 0)[:, None]
        base = np.maximum(q_idx, 0)[:, None] * kk + ks[None]
        tgt[:, :, code, 0] = base
        tgt[:, :, code, 1] = np.minimum(base + 1, total - 1)
        tgt[:, :, code, 2] = crash
        tgt[:, :, code, 3] = out
        prob[:, :, code, 0] = np.where(inside, p_stay, 0.0)
        prob[:, :, code, 1] = np.where(inside, p_adv, 0.0)
        prob[:, :, code, 2] = p_hit
        prob[:, :, code, 3] = np.where(inside, 0.0, p_stay + p_adv)
        on[:, :, code] = ok[:, None]
    if goal_i >= 0:  # the goal (every k) is absorbing
        on[goal_i, :, HALT_CODE] = True
        tgt[goal_i, :, HALT_CODE, 0] = goal_i * kk + ks
        prob[goal_i, :, HALT_CODE, 0] = 1.0
    goals = goal_i * kk + ks if goal_i >= 0 else None
    labels = region_labels(int(index[start]) * kk, crash, out, goals)
    return _rows_mdp(on.reshape(total, codes), tgt, prob, crash, out, labels), cells


def _step_tables(chain: Sequence[Sequence[Outcome]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The other drone's step as padded tables over (k, outcome): where it is, with what
    probability, and whether the outcome advances its progress."""
    kk, width = len(chain), max(len(o) for o in chain)
    at = np.zeros((kk, width, 3), dtype=np.int64)
    p = np.zeros((kk, width))
    adv = np.zeros((kk, width), dtype=bool)
    for k, outcomes in enumerate(chain):
        for j, o in enumerate(outcomes):
            at[k, j], p[k, j], adv[k, j] = o.at, o.p, o.k != k
    return at, p, adv


def _rows_mdp(
    enabled: np.ndarray,
    tgt: np.ndarray,
    prob: np.ndarray,
    crash: int,
    out: int,
    labels: dict[str, np.ndarray],
) -> SparseMdp:
    """One row per `enabled` (state, code) choice of the (state, code, 4) branch tables,
    then crash and out: one self-loop each, last."""
    total, codes = enabled.shape
    tgt_rows = np.concatenate(
        [tgt.reshape(total, codes, 4)[enabled], [[crash, 0, 0, 0], [out, 0, 0, 0]]]
    )
    prob_rows = np.concatenate(
        [prob.reshape(total, codes, 4)[enabled], [[1.0, 0, 0, 0], [1.0, 0, 0, 0]]]
    )
    choice_codes = np.concatenate(
        [
            np.broadcast_to(np.arange(codes, dtype=np.int8), enabled.shape)[enabled],
            np.array([HALT_CODE, HALT_CODE], dtype=np.int8),
        ]
    )
    valid = prob_rows > 0
    branch_start = csr.starts(valid.sum(axis=1))
    choice_start = csr.starts(np.concatenate([enabled.sum(axis=1), [1, 1]]))
    return SparseMdp(choice_start, branch_start, tgt_rows[valid], prob_rows[valid],
                     (choice_codes != HALT_CODE).astype(np.float64), choice_codes, labels)  # fmt: skip
