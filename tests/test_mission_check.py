"""The mission check model (a plan's rest against the current world) and PRISM runs.

The check model holds the drone to the plan's actions (moves, owed `[noop]`s, voluntary
`[wait]`s) with every feature still on, so it fails exactly where the world, the battery
or the clock no longer allow the plan. The PRISM tests run the hand-checked worlds of
the other mission tests through the PRISM CLI, unchanged, and skip without PRISM.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from test_mission_oracle import Mission, optimum, schedule_problems, to_verifly
from verifly import planning
from verifly.engines.storm.engine import StormEngine
from verifly.model.missions import flight_actions
from verifly.world import Box

ENGINE = StormEngine()

BAND = ((150.0, 50.0, -50.0), (250.0, 350.0, 50.0))
ROUTE = [(3, 0, 0), (3, 0, 0), (3, 1, 0), (3, 2, 0), (3, 3, 0), (3, 4, 0)]


def worlds() -> dict[str, Mission]:
    """The hand-checked worlds: battery bound, wait versus detour, crossing drone."""
    return {
        "battery": Mission(
            (6, 3, 1),
            (0, 0, 0),
            (5, 0, 0),
            boxes=[((200.0, -50.0, -50.0), (300.0, 100.0, 50.0))],
            level=9,
        ),
        "wait": Mission((5, 5, 1), (0, 2, 0), (4, 2, 0), areas=[(*BAND, 2)], level=12),
        "detour": Mission((5, 5, 1), (0, 2, 0), (4, 2, 0), areas=[(*BAND, 6)]),
        "drone": Mission((7, 5, 1), (0, 2, 0), (6, 2, 0), drones=[(ROUTE, 1)], level=15),
        "all": Mission(
            (7, 5, 1), (0, 2, 0), (6, 2, 0), areas=[(*BAND, 2)], drones=[(ROUTE, 0)], level=14
        ),
    }


@pytest.mark.parametrize("name", list(worlds()))
def test_a_fresh_plan_checks_ok(tmp_path: Path, name: str) -> None:
    m = worlds()[name]
    world, features = to_verifly(m)
    plan = planning.plan(world, features, engine=ENGINE, workdir=tmp_path, encoding="lean")
    assert plan.time_steps == optimum(m)
    result = planning.check(
        world, features, path=plan.path, waits=plan.waits, engine=ENGINE, workdir=tmp_path / "check"
    )
    assert result.ok and result.reached == len(plan.path) - 1 and result.blocked_at is None
    assert planning.check(world, None, path=plan.path, engine=ENGINE, workdir=tmp_path / "grid").ok


def test_the_actions_spell_out_owed_and_voluntary_waits() -> None:
    world, features = to_verifly(worlds()["all"])
    path = [(0, 2, 0), (1, 2, 0), (2, 2, 0), (3, 2, 0)]
    assert flight_actions(world, features, path, [1, 0, 3, 0]) == [
        "wait", "north", "north", "noop", "noop", "wait", "north",
    ]  # fmt: skip


def test_an_obstacle_on_the_rest_of_the_path_is_found(tmp_path: Path) -> None:
    m = worlds()["wait"]
    world, features = to_verifly(m)
    plan = planning.plan(world, features, engine=ENGINE, workdir=tmp_path, encoding="lean")
    world.add_object(Box((250.0, 150.0, -50.0), (300.0, 250.0, 50.0)))  # blocks (2..3, 1..3)
    result = planning.check(
        world, features, path=plan.path, waits=plan.waits, engine=ENGINE, workdir=tmp_path / "c"
    )
    assert not result.ok and result.reached == 1 and result.blocked_at == 2


def test_too_little_battery_left_fails_the_check(tmp_path: Path) -> None:
    m = worlds()["wait"]
    world, features = to_verifly(m)
    plan = planning.plan(world, features, engine=ENGINE, workdir=tmp_path, encoding="lean")
    assert plan.time_steps == 6
    ok = planning.check(world, features, path=plan.path, waits=plan.waits, battery_level=6,
                       engine=ENGINE, workdir=tmp_path / "ok")  # fmt: skip
    low = planning.check(world, features, path=plan.path, waits=plan.waits, battery_level=5,
                        engine=ENGINE, workdir=tmp_path / "low")  # fmt: skip
    assert ok.ok and not low.ok


def test_the_clock_decides_whether_a_straight_flight_meets_the_drone(tmp_path: Path) -> None:
    # The straight path, no waits, flown from step k: the oracle's replay and the check
    # model must agree for every k; early it meets the crossing drone, late it is gone.
    m = worlds()["drone"]
    world, features = to_verifly(m)
    path = [(x, 2, 0) for x in range(7)]
    checks, replays = [], []
    for k in range(7):
        r = planning.check(world, features, path=path, waits=[0] * 7, step=k, engine=ENGINE,
                          workdir=tmp_path / f"k{k}")  # fmt: skip
        checks.append(r.ok)
        late = Mission(m.shape, m.start, m.goal, drones=m.drones, start_step=k)
        replays.append(schedule_problems(late, path, [0] * 7, list(range(k, k + 7))) == [])
        if k == 0:
            assert not r.ok and r.reached == 1 and r.blocked_at == 2
    assert checks == replays and not checks[0] and checks[-1]


@pytest.mark.prism
@pytest.mark.parametrize("name", list(worlds()))
def test_prism_agrees_with_the_oracle(needs_prism: str, tmp_path: Path, name: str) -> None:
    from verifly.engines.prism.engine import PrismEngine

    m = worlds()[name]
    world, features = to_verifly(m)
    plan = planning.plan(
        world, features, engine=PrismEngine(needs_prism), workdir=tmp_path, encoding="lean"
    )
    assert plan.reachable and plan.time_steps == optimum(m)
    assert schedule_problems(m, plan.path, plan.waits, plan.times) == []


@pytest.mark.prism
def test_prism_battery_out_of_reach(needs_prism: str, tmp_path: Path) -> None:
    from verifly.engines.prism.engine import PrismEngine

    m = worlds()["battery"]
    m.level = 8
    world, features = to_verifly(m)
    plan = planning.plan(
        world, features, engine=PrismEngine(needs_prism), workdir=tmp_path, encoding="lean"
    )
    assert not plan.reachable and plan.battery_limited
