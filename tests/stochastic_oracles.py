"""Independent optima for the stochastic tests: plain value iteration over explicit states.

Written from the models' definitions (the docstring of `verifly.model.stochastic`), not
from verifly's code: the states, transitions and collisions are enumerated here, then
max probability and, over the max-probability choices, min expected moves until the run
stops (goal, crash, or a state of probability 0). "Max-probability" means within `tie`
(relative) of the best in each state, the definition `verifly.engines.storm.policy`
documents; `tie=0` is the strict order (up to 1e-12 here).
"""

from __future__ import annotations

from collections.abc import Callable, Hashable

import numpy as np

Point = tuple[int, int, int]
MOVE_DELTAS: tuple[Point, ...] = (
    (1, 0, 0),
    (-1, 0, 0),
    (0, 1, 0),
    (0, -1, 0),
    (0, 0, 1),
    (0, 0, -1),
)
Dist = list[tuple[float, Hashable]]
CRASH = "crash"
GOAL = "goal"


TIE = 1e-6


def lexicographic(
    states: list[Hashable],
    actions: Callable[[Hashable], list[Dist]],
    init: Hashable,
    tie: float = TIE,
) -> tuple[float, float]:
    """(max P(reach GOAL), min expected steps to GOAL/CRASH/P=0 among P-optimal choices)."""
    v = {s: 0.0 for s in states}
    v[GOAL], v[CRASH] = 1.0, 0.0
    acts = {s: actions(s) for s in states}
    for _ in range(100_000):
        delta = 0.0
        for s in states:
            if not acts[s]:
                continue
            best = max(sum(p * v[t] for p, t in a) for a in acts[s])
            delta = max(delta, abs(best - v[s]))
            v[s] = best
        if delta < 1e-15:
            break
    opt = {}
    for s in states:
        qs = [sum(p * v[t] for p, t in a) for a in acts[s]]
        tol = max(tie, 1e-12) * v[s]
        opt[s] = [a for a, q in zip(acts[s], qs, strict=True) if q >= v[s] - tol]
    e = {s: 0.0 for s in states}
    e[GOAL] = e[CRASH] = 0.0
    stop = {s for s in states if v[s] == 0.0}
    for _ in range(1_000_000):
        delta = 0.0
        for s in states:
            if s in stop or not opt[s]:
                continue
            best = min(1 + sum(p * e[t] for p, t in a) for a in opt[s])
            delta = max(delta, abs(best - e[s]))
            e[s] = best
        if delta < 1e-13:
            break
    return v[init], e[init]


def free_points(blocked: np.ndarray) -> list[Point]:
    return [tuple(int(c) for c in p) for p in np.argwhere(~blocked)]  # type: ignore[misc]


def inside(q: Point, shape: Point) -> bool:
    return all(0 <= c < n for c, n in zip(q, shape, strict=True))


def add(p: Point, d: Point) -> Point:
    return (p[0] + d[0], p[1] + d[1], p[2] + d[2])


def wind_optimum(
    blocked: np.ndarray,
    start: Point,
    goal: Point,
    success: float,
    drift: str = "perpendicular",
    direction: Point | None = None,
    tie: float = TIE,
) -> tuple[float, float]:
    shape = tuple(blocked.shape)

    def ok(q: Point) -> bool:
        return inside(q, shape) and not blocked[q]  # type: ignore[arg-type]

    def where(q: Point) -> Hashable:
        if not ok(q):
            return CRASH
        return GOAL if q == goal else q

    def actions(p: Hashable) -> list[Dist]:
        out = []
        for d in MOVE_DELTAS:
            axis = next(k for k in range(3) if d[k])
            if shape[axis] == 1 or not ok(add(p, d)):  # type: ignore[arg-type]
                continue
            if drift == "downwind":
                drifts = [direction]
            else:
                drifts = [
                    e
                    for e in MOVE_DELTAS
                    if not e[axis] and shape[next(k for k in range(3) if e[k])] > 1
                ]
            dist: Dist = [(success, where(add(p, d)))]  # type: ignore[arg-type]
            if drifts and success < 1:
                dist += [((1 - success) / len(drifts), where(add(p, e))) for e in drifts]  # type: ignore[arg-type]
            elif success < 1:
                dist = [(1.0, where(add(p, d)))]  # type: ignore[arg-type]
            out.append(dist)
        return out

    states = [p for p in free_points(blocked) if p != goal]
    if start == goal:
        return 1.0, 0.0
    return lexicographic(states, actions, start, tie)


def other_chain(
    route: list[Point], blocked: np.ndarray, pa: float, ph: float, pd: float
) -> dict[int, list[tuple[float, int, Point]]]:
    """Their step from progress k: (probability, new progress, point)."""
    shape = tuple(blocked.shape)
    n = len(route)
    out = {}
    for k in range(n):
        if k == n - 1:
            out[k] = [(1.0, k, route[k])]
            continue
        nb = [add(route[k], d) for d in MOVE_DELTAS]
        nb = [q for q in nb if inside(q, shape) and not blocked[q]]  # type: ignore[index]
        steps = [(pa, k + 1, route[k + 1]), (ph, k, route[k])]
        steps += [(pd / len(nb), k, q) for q in nb] if nb else [(pd, k, route[k])]
        out[k] = [s for s in steps if s[0] > 0]
    return out


def drone_optimum(
    blocked: np.ndarray,
    start: Point,
    goal: Point,
    route: list[Point],
    pa: float,
    ph: float,
    pd: float,
    sd: int = 0,
) -> tuple[float, float]:
    """Optimum over policies that see our point, their progress *and their point*."""
    shape = tuple(blocked.shape)
    chain = other_chain(route, blocked, pa, ph, pd)

    def hit(p: Point, o: Point) -> bool:
        return max(abs(a - b) for a, b in zip(p, o, strict=True)) <= sd

    def actions(s: Hashable) -> list[Dist]:
        p, k, _o = s  # type: ignore[misc]
        out = []
        for d in (*MOVE_DELTAS, (0, 0, 0)):
            q = add(p, d)
            if not inside(q, shape) or blocked[q]:  # type: ignore[index]
                continue
            dist: Dist = []
            for prob, kk, o in chain[k]:
                if hit(q, o):
                    dist.append((prob, CRASH))
                elif q == goal:
                    dist.append((prob, GOAL))
                else:
                    dist.append((prob, (q, kk, o)))
            out.append(dist)
        return out

    init = (start, 0, route[0])
    if hit(start, route[0]):
        return 0.0, 0.0
    # Every reachable state: breadth-first from the initial one.
    states, todo, seen = [], [init], {init}
    while todo:
        s = todo.pop()
        states.append(s)
        for a in actions(s):
            for _, t in a:
                if t not in (GOAL, CRASH) and t not in seen:
                    seen.add(t)
                    todo.append(t)
    return lexicographic(states, actions, init)


def wind_transitions(
    blocked: np.ndarray,
    goal: Point,
    success: float,
    drift: str = "perpendicular",
    direction: Point | None = None,
) -> Callable[[Point, Point], Dist]:
    """Where a commanded move from `p` to the neighbour `q` ends: [(probability, state)]."""
    shape = tuple(blocked.shape)

    def where(q: Point) -> Hashable:
        if not (inside(q, shape) and not blocked[q]):  # type: ignore[index]
            return CRASH
        return GOAL if q == goal else q

    def step(p: Point, q: Point) -> Dist:
        d = tuple(b - a for a, b in zip(p, q, strict=True))
        axis = next(k for k in range(3) if d[k])
        if drift == "downwind":
            drifts = [direction]
        else:
            drifts = [
                e
                for e in MOVE_DELTAS
                if not e[axis] and shape[next(k for k in range(3) if e[k])] > 1
            ]
        if success >= 1 or not drifts:
            return [(1.0, where(q))]
        return [(success, where(q))] + [
            ((1 - success) / len(drifts), where(add(p, e)))  # type: ignore[arg-type]
            for e in drifts
        ]

    return step


def policy_value(
    policy: dict[Point, Point], start: Point, step: Callable[[Point, Point], Dist]
) -> tuple[float, float]:
    """(P(goal), expected moves until it stops) of following `policy` on the test's model.

    A point the policy has no move for stops the run there (Storm's policy leaves out
    the states from which the goal cannot be reached).
    """
    if start == GOAL:
        return 1.0, 0.0
    states = list(policy)
    dist = {s: step(s, policy[s]) for s in states}
    p = {s: 0.0 for s in states}
    e = {s: 0.0 for s in states}

    def pv(t: Hashable) -> float:
        return 1.0 if t == GOAL else p.get(t, 0.0)  # type: ignore[arg-type]

    for _ in range(1_000_000):
        delta = 0.0
        for s in states:
            new_p = sum(q * pv(t) for q, t in dist[s])
            new_e = 1 + sum(q * e.get(t, 0.0) for q, t in dist[s])  # type: ignore[arg-type]
            delta = max(delta, abs(new_p - p[s]), abs(new_e - e[s]))
            p[s], e[s] = new_p, new_e
        if delta < 1e-13:
            break
    return p.get(start, 0.0), e.get(start, 0.0)


def bfs_length(
    blocked: np.ndarray,
    start: Point,
    goal: Point,
    through: Callable[[Point], bool] | None = None,
) -> int | None:
    """Fewest unit moves from `start` to `goal` through free points (and `through`)."""
    shape = tuple(blocked.shape)
    dist = {start: 0}
    todo = [start]
    for p in todo:
        if p == goal:
            return dist[p]
        for d in MOVE_DELTAS:
            q = add(p, d)
            if not inside(q, shape) or blocked[q] or q in dist:  # type: ignore[index]
                continue
            if q == goal or through is None or through(q):
                dist[q] = dist[p] + 1
                todo.append(q)
    return None


def has_safe_move(
    step: Callable[[Point, Point], Dist], blocked: np.ndarray
) -> Callable[[Point], bool]:
    """True at a point with a move that cannot crash (a corridor point has none)."""
    shape = tuple(blocked.shape)

    def safe(p: Point) -> bool:
        for d in MOVE_DELTAS:
            q = add(p, d)
            free = inside(q, shape) and not blocked[q]  # type: ignore[index]
            if free and all(t != CRASH for _, t in step(p, q)):
                return True
        return False

    return safe
