"""The explicit Storm route: the same optimum as the PRISM text, certified, incremental."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st

from oracles import ALPHA, bfs, blocked_mask, path_problems, world_cases
from verifly.engines.storm.engine import StormEngine
from verifly.engines.storm.explicit import ExplicitStormEngine, free_space, potential_ok
from verifly.model.explicit.grid import (
    EXIT_LABEL,
    GOAL_LABEL,
    build,
    build_reachable,
    lean_prism_model,
    reachable_mask,
    to_storm,
)
from verifly.wavefront import FreeSpace
from verifly.wavefront import bfs as wave_bfs
from verifly.world import Box, Grid, World

TEXT = StormEngine(isolate=False)
ENGINES = {
    "corridor-storm": ExplicitStormEngine(lower="storm"),
    "corridor-potential": ExplicitStormEngine(lower="potential"),
    "full": ExplicitStormEngine(method="full"),
    "tube": ExplicitStormEngine(corridor_cap=0, tube_radius=1, lower="storm"),
}


def make_world(case: dict) -> World:
    grid = Grid(ALPHA, (0.0, 0.0, 0.0), case["shape"])
    world = World(
        grid, tuple(c * ALPHA for c in case["start"]), tuple(c * ALPHA for c in case["goal"])
    )
    for lo, hi in case["boxes"]:
        world.add_object(Box(lo, hi))
    return world


def _mask(case: dict) -> np.ndarray:
    return blocked_mask(case["shape"], (0.0, 0.0, 0.0), ALPHA, case["boxes"])


@settings(max_examples=25)
@given(case=world_cases(max_shape=(7, 6, 4), max_boxes=4))
def test_explicit_and_prism_text_agree(tmp_path_factory, case: dict) -> None:
    world = make_world(case)
    text = TEXT.solve(lean_prism_model(world), workdir=tmp_path_factory.mktemp("t"), timeout=60)
    full = build_reachable(world)
    assert full.states == text.states  # the same states: the points reachable from the start
    expected = bfs(_mask(case), case["start"], case["goal"])
    event("unreachable" if expected is None else "reachable")
    for name, engine in ENGINES.items():
        got = engine.solve_world(world)
        if expected is None:
            assert not text.finite and not got.finite, name
            continue
        assert got.value == pytest.approx(text.value, abs=1e-3) and got.value == expected, name
        assert path_problems(got.path, _mask(case), case["start"], case["goal"]) == [], name
        assert got.run[0] == dict(zip("xyz", case["start"], strict=True))
        assert got.certificate["value_ok"], name


def test_certificate_states_what_storm_checked() -> None:
    case = {"shape": (8, 6, 3), "boxes": [((150.0, -50.0, -50.0), (250.0, 450.0, 50.0))],
            "start": (0, 0, 0), "goal": (7, 0, 0)}  # fmt: skip
    world = make_world(case)
    r = ExplicitStormEngine(lower="storm").solve_world(world)
    assert r.value == bfs(_mask(case), case["start"], case["goal"])
    cert = r.certificate
    assert cert["lower_method"] == "storm"
    assert cert["lower_property"] == f'Pmax>0 [ F<={int(r.value) - 1} "exit" ]'
    assert cert["bounds"][0] <= r.value <= cert["bounds"][1]
    assert "interval iteration" in r.precision and "exact optimum" in r.precision
    pot = ExplicitStormEngine(lower="potential").solve_world(world)
    assert pot.value == r.value and "not Storm" in pot.certificate["lower_result"]


def test_unreachable_goal_is_certified_by_storm() -> None:
    case = {"shape": (6, 3, 2), "boxes": [((250.0, -50.0, -50.0), (250.0, 250.0, 150.0))],
            "start": (0, 0, 0), "goal": (5, 0, 0)}  # fmt: skip
    for engine in ENGINES.values():
        r = engine.solve_world(make_world(case))
        assert math.isinf(r.value) and r.path == []
        assert r.certificate["property"] == f'Pmax>0 [ F "{EXIT_LABEL}" ]'


def test_start_is_goal_and_blocked_ends() -> None:
    case = {"shape": (3, 3, 2), "boxes": [((50.0, 50.0, -50.0), (100.0, 100.0, 0.0))],
            "start": (2, 2, 1), "goal": (2, 2, 1)}  # fmt: skip
    r = ExplicitStormEngine().solve_world(make_world(case))
    assert r.value == 0 and r.path == [(2, 2, 1)]
    r = ExplicitStormEngine().solve_world(make_world(case), start=(1, 1, 0))
    assert math.isinf(r.value) and "inside an obstacle" in r.message


def test_potential_check_rejects_a_wrong_field() -> None:
    blocked = np.zeros((6, 1, 1), dtype=bool)
    space = FreeSpace.from_blocked(blocked)
    s, g = space.flat((0, 0, 0)), space.flat((5, 0, 0))
    dg = wave_bfs(space, g)
    assert potential_ok(space, dg, s, g, 5)
    assert not potential_ok(space, dg, s, g, 6)  # phi(start) would be wrong
    bad = dg.copy()
    bad[space.flat((2, 0, 0))] = 0  # a "shortcut" the grid does not have
    assert not potential_ok(space, bad, s, g, 5)


def test_umb_archive_is_the_model() -> None:
    case = {"shape": (5, 4, 3), "boxes": [((150.0, -50.0, -50.0), (250.0, 150.0, 150.0))],
            "start": (0, 0, 0), "goal": (4, 3, 2)}  # fmt: skip
    world = make_world(case)
    mdp = build_reachable(world)
    model = to_storm(mdp)
    assert (model.nr_states, model.nr_choices) == (mdp.states, mdp.choices)
    assert list(model.labeling.get_states(GOAL_LABEL)) == [mdp.goal]
    assert list(model.initial_states) == [mdp.start]
    space = FreeSpace.from_blocked(world.blocked)
    ball = build(space, reachable_mask(space, (0, 0, 0)), (0, 0, 0), (4, 3, 2),
                 leak=True)  # fmt: skip
    chain = to_storm(ball, rewards=False, chain=True)
    assert chain.nr_states == ball.states and chain.nr_transitions == ball.choices


@settings(max_examples=25)
@given(
    case=world_cases(max_shape=(8, 7, 4), max_boxes=2),
    extra=st.lists(
        st.tuples(
            st.integers(0, 7),
            st.integers(0, 6),
            st.integers(0, 3),
            st.integers(1, 3),
            st.integers(1, 3),
            st.integers(1, 4),
        ),
        min_size=1,
        max_size=4,
    ),  # fmt: skip
)
def test_incremental_replan_equals_a_plan_from_scratch(case: dict, extra: list) -> None:
    world = make_world(case)
    engine = ExplicitStormEngine()
    previous = engine.solve_world(world)
    for x, y, z, dx, dy, dz in extra:
        lo = (x * ALPHA - 25, y * ALPHA - 25, z * ALPHA - 25)
        world.add_object(
            Box(lo, (lo[0] + dx * ALPHA - 50, lo[1] + dy * ALPHA - 50, lo[2] + dz * ALPHA - 50))
        )
        here = previous.path[len(previous.path) // 2] if previous.path else world.start_index
        if not world.is_free(here):
            here = world.start_index
        again = engine.solve_world(world, start=here, previous=previous)
        fresh = ExplicitStormEngine().solve_world(world.copy(), start=here)
        assert np.array_equal(again.space.free, FreeSpace.from_blocked(world.blocked).free)
        assert again.value == fresh.value
        if again.finite:
            assert path_problems(again.path, world.blocked, here, world.goal_index) == []
        previous = again
    removed = next(iter(world.objects))
    world.remove_object(removed)
    assert np.array_equal(
        free_space(world, previous).free, FreeSpace.from_blocked(world.blocked).free
    )


@settings(max_examples=15)
@given(case=world_cases(max_shape=(7, 6, 4), max_boxes=3))
def test_planner_explicit_encoding_matches_lean(tmp_path_factory, case: dict) -> None:
    from verifly import planning

    world = make_world(case)
    plans = {
        enc: planning.plan(
            world, None, engine=TEXT, encoding=enc, workdir=tmp_path_factory.mktemp(enc)
        )
        for enc in ("lean", "explicit")
    }
    assert plans["explicit"].reachable == plans["lean"].reachable
    assert plans["explicit"].length == plans["lean"].length
    assert plans["explicit"].model_file.endswith("model.pm")
    if plans["explicit"].reachable:
        assert path_problems(plans["explicit"].path, _mask(case), case["start"], case["goal"]) == []


@given(
    shape=st.tuples(st.integers(1, 6), st.integers(1, 6), st.integers(1, 4)),
    data=st.data(),
)
def test_l1_ellipse_is_its_formula(shape: tuple[int, int, int], data: st.DataObject) -> None:
    from verifly.model.explicit.grid import l1_ellipse

    point = st.tuples(*(st.integers(0, n - 1) for n in shape))
    a, b, length = data.draw(point), data.draw(point), data.draw(st.integers(0, 14))
    space = FreeSpace.from_blocked(np.zeros(shape, dtype=bool))
    got = l1_ellipse(space, a, b, length).reshape(space.padded_shape)[1:-1, 1:-1, 1:-1]
    idx = np.indices(shape)
    want = sum(np.abs(idx[k] - a[k]) + np.abs(idx[k] - b[k]) for k in range(3)) <= length
    assert np.array_equal(got, want)


def test_geometric_lower_bound_when_the_path_is_straight() -> None:
    case = {"shape": (6, 4, 2), "boxes": [], "start": (0, 0, 0), "goal": (5, 3, 1)}
    r = ExplicitStormEngine().solve_world(make_world(case))
    assert r.value == 9 and r.certificate["lower_method"] == "geometric"


def test_a_too_small_region_makes_storm_refuse_the_bound() -> None:
    """The exit state keeps the check sound whatever region the BFS picked."""
    from verifly.engines.storm.checks import check
    from verifly.model.explicit.grid import l1_ellipse

    case = {"shape": (8, 6, 3), "boxes": [((150.0, -50.0, -50.0), (250.0, 450.0, 50.0))],
            "start": (0, 0, 0), "goal": (7, 0, 0)}  # fmt: skip
    world = make_world(case)
    d = bfs(_mask(case), case["start"], case["goal"])
    space = FreeSpace.from_blocked(world.blocked)
    region = l1_ellipse(space, case["start"], case["goal"], d - 1)
    tiny = np.zeros(space.free.size, dtype=bool)
    tiny[space.flat(case["start"])] = True
    model = build(space, tiny, case["start"], case["goal"], leak=True, exits=region)
    result = check(to_storm(model, rewards=False), f'Pmax>0 [ F<={d - 1} "exit" ]',
                    only_initial_states=True)  # fmt: skip
    assert bool(result[model.start])
