"""Wind beside boxes beyond a face of the box of operation, against an oracle written here.

A box wholly outside the box of operation still blocks the boundary row when the
box-to-grid rule reaches it: on the low side of an axis, a box whose top lies less than
one grid step below the origin has ``ceil((max - origin) / alpha) == 0``. (On the high
side it never does: the last grid point lies at least one step inside the upper face,
so ``floor((min - origin) / alpha)`` is past it.) A drift into such a point is a crash
like a drift into any obstacle; a policy certified in a world without that box would
claim a `probability` higher than the policy is worth beside it.

Everything the checks compare against is computed in this file, from the definitions:

* the blocked mask, by the box-to-grid rule (`floor(min)..ceil(max)` after the margin,
  clipped to the grid), which `World.blocked` must equal;
* the wind MDP (`README`, `[wind]`; `model/stochastic.py`): a move may be commanded
  into a free grid point only; it succeeds with `success`, else drifts from where the
  drone is, `perpendicular` evenly over the unit moves at right angles along axes with
  more than one point, `downwind` one point along `direction` (along the intended move
  it just succeeds); a drift out of the grid or into a blocked point is a crash; the
  goal ends the run; a point without a move never reaches it;
* Pmax by value iteration, made exact by policy iteration from its greedy policy, and
  the value of the exported policy (the `policy` rows of `plan --json`: `at` -> `next`)
  on its own Markov chain, by a linear solve.

Both model routes are checked: the numpy-built model (`explicit`) and the PRISM text
(`lean` wind, through Storm's text policy engine).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from hypothesis import assume, event, given, settings
from hypothesis import strategies as st

from verifly import planning
from verifly.engines.storm.engine import StormEngine, StormPolicyEngine
from verifly.planning import Mission
from verifly.scenario import WindModelSettings
from verifly.world import Box, Grid, World

Point = tuple[int, int, int]
UNIT = [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)]
ROUTES = {
    "explicit": (StormEngine(), "explicit"),
    "text": (StormPolicyEngine(isolate=False), "progress"),
}
# Storm's sound solvers run at 1e-10 relative (the plan's `precision`); these values are
# at most 1, so 1e-9 absolute covers the solver on each side with room to spare.
SOLVER = 1e-9


@dataclass(frozen=True)
class Wind:
    success: float
    drift: str = "perpendicular"
    direction: Point | None = None


@dataclass(frozen=True)
class Case:
    """A world as the test defines it: integer centimetres, boxes given as (min, max)."""

    alpha: int
    origin: Point
    shape: Point
    extra: Point  # upper face = origin + shape * alpha + extra, 0 <= extra < alpha
    margin: int
    outside: tuple[tuple[Point, Point], ...]
    inside: tuple[tuple[Point, Point], ...]

    @property
    def upper(self) -> Point:
        o, n, e, a = self.origin, self.shape, self.extra, self.alpha
        return (o[0] + n[0] * a + e[0], o[1] + n[1] * a + e[1], o[2] + n[2] * a + e[2])

    def cm(self, p: Sequence[int]) -> tuple[float, float, float]:
        return (
            float(self.origin[0] + p[0] * self.alpha),
            float(self.origin[1] + p[1] * self.alpha),
            float(self.origin[2] + p[2] * self.alpha),
        )


def rule_mask(case: Case, boxes: Sequence[tuple[Point, Point]]) -> np.ndarray:
    """The box-to-grid rule, written out: which grid points `boxes` block."""
    blocked = np.zeros(case.shape, dtype=bool)
    for lo, hi in boxes:
        rng = []
        for k in range(3):
            a = math.floor((lo[k] - case.margin - case.origin[k]) / case.alpha)
            b = math.ceil((hi[k] + case.margin - case.origin[k]) / case.alpha)
            rng.append(slice(max(a, 0), max(min(b, case.shape[k] - 1) + 1, 0)))
        blocked[tuple(rng)] = True
    return blocked


def build_world(case: Case, start: Point, goal: Point, *, outside: bool = True) -> World:
    """verifly's World of `case` (with or without the boxes beyond the faces)."""
    grid = Grid.from_bounds(float(case.alpha), case.cm((0, 0, 0)), case.upper)
    assert grid.shape == case.shape
    world = World(grid, case.cm(start), case.cm(goal), safety_margin=float(case.margin))
    for lo, hi in (*case.outside, *case.inside) if outside else case.inside:
        world.add_object(Box(lo, hi))
    return world


def outcomes(p: Point, d: Point, free: np.ndarray, wind: Wind) -> list[tuple[float, Point | None]]:
    """Where a move `d` commanded at `p` ends: [(probability, point or None for a crash)]."""
    shape = free.shape

    def land(e: Point) -> Point | None:
        q = (p[0] + e[0], p[1] + e[1], p[2] + e[2])
        ok = all(0 <= c < n for c, n in zip(q, shape, strict=True)) and free[q]
        return q if ok else None

    axis = next(k for k in range(3) if d[k])
    if wind.drift == "downwind":
        assert wind.direction is not None
        drifts = [wind.direction]
    else:
        drifts = [e for e in UNIT if not e[axis] and shape[next(k for k in range(3) if e[k])] > 1]
    if wind.success >= 1 or not drifts:
        return [(1.0, land(d))]
    rest = (1.0 - wind.success) / len(drifts)
    return [(wind.success, land(d))] + [(rest, land(e)) for e in drifts]


def moves_at(p: Point, free: np.ndarray) -> list[Point]:
    """The moves that may be commanded at `p`: into a free grid point, on a non-flat axis."""
    out = []
    for d in UNIT:
        axis = next(k for k in range(3) if d[k])
        q = (p[0] + d[0], p[1] + d[1], p[2] + d[2])
        if free.shape[axis] > 1 and 0 <= q[axis] < free.shape[axis] and free[q]:
            out.append(d)
    return out


class Chain:
    """The free points as states 0..n-1, then the crash; rows are sub-stochastic."""

    def __init__(self, free: np.ndarray, goal: Point) -> None:
        self.points = [tuple(int(c) for c in p) for p in np.argwhere(free)]
        self.index = {p: i for i, p in enumerate(self.points)}
        self.free, self.goal = free, goal
        self.crash = len(self.points)

    def row(self, p: Point, d: Point, wind: Wind) -> np.ndarray:
        r = np.zeros(self.crash + 1)
        for prob, q in outcomes(p, d, self.free, wind):
            r[self.crash if q is None else self.index[q]] += prob
        return r

    def value(self, matrix: np.ndarray) -> np.ndarray:
        """P(reach the goal) in the chain `matrix` (goal and crash rows are ignored)."""
        n, g = self.crash + 1, self.index[self.goal]
        m = matrix.copy()
        m[g], m[self.crash] = 0.0, 0.0
        # The states that reach the goal with positive probability; the rest are worth 0.
        reach = np.zeros(n, dtype=bool)
        reach[g] = True
        while True:
            grown = reach | ((m[:, reach] > 0).any(axis=1))
            if (grown == reach).all():
                break
            reach = grown
        live = np.flatnonzero(reach & (np.arange(n) != g))
        v = np.zeros(n)
        v[g] = 1.0
        if live.size:
            a = np.eye(live.size) - m[np.ix_(live, live)]
            v[live] = np.linalg.solve(a, m[live, g])
        return v


def optimum(chain: Chain, wind: Wind) -> tuple[np.ndarray, np.ndarray]:
    """(Pmax in every state, the value iteration's lower bound) of the wind MDP.

    Value iteration from below converges to Pmax; policy iteration from its greedy policy
    (a choice changes only when strictly better) ends at a Bellman fixed point that a
    policy attains, which is Pmax itself, so the oracle is exact up to a linear solve.
    """
    n, g = chain.crash + 1, chain.index[chain.goal]
    choices = [
        [] if p == chain.goal else [(d, chain.row(p, d, wind)) for d in moves_at(p, chain.free)]
        for p in chain.points
    ]
    v = np.zeros(n)
    v[g] = 1.0
    for _ in range(100_000):
        new = v.copy()
        for i, rows in enumerate(choices):
            if rows:
                new[i] = max(r @ v for _, r in rows)
        if np.max(np.abs(new - v)) < 1e-15:
            v = new
            break
        v = new
    lower = v

    def q(i: int, k: int, w: np.ndarray) -> float:
        return float(choices[i][k][1] @ w)

    pick = [
        int(np.argmax([r @ lower for _, r in rows])) if rows else -1
        for i, rows in enumerate(choices)
    ]
    for _ in range(1_000):
        m = np.zeros((n, n))
        for i, k in enumerate(pick):
            if k >= 0:
                m[i] = choices[i][k][1]
        w = chain.value(m)
        changed = False
        for i, rows in enumerate(choices):
            for k in range(len(rows)):
                if q(i, k, w) > w[i] + 1e-13 and q(i, k, w) > q(i, pick[i], w) + 1e-13:
                    pick[i], changed = k, True
        if not changed:
            return w, lower
    raise AssertionError("policy iteration did not settle")


def exported_value(
    rows: Sequence[dict[str, Any]], chain: Chain, start: Point, wind: Wind, *, strict: bool = True
) -> float:
    """P(goal) of following the exported `policy` rows from `start` in `chain`'s world.

    A point the run reaches with no row stops there (worth 0). With `strict` every row
    must command a unit move into a free point; without it (a policy planned in another
    world) a command into a blocked point flies into it, a crash unless it drifts.
    """
    n = chain.crash + 1
    m = np.zeros((n, n))
    for row in rows:
        at, nxt = tuple(row["at"]), tuple(row["next"])
        d = tuple(b - a for a, b in zip(at, nxt, strict=True))
        if at not in chain.index:
            assert not strict, f"a policy row at the blocked point {at}"
            continue
        legal = d in moves_at(at, chain.free)
        assert legal or not strict, f"the policy commands {at} -> {nxt}"
        m[chain.index[at]] = chain.row(at, d, wind)
    return float(chain.value(m)[chain.index[start]])


def scenario(wind: Wind) -> SimpleNamespace:
    settings_ = WindModelSettings(success=wind.success, drift=wind.drift, direction=wind.direction)
    return SimpleNamespace(source="test", wind=settings_, other_drones=(), battery=None,
                           cost_areas=())  # fmt: skip


def plan(world: World, wind: Wind, route: str, workdir: Path) -> Any:
    engine, encoding = ROUTES[route]
    mission = Mission.from_scenario(scenario(wind))
    return planning.plan(world, mission, engine, workdir=workdir, encoding=encoding, timeout=60)


def check_plan(p: Any, chain: Chain, start: Point, wind: Wind, v_star: float) -> float:
    """The certificate against the oracle; returns the exported policy's own value."""
    d = p.to_dict()
    assert p.pmax >= v_star - SOLVER  # an upper bound on Pmax (sound)
    assert p.pmax <= v_star + SOLVER
    if v_star == 0.0:
        assert not p.reachable and p.probability == 0.0
        return 0.0
    own = exported_value(d["policy"], chain, start, wind)
    assert d["probability"] <= own + SOLVER  # never more than the policy is worth
    assert d["probability"] == pytest.approx(own, abs=SOLVER)
    assert d["probability"] <= v_star + SOLVER
    # The promise: the policy falls short of Pmax by at most `pmax_precision`.
    assert d["pmax_shortfall"] <= d["pmax_precision"] + SOLVER
    assert v_star - own <= d["pmax_precision"] + 2 * SOLVER
    return own


@st.composite
def cases(draw: st.DrawFn) -> tuple[Case, Point, Point, Wind]:
    alpha = draw(st.sampled_from([50, 100, 200]))
    shape = (draw(st.integers(2, 5)), draw(st.integers(2, 4)), draw(st.integers(1, 3)))
    origin = tuple(draw(st.integers(-30, 30)) * 10 for _ in range(3))
    extra = tuple(draw(st.integers(0, alpha - 1)) for _ in range(3))
    margin = draw(st.sampled_from([0, 0, 20]))
    upper = tuple(o + n * alpha + e for o, n, e in zip(origin, shape, extra, strict=True))

    def across(k: int) -> tuple[int, int]:
        """An extent along axis k that overlaps the grid's points' span."""
        lo = origin[k] + draw(st.integers(-alpha, (shape[k] - 1) * alpha))
        return lo, lo + draw(st.integers(1, shape[k] * alpha))

    def slab(near: bool) -> tuple[Point, Point]:
        """A slab 0-150 cm beyond a face; `near`: a low face, closer than one step."""
        axis = draw(st.integers(0, 2))
        low = True if near else draw(st.booleans())
        # Near: beyond the face even inflated (gap > margin), within a step of row 0.
        gap = draw(st.integers(margin + 1, min(alpha - 1 + margin, 150)) if near else
                   st.integers(0, 150))  # fmt: skip
        thick = draw(st.integers(1, 300))
        lo, hi = [0, 0, 0], [0, 0, 0]
        for k in range(3):
            lo[k], hi[k] = across(k)
        if low:
            hi[axis] = origin[axis] - gap
            lo[axis] = hi[axis] - thick
        else:
            lo[axis] = upper[axis] + gap
            hi[axis] = lo[axis] + thick
        return (lo[0], lo[1], lo[2]), (hi[0], hi[1], hi[2])

    outside = (slab(True), *(slab(False) for _ in range(draw(st.integers(0, 2)))))
    inside = []
    for _ in range(draw(st.integers(0, 2))):
        p = [origin[k] + draw(st.integers(0, shape[k] - 1)) * alpha for k in range(3)]
        size = draw(st.integers(0, alpha // 2))
        inside.append(((p[0], p[1], p[2]), (p[0] + size, p[1] + size, p[2] + size)))
    case = Case(alpha, origin, shape, extra, margin, outside, tuple(inside))
    free = ~rule_mask(case, (*outside, *inside))
    points = [tuple(int(c) for c in p) for p in np.argwhere(free)]
    if len(points) < 2:
        # Everything blocked: keep the slabs, drop the boxes inside.
        case = Case(alpha, origin, shape, extra, margin, outside, ())
        points = [tuple(int(c) for c in p) for p in np.argwhere(~rule_mask(case, outside))]
    assume(len(points) >= 2)  # slabs on two low faces of a 2 x 2 x 1 grid leave one
    start, goal = draw(st.lists(st.sampled_from(points), min_size=2, max_size=2, unique=True))
    success = draw(st.sampled_from([0.7, 0.8, 0.9]))
    if draw(st.booleans()):
        wind = Wind(success)
    else:
        wind = Wind(success, "downwind", draw(st.sampled_from(UNIT)))
    return case, start, goal, wind


@settings(max_examples=12)
@given(drawn=cases())
def test_wind_beside_boxes_beyond_a_face_matches_the_oracle(
    drawn: tuple[Case, Point, Point, Wind], tmp_path_factory: pytest.TempPathFactory
) -> None:
    case, start, goal, wind = drawn
    world = build_world(case, start, goal)
    full = rule_mask(case, (*case.outside, *case.inside))
    assert (world.blocked == full).all()  # World keeps the boxes beyond a face
    near = rule_mask(case, case.outside[:1])
    assert near.any()  # the near slab blocks (part of) a boundary row
    lo, hi = case.outside[0]
    operation = Box(case.cm((0, 0, 0)), case.upper)
    assert not world.inflate(Box(lo, hi)).intersects(operation)
    chain = Chain(~full, goal)
    v, lower = optimum(chain, wind)
    v_star = float(v[chain.index[start]])
    assert lower[chain.index[start]] <= v_star + 1e-12
    assert v_star - lower[chain.index[start]] <= 1e-9  # the value iteration converged
    inner = rule_mask(case, case.inside)  # the world the in-bounds filter left
    blind = Chain(~inner, goal)
    if optimum(blind, wind)[0][blind.index[start]] > v_star + 1e-9:
        event("the boxes beyond the faces lower Pmax")
    out = tmp_path_factory.mktemp("beyond")
    for route in ROUTES:
        p = plan(world, wind, route, out / route)
        check_plan(p, chain, start, wind, v_star)


# The case in point: a 6 x 3 x 1 world at 100 cm whose boundary row y = 0 touches a box
# 40 cm beyond the y = 0 face (outside the box of operation, so an in-bounds filter would
# leave it out, yet ceil(-0.4) = 0 blocks x = 1..4 of that row).
ISSUE = Case(
    alpha=100,
    origin=(0, 0, 0),
    shape=(6, 3, 1),
    extra=(50, 50, 0),
    margin=0,
    outside=(((100, -300, -50), (400, -40, 50)),),
    inside=(),
)
ISSUE_START, ISSUE_GOAL = (0, 1, 0), (5, 1, 0)


@pytest.mark.parametrize("route", list(ROUTES))
def test_issue_boundary_row_touched_by_a_box_outside(route: str, tmp_path: Path) -> None:
    wind = Wind(0.9)
    full = rule_mask(ISSUE, ISSUE.outside)
    assert full[1:5, 0, 0].all() and full.sum() == 4
    chain = Chain(~full, ISSUE_GOAL)
    v_star = float(optimum(chain, wind)[0][chain.index[ISSUE_START]])

    # Planned without the box (what the in-bounds filter gave): the policy flies along
    # y = 1 and counts its drifts to y = 0 as safe, so it claims more than it is worth.
    blind = plan(build_world(ISSUE, ISSUE_START, ISSUE_GOAL, outside=False), wind, route,
                 tmp_path / "blind")  # fmt: skip
    rows = blind.to_dict()["policy"]
    blind_worth = exported_value(rows, chain, ISSUE_START, wind, strict=False)
    assert blind.probability > blind_worth + 1e-2

    # Planned in the world with the box: the claim is what the policy is worth there.
    world = build_world(ISSUE, ISSUE_START, ISSUE_GOAL)
    assert (world.blocked == full).all()
    p = plan(world, wind, route, tmp_path / "full")
    own = check_plan(p, chain, ISSUE_START, wind, v_star)
    assert own > blind_worth  # and it is better there than the blind policy
    assert v_star == pytest.approx(0.8656834461, abs=1e-9)
