"""The four composed scenarios (bundled: `src/verifly/data/scenarios/`), at `verifly check`
level: each plans with the objective its features call for, the description has a line
per feature, each feature changes the answer the way it should, and without the added
feature the composed model gives what the bundled single-feature planners give (their
semantics kept). PRISM opens each written model with Storm's value (`prism` marker).

Being bundled, every bundled-scenario test covers them too; `test_fly_composed` flies them.
"""

from __future__ import annotations

import dataclasses
import math
import re
import subprocess
from pathlib import Path

import pytest

from test_mission_oracle import Mission, optimum
from verifly import planning
from verifly.engines.storm.engine import StormEngine
from verifly.planning.composed import ComposedPlan, plan_composed
from verifly.scenario import Scenario, load_scenario
from verifly.scenarios import bundled_dir, resolve
from verifly.world import World

HERE = bundled_dir()
NAMES = ("wind_battery", "patrol_costs", "known_battery_costs", "everything")


def scenario(name: str) -> Scenario:
    return load_scenario(HERE / f"{name}.toml")


def plan(sc: Scenario | planning.Mission, world: World, tmp: Path) -> ComposedPlan:
    return plan_composed(world, sc, engine=StormEngine(isolate=False), workdir=tmp)


def test_wind_battery(tmp_path: Path) -> None:
    sc = scenario("wind_battery")
    world = World.from_scenario(sc)
    p = plan(sc, world, tmp_path / "with")
    assert [d.split(":")[0] for d in p.description] == ["battery", "wind", "objective"]
    # Without the battery: the bundled wind planner's own answer (text route, same tie).
    alone = planning.plan(world, planning.Mission.from_scenario(load_scenario(resolve("wind"))), StormEngine(),
                          workdir=tmp_path / "alone", encoding="progress")  # fmt: skip
    free = plan(planning.Mission.from_scenario(sc).without_battery(), world, tmp_path / "free")
    assert free.value == pytest.approx(alone.pmax, abs=1e-9)
    assert free.expected_time_steps == pytest.approx(alone.expected_moves, rel=1e-6)
    # The battery costs probability: the safe way round and its corrections must fit in 36.
    assert p.reachable and 0.9 < p.value < free.value - 1e-3
    assert p.probability == pytest.approx(p.value, abs=1e-6)
    assert p.path[0] == world.start_index and p.path[-1] == world.goal_index
    assert len(p.path) - 1 <= 36


def test_patrol_costs(tmp_path: Path) -> None:
    sc = scenario("patrol_costs")
    world = World.from_scenario(sc)
    p = plan(sc, world, tmp_path / "with")
    assert [d.split(":")[0] for d in p.description] == [
        "cost areas", "probabilistic drone patrol", "objective"]  # fmt: skip
    # Without the park: the bundled prob_drone planner's own answer (both in the progress
    # encoding, from different code): the same probability and expected steps.
    alone = planning.plan(world, planning.Mission.from_scenario(load_scenario(resolve("prob_drone"))), StormEngine(),
                          workdir=tmp_path / "alone", encoding="progress")  # fmt: skip
    no_park = dataclasses.replace(planning.Mission.from_scenario(sc), cost_areas=())
    free = plan(no_park, world, tmp_path / "free")
    assert free.value == pytest.approx(alone.pmax, abs=1e-9)
    assert free.expected_time_steps == pytest.approx(alone.expected_moves, rel=1e-6)
    # The park's waits cost time, not safety.
    assert p.value == pytest.approx(1.0, abs=1e-9)
    assert p.expected_time_steps is not None and free.expected_time_steps is not None
    assert p.expected_time_steps > free.expected_time_steps + 1.0


def test_known_battery_costs(tmp_path: Path) -> None:
    sc = scenario("known_battery_costs")
    world = World.from_scenario(sc)
    p = plan(sc, world, tmp_path)
    assert not p.stochastic and p.objective == "min_time_steps"
    assert [d.split(":")[0] for d in p.description] == [
        "battery", "cost areas", "known drone crosser", "objective"]  # fmt: skip
    crosser = sc.other_drones[0]
    area = sc.cost_areas[0]
    mission = Mission(
        shape=world.shape, start=world.start_index, goal=world.goal_index,
        areas=[(area.min, area.max, area.wait_steps)],
        drones=[([tuple(q) for q in crosser.grid_path], crosser.safety_distance)],  # type: ignore[misc]
        level=16,
    )  # fmt: skip
    want = optimum(mission)
    assert want == 13 and p.value == want and p.time_steps == want
    assert p.battery_left == 16 - want
    assert optimum(dataclasses.replace(mission, level=12)) is None  # the battery binds at 12


def test_everything(tmp_path: Path) -> None:
    sc = scenario("everything")
    world = World.from_scenario(sc)
    p = plan(sc, world, tmp_path / "with")
    assert [d.split(":")[0] for d in p.description] == [
        "battery", "cost areas", "known drone courier", "probabilistic drone patrol", "wind",
        "objective"]  # fmt: skip
    assert p.objective == "max_probability_then_min_expected_time_steps"
    free = plan(planning.Mission.from_scenario(sc).without_battery(), world, tmp_path / "free")
    assert 0.5 < p.value < free.value < 1.0  # wind and the patrol leave risk; the battery adds
    assert p.path[0] == world.start_index and p.path[-1] == world.goal_index
    start = {
        "x": 0,
        "y": 2,
        "z": 0,
        "c": 0,
        "w": 0,
        "t": 0,
        "k1": 0,
        "q1x": 5,
        "q1y": 0,
        "q1z": 0,
        "b": 20,
    }
    assert p.action_at(start) == "north"  # the policy's first move: towards the gap


@pytest.mark.prism
@pytest.mark.parametrize("name", NAMES)
def test_composed_scenario_opens_in_prism(name: str, tmp_path: Path, needs_prism: str) -> None:
    sc = scenario(name)
    p = plan(sc, World.from_scenario(sc), tmp_path)
    prop = Path(p.model_file).with_suffix(".props").read_text(encoding="utf-8").splitlines()[0]
    out = subprocess.run([needs_prism, p.model_file, "-pf", prop, "-epsilon", "1e-10"],
                         capture_output=True, text=True, timeout=300)  # fmt: skip
    found = re.findall(r"^Result: (\S+)", out.stdout, re.M)
    assert out.returncode == 0 and found, out.stdout[-2000:]
    assert math.isfinite(float(found[-1]))
    assert float(found[-1]) == pytest.approx(p.value, abs=1e-6)
