"""Trusted plans: every plan is re-checked, independently of the engine, before it flies.

Why. Value iteration can stop early, and Storm has had bugs that produced wrong
schedulers; a plan read from an engine's run can also be partial (no scheduler, a run
that stops short). So the controller flies nothing that has not passed a second check
that shares no code with the engine or the model builder (only the table of the six
unit moves, `verifly.moves`):

* `verify_path(world, path, start, goal)`: a deterministic plan is a list of grid
  points; it must start at `start`, end at `goal`, stay in the grid, take unit moves
  only and touch only free points of the *current* world. Pure numpy/Python, microseconds
  for a demo path.
* `verify_policy(...)`: a stochastic plan (wind) is applied to a chain built here from
  the movement rules (not from the PRISM model), and its probability of reaching the goal
  is bounded from both sides by interval iteration (reach from below, crash from below,
  so `[reach, 1 - crash]` contains the true value); the engine's claimed probability must
  lie in that interval, widened by `tolerance`. Every move it commands must also be a
  unit move to a free point.

Both return a list of problems (empty: trusted), each a sentence naming the point, so a
refusal in the event log says why. `cross_check` (for `verifly check --cross-check`) is
in `verifly.crosscheck`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from verifly.moves import MOVE_DELTAS, step
from verifly.triples import index3
from verifly.world import Index3, World

MAX_LISTED = 10  # problems listed before "and N more"


def _cap(problems: list[str]) -> list[str]:
    if len(problems) > MAX_LISTED:
        return problems[:MAX_LISTED] + [f"and {len(problems) - MAX_LISTED} more"]
    return problems


def _inside(p: Sequence[int], shape: Sequence[int]) -> bool:
    return len(p) == 3 and all(0 <= int(c) < n for c, n in zip(p, shape, strict=True))


def verify_path(
    world: World, path: Sequence[Sequence[int]], start: Index3 | None, goal: Index3 | None
) -> list[str]:
    """Why `path` must not be flown in `world` (empty list: it may).

    `start`/`goal` None skip that end's check (a remaining path is checked from wherever
    the drone is committed to).
    """
    problems: list[str] = []
    if not path:
        return ["the plan has no points (a result without a scheduler?)"]
    shape = world.shape
    blocked = world.blocked
    pts: list[Index3] = []
    for i, p in enumerate(path):
        try:
            values = tuple(int(c) for c in p)
        except (TypeError, ValueError):
            problems.append(f"point {i} is not a grid point: {p!r}")
            continue
        if len(values) != 3 or not _inside(values, shape):
            problems.append(f"point {i} {values} is outside the grid {tuple(shape)}")
            continue
        q = index3(values)
        if blocked[q]:
            problems.append(f"point {i} {q} is inside an obstacle")
        pts.append(q)
    if start is not None and pts and pts[0] != tuple(start):
        problems.append(f"the plan starts at {pts[0]}, not at {tuple(start)}")
    if goal is not None and pts and pts[-1] != tuple(goal):
        problems.append(f"the plan ends at {pts[-1]}, not at the goal {tuple(goal)}")
    for i in range(1, len(pts)):
        step = sum(abs(a - b) for a, b in zip(pts[i], pts[i - 1], strict=True))
        if step != 1:
            problems.append(f"move {i} from {pts[i - 1]} to {pts[i]} is not one unit move")
    return _cap(problems)


Dist = list[tuple[float, Index3 | None]]  # (probability, next point; None: crash)


def wind_transitions(
    world: World,
    success: float,
    drift: str = "perpendicular",
    direction: Index3 | None = None,
) -> Callable[[Index3, Index3], Dist]:
    """The wind model's rules, written from its description, not from its PRISM text.

    A command from p to a neighbour q succeeds with `success`; otherwise the drone
    drifts from p by one unit: downwind (`direction`), or evenly to each unit move
    perpendicular to the commanded one (along axes the grid has). Leaving the grid or
    entering an obstacle is a crash.
    """
    shape = world.shape
    blocked = world.blocked

    def where(q: Index3) -> Index3 | None:
        return q if _inside(q, shape) and not blocked[q] else None

    def rule(p: Index3, q: Index3) -> Dist:
        d = tuple(b - a for a, b in zip(p, q, strict=True))
        axis = next(k for k in range(3) if d[k])
        if drift == "downwind":
            drifts = [direction] if direction is not None else []
        else:
            drifts = [e for e in MOVE_DELTAS if not e[axis] and shape[_axis(e)] > 1]
        out: Dist = [(success, where(q))]
        if drifts and success < 1:
            share = (1.0 - success) / len(drifts)
            out += [(share, where(step(p, e))) for e in drifts]
        elif success < 1:
            out = [(1.0, where(q))]
        return out

    return rule


def _axis(e: Sequence[int]) -> int:
    return next(k for k in range(3) if e[k])


def policy_bounds(
    policy: Mapping[Index3, Index3],
    start: Index3,
    goal: Index3,
    rule: Callable[[Index3, Index3], Dist],
    *,
    max_iterations: int = 200_000,
    epsilon: float = 1e-10,
) -> tuple[float, float, list[str]]:
    """(lower, upper) bound on the policy's probability of reaching `goal`, and problems.

    The induced chain is built by following the policy from `start`; a state the policy
    has no move for (other than the goal) ends the run without reaching the goal.
    """
    problems: list[str] = []
    chain = _induced_chain(policy, start, goal, rule, problems)
    if tuple(start) == tuple(goal):
        return 1.0, 1.0, problems
    reach, crash = _absorption(chain, max_iterations, epsilon)
    never = _never_reached(chain, policy, goal, max_iterations, epsilon)
    lower = float(reach[0])
    upper = float(min(1.0, 1.0 - crash[0] - never[0]))
    return lower, max(lower, upper), _cap(problems)


@dataclass(frozen=True)
class _InducedChain:
    """The policy's chain: transitions among non-absorbing states (state 0 the start)
    and each state's one-step probability of the goal and of a crash."""

    order: list[Index3]  # state i is point order[i]
    r: np.ndarray  # transition sources
    c: np.ndarray  # their targets
    w: np.ndarray  # their probabilities
    b_goal: np.ndarray
    b_crash: np.ndarray


def _induced_chain(
    policy: Mapping[Index3, Index3],
    start: Index3,
    goal: Index3,
    rule: Callable[[Index3, Index3], Dist],
    problems: list[str],
) -> _InducedChain:
    """Follow the policy from `start` with `rule`'s outcomes; bad moves go to `problems`."""
    index: dict[Index3, int] = {}
    order: list[Index3] = []

    def sid(p: Index3) -> int:
        if p not in index:
            index[p] = len(order)
            order.append(p)
        return index[p]

    rows: list[int] = []
    cols: list[int] = []
    probs: list[float] = []
    goal_b: dict[int, float] = {}
    crash_b: dict[int, float] = {}
    sid(index3(start))
    k = 0
    while k < len(order):
        p = order[k]
        k += 1
        if p == tuple(goal):
            continue
        move_to = policy.get(p)
        if move_to is None:
            continue  # stuck: neither goal nor crash
        q = index3(move_to)  # a caller's policy may hold lists or numpy ints
        if q == p:
            continue  # a hover forever never reaches the goal
        if sum(abs(a - b) for a, b in zip(p, q, strict=True)) != 1:
            problems.append(f"the policy commands {p} -> {q}, not a unit move")
            continue
        dist = rule(p, q)
        if abs(sum(pr for pr, _ in dist) - 1.0) > 1e-9:
            problems.append(f"the move rule at {p} -> {q} does not sum to 1")
        for pr, nxt in dist:
            i = index[p]
            if nxt is None:
                crash_b[i] = crash_b.get(i, 0.0) + pr
            elif nxt == tuple(goal):
                goal_b[i] = goal_b.get(i, 0.0) + pr
            else:
                rows.append(i)
                cols.append(sid(nxt))
                probs.append(pr)
    n = len(order)
    b_goal, b_crash = np.zeros(n), np.zeros(n)
    for i, v in goal_b.items():
        b_goal[i] = v
    for i, v in crash_b.items():
        b_crash[i] = v
    return _InducedChain(
        order,
        np.array(rows, dtype=np.int64),
        np.array(cols, dtype=np.int64),
        np.array(probs),
        b_goal,
        b_crash,
    )


def _absorption(
    chain: _InducedChain, max_iterations: int, epsilon: float
) -> tuple[np.ndarray, np.ndarray]:
    """Each state's probability of the goal and of a crash (value iteration from below)."""
    r, c, w = chain.r, chain.c, chain.w
    n = len(chain.order)
    reach, crash = np.zeros(n), np.zeros(n)
    for _ in range(max_iterations):
        new_reach = chain.b_goal.copy()
        new_crash = chain.b_crash.copy()
        if len(r):
            np.add.at(new_reach, r, w * reach[c])
            np.add.at(new_crash, r, w * crash[c])
        done = max(
            float(np.max(np.abs(new_reach - reach), initial=0.0)),
            float(np.max(np.abs(new_crash - crash), initial=0.0)),
        )
        reach, crash = new_reach, new_crash
        if done < epsilon:
            break
    return reach, crash


def _never_reached(
    chain: _InducedChain,
    policy: Mapping[Index3, Index3],
    goal: Index3,
    max_iterations: int,
    epsilon: float,
) -> np.ndarray:
    """Each state's probability of getting stuck (no move, or a hover).

    Stuck states never reach the goal: they count as "not reaching" for the upper bound
    through a third absorbing outcome, computed the same way.
    """
    r, c, w = chain.r, chain.c, chain.w
    stuck = np.zeros(len(chain.order))
    for i, p in enumerate(chain.order):
        if p != tuple(goal) and (policy.get(p) is None or tuple(policy[p]) == p):
            stuck[i] = 1.0
    never = stuck.copy()
    if stuck.any() and len(r):
        for _ in range(max_iterations):
            new = stuck.copy()
            np.add.at(new, r, w * never[c])
            new = np.minimum(new, 1.0)
            if float(np.max(np.abs(new - never))) < epsilon:
                never = new
                break
            never = new
    return never


def verify_policy(
    world: World,
    policy: Mapping[Index3, Index3],
    start: Index3,
    goal: Index3,
    claimed: float,
    rule: Callable[[Index3, Index3], Dist],
    *,
    tolerance: float = 1e-4,
) -> list[str]:
    """Why a grid-point policy must not be flown (empty: its claimed value holds)."""
    problems: list[str] = []
    shape, blocked = world.shape, world.blocked
    for p, q in policy.items():
        for what, point in (("state", p), ("target", q)):
            if not _inside(point, shape):
                problems.append(f"policy {what} {tuple(point)} is outside the grid")
            elif blocked[tuple(point)]:
                problems.append(f"policy {what} {tuple(point)} is inside an obstacle")
    lower, upper, more = policy_bounds(policy, start, goal, rule)
    problems += more
    if not lower - tolerance <= claimed <= upper + tolerance:
        problems.append(
            f"the engine claims probability {claimed:.6g}, but the policy's own chain gives "
            f"[{lower:.6g}, {upper:.6g}]"
        )
    return _cap(problems)
