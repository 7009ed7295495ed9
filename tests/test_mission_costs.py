"""Cost areas: waits owed per entered point, traded against detours."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from oracles import world_cases
from test_mission_oracle import Mission, optimum, schedule_problems, to_verifly
from verifly import planning
from verifly.engines.storm.engine import StormEngine
from verifly.model.costs import area_points
from verifly.model.missions import build_mission_model
from verifly.world import Box, Grid

ENGINE = StormEngine()
# A band across the direct route of a 5 x 5 grid: grid x = 2, y = 1..3. Straight through
# from (0, 2, 0) to (4, 2, 0) costs 4 moves + w waits; around it (y = 0 or 4) 8 moves.
BAND = ((150.0, 50.0, -50.0), (250.0, 350.0, 50.0))


def band(wait: int, level: int | None = None) -> Mission:
    return Mission((5, 5, 1), (0, 2, 0), (4, 2, 0), areas=[(*BAND, wait)], level=level)


@pytest.mark.parametrize("wait", [1, 2, 3])
def test_small_waits_go_through_and_wait(tmp_path: Path, wait: int) -> None:
    m = band(wait)
    world, features = to_verifly(m)
    plan = planning.plan(world, features, engine=ENGINE, workdir=tmp_path, encoding="lean")
    assert plan.reachable and plan.time_steps == optimum(m) == 4 + wait
    assert plan.path == tuple((x, 2, 0) for x in range(5))
    assert plan.waits == (0, 0, wait, 0, 0)
    assert plan.times == (0, 1, 2, 3 + wait, 4 + wait)
    # expected_moves counts every command, waits too: the time steps of a schedule.
    assert plan.length == 4 and plan.expected_moves == 4.0 + wait
    assert schedule_problems(m, plan.path, plan.waits, plan.times) == []


@pytest.mark.parametrize("wait", [5, 9])
def test_large_waits_detour(tmp_path: Path, wait: int) -> None:
    m = band(wait)
    world, features = to_verifly(m)
    plan = planning.plan(world, features, engine=ENGINE, workdir=tmp_path, encoding="lean")
    assert plan.reachable and plan.time_steps == optimum(m) == 8
    assert sum(plan.waits) == 0 and plan.length == 8
    assert all(not (p[0] == 2 and 1 <= p[1] <= 3) for p in plan.path)
    assert schedule_problems(m, plan.path, plan.waits, plan.times) == []


def test_waits_spend_battery(tmp_path: Path) -> None:
    # Through with 3 waits takes 7 steps; a battery of 7 allows it, of 6 does not (the
    # detour takes 8).
    world, features = to_verifly(band(3, level=7))
    plan = planning.plan(world, features, engine=ENGINE, workdir=tmp_path, encoding="lean")
    assert plan.reachable and plan.battery_left == 0 and sum(plan.waits) == 3
    world, features = to_verifly(band(3, level=6))
    plan = planning.plan(world, features, engine=ENGINE, workdir=tmp_path / "low", encoding="lean")
    assert not plan.reachable and plan.battery_limited and "7 steps" in plan.message


@pytest.mark.parametrize("order", [1, -1])
def test_overlapping_areas_cost_the_largest_wait(tmp_path: Path, order: int) -> None:
    # A corridor forces the way through both: A (x = 1..3) costs 1, B (x = 2, inside A)
    # costs 6; (2, 0, 0) owes 6, not 1 (first listed) nor 7 (the sum), whatever the order.
    areas = [
        ((50.0, -50.0, -50.0), (350.0, 50.0, 50.0), 1),
        ((150.0, -50.0, -50.0), (250.0, 50.0, 50.0), 6),
    ][::order]
    m = Mission((5, 1, 1), (0, 0, 0), (4, 0, 0), areas=areas)
    assert m.cost((2, 0, 0)) == 6 and m.cost((1, 0, 0)) == 1 and optimum(m) == 12
    world, features = to_verifly(m)
    plan = planning.plan(world, features, engine=ENGINE, workdir=tmp_path, encoding="lean")
    assert plan.time_steps == 12 and plan.waits == (0, 1, 6, 1, 0)
    assert schedule_problems(m, plan.path, plan.waits, plan.times) == []
    text = build_mission_model(world, features).text
    assert "w : [0..6] init 0;" in text and "[noop] w>0" in text


def test_area_points_are_the_points_inside_the_box() -> None:
    grid = Grid(100.0, (0.0, 0.0, 0.0), (6, 6, 2))
    box = area_points(grid, Box((150.0, 100.0, -50.0), (350.0, 399.0, 50.0)))
    assert box is not None and (box.lo, box.hi) == ((2, 1, 0), (3, 3, 0))
    assert area_points(grid, Box((110.0, 0.0, 0.0), (190.0, 100.0, 100.0))) is None
    assert area_points(grid, Box((-500.0, -500.0, -500.0), (-100.0, 100.0, 100.0))) is None


def test_bundled_battery_costs(tmp_path: Path) -> None:
    from verifly import planning
    from verifly.scenario import load_scenario
    from verifly.scenarios import resolve
    from verifly.world import World

    scenario = load_scenario(resolve("battery_costs"))
    world = World.from_scenario(scenario)
    features = planning.Mission.from_scenario(scenario)
    m = Mission(
        world.shape,
        world.start_index,
        world.goal_index,
        boxes=[(o.min, o.max) for o in scenario.objects],
        areas=[(a.min, a.max, a.wait_steps) for a in scenario.cost_areas],
        level=scenario.battery.capacity if scenario.battery else None,
    )
    plan = planning.plan(world, features, engine=ENGINE, workdir=tmp_path, encoding="lean")
    assert plan.reachable and plan.time_steps == optimum(m) == 18
    assert sum(plan.waits) == 1 and plan.battery_left == 24 - 18
    assert schedule_problems(m, plan.path, plan.waits, plan.times) == []


@settings(max_examples=25)
@given(
    case=world_cases(max_shape=(6, 6, 2), max_boxes=2),
    areas=st.lists(
        st.tuples(
            st.tuples(*(st.integers(-1, 12).map(lambda v: v * 50.0) for _ in range(3))),
            st.tuples(*(st.integers(0, 6).map(lambda v: v * 50.0) for _ in range(3))),
            st.integers(1, 6),
        ),
        max_size=3,
    ),
    battery=st.one_of(st.none(), st.integers(1, 20)),
)
def test_costs_against_the_oracle(tmp_path_factory, case: dict, areas: list, battery) -> None:
    specs = [
        (lo, tuple(a + s + 1.0 for a, s in zip(lo, size, strict=True)), w) for lo, size, w in areas
    ]
    m = Mission(
        case["shape"], case["start"], case["goal"], boxes=case["boxes"], areas=specs, level=battery
    )
    expected = optimum(m)
    world, features = to_verifly(m)
    plan = planning.plan(
        world, features, engine=ENGINE, workdir=tmp_path_factory.mktemp("c"), encoding="lean"
    )
    if expected is None:
        assert not plan.reachable
        return
    assert plan.reachable and plan.time_steps == expected
    assert schedule_problems(m, plan.path, plan.waits, plan.times) == []
    if battery is not None:
        assert plan.battery_left == battery - expected
