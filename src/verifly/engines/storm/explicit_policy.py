"""Wind policies on numpy-built models: Storm's sound values, numpy for everything else.

What is computed (`solve_wind`), for the wind MDP M of `verifly.model.explicit.wind`:

1. **A region S and a bracket on Pmax.** S is the free points within r moves (inside
   the points reachable from the start) of one shortest path; Storm checks
   ``Pmax=? [ F "goal" ]`` (lo) and ``Pmax=? [ F ("goal" | "out") ]`` (hi) on M over
   S with a sound solver (`topological_environment`: Storm's topological solver,
   optimistic value iteration in each SCC, soundness forced; interval iteration can
   take minutes on a world of a few hundred points, see there). lo <= Pmax(M) <= hi
   (module doc of `verifly.model.explicit.wind`). While hi - lo is above `gap`, r doubles;
   once S holds every reachable point, `out` is unreachable and lo = hi = Pmax(M) up to
   Storm's precision.
   Drifts rarely carry a drone far from where it means to be, so a tube a few points
   wide already pins Pmax on big worlds.
2. **The lexicographic policy** (as `verifly.engines.storm.policy` defines it, there
   from the PRISM text): keep in each state the choices whose one-step value (numpy,
   from lo's value vector) is within `tol = max(tie, 4 * precision) * v(s)` of v(s),
   and Storm's ``R{"moves"}min=? [ F "stop" ]`` on that sub-MDP (`stop`: goal, crash,
   out, or v = 0). The policy is greedy on Storm's Rmin values (numpy, one pass over
   the sub-MDP's choices): with every move costing 1 and the values within far less
   than 1 of the optimum, a greedy choice cannot close a loop that never stops. If
   the policy falls more than `promise` (`pmax_precision`) below hi, the tie becomes
   absolute and ten times smaller a pass until it does not
   (`verifly.engines.storm.ties`: why a tie at all, and why not a smaller promise).
3. **The policy as evaluated.** Its induced chain goes back to Storm (sound):
   ``P=? [ F "goal" ]`` and ``R=? [ F "stop" ]`` are the `probability` and
   `expected_moves` reported. The shortfall from Pmax is at most `hi - probability`
   (reported as `pmax_shortfall`): the tie tolerance, the bracket and Storm's
   precision together, as evaluated rather than assumed; at most `pmax_precision`
   unless even the finest tie could not keep it (then said so in `pmax_shortfall`).

No step walks the model per state in Python: the policy's reachable states, their
moves and the likeliest run (the most probable branch at every step) are numpy.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypedDict

import numpy as np

from verifly.engines.base import PolicyResult
from verifly.engines.storm.checks import Phases, check, topological_environment, tube
from verifly.engines.storm.ties import OBJECTIVE, PMAX_PRECISION, TiePass, attain, tie_schedule
from verifly.model.explicit.sparse import (
    SparseMdp,
    induced,
    one_step,
    reachable,
    restrict,
    sparse_to_storm,
)
from verifly.model.explicit.wind import CRASH, GOAL, OUT, STAY, build_wind_mdp
from verifly.moves import MOVE_DELTAS
from verifly.wavefront import UNREACHED, FreeSpace, bfs, descend
from verifly.world import Index3

if TYPE_CHECKING:
    import stormpy  # no stubs: its objects are Any to mypy, named for the reader

    from verifly.model.stochastic import Outcome

STOP = "stop"
# A policy key: a point, or (point, progress) past another drone; spelled as
# `planning.result.PolicyKey` (whose third form, with the drone's point, is not made here).
PolicyKey = Index3 | tuple[Index3, int] | tuple[Index3, int, Index3]

Build = Callable[[np.ndarray], tuple[SparseMdp, np.ndarray, int]]
"""A region's model: (mdp, the region's padded flat points, K), see `solve_region`."""


class RegionOptions(TypedDict, total=False):
    """`solve_region`'s settings, which `solve_wind` and `solve_prob_drone` pass on."""

    precision: float
    choose_precision: float
    tie: float
    promise: float
    gap: float
    radius: int
    timeout: float


class _RegionPass(TiePass):
    """One tie pass on a region's model (`_policy`)."""

    sub: SparseMdp  # the kept choices
    chain: SparseMdp  # the greedy policy's induced chain
    cmodel: stormpy.models.SparseMdp  # that chain in Storm
    chosen: np.ndarray
    kept: int


class _RegionPolicy(_RegionPass):
    stop: np.ndarray
    expected_moves: float


DEFAULT_GAP = 1e-7
DEFAULT_RADIUS = 8
CHOOSE_PRECISION = 1e-12
WHOLE_FINE_STATES = 20_000
WHOLE_PRECISION = 1e-6

RegionPolicy = PolicyResult[dict[Any, Index3], Index3]
"""A numpy-built route's policy: the next point for every point (or (point, progress))
the policy reaches, and the likeliest run as points."""


def _closed(space: FreeSpace, region: np.ndarray) -> bool:
    """Whether no move leads from `region` to a free point outside it (then it holds
    every point reachable from its own, and "out" is unreachable)."""
    cells = np.flatnonzero(region)
    return not any(
        np.any(space.free[nb] & ~region[nb]) for nb in (cells + off for off in space.offsets)
    )


def _fast_environment(precision: float) -> stormpy.Environment:
    """Storm's plain value iteration: values that only *choose* (nothing certified by them)."""
    import stormpy
    import stormpy.environments as envs

    env = envs.Environment()
    mm = env.solver().min_max()
    mm.method = envs.MinMaxMethod.VALUE_ITERATION
    mm.precision = stormpy.Rational(precision)
    return env


def state_values(
    model: stormpy.models.SparseMdp, formula: str, env: stormpy.Environment
) -> np.ndarray:
    """The value of `formula` in every state of `model`, checked in `env`."""
    result = check(model, formula, environment=env)
    return np.asarray(result.get_value_vector(), dtype=np.float64)


def _greedy(mdp: SparseMdp, r: np.ndarray) -> np.ndarray:
    """Per state, the (global) choice of least `reward + sum P r` (first on ties)."""
    with np.errstate(invalid="ignore"):
        q = mdp.reward + one_step(mdp, np.where(np.isfinite(r), r, 1e300))
    order = np.lexsort((q, mdp.state_of_choice()))
    return order[mdp.choice_start[:-1]]


def _likeliest_run(chain: SparseMdp, start: int, stop: np.ndarray, limit: int) -> list[int]:
    """States along the most probable branch at every step, until `stop` or a repeat."""
    run, seen = [start], {start}
    bs, cs = chain.branch_start, chain.choice_start
    while not stop[run[-1]] and len(run) <= limit:
        c = int(cs[run[-1]])
        lo, hi = int(bs[c]), int(bs[c + 1])
        nxt = int(chain.target[lo + int(np.argmax(chain.prob[lo:hi]))])
        if nxt in seen:
            break
        seen.add(nxt)
        run.append(nxt)
    return run


def solve_wind(
    space: FreeSpace,
    start: Index3,
    goal: Index3,
    *,
    success: float,
    drift: str = "perpendicular",
    direction: Index3 | None = None,
    **kw: Any,
) -> RegionPolicy:
    """The wind policy from `start` (see the module doc)."""
    sf, gf = space.flat(start), space.flat(goal)

    def build(region: np.ndarray) -> tuple[SparseMdp, np.ndarray, int]:
        mdp, cells = build_wind_mdp(space, region, sf, gf, success=success, drift=drift,
                                    direction=direction)  # fmt: skip
        return mdp, cells, 1

    return solve_region(space, start, goal, build, progress=False, **kw)


def solve_prob_drone(
    space: FreeSpace,
    start: Index3,
    goal: Index3,
    *,
    chain: Sequence[Sequence[Outcome]],
    safety: int,
    **kw: Any,
) -> RegionPolicy:
    """The policy past a probabilistic drone (`verifly.model.explicit.drone`), keyed (x, k)."""
    from verifly.model.explicit.drone import build_drone_mdp

    sf, gf = space.flat(start), space.flat(goal)

    def build(region: np.ndarray) -> tuple[SparseMdp, np.ndarray, int]:
        mdp, cells = build_drone_mdp(space, region, sf, gf, chain, safety)
        return mdp, cells, len(chain)

    return solve_region(space, start, goal, build, progress=True, **kw)


def solve_region(
    space: FreeSpace,
    start: Index3,
    goal: Index3,
    build: Build,
    *,
    progress: bool,
    precision: float = 1e-10,
    choose_precision: float = CHOOSE_PRECISION,
    tie: float = 1e-6,
    promise: float = PMAX_PRECISION,
    gap: float = DEFAULT_GAP,
    radius: int = DEFAULT_RADIUS,
    timeout: float = 120.0,
) -> RegionPolicy:
    """Bracket, policy and evaluation (module doc) on the models `build(region)` gives.

    `build` returns (mdp, the region's padded flat points, K): state s is point s // K
    with progress s % K (K = 1 without another drone), then crash and out.
    """
    ph = Phases(timeout)
    sf, gf = space.flat(start), space.flat(goal)
    env, desc = topological_environment(precision)
    coarse = _fast_environment(choose_precision)
    dg = bfs(space, gf, stop=sf)
    if dg[sf] == UNREACHED:
        ph.done("bfs")
        return RegionPolicy(
            pmax=0.0, probability=0.0, expected_moves=math.inf, rmin=math.inf, policy={},
            run=[], run_reaches_goal=False, states=0, transitions=0, choices=0,
            kept_choices=0, timings=ph.timings, precision=desc, tie=float(tie),
            pmax_precision=float(promise), objective=OBJECTIVE,
            scope="goal not connected to the start (graph search: no move or drift leads "
            "there)",
        )  # fmt: skip
    path = descend(space, dg, sf)
    ph.done("bfs")
    envs = _Environments(env, desc, coarse, precision, choose_precision)
    br = _bracket(space, sf, path, build, radius, gap, envs, ph)
    mdp = br.mdp
    pol = _policy(mdp, br.v, br.hi, tie, promise, br.v_error, coarse, env)
    ph.done("expected_moves")
    p_pol, e_pol = pol["probability"], pol["expected_moves"]
    n_points = br.cells.size
    scope = (
        f"every point reachable from the start ({n_points} points, {mdp.states} states)"
        if br.whole
        else f"the points within {br.radius} moves of one shortest path ({n_points} of "
        f"{int(np.count_nonzero(space.free))} free points, {mdp.states} states); a branch "
        'leaving them goes to "out"'
    )
    policy = _controller_policy(space, br, pol, progress)
    run = _likeliest_run(pol["chain"], mdp.init, pol["stop"], limit=4 * mdp.states)
    on_grid = np.asarray([s for s in run if s < n_points * br.kk], dtype=np.int64)
    path_points = [tuple(p) for p in space.indices(br.cells[on_grid // br.kk]).tolist()]
    ph.done("policy")
    return RegionPolicy(
        pmax=br.hi,
        probability=p_pol,
        expected_moves=e_pol,
        rmin=pol["rmin"],
        policy=policy,
        run=path_points,
        run_reaches_goal=bool(mdp.mask(GOAL)[run[-1]]),
        states=mdp.states,
        transitions=mdp.branches,
        choices=mdp.choices,
        kept_choices=pol["kept"],
        timings=ph.timings,
        precision=br.desc,
        tie=pol["tie"],
        tie_kind=pol["tie_kind"],
        pmax_precision=float(promise),
        objective=OBJECTIVE,
        pmax_shortfall=max(0.0, br.hi - p_pol),
        scope=scope,
    )


@dataclass(frozen=True)
class _Bracket:
    """The region whose model holds what matters, its model and Pmax bracket there."""

    mdp: SparseMdp
    cells: np.ndarray  # the region's padded flat points
    kk: int  # states a point (the other drone's progress; 1 without one)
    v: np.ndarray  # Pmax values to choose by
    v_error: float  # their error, relative
    hi: float  # a sound upper bound on Pmax at the start
    whole: bool  # the region is every point reachable from the start
    radius: int | None  # the tube's radius (None: no tube)
    desc: str  # the precision the bound was checked at


@dataclass(frozen=True)
class _Environments:
    """Storm's two solver settings: sound (`env`, described by `desc`), and plain value
    iteration for values that only choose (`coarse`)."""

    env: stormpy.Environment
    desc: str
    coarse: stormpy.Environment
    precision: float
    choose_precision: float


def _bracket(
    space: FreeSpace,
    sf: int,
    path: list[int],
    build: Build,
    radius: int,
    gap: float,
    envs: _Environments,
    ph: Phases,
) -> _Bracket:
    """Tubes round `path`, the radius doubling until Pmax's bracket is within `gap` or
    the tube is the whole reachable space."""
    env, desc, coarse = envs.env, envs.desc, envs.coarse
    r: int | None = radius
    while True:
        around = tube(space, path, space.free, r) if r is not None else None
        region = around if around is not None else bfs(space, sf) != UNREACHED
        whole = _closed(space, region)
        mdp, cells, kk = build(region)
        ph.done("build")
        model = sparse_to_storm(mdp)
        ph.done("load")
        if whole and mdp.states <= WHOLE_FINE_STATES:
            # Storm's sound Pmax both bounds and chooses: one check, not two.
            v = state_values(model, f'Pmax=? [ F "{GOAL}" ]', env)
            v_error, hi = envs.precision, float(v[mdp.init])
        else:
            # Values to choose by (plain value iteration: they only pick choices) and
            # the sound upper bound. On a whole big model it converges too slowly (a
            # drone that keeps correcting loses probability very slowly), so it is
            # checked coarser there.
            v = state_values(model, f'Pmax=? [ F "{GOAL}" ]', coarse)
            v_error, bound_env = envs.choose_precision, env
            if whole:
                bound_env, desc = topological_environment(WHOLE_PRECISION)
            target = f'"{GOAL}"' if whole else f'("{GOAL}" | "{OUT}")'
            hi = float(state_values(model, f"Pmax=? [ F {target} ]", bound_env)[mdp.init])
        ph.done("check")
        if whole or hi - float(v[mdp.init]) <= gap:  # the region holds what matters
            return _Bracket(mdp, cells, kk, v, v_error, hi, whole, r, desc)
        r = r * 2 if r is not None and r * 2 < 3 * max(space.shape) else None


def _controller_policy(
    space: FreeSpace, br: _Bracket, pol: _RegionPolicy, progress: bool
) -> dict[PolicyKey, Index3]:
    """What the controller needs: a move (the next point) for every state the policy can
    reach, keyed by point, or by (point, progress) past another drone."""
    sub, chain, chosen, stop = pol["sub"], pol["chain"], pol["chosen"], pol["stop"]
    kk = br.kk
    seen = reachable(chain, br.mdp.init, stop)
    states = np.flatnonzero(seen & ~stop)
    moves = sub.action[chosen[states]].astype(np.int64)
    states, moves = states[moves <= STAY], moves[moves <= STAY]
    points = space.indices(br.cells[states // kk])
    deltas = np.asarray([*MOVE_DELTAS, (0, 0, 0)], dtype=np.int64)
    nxt = points + deltas[moves]
    at = map(tuple, points.tolist())
    if progress:
        keys: Iterator[PolicyKey] = zip(at, (states % kk).tolist(), strict=True)
    else:
        keys = at
    return dict(zip(keys, map(tuple, nxt.tolist()), strict=True))


def _policy(
    mdp: SparseMdp,
    v: np.ndarray,
    hi: float,
    tie: float,
    promise: float,
    v_error: float,
    coarse: stormpy.Environment,
    env: stormpy.Environment,
) -> _RegionPolicy:
    """The lexicographic policy on `mdp` from Pmax values `v` (within `v_error`, relative,
    of the truth), and its own values (env).

    Tie passes (`tie_schedule`, `attain`): the relative `tie` first, then absolute ties
    ten times smaller each, until the policy's own sound probability is within `promise`
    of `hi` (an upper bound on Pmax). Each pass keeps the choices within the tie of v(s)
    (and the best one), takes Storm's Rmin over them and the greedy choice on it.
    """
    q = one_step(mdp, v)
    owner = mdp.state_of_choice()
    vs = v[owner]
    counts = np.diff(mdp.choice_start)
    qmax = np.maximum.reduceat(q, mdp.choice_start[:-1])
    stop = mdp.mask(GOAL) | mdp.mask(CRASH) | mdp.mask(OUT) | (v == 0.0)
    labels = dict(mdp.labels, **{STOP: np.flatnonzero(stop)})

    def one_pass(tol: np.ndarray) -> _RegionPass:
        keep = (q >= vs - tol[owner]) | (q >= qmax[owner]) | (counts[owner] == 1)
        sub = restrict(mdp, keep, labels)
        rvals = state_values(sparse_to_storm(sub), f'R{{"moves"}}min=? [ F "{STOP}" ]', coarse)
        chosen = _greedy(sub, rvals)
        chain = induced(sub, chosen, labels)
        cmodel = sparse_to_storm(chain)
        p_pol = float(state_values(cmodel, f'Pmax=? [ F "{GOAL}" ]', env)[mdp.init])
        return _RegionPass(sub=sub, chain=chain, cmodel=cmodel, chosen=chosen, kept=int(keep.sum()),
                    rmin=float(rvals[mdp.init]), probability=p_pol)  # fmt: skip

    best = attain(tie_schedule(v, tie, 4.0 * v_error), one_pass, hi, promise)
    e_pol = float(state_values(best["cmodel"], f'R{{"moves"}}max=? [ F "{STOP}" ]', env)[mdp.init])
    return _RegionPolicy(
        **best, stop=stop, expected_moves=e_pol if math.isfinite(e_pol) else math.inf
    )
