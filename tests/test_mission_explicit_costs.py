"""Battery and cost areas on the explicit route, against a Dijkstra oracle.

The oracle is written here from the features' definitions: a move into a free neighbour q
costs 1 + the wait steps of q (the largest of the cost areas whose box holds q's
coordinates), 1 into the goal; the fewest time steps is the cheapest path, and a
battery of `level` units allows at most `level` steps. Heap-based Dijkstra over
points, nothing shared with verifly's numpy code.
"""

from __future__ import annotations

import heapq
import math
from pathlib import Path

import numpy as np
import pytest

from fly_helpers import fly_to_goal, small_scenario
from oracles import ALPHA, STEPS
from test_mission_oracle import Mission, schedule_problems, to_verifly
from verifly import planning
from verifly.engines.storm.engine import StormEngine
from verifly.model.explicit.costs import entry_costs, weighted_distances, weighted_potential_ok
from verifly.wavefront import UNREACHED, FreeSpace

Point = tuple[int, int, int]


def dijkstra(m: Mission) -> int | None:
    """Fewest time steps start -> goal (moves plus owed waits), ignoring the battery."""
    blocked = m.blocked
    if blocked[m.start] or blocked[m.goal]:
        return None
    best = {m.start: 0}
    heap = [(0, m.start)]
    while heap:
        d, p = heapq.heappop(heap)
        if p == m.goal:
            return d
        if d > best[p]:
            continue
        for step in STEPS:
            q = (p[0] + step[0], p[1] + step[1], p[2] + step[2])
            if not all(0 <= c < n for c, n in zip(q, m.shape, strict=True)) or blocked[q]:
                continue
            nd = d + 1 + (0 if q == m.goal else m.cost(q))
            if nd < best.get(q, math.inf):
                best[q] = nd
                heapq.heappush(heap, (nd, q))
    return None


def random_mission(rng: np.random.Generator) -> Mission:
    shape = tuple(int(v) for v in rng.integers((4, 3, 1), (10, 8, 4), endpoint=True))
    boxes = []
    for _ in range(int(rng.integers(0, 5))):
        lo = [float(rng.integers(0, n)) * ALPHA - 25.0 for n in shape]
        size = [float(rng.integers(1, 4)) * ALPHA for _ in shape]
        boxes.append((tuple(lo), tuple(a + s - 50.0 for a, s in zip(lo, size, strict=True))))
    areas = []
    for _ in range(int(rng.integers(1, 4))):
        lo = [float(rng.integers(0, n)) * ALPHA - 40.0 for n in shape]
        size = [float(rng.integers(1, 5)) * ALPHA for _ in shape]
        hi = tuple(a + s - 20.0 for a, s in zip(lo, size, strict=True))
        areas.append((tuple(lo), hi, int(rng.integers(1, 6))))
    start = tuple(int(rng.integers(0, n)) for n in shape)
    goal = tuple(int(rng.integers(0, n)) for n in shape)
    return Mission(shape, start, goal, boxes=boxes, areas=areas)  # type: ignore[arg-type]


CASES = 30


@pytest.mark.parametrize("case", range(CASES))
def test_random_worlds_match_dijkstra(case: int, tmp_path: Path) -> None:
    rng = np.random.default_rng(1300 + case)
    m = random_mission(rng)
    expected = dijkstra(m)
    # A battery that is enough, exactly enough, or one short (when there is a path).
    levels: list[int | None] = [None]
    if expected is not None and expected > 1:  # a battery holds at least one unit
        levels += [expected, expected - 1, expected + int(rng.integers(1, 9))]
    for level in levels:
        m.level = level
        world, features = to_verifly(m)
        plan = planning.plan(world, features, engine=StormEngine(), workdir=tmp_path,
                            encoding="auto")  # fmt: skip
        assert Path(plan.model_file).exists()  # the PRISM text is still the exported model
        fits = expected is not None and (level is None or expected <= level)
        if not fits:
            assert not plan.reachable, (m, level, plan.time_steps)
            assert plan.battery_limited == (expected is not None), plan.message
            if expected is not None:
                assert f"takes {expected} steps" in plan.message
            continue
        assert plan.reachable and plan.encoding == "explicit", plan.message
        assert plan.time_steps == expected, (m, level)
        assert schedule_problems(m, plan.path, plan.waits, plan.times) == []
        if level is not None:
            assert plan.battery_left == level - expected
            assert "battery" in plan.precision and "<=" in plan.precision


@pytest.mark.parametrize("case", range(6))
def test_explicit_and_prism_text_agree_in_storm(case: int, tmp_path: Path) -> None:
    """The numpy model and the mission's PRISM text (battery and wait counter) in Storm."""
    rng = np.random.default_rng(2600 + case)
    m = random_mission(rng)
    expected = dijkstra(m)
    m.level = None if expected is None else max(1, expected - int(rng.integers(0, 2)))
    world, features = to_verifly(m)
    explicit = planning.plan(world, features, engine=StormEngine(), workdir=tmp_path / "e",
                            encoding="auto")  # fmt: skip
    text = planning.plan(world, features, engine=StormEngine(), workdir=tmp_path / "t",
                        encoding="lean")  # fmt: skip
    assert explicit.encoding == "explicit" and text.encoding == "lean"
    assert (explicit.reachable, explicit.time_steps, explicit.battery_left) == (
        text.reachable, text.time_steps, text.battery_left)  # fmt: skip
    assert explicit.battery_limited == text.battery_limited


def test_weighted_distances_match_dijkstra_everywhere() -> None:
    rng = np.random.default_rng(7)
    m = random_mission(rng)
    m.start = next(p for p in np.ndindex(m.shape) if not m.blocked[p])  # type: ignore[assignment]
    world, features = to_verifly(m)
    space = FreeSpace.from_blocked(world.blocked)
    from verifly.model.missions import cost_areas_of

    cost = entry_costs(space, cost_areas_of(world, features.cost_areas), space.flat(m.goal))
    ds = weighted_distances(space, space.flat(m.start), cost)
    for p in np.ndindex(m.shape):
        target = Mission(m.shape, m.start, p, boxes=m.boxes, areas=m.areas)  # type: ignore[arg-type]
        want = dijkstra(target) if not m.blocked[p] else None
        got = int(ds[space.flat(p)])  # type: ignore[arg-type]
        # Into p the oracle charges 1 (p is its goal); the search charges p's own cost.
        if want is not None and p != m.start:
            want += target.cost(p)  # type: ignore[arg-type]
        assert (None if got == UNREACHED else got) == want, p


def test_potential_check_rejects_a_wrong_lower_bound() -> None:
    m = Mission((6, 4, 1), (0, 1, 0), (5, 1, 0), areas=[((150, -50, -50), (250, 350, 50), 2)])
    world, features = to_verifly(m)
    from verifly.model.missions import cost_areas_of

    space = FreeSpace.from_blocked(world.blocked)
    s, g = space.flat(m.start), space.flat(m.goal)
    cost = entry_costs(space, cost_areas_of(world, features.cost_areas), g)
    dg = weighted_distances(space, g, cost, backward=True)
    d = int(dg[s])
    assert d == dijkstra(m) == 7
    assert weighted_potential_ok(space, cost, dg, s, g, d)
    assert not weighted_potential_ok(space, cost, dg, s, g, d + 1)  # claims more than holds
    bad = dg.copy()
    bad[space.flat((3, 1, 0))] += 3  # one point's distance too large: some move breaks it
    assert not weighted_potential_ok(space, cost, bad, s, g, d)


SMALL_BATTERY_COSTS = small_scenario(
    "battery_costs_small",
    size=(1400, 900, 400),
    start=(100, 700, 100),
    goal=(1200, 200, 100),
    objects=[("TemplateCube_Rounded_tower", (400, 300, -100), (600, 600, 300))],
    extra="""
[battery]
capacity = 40

[[cost_areas]]
name = "across"
min = [850, -100, -100]
max = [950, 1000, 500]
wait_steps = 2
""",
)


def test_verifly_fly_small_battery_costs_world(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The demo layout in small (a tower, a cost area across the way, a battery), flown."""
    # The PRISM text is written for the user, though the explicit route plans.
    plan, _ = fly_to_goal(tmp_path, capsys, SMALL_BATTERY_COSTS, "mission_model.pm")
    m = Mission((14, 9, 4), (1, 7, 1), (12, 2, 1),
                boxes=[((400, 300, -100), (600, 600, 300))],
                areas=[((850, -100, -100), (950, 1000, 500), 2)], level=40)  # fmt: skip
    assert plan["states"] < 14 * 9 * 4  # the explicit route: no battery product
    assert plan["time_steps"] == dijkstra(m) == len(plan["path"]) - 1 + sum(plan["waits"])
    assert plan["battery_left"] == 40 - plan["time_steps"]
