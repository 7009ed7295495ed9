"""Bad input for composed missions: a battery short of the goal says by how
much (exit 3), a probabilistic drone's route leaving the box names the point (exit 2),
and `describe` says what each feature puts in the model."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from verifly.engines.storm.engine import StormEngine
from verifly.errors import ExitCode, ScenarioError, UnreachableGoal
from verifly.model.composed import describe
from verifly.model.features import Mission
from verifly.planning.composed import plan_composed
from verifly.scenario import scenario_from_dict
from verifly.world import World


def corridor(**extra: Any) -> dict[str, Any]:
    """A 6 x 1 x 1 corridor from (0, 0, 0) to (5, 0, 0): five moves, nothing in the way."""
    data: dict[str, Any] = dict(
        discretization_factor=100, x_0=0, y_0=0, z_0=0, x_max=600, y_max=100, z_max=100,
        start_x=0, start_y=0, start_z=0, goal_x=500, goal_y=0, goal_z=0,
    )  # fmt: skip
    return {**data, **extra}


def plan(data: dict[str, Any], tmp_path: Path) -> Any:
    scenario = scenario_from_dict(data, source="corridor.toml")
    return plan_composed(
        World.from_scenario(scenario), scenario, engine=StormEngine(isolate=False),
        workdir=tmp_path,
    )  # fmt: skip


def test_deterministic_battery_short_of_the_goal_names_the_shortfall(tmp_path: Path) -> None:
    park = [dict(name="park", min=[150, -50, -50], max=[250, 50, 50], wait_steps=3)]
    p = plan(corridor(battery={"capacity": 7}, cost_areas=park), tmp_path)
    # Five moves plus three waits on entering (2, 0, 0): eight steps, one more than the charge.
    assert not p.reachable and p.battery_limited
    assert "takes 8 steps" in p.message and "battery has 7" in p.message
    with pytest.raises(UnreachableGoal) as err:
        p.require_reachable()
    assert err.value.exit_code == ExitCode.UNREACHABLE == 3


def test_stochastic_battery_short_of_the_goal_names_the_shortfall(tmp_path: Path) -> None:
    # Two rows wide; the other drone hovers off the way at (5, 1, 0).
    drone = dict(name="patrol", mode="probabilistic", grid_path=[[5, 1, 0]], p_advance=1.0)
    p = plan(corridor(y_max=200, battery={"capacity": 4}, other_drones=[drone]), tmp_path)
    assert p.stochastic and not p.reachable and p.battery_limited
    assert "takes 5 time steps" in p.message and "battery has 4" in p.message
    with pytest.raises(UnreachableGoal):
        p.require_reachable()


def test_goal_out_of_reach_without_the_battery_is_not_blamed_on_it(tmp_path: Path) -> None:
    drone = dict(name="patrol", mode="probabilistic", grid_path=[[3, 0, 0], [3, 0, 0]],
                 p_advance=0.5, p_hover=0.5)  # fmt: skip
    # The other drone ends its route on the only way (3, 0, 0) and hovers there for good.
    p = plan(corridor(battery={"capacity": 20}, other_drones=[drone]), tmp_path)
    assert not p.reachable and not p.battery_limited
    assert p.message == "the goal cannot be reached safely"


def test_probabilistic_route_leaving_the_box_names_the_point() -> None:
    drone = dict(name="patrol", mode="probabilistic", p_advance=1.0,
                 grid_path=[[4, 0, 0], [5, 0, 0], [6, 0, 0]])  # fmt: skip
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(corridor(other_drones=[drone]), source="corridor.toml")
    assert "other_drones[0].grid_path[2] (6, 0, 0) is outside the grid (6, 1, 1)" in str(err.value)
    assert err.value.exit_code == ExitCode.BAD_INPUT == 2


def test_describe_has_one_line_per_feature() -> None:
    data = corridor(
        battery={"capacity": 9},
        cost_areas=[dict(name="park", min=[150, -50, -50], max=[250, 50, 50], wait_steps=1)],
        other_drones=[
            dict(name="courier", grid_path=[[5, 0, 0]]),
            dict(name="patrol", mode="probabilistic", grid_path=[[4, 0, 0]], p_advance=1.0),
        ],
        wind={"success": 0.9},
    )
    scenario = scenario_from_dict(data, source="corridor.toml")
    lines = describe(Mission.from_scenario(scenario), World.from_scenario(scenario))
    heads = [line.split(":")[0] for line in lines]
    assert heads == ["battery", "cost areas", "known drone courier", "probabilistic drone patrol",
                     "wind", "objective"]  # fmt: skip
    assert "move, drift, wait and noop" in lines[0]
    assert "Pmax" in lines[-1]
