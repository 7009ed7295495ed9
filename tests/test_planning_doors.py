"""The old doors (`planner`, `mission`, `stochastic`) are the front door underneath.

They stay only until the other issue-12 branches are merged; each must give exactly
`planning.plan`'s answer, with its old argument names mapped (`start_step` -> `step`).
"""

from __future__ import annotations

from pathlib import Path

from verifly import mission, planner, planning, stochastic
from verifly.engines.storm import StormEngine
from verifly.scenario import load_scenario
from verifly.scenarios import resolve
from verifly.world import World

ENGINE = StormEngine()


def _world(name: str):
    sc = load_scenario(resolve(name))
    return sc, World.from_scenario(sc), planning.Mission.from_scenario(sc)


def test_plan_path_and_check_path_are_the_front_door(tmp_path: Path) -> None:
    _, world, _ = _world("demo")
    old = planner.plan_path(world, engine=ENGINE, workdir=tmp_path / "o")
    new = planning.plan(world, None, ENGINE, encoding="lean", workdir=tmp_path / "n")
    assert old.encoding == "lean" and (old.path, old.value) == (new.path, new.value)
    assert planner.check_path(world, old.path, engine=ENGINE, workdir=tmp_path / "c").ok


def test_plan_mission_maps_start_step_to_step(tmp_path: Path) -> None:
    _, world, features = _world("known_drone")
    kw = dict(start=(1, 4, 0), start_step=1)
    old = mission.plan_mission(world, features, engine=ENGINE, workdir=tmp_path / "o", **kw)
    new = planning.plan(world, features, ENGINE, start=(1, 4, 0), step=1, encoding="lean",
                        workdir=tmp_path / "n")  # fmt: skip
    assert isinstance(old, mission.MissionPlan) and old.start_step == 1
    assert (old.path, old.waits, old.times) == (new.path, new.waits, new.times)
    ok = mission.check_mission(world, features, old.path, old.waits, start_step=1,
                               engine=ENGINE, workdir=tmp_path / "c")  # fmt: skip
    assert ok.ok


def test_plan_stochastic_is_the_text_policy_route(tmp_path: Path) -> None:
    sc, world, features = _world("wind")
    old = stochastic.plan_stochastic(world, sc, engine=ENGINE, workdir=tmp_path / "o")
    new = planning.plan(world, features, ENGINE, encoding="progress", workdir=tmp_path / "n")
    assert isinstance(old, stochastic.PolicyPlan) and old.encoding == new.encoding == "wind"
    assert old.probability == new.probability and dict(old.policy) == dict(new.policy)
