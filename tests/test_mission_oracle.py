"""An independent oracle for the mission models, and its own hand-checked tests.

Written from the features' definitions, not from verifly's model: a breadth-first search over
(point, wait steps owed, time step), one layer per time step, so the first layer that
holds the goal is the fewest time steps (moves plus waits). Rules:

* a move enters a free 6-neighbour inside the grid; entering a point that lies (by its
  coordinates in cm) inside cost areas owes the largest of their `wait_steps`;
* while waits are owed the only step is a wait in place, counting them down;
* with other drones the drone may also wait voluntarily (when nothing is owed);
* no step may end within a drone's safety distance (Chebyshev, grid points) of the
  drone's point at the next step, nor swap places with it; drones hover at their
  route's end;
* every step spends one battery unit; at most `level` steps.

`schedule_problems` states what a flyable schedule is, for a plan's path, waits, times.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from oracles import ALPHA, STEPS, blocked_mask
from verifly import planning
from verifly.scenario import BatterySettings, CostAreaSpec, OtherDroneSpec
from verifly.world import Box, Grid, World

Point = tuple[int, int, int]


@dataclass
class Mission:
    """Plain data for one mission world (lengths in cm, alpha 100, origin 0)."""

    shape: Point
    start: Point
    goal: Point
    boxes: list[tuple[tuple[float, ...], tuple[float, ...]]] = field(default_factory=list)
    areas: list[tuple[tuple[float, ...], tuple[float, ...], int]] = field(default_factory=list)
    drones: list[tuple[list[Point], int]] = field(default_factory=list)  # (route, safety)
    level: int | None = None
    start_step: int = 0

    @property
    def blocked(self) -> np.ndarray:
        return blocked_mask(self.shape, (0.0, 0.0, 0.0), ALPHA, self.boxes)

    def cost(self, p: Point) -> int:
        """Wait steps owed on entering p: largest wait of the areas whose box holds it."""
        owed = 0
        for lo, hi, wait in self.areas:
            if all(a <= c * ALPHA <= b for a, c, b in zip(lo, p, hi, strict=True)):
                owed = max(owed, wait)
        return owed

    def other_at(self, route: Sequence[Point], step: int) -> Point:
        return tuple(route[min(step, len(route) - 1)])  # type: ignore[return-value]

    def step_ok(self, p: Point, q: Point, step: int) -> bool:
        """The step from p (at `step`) to q (at `step + 1`) keeps clear of every drone."""
        for route, safety in self.drones:
            now, nxt = self.other_at(route, step), self.other_at(route, step + 1)
            if max(abs(a - b) for a, b in zip(q, nxt, strict=True)) <= safety:
                return False
            if q == now and p == nxt:
                return False
        return True


def optimum(m: Mission, *, allow_swap: bool = False) -> int | None:
    """Fewest time steps from start to goal under the rules above; None if none."""
    blocked = m.blocked
    if blocked[m.start] or blocked[m.goal]:
        return None
    for route, safety in m.drones:
        other = m.other_at(route, m.start_step)
        if max(abs(a - b) for a, b in zip(m.start, other, strict=True)) <= safety:
            return None
    horizon = max((len(r) for r, _ in m.drones), default=1) - 1

    def ok(p: Point, q: Point, step: int) -> bool:
        if allow_swap:  # only the distance rule: shows what the swap rule forbids
            return all(
                max(abs(a - b) for a, b in zip(q, m.other_at(r, step + 1), strict=True)) > s
                for r, s in m.drones
            )
        return m.step_ok(p, q, step)

    frontier = {(m.start, 0)}
    seen = {(m.start, 0, min(m.start_step, horizon))}
    k = 0
    while frontier:
        if any(p == m.goal for p, _ in frontier):
            return k
        if m.level is not None and k >= m.level:
            return None
        step = m.start_step + k
        nxt: set[tuple[Point, int]] = set()
        for p, owed in frontier:
            options: list[tuple[Point, int]] = []
            if owed > 0:
                options.append((p, owed - 1))
            else:
                if m.drones:
                    options.append((p, 0))
                for d in STEPS:
                    q = (p[0] + d[0], p[1] + d[1], p[2] + d[2])
                    if all(0 <= c < n for c, n in zip(q, m.shape, strict=True)) and not blocked[q]:
                        options.append((q, m.cost(q)))
            for q, w in options:
                if not ok(p, q, step):
                    continue
                key = (q, w, min(step + 1, horizon))
                if key in seen:
                    continue
                seen.add(key)
                nxt.add((q, w))
        frontier = nxt
        k += 1
    return None


def schedule_problems(
    m: Mission, path: Sequence[Point], waits: Sequence[int], times: Sequence[int]
) -> list[str]:
    """Everything wrong with a plan's schedule (empty: it flies under the rules)."""
    out: list[str] = []
    blocked = m.blocked
    if not path:
        return ["empty path"]
    if tuple(path[0]) != m.start or tuple(path[-1]) != m.goal:
        out.append(f"runs {path[0]} -> {path[-1]}, not {m.start} -> {m.goal}")
    if not (len(path) == len(waits) == len(times)):
        out.append("path, waits and times differ in length")
        return out
    if times[0] != m.start_step:
        out.append(f"starts at step {times[0]}, not {m.start_step}")
    for i in range(1, len(path)):
        p, q = tuple(path[i - 1]), tuple(path[i])
        if sorted(abs(a - b) for a, b in zip(p, q, strict=True)) != [0, 0, 1]:
            out.append(f"{p} -> {q} is not one unit move")
        if blocked[q]:
            out.append(f"point {i} {q} is blocked")
        if times[i] != times[i - 1] + waits[i - 1] + 1:
            out.append(f"time at point {i} is {times[i]}, not {times[i - 1] + waits[i - 1] + 1}")
        owed = m.cost(q)
        if i < len(path) - 1 and waits[i] < owed:
            out.append(f"waits {waits[i]} at {q}, which owes {owed}")
        if not m.drones and i < len(path) - 1 and waits[i] != owed:
            out.append(f"waits {waits[i]} at {q} with nothing to wait for (owes {owed})")
    if not m.drones and waits[0] != 0:
        out.append("waits at the start with nothing to wait for")
    timeline: list[Point] = []
    for p, w in zip(path, waits, strict=True):
        timeline += [tuple(p)] * (w + 1)  # type: ignore[list-item]
    for k in range(len(timeline) - 1):
        if not m.step_ok(timeline[k], timeline[k + 1], m.start_step + k):
            out.append(f"step {m.start_step + k}: {timeline[k]} -> {timeline[k + 1]} is unsafe")
    if m.level is not None and len(timeline) - 1 > m.level:
        out.append(f"takes {len(timeline) - 1} steps on a battery of {m.level}")
    return out


def to_verifly(m: Mission) -> tuple[World, planning.Mission]:
    """The same mission as verifly's World and planning.Mission (the thing under test)."""
    grid = Grid(ALPHA, (0.0, 0.0, 0.0), m.shape)
    world = World(grid, grid.point(m.start), grid.point(m.goal))
    for lo, hi in m.boxes:
        world.add_object(Box(lo, hi))
    features = planning.Mission(
        battery=BatterySettings(capacity=m.level) if m.level else None,
        cost_areas=tuple(CostAreaSpec(min=lo, max=hi, wait_steps=w) for lo, hi, w in m.areas),
        known_drones=tuple(
            OtherDroneSpec(name=f"other{i}", grid_path=list(r), safety_distance=s)
            for i, (r, s) in enumerate(m.drones)
        ),
    )
    return world, features


# -- the oracle's own tests, on worlds small enough to count by hand ---------------------


def test_oracle_plain_is_manhattan() -> None:
    assert optimum(Mission((5, 3, 1), (0, 0, 0), (4, 2, 0))) == 6


def test_oracle_battery_bound() -> None:
    assert optimum(Mission((5, 3, 1), (0, 0, 0), (4, 2, 0), level=6)) == 6
    assert optimum(Mission((5, 3, 1), (0, 0, 0), (4, 2, 0), level=5)) is None


def test_oracle_cost_area_wait_or_detour() -> None:
    # Band x = 2, y = 1..3 of a 5 x 5 grid: through costs 4 + w, around 8.
    area = ((150.0, 50.0, -50.0), (250.0, 350.0, 50.0))
    for w, expected in ((1, 5), (3, 7), (4, 8), (6, 8)):
        m = Mission((5, 5, 1), (0, 2, 0), (4, 2, 0), areas=[(*area, w)])
        assert optimum(m) == expected


def test_oracle_known_drone_head_on_needs_a_pocket() -> None:
    # 1-D corridor: the other drone comes head on; swapping is forbidden.
    m = Mission((4, 1, 1), (0, 0, 0), (3, 0, 0), drones=[([(1, 0, 0), (0, 0, 0)], 0)])
    assert optimum(m) is None
    assert optimum(m, allow_swap=True) == 3
