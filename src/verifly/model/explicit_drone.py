"""The probabilistic other drone (progress encoding) built with numpy, over a region.

The same MDP as `verifly.model.stochastic.build_prob_drone_model(encoding="progress")`:
state (our point x, their progress k), then `crash` and `out`. Our choices: the six unit
moves into a free grid point and `[wait]` (code 6); their step from k is
`verifly.model.stochastic.drone_chain`'s outcomes (probability, new progress, where they
are for that step). After the step, our point within the safety distance (Chebyshev) of
theirs is a crash; otherwise we are at (q, k'), or `out` if q lies outside the region
(the bracket of `verifly.model.explicit_wind`'s doc). The goal (any k) is absorbing.
States are numbered point-major: state i * K + k for the region's i-th point.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from verifly.model.explicit_sparse import SparseMdp
from verifly.model.explicit_wind import CRASH, GOAL, OUT
from verifly.model.stochastic import Outcome
from verifly.wavefront import MOVE_DELTAS, FreeSpace

WAIT_CODE = 6
HALT_CODE = 7


def build_drone_mdp(
    space: FreeSpace,
    mask: np.ndarray,
    start: int,
    goal: int,
    chain: Sequence[Sequence[Outcome]],
    safety: int,
) -> tuple[SparseMdp, np.ndarray]:
    """(the MDP over the region's points times the progress, the points' padded flats)."""
    free = space.free
    mask = mask & free
    cells = np.flatnonzero(mask)
    n, kk = cells.size, len(chain)
    total = n * kk
    crash, out = total, total + 1
    index = np.full(free.size, -1, dtype=np.int64)
    index[cells] = np.arange(n)
    pts = space.indices(cells)
    offsets = np.append(space.offsets, 0)
    width = max(len(o) for o in chain)
    blocks = []  # (state, code, targets (m, width), probs (m, width))
    goal_i = int(index[goal]) if mask[goal] else -1
    for code, off in enumerate(offsets):
        ok = free[cells + off]
        if goal_i >= 0:
            ok[goal_i] = False
        src = np.flatnonzero(ok)
        q_flat = cells[src] + off
        q_idx = index[q_flat]
        delta = MOVE_DELTAS[code] if code < WAIT_CODE else (0, 0, 0)
        q_pts = pts[src] + np.asarray(delta, dtype=np.int64)
        for k, outcomes in enumerate(chain):
            tgt = np.full((src.size, width), np.iinfo(np.int64).max, dtype=np.int64)
            prob = np.zeros((src.size, width), dtype=np.float64)
            for j, o in enumerate(outcomes):
                at = np.asarray(o.at, dtype=np.int64)
                hit = np.max(np.abs(q_pts - at), axis=1) <= safety
                t = np.where(q_idx >= 0, q_idx * kk + o.k, out)
                tgt[:, j] = np.where(hit, crash, t)
                prob[:, j] = o.p
            blocks.append((src * kk + k, np.full(src.size, code), tgt, prob))
    # Goal states, crash and out: one self-loop each (reward 0).
    loops = np.concatenate([goal_i * kk + np.arange(kk) if goal_i >= 0 else
                            np.zeros(0, np.int64), [crash, out]]).astype(np.int64)  # fmt: skip
    ltgt = np.full((loops.size, width), np.iinfo(np.int64).max, dtype=np.int64)
    lprob = np.zeros((loops.size, width))
    ltgt[:, 0], lprob[:, 0] = loops, 1.0
    blocks.append((loops, np.full(loops.size, HALT_CODE), ltgt, lprob))
    state = np.concatenate([b[0] for b in blocks])
    code = np.concatenate([b[1] for b in blocks])
    tgt = np.concatenate([b[2] for b in blocks])
    prob = np.concatenate([b[3] for b in blocks])
    order = np.lexsort((code, state))
    state, code, tgt, prob = state[order], code[order], tgt[order], prob[order]
    srt = np.argsort(tgt, axis=1, kind="stable")
    tgt = np.take_along_axis(tgt, srt, axis=1)
    prob = np.take_along_axis(prob, srt, axis=1)
    for j in range(width - 1, 0, -1):  # merge equal targets (crash, several drifts)
        dup = (tgt[:, j] == tgt[:, j - 1]) & (prob[:, j] > 0)
        prob[dup, j - 1] += prob[dup, j]
        prob[dup, j] = 0.0
    valid = prob > 0
    branch_start = np.zeros(state.size + 1, dtype=np.int64)
    np.cumsum(valid.sum(axis=1), out=branch_start[1:])
    choice_start = np.zeros(total + 3, dtype=np.int64)
    np.cumsum(np.bincount(state, minlength=total + 2), out=choice_start[1:])
    labels = {
        "init": np.array([int(index[start]) * kk], dtype=np.int64),
        CRASH: np.array([crash], dtype=np.int64),
        OUT: np.array([out], dtype=np.int64),
    }
    if goal_i >= 0:
        labels[GOAL] = goal_i * kk + np.arange(kk, dtype=np.int64)
    mdp = SparseMdp(choice_start, branch_start, tgt[valid], prob[valid],
                    (code != HALT_CODE).astype(np.float64), code.astype(np.int8), labels)  # fmt: skip
    return mdp, cells
