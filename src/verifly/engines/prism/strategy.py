"""Following a strategy PRISM exported: the run from the initial state, and the policy.

PRISM's dot export of the induced model restricted to the states the strategy reaches
(`-exportstrat F.dot:type=dot,reach=true,states=true`) names each state by its
valuation and each edge by its probability and action: the strategy's choice in every
state it can reach, and where that choice leads. The run is the likeliest path from the
initial state to a goal state; the policy is the action in every state; the induced
chain also gives the strategy's own probability of the goal and its expected moves.

Where every move carries one action (the seed encoding's `[change_pos]`), the dot export
cannot say which choice the strategy took (PRISM induces by action), so the strategy is
read as choice indices (`type=indices`) and followed through the `.tra` of the same run
(`follow_indices`).
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from typing import Any

import numpy as np

from verifly.engines import runs
from verifly.engines.prism.parsers import InducedChain, State, TraFile
from verifly.errors import EngineError


def follow_chain(chain: InducedChain, initial: State, goal: Collection[State]) -> list[State]:
    """The likeliest run of the induced chain from `initial` until a goal state.

    Stops early (the last state not a goal) where the strategy has no choice, where
    PRISM's deadlock self-loop is the only edge, or where the likeliest successor was
    visited before (a strategy that circles, waiting for a favourable outcome).
    """
    index = chain.index_of()
    if initial not in index:
        raise EngineError(f"the strategy export has no initial state {initial}")
    s = index[initial]
    run, seen = [initial], {s}
    while chain.states[s] not in goal:
        out = [e for e in chain.edges.get(s, []) if e[2]]
        if not out:
            break
        s = max(out, key=lambda e: e[1])[0]
        if s in seen:
            break
        seen.add(s)
        run.append(chain.states[s])
    return run


def chain_policy(chain: InducedChain, goal: Collection[State]) -> dict[State, str]:
    """The strategy's action in every state it reaches, goal states left out."""
    out: dict[State, str] = {}
    for i, edges in chain.edges.items():
        v = chain.states[i]
        acts = {a for _, _, a in edges if a}
        if v not in goal and len(acts) == 1:
            out[v] = acts.pop()
    return out


def chain_values(
    chain: InducedChain, initial: State, goal: Collection[State], stop: Collection[State]
) -> tuple[float, float]:
    """The strategy's own probability of the goal and its expected moves until `stop`.

    Solved as sparse linear systems on the induced chain (it has only the states the
    strategy reaches, and a few successors each). Moves are steps with an action that are
    not PRISM's deadlock loops; states that cannot reach `stop` get infinite expected moves.
    """
    from scipy import sparse

    ids = sorted(chain.states)
    pos = {i: k for k, i in enumerate(ids)}
    n = len(ids)
    rows, cols, probs = [], [], []
    move = np.zeros(n)
    for i, edges in chain.edges.items():
        for j, prob, _ in edges:
            rows.append(pos[i])
            cols.append(pos[j])
            probs.append(prob)
        move[pos[i]] = 1.0 if any(a for _, _, a in edges) else 0.0
    p = sparse.csr_matrix((probs, (rows, cols)), shape=(n, n))  # duplicates are summed
    is_goal = np.array([chain.states[i] in goal for i in ids])
    is_stop = np.array([chain.states[i] in stop for i in ids]) | is_goal
    start = pos[chain.index_of()[initial]]
    prob = _absorbing(p, is_goal, is_goal, np.zeros(n))[start]
    can_stop = _reaches(p, is_stop)
    if not can_stop[start]:
        return float(prob), float("inf")
    # Expected moves: only over states that stop surely (else the expectation is infinite).
    sure = _absorbing(p, is_stop, is_stop, np.zeros(n)) > 1 - 1e-12
    if not sure[start]:
        return float(prob), float("inf")
    moves = _absorbing(p, is_stop, np.zeros(n, dtype=bool), move, keep=sure)[start]
    return float(prob), float(moves)


def _reaches(p: Any, target: np.ndarray) -> np.ndarray:
    """The states with a path of positive probability into `target` (backwards BFS)."""
    hit = target.copy()
    frontier = target.astype(float)
    while frontier.any():
        new = (p @ frontier > 0) & ~hit
        hit |= new
        frontier = new.astype(float)
    return hit


def _absorbing(
    p: Any,
    absorbing: np.ndarray,
    value_one: np.ndarray,
    reward: np.ndarray,
    keep: np.ndarray | None = None,
) -> np.ndarray:
    """x = reward + P x on transient states, x = value_one on absorbing ones (x = 0 where
    the target is out of reach, or outside `keep`). `p` is a scipy sparse matrix."""
    from scipy import sparse
    from scipy.sparse.linalg import spsolve

    live = ~absorbing & (_reaches(p, absorbing) if keep is None else keep & ~absorbing)
    x = np.where(value_one, 1.0, 0.0)
    if not live.any():
        return x
    inner = p[live][:, live]
    a = sparse.identity(inner.shape[0], format="csc") - inner.tocsc()
    b = reward[live] + p[live][:, ~live] @ x[~live]
    x[live] = np.atleast_1d(spsolve(a, b))
    return x


def likeliest_run(
    chain: InducedChain, initial: State, goal: Collection[State], avoid: Collection[State] = ()
) -> list[State]:
    """The most probable path of the chain from `initial` to a goal state, through no
    state of `avoid` (Dijkstra on -log p); [initial] alone when no goal is reachable."""
    index = chain.index_of()
    if initial not in index:
        raise EngineError(f"the strategy export has no initial state {initial}")
    run = runs.likeliest_run(
        index[initial],
        lambda s: (
            (t, p)
            for t, p, action in chain.edges.get(s, [])
            if action and chain.states[t] not in avoid
        ),
        lambda s: chain.states[s] in goal,
    )
    return [initial] if run is None else [chain.states[i] for i in run]


def follow_indices(
    choice: Mapping[int, int], tra: TraFile, initial: int, goal: Collection[int]
) -> list[int]:
    """State indices from `initial` to a goal, taking the strategy's choice index in each
    state and that choice's likeliest successor (for models whose moves share one action,
    where an action cannot say which choice was meant)."""
    run, seen, s = [initial], {initial}, initial
    while s not in goal and s in choice:
        matching = [c for c in tra.choices_of(s) if c.index == choice[s]]
        if not matching:
            raise EngineError(f"the strategy picks choice {choice[s]} of state {s}, which has none")
        s = matching[0].likeliest()
        if s in seen:
            break
        seen.add(s)
        run.append(s)
    return run
