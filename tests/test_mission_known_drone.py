"""Another drone on a known path: same clock, keep away, no swaps."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st

from oracles import STEPS, world_cases
from test_mission_oracle import Mission, optimum, schedule_problems, to_verifly
from verifly import planning
from verifly.engines.storm.engine import StormEngine
from verifly.model.missions import build_mission_model
from verifly.scenario import load_scenario
from verifly.scenarios import resolve
from verifly.world import World

ENGINE = StormEngine()


def plan_of(m: Mission, tmp_path: Path, **kw):
    world, features = to_verifly(m)
    kw.setdefault("encoding", "lean")
    return planning.plan(world, features, ENGINE, workdir=tmp_path, step=m.start_step, **kw)


def test_head_on_in_a_corridor_is_unreachable_because_swaps_are_forbidden(tmp_path: Path) -> None:
    m = Mission((4, 1, 1), (0, 0, 0), (3, 0, 0), drones=[([(1, 0, 0), (0, 0, 0)], 0)])
    assert optimum(m) is None and optimum(m, allow_swap=True) == 3
    plan = plan_of(m, tmp_path)
    assert not plan.reachable and not plan.battery_limited


def test_head_on_with_a_pocket_hides_and_waits(tmp_path: Path) -> None:
    # A corridor y = 0, z = 0 from x = 0 to 4 with one pocket at (2, 1, 0); everything
    # else is blocked but (0, 0, 1), where the other drone leaves the corridor after
    # flying it head on from the goal's end. The only way past it is the pocket.
    route = [(4, 0, 0)] * 3 + [(3, 0, 0), (2, 0, 0), (1, 0, 0), (0, 0, 0), (0, 0, 1)]
    m = Mission(
        (5, 2, 2),
        (0, 0, 0),
        (4, 0, 0),
        boxes=[
            ((-50.0, 100.0, -50.0), (100.0, 150.0, 50.0)),
            ((300.0, 100.0, -50.0), (450.0, 150.0, 50.0)),
            ((100.0, -50.0, 100.0), (450.0, 150.0, 150.0)),
        ],
        drones=[(route, 0)],
    )
    free = sorted(map(tuple, zip(*(~m.blocked).nonzero(), strict=True)))
    assert free == [(0, 0, 0), (0, 0, 1), (1, 0, 0), (2, 0, 0), (2, 1, 0), (3, 0, 0), (4, 0, 0)]
    expected = optimum(m)
    assert expected == 7
    plan = plan_of(m, tmp_path)
    assert plan.reachable and plan.time_steps == expected
    assert (2, 1, 0) in plan.path
    assert schedule_problems(m, plan.path, plan.waits, plan.times) == []


def test_crossing_drone_waits_or_detours_as_the_oracle_says(tmp_path: Path) -> None:
    # Crossing the straight route at (3, 2, 0) at step 3.
    route = [(3, 0, 0), (3, 0, 0), (3, 1, 0), (3, 2, 0), (3, 3, 0), (3, 4, 0)]
    for safety in (0, 1):
        m = Mission((7, 5, 1), (0, 2, 0), (6, 2, 0), drones=[(route, safety)])
        expected = optimum(m)
        plan = plan_of(m, tmp_path / f"s{safety}")
        assert plan.reachable and plan.time_steps == expected
        assert schedule_problems(m, plan.path, plan.waits, plan.times) == []
        assert plan.times[-1] == expected
        timeline = plan.timeline()
        assert len(timeline) == expected + 1
    # With no other drone it would be 6 straight moves; the drone costs extra steps.
    assert optimum(Mission((7, 5, 1), (0, 2, 0), (6, 2, 0))) == 6
    assert optimum(Mission((7, 5, 1), (0, 2, 0), (6, 2, 0), drones=[(route, 1)])) > 6


def test_a_replan_keeps_the_clock(tmp_path: Path) -> None:
    route = [(3, 0, 0), (3, 0, 0), (3, 1, 0), (3, 2, 0), (3, 3, 0), (3, 4, 0)]
    for step in (0, 2, 3, 9):
        m = Mission((7, 5, 1), (1, 2, 0), (6, 2, 0), drones=[(route, 1)], start_step=step)
        expected = optimum(m)
        plan = plan_of(m, tmp_path / f"t{step}")
        assert plan.time_steps == expected and plan.times[0] == step
        assert plan.times[-1] == step + expected
        assert schedule_problems(m, plan.path, plan.waits, plan.times) == []


def test_start_too_close_is_a_clear_failure(tmp_path: Path) -> None:
    m = Mission((4, 4, 1), (0, 0, 0), (3, 3, 0), drones=[([(1, 1, 0)], 1)])
    plan = plan_of(m, tmp_path)
    assert not plan.reachable and "safety distance" in plan.message


def test_the_model_waits_and_shares_one_clock() -> None:
    m = Mission(
        (4, 4, 1),
        (0, 0, 0),
        (3, 3, 0),
        drones=[([(3, 0, 0), (3, 1, 0)], 0), ([(0, 3, 0), (1, 3, 0), (2, 3, 0)], 1)],
        level=10,
    )
    world, features = to_verifly(m)
    text = build_mission_model(world, features).text
    assert "t : [0..2] init 0;" in text
    assert "[wait] b>0 -> (b'=b-1);" in text
    assert "formula o2_nx = (t<=0 ? 1 : 2);" in text


def test_bundled_known_drone(tmp_path: Path) -> None:
    scenario = load_scenario(resolve("known_drone"))
    world = World.from_scenario(scenario)
    features = planning.Mission.from_scenario(scenario)
    drones = [(list(map(tuple, d.grid_path)), d.safety_distance) for d in scenario.other_drones]
    m = Mission(world.shape, world.start_index, world.goal_index, drones=drones)
    plan = planning.plan(world, features, engine=ENGINE, workdir=tmp_path, encoding="lean")
    assert plan.reachable and plan.time_steps == optimum(m)
    assert schedule_problems(m, plan.path, plan.waits, plan.times) == []


def _shortest(blocked, a, b) -> list | None:
    """A shortest route from a to b through free points (plain BFS, for test routes)."""
    parent = {a: None}
    queue = [a]
    for p in queue:
        if p == b:
            out = [p]
            while parent[out[-1]] is not None:
                out.append(parent[out[-1]])
            return out[::-1]
        for d in STEPS:
            q = tuple(x + y for x, y in zip(p, d, strict=True))
            inside = all(0 <= c < n for c, n in zip(q, blocked.shape, strict=True))
            if inside and not blocked[q] and q not in parent:
                parent[q] = p
                queue.append(q)
    return None


def _far(p, *points) -> bool:
    return all(max(abs(a - b) for a, b in zip(p, q, strict=True)) > 1 for q in points)


@st.composite
def missions(draw):  # type: ignore[no-untyped-def]
    """Random worlds with one or two drones, each flying (with random hovers) from a
    free point away from the start and the goal, through a point of the main drone's
    shortest route, to another such point: in the way while they fly, never for good."""
    case = draw(world_cases(max_shape=(7, 7, 2), max_boxes=2))
    m = Mission(case["shape"], case["start"], case["goal"], boxes=case["boxes"])
    blocked = m.blocked
    main = _shortest(blocked, m.start, m.goal) or [m.start]
    # Free points away from start and goal that connect to the main drone's route.
    ends = [
        p
        for p in (tuple(int(c) for c in idx) for idx in zip(*(~blocked).nonzero(), strict=True))
        if _far(p, m.start, m.goal) and _shortest(blocked, p, m.start) is not None
    ]
    assume(ends)
    drones = []
    for _ in range(draw(st.integers(1, 2))):
        p, q = draw(st.sampled_from(ends)), draw(st.sampled_from(ends))
        mid = main[draw(st.integers(0, len(main) - 1))]
        way = _shortest(blocked, p, mid) + _shortest(blocked, mid, q)[1:]  # type: ignore[operator]
        route = []
        for r in way:
            route += [r] * draw(st.integers(1, 2))
        drones.append((route, draw(st.integers(0, 1))))
    m.drones = drones
    m.level = draw(st.one_of(st.none(), st.integers(8, 30)))
    m.start_step = draw(st.integers(0, 2))
    return m


@settings(
    max_examples=int(os.environ.get("VERIFLY_HYPOTHESIS_EXAMPLES", "40")),
    suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow],
)
@given(m=missions())
def test_known_drones_against_the_oracle(tmp_path_factory, m: Mission) -> None:
    expected = optimum(m)
    free = optimum(Mission(m.shape, m.start, m.goal, boxes=m.boxes))
    event("unreachable" if expected is None else "delayed" if expected != free else "as if alone")
    plan = plan_of(m, tmp_path_factory.mktemp("k"))
    if expected is None:
        assert not plan.reachable
        return
    assert plan.reachable and plan.time_steps == expected
    assert schedule_problems(m, plan.path, plan.waits, plan.times) == []
    if m.level is not None:
        assert plan.battery_left == m.level - expected


@pytest.mark.parametrize("name", ["known_drone", "battery_costs"])
def test_bundled_scenarios_through_the_cli(tmp_path: Path, capsys, name: str) -> None:
    import json

    from verifly.cli.main import main

    assert main(["plan", name, "--json", "--out", str(tmp_path)]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["probability"] == 1.0 and len(data["times"]) == len(data["path"])
    # expected_moves counts waits too: for a schedule it is its time steps.
    assert data["expected_moves"] == data["time_steps"] == data["length"] + sum(data["waits"])


def test_stochastic_features_choose_the_policy_route(tmp_path: Path) -> None:
    from verifly.errors import InputError
    from verifly.planning.result import MAX_PROBABILITY
    from verifly.scenario import scenario_from_dict

    data = {
        "discretization_factor": 100, "x_0": 0, "y_0": 0, "z_0": 0,
        "x_max": 400, "y_max": 400, "z_max": 100, "start_x": 0, "start_y": 0,
        "start_z": 0, "goal_x": 300, "goal_y": 300, "goal_z": 0,
        "wind": {"success": 0.9}, "battery": {"capacity": 9},
    }  # fmt: skip
    scenario = scenario_from_dict(data)
    features = planning.Mission.from_scenario(scenario)
    assert features.stochastic_features == ("wind",) and features.battery is not None
    # Wind with a battery: the composed model, with the battery honoured.
    route = planning.choose(features, ENGINE)
    assert (route.kind, route.encoding, route.objective) == ("policy", "composed", MAX_PROBABILITY)
    world = World.from_scenario(scenario)
    both = planning.plan(world, features, ENGINE, workdir=tmp_path / "both")
    wind = planning.plan(world, features.without_battery(), ENGINE, workdir=tmp_path / "wind")
    assert wind.kind == "wind" and both.kind == "composed" and both.reachable
    # A battery only takes runs away: never more likely than wind alone; 6 moves of the 9
    # the battery holds are the shortest way, so some runs with drifts still arrive.
    assert 0.0 < both.value <= wind.value + 1e-9
    # Without wind the battery goes the schedule route, with its own objective.
    plain = planning.choose(dataclasses.replace(features, wind=None), ENGINE)
    assert plain.kind == "schedule"
    with pytest.raises(InputError, match="battery level"):
        planning.choose(features.without_battery(), ENGINE, battery_level=5)
