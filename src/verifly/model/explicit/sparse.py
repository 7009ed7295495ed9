"""Probabilistic MDPs as CSR arrays, for Storm (as a UMB archive) and for numpy.

`verifly.model.explicit.grid` covers deterministic choices (one target per move); wind and
other drones need choices with several branches. `SparseMdp` is the general form:
states `0..n-1`, the choices of state `s` are `choice_start[s] .. choice_start[s+1]-1`,
the branches of choice `c` are `branch_start[c] .. branch_start[c+1]-1`, each with a
`target` and a `prob`; one reward per choice and one action code per choice (what the
choice commands, so a policy can be read off without Storm's choice labels).

Everything a policy needs is numpy over these arrays, once per model, never per state:
one-step values (`one_step`), keeping some choices (`restrict`), the chain a memoryless
policy induces (`induced`), and the states it can reach (`reachable`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from verifly.model import csr
from verifly.model.csr import UmbModel

if TYPE_CHECKING:
    import stormpy  # no stubs: its objects are Any to mypy, named for the reader

REWARD = "moves"


@dataclass
class SparseMdp:
    """An MDP as CSR arrays; `labels` name sets of states (`"init"` holds the start)."""

    choice_start: np.ndarray
    branch_start: np.ndarray
    target: np.ndarray
    prob: np.ndarray
    reward: np.ndarray
    action: np.ndarray
    labels: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def states(self) -> int:
        return int(self.choice_start.size - 1)

    @property
    def choices(self) -> int:
        return int(self.branch_start.size - 1)

    @property
    def branches(self) -> int:
        return int(self.target.size)

    @property
    def init(self) -> int:
        return int(self.labels["init"][0])

    def state_of_choice(self) -> np.ndarray:
        return np.repeat(np.arange(self.states), np.diff(self.choice_start))

    def choice_of_branch(self) -> np.ndarray:
        return np.repeat(np.arange(self.choices), np.diff(self.branch_start))

    def mask(self, label: str) -> np.ndarray:
        out = np.zeros(self.states, dtype=bool)
        out[self.labels.get(label, np.zeros(0, dtype=np.int64))] = True
        return out


def one_step(mdp: SparseMdp, v: np.ndarray) -> np.ndarray:
    """`sum_t P(c, t) v(t)` for every choice c."""
    return np.bincount(
        mdp.choice_of_branch(), weights=mdp.prob * v[mdp.target], minlength=mdp.choices
    )


def restrict(mdp: SparseMdp, keep: np.ndarray, labels: dict[str, np.ndarray]) -> SparseMdp:
    """The same states with only the choices in boolean `keep` (every state keeps one)."""
    counts = np.bincount(mdp.state_of_choice()[keep], minlength=mdp.states)
    if np.any(counts == 0):
        raise ValueError("restrict: a state would lose all its choices")
    choice_start = csr.starts(counts)
    branch_start = csr.starts(np.diff(mdp.branch_start)[keep])
    on_branch = keep[mdp.choice_of_branch()]
    return SparseMdp(choice_start, branch_start, mdp.target[on_branch], mdp.prob[on_branch],
                     mdp.reward[keep], mdp.action[keep], labels)  # fmt: skip


def induced(mdp: SparseMdp, chosen: np.ndarray, labels: dict[str, np.ndarray]) -> SparseMdp:
    """The chain of a memoryless policy: state s keeps only its choice `chosen[s]` (global)."""
    keep = np.zeros(mdp.choices, dtype=bool)
    keep[chosen] = True
    return restrict(mdp, keep, labels)


def reachable(mdp: SparseMdp, start: int, stop: np.ndarray | None = None) -> np.ndarray:
    """States reachable from `start` with positive probability, not expanding `stop` states."""
    seen = np.zeros(mdp.states, dtype=bool)
    seen[start] = True
    frontier = np.array([start], dtype=np.int64)
    cs, bs = mdp.choice_start, mdp.branch_start
    while frontier.size:
        if stop is not None:
            frontier = frontier[~stop[frontier]]
        if frontier.size == 0:
            break
        # Branches of every choice of the frontier: one gather per layer.
        cidx = _ranges(cs[frontier], cs[frontier + 1])
        bidx = _ranges(bs[cidx], bs[cidx + 1])
        nxt = mdp.target[bidx][mdp.prob[bidx] > 0]
        nxt = np.unique(nxt[~seen[nxt]])
        seen[nxt] = True
        frontier = nxt
    return seen


def _ranges(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The concatenation of `arange(lo[i], hi[i])` for all i, without a Python loop."""
    sizes = hi - lo
    total = int(sizes.sum())
    if total == 0:
        return np.zeros(0, dtype=np.int64)
    starts = np.repeat(lo - np.concatenate(([0], np.cumsum(sizes)[:-1])), sizes)
    return starts + np.arange(total, dtype=np.int64)


# -- to Storm ------------------------------------------------------------------------------
def sparse_to_storm(mdp: SparseMdp) -> stormpy.models.SparseModel:
    """The model as a stormpy sparse MDP, through a temporary UMB archive."""
    return UmbModel(
        mdp.states,
        mdp.choices,
        mdp.branches,
        mdp.labels,
        csr.stream(mdp.choice_start, np.uint64),
        csr.stream(mdp.branch_start, np.uint64),
        csr.stream(mdp.target, np.uint64),
        csr.stream(mdp.prob, np.float64),
        csr.stream(mdp.reward, np.float64),
        REWARD,
    ).to_storm()
