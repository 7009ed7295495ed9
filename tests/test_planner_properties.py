"""Planner invariants over random small worlds, through the real Storm engine.

Every path is checked against `oracles.path_problems` and its length against a
breadth-first search written in `oracles.py`; both encodings must agree with it.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import event, given, settings

from oracles import ALPHA, bfs, bfs_distances, blocked_mask, path_problems, world_cases
from verifly import planning
from verifly.engines.storm.engine import StormEngine
from verifly.world import Box, Grid, World

ENGINE = StormEngine()


def make_world(case: dict) -> World:
    shape = case["shape"]
    grid = Grid(ALPHA, (0.0, 0.0, 0.0), shape)
    start = tuple(c * ALPHA for c in case["start"])
    goal = tuple(c * ALPHA for c in case["goal"])
    world = World(grid, start, goal)
    for lo, hi in case["boxes"]:
        world.add_object(Box(lo, hi))
    return world


def oracle_mask(case: dict):
    return blocked_mask(case["shape"], (0.0, 0.0, 0.0), ALPHA, case["boxes"])


@pytest.mark.parametrize("encoding", ["lean", "seed"])
@settings(max_examples=30)
@given(case=world_cases())
def test_plan_is_valid_and_optimal(tmp_path_factory, encoding: str, case: dict) -> None:
    world = make_world(case)
    mask = oracle_mask(case)
    expected = bfs(mask, case["start"], case["goal"])
    workdir = tmp_path_factory.mktemp("plan")
    plan = planning.plan(world, None, engine=ENGINE, encoding=encoding, workdir=workdir, timeout=60)
    assert Path(plan.model_file).is_file()
    event("unreachable" if expected is None else f"reachable, {len(case['boxes'])} box(es)")
    if expected is None:
        assert not plan.reachable
        assert plan.length is None and plan.path == ()
        return
    assert plan.reachable, f"BFS finds {expected} moves, {encoding} says unreachable"
    assert path_problems(plan.path, mask, case["start"], case["goal"]) == []
    assert plan.length == expected == len(plan.path) - 1
    assert len(set(plan.path)) == len(plan.path)
    assert plan.path_ned[0] == (0.0, 0.0, 0.0)
    assert len(plan.path_ned) == len(plan.path)


@settings(max_examples=20)
@given(case=world_cases(max_boxes=5))
def test_seed_and_lean_agree(tmp_path_factory, case: dict) -> None:
    world = make_world(case)
    lengths = {}
    for encoding in ("lean", "seed"):
        workdir = tmp_path_factory.mktemp(encoding)
        plan = planning.plan(
            world, None, engine=ENGINE, encoding=encoding, workdir=workdir, timeout=60
        )
        lengths[encoding] = plan.length
    assert lengths["lean"] == lengths["seed"]


@settings(max_examples=25)
@given(case=world_cases(max_boxes=3))
def test_check_model_on_free_and_blocked_paths(tmp_path_factory, case: dict) -> None:
    world = make_world(case)
    plan = planning.plan(
        world,
        None,
        engine=ENGINE,
        workdir=tmp_path_factory.mktemp("p"),
        timeout=60,
        encoding="lean",
    )
    if not plan.reachable or plan.length < 2:
        return
    ok = planning.check(
        world, None, path=plan.path, engine=ENGINE, workdir=tmp_path_factory.mktemp("c")
    )
    assert ok.ok and ok.blocked_at is None and ok.reached == plan.length

    # Drop a small box on a point in the middle of the path.
    k = len(plan.path) // 2
    centre = world.grid_to_unreal(plan.path[k])
    lo = tuple(c - 10.0 for c in centre)
    hi = tuple(c + 10.0 for c in centre)
    world.add_object(Box(lo, hi))
    mask = blocked_mask(case["shape"], (0.0, 0.0, 0.0), ALPHA, [*case["boxes"], (lo, hi)])
    first_blocked = next(i for i, p in enumerate(plan.path) if mask[p])
    bad = planning.check(
        world, None, path=plan.path, engine=ENGINE, workdir=tmp_path_factory.mktemp("b")
    )
    assert not bad.ok
    assert bad.blocked_at == first_blocked

    # Re-plan from the last point the check reached: the new-path model from there.
    if first_blocked > 0:
        mid = plan.path[first_blocked - 1]
        new = planning.plan(
            world,
            None,
            start=mid,
            engine=ENGINE,
            workdir=tmp_path_factory.mktemp("n"),
            timeout=60,
            encoding="lean",
        )
        assert new.length == bfs_distances(mask, mid).get(case["goal"])
        if new.reachable:
            assert path_problems(new.path, mask, mid, case["goal"]) == []
            assert Path(new.model_file).name == "new_path_model.pm"


def test_unreachable_behind_a_wall(tmp_path: Path) -> None:
    # A wall across the whole y-z plane at x = 3 splits the grid in two.
    case = {
        "shape": (6, 4, 2),
        "boxes": [((300.0, -100.0, -100.0), (300.0, 500.0, 300.0))],
        "start": (0, 0, 0),
        "goal": (5, 3, 1),
    }
    assert bfs(oracle_mask(case), case["start"], case["goal"]) is None
    for encoding in ("lean", "seed"):
        plan = planning.plan(
            make_world(case), None, engine=ENGINE, encoding=encoding, workdir=tmp_path / encoding
        )
        assert not plan.reachable and plan.length is None
        assert plan.states > 0  # the engine really ran


def test_demo_scenario_optimum(tmp_path: Path) -> None:
    from verifly.scenario import load_scenario
    from verifly.scenarios import resolve

    scenario = load_scenario(resolve("demo"))
    world = World.from_scenario(scenario)
    alpha = scenario.discretization_factor
    start = [round((s - o) / alpha) for s, o in zip(scenario.start, scenario.origin, strict=True)]
    goal = [round((g - o) / alpha) for g, o in zip(scenario.goal, scenario.origin, strict=True)]
    assert start == [40, 51, 2] and goal == [70, 42, 2]
    # The tower spans y 5..30 (grid); the start/goal rows y 42..51 at x 40..70 miss it,
    # so the Manhattan distance is achievable.
    tower_lo, tower_hi = scenario.objects[0].min, scenario.objects[0].max
    assert tower_hi[1] / alpha < min(start[1], goal[1])
    manhattan = sum(abs(a - b) for a, b in zip(start, goal, strict=True))
    assert manhattan == 39
    mask = blocked_mask(world.shape, scenario.origin, alpha, [(tower_lo, tower_hi)])
    plan = planning.plan(world, None, engine=ENGINE, workdir=tmp_path, timeout=120, encoding="lean")
    assert plan.reachable and plan.length == manhattan
    assert path_problems(plan.path, mask, tuple(start), tuple(goal)) == []
    assert plan.timings["total"] >= plan.timings["build"] + plan.timings["check"] - 1e-9


def test_check_model_whose_first_move_is_blocked(tmp_path: Path) -> None:
    # Found by hypothesis: a box over every point after the start leaves the check model
    # no command that can fire; Storm then simplifies every variable into a constant.
    case = {"shape": (4, 2, 1), "boxes": [], "start": (0, 0, 0), "goal": (3, 0, 0)}
    world = make_world(case)
    plan = planning.plan(
        world, None, engine=ENGINE, workdir=tmp_path / "p", timeout=60, encoding="lean"
    )
    centre = world.grid_to_unreal(plan.path[2])
    world.add_object(Box(tuple(c - 10.0 for c in centre), tuple(c + 10.0 for c in centre)))
    mask = blocked_mask(
        case["shape"],
        (0.0, 0.0, 0.0),
        ALPHA,
        [(tuple(c - 10.0 for c in centre), tuple(c + 10.0 for c in centre))],
    )
    first_blocked = next(i for i, p in enumerate(plan.path) if mask[p])
    bad = planning.check(world, None, path=plan.path, engine=ENGINE, workdir=tmp_path / "b")
    assert (bad.ok, bad.reached, bad.blocked_at) == (False, 0, first_blocked)
