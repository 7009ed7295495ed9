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
    # The other drone's step as padded tables over (k, outcome).
    width = max(len(o) for o in chain)
    at = np.zeros((kk, width, 3), dtype=np.int64)
    p = np.zeros((kk, width))
    adv = np.zeros((kk, width), dtype=bool)
    for k, outcomes in enumerate(chain):
        for j, o in enumerate(outcomes):
            at[k, j], p[k, j], adv[k, j] = o.at, o.p, o.k != k
    at16 = at.astype(np.int16)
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
        # hit[i, k, j]: our point after the move is within `safety` of their outcome j
        # (axis by axis on small integers: far less memory traffic than one 4-d array).
        hit = np.ones((n, kk, width), dtype=bool)
        for axis in range(3):
            d = q_pts[:, axis].astype(np.int16)[:, None, None] - at16[None, :, :, axis]
            hit &= (d <= safety) & (d >= -safety)
        safe_p = np.where(hit, 0.0, p[None])
        p_stay = (safe_p * ~adv[None]).sum(axis=2)
        p_adv = (safe_p * adv[None]).sum(axis=2)
        p_hit = np.where(hit, p[None], 0.0).sum(axis=2)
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
    on = on.reshape(total, codes)
    tgt = tgt.reshape(total, codes, 4)[on]
    prob = prob.reshape(total, codes, 4)[on]
    code = np.broadcast_to(np.arange(codes, dtype=np.int8), on.shape)[on]
    # crash and out: one self-loop each, last.
    tgt = np.concatenate([tgt, [[crash, 0, 0, 0], [out, 0, 0, 0]]])
    prob = np.concatenate([prob, [[1.0, 0, 0, 0], [1.0, 0, 0, 0]]])
    code = np.concatenate([code, np.array([HALT_CODE, HALT_CODE], dtype=np.int8)])
    valid = prob > 0
    branch_start = np.zeros(code.size + 1, dtype=np.int64)
    np.cumsum(valid.sum(axis=1), out=branch_start[1:])
    counts = np.concatenate([on.sum(axis=1), [1, 1]])
    choice_start = np.zeros(total + 3, dtype=np.int64)
    np.cumsum(counts, out=choice_start[1:])
    labels = {
        "init": np.array([int(index[start]) * kk], dtype=np.int64),
        CRASH: np.array([crash], dtype=np.int64),
        OUT: np.array([out], dtype=np.int64),
    }
    if goal_i >= 0:
        labels[GOAL] = goal_i * kk + ks
    mdp = SparseMdp(choice_start, branch_start, tgt[valid], prob[valid],
                    (code != HALT_CODE).astype(np.float64), code, labels)  # fmt: skip
    return mdp, cells
