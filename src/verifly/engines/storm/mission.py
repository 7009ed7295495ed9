"""Storm on numpy-built mission models: battery and cost areas at the plain route's speed.

What is certified (the plain route's argument, `verifly.engines.storm.explicit`, with
weights). Let M be the lean grid MDP of the world from the start, every move into
point q costing `cost(q) = 1 + wait(q)` time steps (`verifly.model.explicit.costs`):
the mission model of `verifly.model.missions` without the battery, its wait counter folded
into the weights (nothing else can happen during the owed `[noop]`s). Its
`R{"moves"}min=? [ F "goal" ]` at the start is an integer d, the fewest time steps.

1. **Upper bound and the plan (Storm).** Weighted distances from the start (ds) and to
   the goal (dg) by a bucketed Dijkstra only choose the corridor C = {ds + dg = d}
   (near one cheapest path where it is large). Storm computes Rmin with its sound
   interval iteration on the sub-MDP of C and its scheduler; the bounds must hold d
   and no other integer, and the scheduler's run must cost d. Its choices are M's.
2. **Lower bound (numpy, not Storm).** phi = min(dg, d) satisfies phi(goal) = 0,
   phi(start) = d and phi(x) <= phi(y) + cost(y) on every move x -> y between free
   points (`weighted_potential_ok`, one vectorised pass): every path costs >= d.

If a check fails the whole reachable M goes to Storm, fully Storm-certified.

**The battery.** It only drains: one unit per time step, never recharged, and nothing
else depends on the charge. A run of the product model (M times the charge) is a run of
M with the same steps, and a run of M with T steps is a run of the product exactly when
T <= the charge at the start (at step k the charge is level - (k - 1) >= 1). So the
product's optimum is M's optimum d when d <= level, and infinite otherwise: the
battery is the bound `value <= level`, checked on M, without the product blow-up. The
certificate says so (`battery`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, TypedDict

import numpy as np

from verifly.engines.storm.checks import Phases, interval_environment, tube
from verifly.engines.storm.explicit import ExplicitResult, ExplicitStormEngine, Reuse
from verifly.errors import EngineError
from verifly.model.explicit.costs import weighted_distances, weighted_potential_ok
from verifly.model.explicit.grid import STAY, ExplicitMdp, build, reachable_mask
from verifly.model.known_drone import KnownDrone
from verifly.wavefront import UNREACHED, FreeSpace, bfs
from verifly.world import Index3

if TYPE_CHECKING:
    import stormpy  # no stubs: its objects are Any to mypy, named for the reader

    from verifly.model.explicit.sparse import SparseMdp


def with_weights(mdp: ExplicitMdp, cost: np.ndarray) -> ExplicitMdp:
    """`mdp` with each move's reward the entry cost of its target (self-loops 0)."""
    w = np.zeros(mdp.choices, dtype=np.float64)
    moves = mdp.move != STAY
    w[moves] = cost[mdp.cells[mdp.target[moves]]]
    mdp.weights = w
    return mdp


def _cheapest_path(space: FreeSpace, cost: np.ndarray, dg: np.ndarray, s: int) -> list[int]:
    """Flats of one cheapest path from `s`: always into a neighbour y with dg[y] + cost[y] = dg."""
    path, here = [s], s
    while dg[here] > 0:
        nbs = here + space.offsets
        ok = (dg[nbs] != UNREACHED) & (dg[nbs] + cost[nbs] == dg[here])
        here = int(nbs[int(np.argmax(ok))])
        path.append(here)
    return path


def solve_costs(
    engine: ExplicitStormEngine,
    space: FreeSpace,
    cost: np.ndarray,
    s: Index3,
    g: Index3,
    *,
    timeout: float,
) -> ExplicitResult:
    """The certified cheapest path from `s` to `g` when entering q costs `cost[q]` steps."""
    ph = Phases(timeout)
    extra: Reuse = dict(space=space)
    sf, gf = space.flat(s), space.flat(g)
    if not (space.free[sf] and space.free[gf]):
        return ExplicitResult(engine.name, math.inf, [], 0, 0, ph.timings,
                              message="start or goal inside an obstacle: nothing to check",
                              **extra)  # fmt: skip
    dg = weighted_distances(space, gf, cost, backward=True)
    if dg[sf] == UNREACHED:
        ph.done("bfs")
        reach = reachable_mask(space, s, g)
        return engine._unreachable(space, reach, s, g, ph, extra)
    d = int(dg[sf])
    ds = weighted_distances(space, sf, cost, stop=gf)
    ph.done("bfs")
    on = (ds != UNREACHED) & (dg != UNREACHED) & (ds + dg == d)
    scope = "the corridor sub-MDP (points on cheapest paths)"
    if np.count_nonzero(on) > engine.corridor_cap:
        path = _cheapest_path(space, cost, dg, sf)
        on = tube(space, path, on, engine.tube_radius)
        scope = (
            "the corridor sub-MDP (points on cheapest paths within "
            f"{engine.tube_radius} moves of one of them)"
        )
    corridor = with_weights(build(space, on, s, g), cost)
    ph.done("build")
    out = engine._plan_on(corridor, d, ph, extra, scope=scope)
    lower_ok = out.certificate.get("value_ok") and weighted_potential_ok(space, cost, dg, sf, gf, d)
    ph.done("check_lower")
    if not lower_ok:
        reach = reachable_mask(space, s, g)
        full = engine._plan_on(with_weights(build(space, reach, s, g), cost), None, ph, extra,
                               scope="")  # fmt: skip
        full.message = f"corridor checks failed for cost {d}; solved on the full model"
        return full
    out.certificate.update(
        lower_bound=d,
        lower_method="potential",
        lower_result="phi=min(dg,d) satisfies phi(x) <= phi(y) + cost(y) on every move "
        "between free points (numpy check, not Storm)",
    )
    out.precision += f"; lower bound {d}: weighted potential check (numpy)"
    return out


class TimedPath(TypedDict):
    """What `solve_known_drones` found: the fewest time steps and their run."""

    steps: int | None  # None: no run reaches the goal
    positions: list[Index3]
    states: int
    transitions: int
    timings: dict[str, float]
    bound: int | None  # the bound U the optimum was found within
    precision: str


def solve_known_drones(
    space: FreeSpace,
    drones: list[KnownDrone],
    s: Index3,
    g: Index3,
    *,
    start_step: int,
    precision: float = 1e-6,
    slack: int = 8,
    timeout: float = 120.0,
) -> TimedPath:
    """Fewest time steps past drones on known routes (`verifly.model.explicit.timed`).

    The bound U starts at the static distance plus `slack` and doubles its slack until
    the restricted model's optimum V is <= U (then V is the optimum), or until the
    restriction keeps every state (then V is the optimum, infinite included).
    """
    from verifly.model.explicit.timed import GOAL, distances_ok

    ph = Phases(timeout)
    sf, gf = space.flat(s), space.flat(g)
    ds, dg = bfs(space, sf), bfs(space, gf)
    if not (distances_ok(space, ds, sf) and distances_ok(space, dg, gf)):
        raise EngineError("the distance fields failed their check")  # a BFS bug
    ph.done("bfs")
    horizon = max(len(d.route) for d in drones) - 1
    last = max(0, horizon - start_step)
    reached = dg[space.free & (dg != UNREACHED)]
    widest = last + (int(reached.max()) if reached.size else 0) + 1
    env, desc = interval_environment(precision)
    if dg[sf] == UNREACHED:
        return TimedPath(steps=None, positions=[], states=0, transitions=0, timings=ph.timings,
                    precision="exact: the goal is not connected to the start", bound=None)  # fmt: skip
    mdp, layers, r, bound = _bounded_values(
        space, drones, ds, dg, sf, gf, start_step, slack, widest, env, ph
    )
    v = float(r[mdp.init])
    whole = bound >= widest
    scope = (
        f"every state (bound {bound} >= horizon + farthest distance)"
        if whole
        else f"the states on runs of at most U = {bound} steps ({mdp.states} states)"
    )
    if not math.isfinite(v):
        return TimedPath(steps=None, positions=[], states=mdp.states, transitions=mdp.branches,
                    timings=ph.timings, bound=bound,
                    precision=f"{desc}; Rmin infinite on {scope}")  # fmt: skip
    state, positions = _greedy_run(space, mdp, layers, r, bound)
    steps = len(positions) - 1
    if not mdp.mask(GOAL)[state] or abs(steps - v) > 0.5:
        raise EngineError(f"the scheduler's run takes {steps} steps, Storm's value is {v:g}")
    ph.done("run")
    return TimedPath(
        steps=steps,
        positions=positions,
        states=mdp.states,
        transitions=mdp.branches,
        timings=ph.timings,
        bound=bound,
        precision=f"{desc}; Rmin {v:.9g} on {scope}; exact optimum {steps} (an integer, "
        f"<= U, so no run left out is shorter; ds and dg checked as lower bounds)",
    )


def _bounded_values(
    space: FreeSpace,
    drones: list[KnownDrone],
    ds: np.ndarray,
    dg: np.ndarray,
    sf: int,
    gf: int,
    start_step: int,
    slack: int,
    widest: int,
    env: stormpy.Environment,
    ph: Phases,
) -> tuple[SparseMdp, list[np.ndarray], np.ndarray, int]:
    """(timed MDP, its layers, Storm's Rmin values, bound U) for the first U that holds
    the optimum: U = distance + slack, the slack doubling until V <= U or U >= `widest`."""
    from verifly.engines.storm.explicit_policy import state_values
    from verifly.model.explicit.sparse import sparse_to_storm
    from verifly.model.explicit.timed import GOAL, build_timed_mdp

    extra = slack
    while True:
        bound = int(dg[sf]) + extra
        mdp, layers = build_timed_mdp(space, ds, dg, sf, gf, drones, start_step, bound)
        ph.done("build")
        model = sparse_to_storm(mdp)
        ph.done("load")
        r = state_values(model, f'R{{"moves"}}min=? [ F "{GOAL}" ]', env)
        ph.done("check")
        v = float(r[mdp.init])
        if (math.isfinite(v) and v <= bound + 0.5) or bound >= widest:
            return mdp, layers, r, bound
        extra *= 2


def _greedy_run(
    space: FreeSpace, mdp: SparseMdp, layers: list[np.ndarray], r: np.ndarray, bound: int
) -> tuple[int, list[Index3]]:
    """(last state, positions) of the greedy choice on Storm's values from the start,
    one time step a state, at most `bound` + 1 of them."""
    from verifly.model.explicit.sparse import one_step
    from verifly.model.explicit.timed import GOAL, WAIT_CODE

    q = mdp.reward + one_step(mdp, np.where(np.isfinite(r), r, 1e300))
    # The values are integers: round, and on a tie hover rather than fly back and forth.
    key = np.round(q) * 16 + np.where(mdp.action == WAIT_CODE, 0, 1 + mdp.action)
    cells = np.concatenate(layers)
    goal_mask = mdp.mask(GOAL)
    state, positions = mdp.init, [space.index(int(cells[mdp.init]))]
    while not goal_mask[state] and len(positions) <= bound + 1:
        lo, hi = int(mdp.choice_start[state]), int(mdp.choice_start[state + 1])
        c = lo + int(np.argmin(key[lo:hi]))
        state = int(mdp.target[c])
        positions.append(space.index(int(cells[state])))
    return state, positions
