"""Battery: one unit per step, the bound exact, the CLI's answers."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from oracles import world_cases
from test_mission_oracle import Mission, optimum, schedule_problems, to_verifly
from verifly import planning
from verifly.cli.main import main
from verifly.engines.storm.engine import StormEngine
from verifly.model.missions import build_mission_model
from verifly.scenario import BatterySettings

ENGINE = StormEngine()
# A wall blocks grid x 2..3, y 0..1: the fewest moves from (0, 0, 0) to (5, 0, 0) are 9.
WALL = ((200.0, -50.0, -50.0), (300.0, 100.0, 50.0))


def walled(level: int | None) -> Mission:
    return Mission((6, 3, 1), (0, 0, 0), (5, 0, 0), boxes=[WALL], level=level)


def test_oracle_agrees_on_the_walled_world() -> None:
    assert optimum(walled(None)) == 9


def test_capacity_exactly_the_shortest_length(tmp_path: Path) -> None:
    m = walled(9)
    world, features = to_verifly(m)
    plan = planning.plan(world, features, engine=ENGINE, workdir=tmp_path, encoding="lean")
    assert plan.reachable and plan.length == plan.time_steps == optimum(m) == 9
    assert plan.battery_left == 0 and plan.battery_start == 9
    assert schedule_problems(m, plan.path, plan.waits, plan.times) == []
    assert plan.times == tuple(range(10)) and plan.waits == (0,) * 10
    assert plan.probability == 1.0 and plan.expected_moves == 9.0


def test_one_unit_less_is_out_of_reach_with_a_clear_message(tmp_path: Path) -> None:
    m = walled(8)
    assert optimum(m) is None
    world, features = to_verifly(m)
    plan = planning.plan(world, features, engine=ENGINE, workdir=tmp_path, encoding="lean")
    assert not plan.reachable and plan.battery_limited
    assert plan.path == () and plan.battery_left is None and plan.probability == 0.0
    assert plan.message.startswith("goal out of reach on the battery")
    assert "9 steps" in plan.message and "battery has 8" in plan.message


def test_a_replan_starts_from_what_is_left(tmp_path: Path) -> None:
    world, features = to_verifly(walled(20))
    # One move flown, to (0, 1, 0): 8 moves remain, and 8 units are just enough.
    plan = planning.plan(
        world,
        features,
        start=(0, 1, 0),
        battery_level=8,
        engine=ENGINE,
        workdir=tmp_path,
        encoding="lean",
    )
    assert plan.reachable and plan.length == 8 and plan.battery_left == 0
    assert plan.battery_capacity == 20 and plan.battery_start == 8
    low = planning.plan(
        world,
        features,
        start=(0, 1, 0),
        battery_level=7,
        engine=ENGINE,
        workdir=tmp_path / "b",
        encoding="lean",
    )
    assert not low.reachable and low.battery_limited


def test_battery_level_is_checked() -> None:
    world, features = to_verifly(walled(5))
    with pytest.raises(ValueError, match="outside 0..5"):
        build_mission_model(world, features, battery_level=6)
    with pytest.raises(ValueError, match="no battery"):
        build_mission_model(world, planning.Mission(), battery_level=3)


def test_the_model_has_a_synchronising_battery_module() -> None:
    world, features = to_verifly(walled(9))
    text = build_mission_model(world, features).text
    assert "b : [0..9] init 9;" in text
    for move in ("north", "south", "east", "west", "up", "down"):
        assert f"[{move}] b>0 -> (b'=b-1);" in text
    assert build_mission_model(world, features).objective == 'R{"time"}min=? [ F "goal" ]'


@settings(max_examples=25)
@given(case=world_cases(max_shape=(6, 6, 2), max_boxes=3), slack=st.integers(-2, 2))
def test_battery_bound_against_the_oracle(tmp_path_factory, case: dict, slack: int) -> None:
    shortest = optimum(Mission(case["shape"], case["start"], case["goal"], boxes=case["boxes"]))
    level = max(1, (shortest or 3) + slack)
    m = Mission(case["shape"], case["start"], case["goal"], boxes=case["boxes"], level=level)
    expected = optimum(m)
    world, features = to_verifly(m)
    plan = planning.plan(
        world, features, engine=ENGINE, workdir=tmp_path_factory.mktemp("b"), encoding="lean"
    )
    if expected is None:
        assert not plan.reachable
        assert plan.battery_limited == (shortest is not None)
        return
    assert plan.reachable and plan.time_steps == expected
    assert plan.battery_left == level - expected
    assert schedule_problems(m, plan.path, plan.waits, plan.times) == []


# -- the CLI ------------------------------------------------------------------------------

SCENARIO = """
name = "walled_battery"
discretization_factor = 100
x_0 = 0
y_0 = 0
z_0 = 0
x_max = 600
y_max = 300
z_max = 100
start_x = 0
start_y = 0
start_z = 0
goal_x = 500
goal_y = 0
goal_z = 0

[[objects]]
min = [200, -50, -50]
max = [300, 100, 50]
"""


def test_cli_json_has_battery_left(tmp_path: Path, capsys) -> None:
    path = tmp_path / "s.toml"
    path.write_text(SCENARIO + "\n[battery]\ncapacity = 11\n")
    code = main(["plan", str(path), "--json", "--out", str(tmp_path / "run")])
    data = json.loads(capsys.readouterr().out)
    assert code == 0
    assert data["battery_left"] == 2 and data["probability"] == 1.0
    assert data["expected_moves"] == 9.0 and data["length"] == 9


def test_cli_out_of_reach_on_the_battery_exits_3_with_one_line(tmp_path: Path, capsys) -> None:
    path = tmp_path / "s.toml"
    path.write_text(SCENARIO + "\n[battery]\ncapacity = 8\n")
    code = main(["plan", str(path), "--out", str(tmp_path / "run")])
    captured = capsys.readouterr()
    assert code == 3
    assert "out of reach on the battery" in captured.out
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and "out of reach on the battery" in lines[0] and "9 steps" in lines[0]


def test_cli_without_sections_keeps_the_plain_plan(tmp_path: Path, capsys) -> None:
    path = tmp_path / "s.toml"
    path.write_text(SCENARIO)
    assert main(["plan", str(path), "--json", "--out", str(tmp_path / "run")]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["kind"] == "basic" and Path(data["model_file"]).name == "model.pm"
    assert data["battery_left"] is None and data["probability"] == 1.0
    assert data["expected_moves"] == 9.0 and data["waits"] == [0] * 10


def test_features_from_scenario_battery(tmp_path: Path) -> None:
    from verifly.scenario import load_scenario

    path = tmp_path / "s.toml"
    path.write_text(SCENARIO + "\n[battery]\ncapacity = 7\n")
    f = planning.Mission.from_scenario(load_scenario(path))
    assert f.battery == BatterySettings(capacity=7) and not f.empty
    assert f.names == ("battery",)
