"""The composed scenarios through the one front door: `verifly plan` plans every mix of
features, its JSON fits the one schema and equals what the composed planner
says (`test_fly_composed` flies them)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from verifly.cli.main import main
from verifly.engines.storm.engine import StormEngine
from verifly.planning.composed import plan_composed
from verifly.planning.schema import validate
from verifly.scenario import load_scenario
from verifly.scenarios import bundled_dir, resolve
from verifly.world import World

HERE = bundled_dir()
STOCHASTIC = ["wind_battery", "patrol_costs", "everything"]


@pytest.mark.parametrize("name", [*STOCHASTIC, "known_battery_costs"])
def test_plan_goes_through_the_front_door(name: str, tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    path = HERE / f"{name}.toml"
    assert main(["plan", str(path), "--json", "--out", str(tmp_path / "run")]) == 0
    d = json.loads(capsys.readouterr().out)
    validate(d, "plan")
    sc = load_scenario(path)
    alone = plan_composed(World.from_scenario(sc), sc, engine=StormEngine(),
                          workdir=tmp_path / "alone")  # fmt: skip
    if name in STOCHASTIC:
        assert d["kind"] == "composed" and d["objective"].startswith("max probability")
        assert d["value"] == pytest.approx(alone.pmax, abs=1e-9)
        assert d["expected_moves"] == pytest.approx(alone.expected_time_steps, rel=1e-6)
        assert d["extra"]["state_policy"] and d["policy"] == []
    else:  # nothing random: the schedule planner, and the composed one agrees
        assert d["kind"] == "mission" and d["value"] == alone.value
    assert d["reachable"] and d["path"][0] == d["start"] and d["path"][-1] == d["goal"]


def test_check_says_what_the_model_contains_one_line_per_feature(capsys) -> None:  # type: ignore[no-untyped-def]
    assert main(["check", "everything", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    validate(d, "check")
    sc = load_scenario(resolve("everything"))
    # The features the scenario file turns on, read here from the scenario itself.
    wanted = ["battery"] * (sc.battery is not None) + ["cost areas"] * bool(sc.cost_areas)
    wanted += [f"{d_.mode.replace('probabilistic', 'probabilistic drone').replace('known', 'known drone')} {d_.name}" for d_ in sc.other_drones]  # fmt: skip
    wanted += ["wind"] * (sc.wind is not None)
    heads = [line.split(":")[0] for line in d["model"]]
    assert sorted(heads[:-1]) == sorted(wanted) and heads[-1] == "objective"
    assert "charge left" in d["model"][-1]
    assert main(["check", "demo", "--json"]) == 0
    plain = json.loads(capsys.readouterr().out)["model"]
    assert plain == ["objective: the fewest moves (no battery, cost areas, other drones or wind)"]


def test_a_battery_short_of_the_goal_exits_3_naming_the_shortfall(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    text = (bundled_dir() / "wind_battery.toml").read_text(encoding="utf-8")
    sc = load_scenario(bundled_dir() / "wind_battery.toml")
    assert sc.battery is not None and sc.battery.capacity > 8
    short = tmp_path / "short.toml"
    short.write_text(text.replace(f"capacity = {sc.battery.capacity}", "capacity = 8"), "utf-8")
    # The fewest steps without wind or battery, by a BFS written here on the same world:
    world = World.from_scenario(load_scenario(short))
    frontier, seen, steps = [world.start_index], {world.start_index}, 0
    while world.goal_index not in seen:
        steps += 1
        frontier = [
            q
            for p in frontier
            for q in ((p[0] + dx, p[1] + dy, p[2] + dz) for dx, dy, dz in
                      ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)))
            if world.grid.contains(q) and world.is_free(q) and q not in seen and not seen.add(q)
        ]  # fmt: skip
    assert steps > 8
    assert main(["plan", str(short), "--out", str(tmp_path / "run")]) == 3
    err = capsys.readouterr().err
    assert f"the fastest way takes {steps} time steps, the battery has 8" in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
