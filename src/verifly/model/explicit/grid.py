"""The grid MDP built directly as arrays, for Storm without PRISM text in between.

The model is the lean encoding's (`verifly.model.encodings`, `encoding="lean"`): one
state per free grid point, one choice per unit move to a free neighbour (the lean
move order: north, south, east, west, up, down), reward 1 per move (reward structure
`moves`), label `"goal"` on the goal point. Two differences, neither of which changes
`R{"moves"}min=? [ F "goal" ]` or `Pmax=? [ F "goal" ]` at the start:

* the goal is absorbing: its only choice is a self-loop with reward 0 (what happens
  after the goal is reached does not enter either property);
* only a chosen set of points becomes states. `reachable_mask` gives the points reachable
  from the start without passing the goal: exactly the states Storm builds from the lean
  PRISM text (its builder makes the property's goal absorbing, too);
  smaller sets give the sub-models `verifly.engines.storm.explicit` certifies with.
  A move out of the set is dropped, or, with `leak=True`, goes to one extra absorbing
  state labelled `"exit"` (so the sub-model over-approximates every path of the full
  model until it first leaves the set); `exits=` limits that to moves into a given set.

`lean_prism_model` is the exported, equivalent description: the lean PRISM program of the
same world (a test checks both give the same optimum on random worlds).

Everything is built in bulk with numpy (per move direction, never per state), and handed
to Storm as a UMB archive of the very CSR arrays built here (`verifly.model.csr`).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from verifly.model import csr
from verifly.model.csr import UmbModel
from verifly.model.prism_model import PrismModel
from verifly.moves import WAIT_CODE
from verifly.wavefront import UNREACHED, FreeSpace, bfs
from verifly.world import Index3, World

if TYPE_CHECKING:
    import stormpy  # no stubs: its objects are Any to mypy, named for the reader

STAY = WAIT_CODE  # `move` of the goal's and the exit's self-loop; 0..5 are the lean moves
GOAL_LABEL = "goal"
EXIT_LABEL = "exit"
REWARD = "moves"


@dataclass
class ExplicitMdp:
    """A grid MDP as CSR arrays over states `0 .. states-1`.

    `cells[i]` is the padded flat index (see `FreeSpace`) of grid state `i`; the exit
    state, if any, is the last state and has no cell. Choices of state `i` are
    `choice_start[i] .. choice_start[i+1]-1`; every choice is deterministic: it goes to
    state `target[c]` by move `move[c]` (`STAY` for a self-loop) with reward `reward[c]`.
    """

    space: FreeSpace
    cells: np.ndarray
    choice_start: np.ndarray
    target: np.ndarray
    move: np.ndarray
    start: int
    goal: int | None
    exit: int | None = None
    labels: dict[str, np.ndarray] = field(default_factory=dict)
    weights: np.ndarray | None = None  # reward per choice; None: 1 per move, 0 per STAY

    @property
    def states(self) -> int:
        return int(self.choice_start.size - 1)

    @property
    def choices(self) -> int:
        return int(self.target.size)

    @property
    def reward(self) -> np.ndarray:
        """The reward of every choice: `weights`, or 1 per move and 0 per self-loop."""
        if self.weights is not None:
            return np.asarray(self.weights, dtype=np.float64)
        return (self.move != STAY).astype(np.float64)

    def state_of(self, index: Index3) -> int | None:
        """The state of a grid point, or None if it is not in the model."""
        f = self.space.flat(index)
        i = int(np.searchsorted(self.cells, f))
        return i if i < self.cells.size and int(self.cells[i]) == f else None

    def point(self, state: int) -> Index3:
        return self.space.index(int(self.cells[state]))

    def successor(self, state: int, local_choice: int) -> tuple[int, int]:
        """(next state, move) of a state's `local_choice`-th choice."""
        c = int(self.choice_start[state]) + int(local_choice)
        return int(self.target[c]), int(self.move[c])


def reachable_mask(space: FreeSpace, start: Index3, goal: Index3 | None = None) -> np.ndarray:
    """Padded flat mask of the free points reachable from `start` without passing `goal`.

    These are the states Storm builds from the lean PRISM text: it makes the goal of the
    property absorbing, so what lies only beyond the goal is never explored.
    """
    s = space.flat(start)
    if goal is None or not space.is_free(goal):
        return bfs(space, s) != UNREACHED
    g = space.flat(goal)
    if g == s:
        mask = np.zeros(space.free.size, dtype=bool)
        mask[s] = True
        return mask
    space.free[g] = False
    try:
        mask = bfs(space, s) != UNREACHED
    finally:
        space.free[g] = True
    mask[g] = bool(mask[g + space.offsets].any())
    return mask


def build(
    space: FreeSpace,
    mask: np.ndarray,
    start: Index3,
    goal: Index3,
    *,
    leak: bool = False,
    exits: np.ndarray | None = None,
) -> ExplicitMdp:
    """The sub-model over the free points in padded flat `mask` (must hold `start`).

    The goal becomes absorbing if it is in `mask`. See the module docstring for `leak`;
    with `exits` (a padded flat mask) only moves into `exits` go to the exit state, other
    moves out of `mask` are dropped.
    """
    mask = mask & space.free
    s_flat, g_flat = space.flat(start), space.flat(goal)
    if not mask[s_flat]:
        raise ValueError(f"start {start} is not among the model's points")
    # int32 halves the memory traffic; it holds any grid of up to 2**31 points.
    itype: type[np.signedinteger[Any]] = np.int32 if mask.size < 2**31 - 1 else np.int64
    cells = np.flatnonzero(mask).astype(itype)
    n = cells.size
    rows = n + 1 if leak else n
    state_of = np.full(mask.size, -1, dtype=itype)
    state_of[cells] = np.arange(n, dtype=itype)
    goal_state = int(state_of[g_flat]) if mask[g_flat] else None
    exit_state = n if leak else None

    # Column k of `on` / `to`: is move k a choice of the state, and where does it go.
    # Column STAY is the self-loop of the goal and the exit. Reading the True entries
    # row by row gives the choices grouped by state, in the lean move order.
    on = np.zeros((rows, STAY + 1), dtype=bool)
    to = np.empty((rows, STAY + 1), dtype=itype)
    nb = np.empty(n, dtype=itype)
    inside = np.empty(n, dtype=bool)
    exit_ok = space.free if exits is None else space.free & exits
    for k, off in enumerate(space.offsets):
        np.add(cells, itype(off), out=nb)
        np.take(mask, nb, out=inside)
        np.take(state_of, nb, out=to[:n, k])
        if leak:
            np.take(exit_ok, nb, out=on[:n, k])
            on[:n, k] |= inside
            to[:n, k][~inside] = exit_state
        else:
            on[:n, k] = inside
    to[:, STAY] = np.arange(rows, dtype=itype)
    if goal_state is not None:
        on[goal_state] = False
        on[goal_state, STAY] = True
    if exit_state is not None:
        on[exit_state] = False
        on[exit_state, STAY] = True
    choice_start = csr.starts(on.sum(axis=1))
    target = to[on]
    move = np.broadcast_to(np.arange(STAY + 1, dtype=np.int8), on.shape)[on]
    start_state = int(state_of[s_flat])
    labels = {"init": np.array([start_state], dtype=np.int64)}
    if goal_state is not None:
        labels[GOAL_LABEL] = np.array([goal_state], dtype=np.int64)
    if exit_state is not None:
        labels[EXIT_LABEL] = np.array([exit_state], dtype=np.int64)
    return ExplicitMdp(space, cells, choice_start, target, move, start_state, goal_state,
                       exit_state, labels)  # fmt: skip


def l1_ellipse(space: FreeSpace, a: Index3, b: Index3, length: int) -> np.ndarray:
    """Padded flat mask of the grid points x with |x - a|_1 + |x - b|_1 <= `length`.

    Every path of at most `length` unit moves from `a` to `b` stays inside (each move
    changes a point's L1 distance to `a`, and to `b`, by exactly 1). Computed on the
    bounding box of the set only.
    """
    mask = np.zeros(space.free.size, dtype=bool)
    slack = length - sum(abs(p - q) for p, q in zip(a, b, strict=True))
    if slack < 0:
        return mask
    lo = [max(0, min(p, q) - slack // 2) for p, q in zip(a, b, strict=True)]
    hi = [min(n - 1, max(p, q) + slack // 2) for p, q, n in zip(a, b, space.shape, strict=True)]
    axes = np.ogrid[tuple(slice(u, v + 1) for u, v in zip(lo, hi, strict=True))]
    total = sum(np.abs(ax - p) + np.abs(ax - q) for ax, p, q in zip(axes, a, b, strict=True))
    box = mask.reshape(space.padded_shape)[
        tuple(slice(u + 1, v + 2) for u, v in zip(lo, hi, strict=True))
    ]
    box[...] = total <= length
    return mask


def build_reachable(world: World, start: Index3 | None = None) -> ExplicitMdp:
    """The full model: every free point reachable from `start` (default: the world's start)."""
    space = FreeSpace.from_blocked(world.blocked)
    s = world.start_index if start is None else start
    return build(space, reachable_mask(space, s, world.goal_index), s, world.goal_index)


def lean_prism_model(world: World, start: Index3 | None = None) -> PrismModel:
    """The equivalent PRISM description: the lean encoding of the same world and start."""
    from verifly.model.encodings import build_model

    return build_model(world, start=start, encoding="lean")


# -- to Storm (a UMB archive, see `verifly.model.csr`) ------------------------------------
def _uniform(choice_start: np.ndarray) -> Iterator[np.ndarray]:
    """Each state's branches with probability 1/(its number of branches)."""
    counts = np.diff(choice_start)
    yield np.repeat(1.0 / np.maximum(counts, 1), counts)


def umb_model(mdp: ExplicitMdp, *, rewards: bool = True, chain: bool = False) -> UmbModel:
    """The archive of the model; with `chain=True`, of its graph instead.

    The graph is a Markov chain whose branches from a state are its choices, with uniform
    probabilities. It has the same paths, so the same answers to qualitative properties
    like `P>0 [ F<=k "exit" ]`; no rewards.
    """
    n, c = mdp.states, mdp.choices
    if chain:
        return UmbModel(n, n, c, mdp.labels, None, csr.stream(mdp.choice_start, np.uint64),
                        csr.stream(mdp.target, np.uint64), _uniform(mdp.choice_start))  # fmt: skip
    return UmbModel(
        n,
        c,
        c,
        mdp.labels,
        csr.stream(mdp.choice_start, np.uint64),
        csr.arange(c + 1),
        csr.stream(mdp.target, np.uint64),
        csr.ones(c),
        iter([mdp.reward]) if rewards else None,
        REWARD,
    )


def write_umb(mdp: ExplicitMdp, path: Path, *, rewards: bool = True, chain: bool = False) -> Path:
    """Write the model as an uncompressed UMB archive (see `umb_model`)."""
    return umb_model(mdp, rewards=rewards, chain=chain).write(path)


@contextmanager
def umb_file(mdp: ExplicitMdp, *, rewards: bool = True, chain: bool = False) -> Iterator[Path]:
    """The model as a temporary UMB archive (in memory-backed /dev/shm where there is one)."""
    with csr.scratch_file() as path:
        yield write_umb(mdp, path, rewards=rewards, chain=chain)


def to_storm(
    mdp: ExplicitMdp, *, rewards: bool = True, chain: bool = False
) -> stormpy.models.SparseModel:
    """The model as a stormpy sparse MDP (or its graph as a DTMC, see `umb_model`)."""
    return umb_model(mdp, rewards=rewards, chain=chain).to_storm()
