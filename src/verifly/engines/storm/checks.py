"""What every explicit (numpy-built) Storm route shares: Storm's sound interval
iteration and its checks, phase timing against the time-out, and two numpy pieces of
the certificates (the tube around a path, the potential check of a lower bound).

Split from `explicit` so that the grid, mission and policy routes
(`explicit`, `mission`, `explicit_policy`) share them
without one route's module carrying the others' tools.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np

from verifly.errors import EngineError, EngineTimeout
from verifly.wavefront import UNREACHED, FreeSpace

if TYPE_CHECKING:
    import stormpy  # no stubs: its objects are Any to mypy, named for the reader


def tube(space: FreeSpace, path: list[int], within: np.ndarray, radius: int) -> np.ndarray:
    """The points of `within` at most `radius` moves (inside `within`) from a path's points."""
    mask = np.zeros(space.free.size, dtype=bool)
    front = np.asarray(path, dtype=np.int64)
    mask[front] = True
    for _ in range(radius):
        nb = (front[:, None] + space.offsets).reshape(-1)
        nb = nb[within[nb] & ~mask[nb]]
        mask[nb] = True
        front = np.unique(nb)
    return mask


def potential_ok(space: FreeSpace, to_goal: np.ndarray, start: int, goal: int, d: int) -> bool:
    """Whether phi = min(to_goal, d) (d where unknown) proves every path start->goal >= d.

    Checks phi(goal) = 0, phi(start) = d and phi(x) <= phi(y) + 1 for every two free
    neighbours x, y, with plain slices of the padded flat arrays (no BFS code involved).
    """
    phi = np.where(to_goal == UNREACHED, d, np.minimum(to_goal, d)).astype(np.int32)
    if phi[goal] != 0 or phi[start] != d:
        return False
    free, n = space.free, space.free.size
    for off in (int(o) for o in space.offsets if o > 0):
        a, b = slice(0, n - off), slice(off, n)
        both = free[a] & free[b]
        diff = phi[a] - phi[b]
        if np.any(both & ((diff > 1) | (diff < -1))):
            return False
    return True


def interval_environment(precision: float) -> tuple[stormpy.Environment, str]:
    """Storm's interval iteration with soundness forced, and the line that says so."""
    import stormpy
    import stormpy.environments as envs

    env = envs.sound()
    mm = env.solver().min_max()
    mm.method = envs.MinMaxMethod.INTERVAL_ITERATION
    mm.precision = stormpy.Rational(precision)
    kind = "relative" if mm.relative_termination_criterion else "absolute"
    return env, f"Storm interval iteration, soundness forced, precision {precision:g} {kind}"


def topological_environment(precision: float) -> tuple[stormpy.Environment, str]:
    """Storm's topological solver with soundness forced: SCC by SCC (each to a share of
    `precision`), optimistic value iteration in each, the solver Storm's text route uses.

    Sound like interval iteration (the upper bound it returns is verified inductive:
    one Bellman step does not raise it), but it does not wait for an upper bound
    iterated down from 1. Interval iteration does, and on wind models that is what
    takes the time: a drone circling where the free space is open (drifts landing on
    free points, steered back) leaves only through several drifts in a row, so some
    policy stays about 1e9 moves and the upper bound's error shrinks by a factor of
    only about 1 - 1e-9 a sweep (a 252-point 8x9x4 world, tests/test_wind_slow_world.py:
    229 s for Pmax by interval iteration, 0.6 s by this solver, 1.4e-10 apart). Not a
    cure-all: on an open box of 9^3 points or more (no obstacle at all) it stalls as
    well (Storm: optimistic value iteration "might be stuck"), on the text route too.
    """
    import stormpy
    import stormpy.environments as envs

    env = envs.sound()
    mm = env.solver().min_max()
    mm.method = envs.MinMaxMethod.TOPOLOGICAL
    mm.precision = stormpy.Rational(precision)
    kind = "relative" if mm.relative_termination_criterion else "absolute"
    return env, (
        "Storm topological solver (optimistic value iteration in each SCC), soundness "
        f"forced, precision {precision:g} {kind}"
    )


def check(model: stormpy.models.SparseModel, formula: str, **kw: object) -> stormpy.CheckResult:
    """Storm's check of `formula` on `model`; a failure is an `EngineError` naming it."""
    import stormpy

    try:
        prop = stormpy.parse_properties(formula)[0]
        return stormpy.model_checking(model, prop, **kw)
    except RuntimeError as exc:
        raise EngineError(f"Storm could not check {formula}: {str(exc).strip()}") from None


class Phases:
    """Time per phase of one explicit route, and its time-out, checked between phases."""

    def __init__(self, timeout: float) -> None:
        self.t0 = time.perf_counter()
        self.last = self.t0
        self.timeout = timeout
        self.timings: dict[str, float] = {}

    def done(self, name: str) -> None:
        now = time.perf_counter()
        self.timings[name] = self.timings.get(name, 0.0) + now - self.last
        self.last = now
        if now - self.t0 > self.timeout:
            raise EngineTimeout(
                f"explicit Storm route took {now - self.t0:.1f} s by the end of {name}, "
                f"over the {self.timeout:g} s time-out (checked between phases)"
            )
