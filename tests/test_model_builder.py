"""The PRISM model builder: program assembly, the two encodings, and the obstacle rule.

The obstacle tests build the lean model in Storm directly and compare its state space
with a breadth-first search over the oracle's blocked mask: the model's reachable
states must be exactly the free points the drone can reach.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import stormpy
from hypothesis import given, settings
from hypothesis import strategies as st

from oracles import ALPHA, bfs_distances, blocked_mask, world_cases
from verifly.model import (
    Command,
    Fragment,
    IndexBox,
    Module,
    Variable,
    assemble,
    blocked_boxes,
    build_check_model,
    build_model,
    coalesce,
)
from verifly.moves import MOVE_ACTIONS
from verifly.scenario import load_scenario
from verifly.scenarios import resolve
from verifly.world import Box, Grid, World


def make_world(case: dict) -> World:
    world = World(
        Grid(ALPHA, (0.0, 0.0, 0.0), case["shape"]),
        tuple(c * ALPHA for c in case["start"]),
        tuple(c * ALPHA for c in case["goal"]),
    )
    for lo, hi in case["boxes"]:
        world.add_object(Box(lo, hi))
    return world


def demo_world() -> World:
    return World.from_scenario(load_scenario(resolve("demo")))


def storm_states(text: str, tmp: Path) -> tuple[list[dict[str, int]], object]:
    path = tmp / "m.pm"
    path.write_text(text)
    program = stormpy.parse_prism_program(str(path))
    options = stormpy.BuilderOptions()
    options.set_build_state_valuations()
    model = stormpy.build_model(program, options=options)
    import json

    vals = [json.loads(str(model.state_valuations.to_json(s))) for s in range(model.nr_states)]
    return vals, model


# -- assembly ----------------------------------------------------------------------------


def test_variable_initial_value_must_be_in_range() -> None:
    with pytest.raises(ValueError, match="outside its range"):
        Variable("x", 0, 3, 5)


def test_assemble_refuses_clashing_names() -> None:
    a = Fragment(modules=(Module("m", (Variable("x", 0, 1, 0),), ()),))
    b = Fragment(formulas=(("x", "true"),))
    with pytest.raises(ValueError, match="clashes"):
        assemble([a, b])


def test_guard_conjuncts_go_to_the_first_module_with_the_action() -> None:
    drone = Fragment(
        modules=(Module("drone", (Variable("x", 0, 3, 0),), (Command("east", "x<3", "(x'=x+1)"),)),)
    )
    battery = Fragment(
        modules=(
            Module("battery", (Variable("b", 0, 5, 5),), (Command("east", "b>0", "(b'=b-1)"),)),
        )
    )
    wall = Fragment(guards=(("east", "!(x=1)"), ("north", "false")))
    text = assemble([drone, battery, wall]).render()
    assert "[east] x<3 & !(x=1) -> (x'=x+1);" in text
    assert "[east] b>0 -> (b'=b-1);" in text
    assert "north" not in text  # conjuncts for actions no module has are dropped


@pytest.mark.parametrize("encoding", ["lean", "seed"])
def test_models_are_prism_shaped(encoding: str) -> None:
    model = build_model(demo_world(), encoding=encoding)
    text = model.text
    assert (
        text.splitlines()[[ln.startswith("//") for ln in text.splitlines()].index(False)] == "mdp"
    )
    commands = [ln.strip() for ln in text.splitlines() if "->" in ln]
    assert commands and all(re.match(r"^\[[A-Za-z_]\w*\] ", c) for c in commands)
    assert re.search(r'^label "goal" = ', text, re.M)
    assert 'rewards "moves"' in text and "endrewards" in text
    for m in re.finditer(r"(\w+) : \[(-?\d+)\.\.(-?\d+)\] init (-?\d+);", text):
        assert int(m[2]) <= int(m[4]) <= int(m[3]), m[0]
    assert model.objective == 'R{"moves"}min=? [ F "goal" ]'
    assert 'Pmax=? [ F "goal" ]' in model.properties_text


def test_lean_moves_are_named() -> None:
    text = build_model(demo_world()).text
    for action in ("north", "south", "east", "west", "up", "down"):
        assert f"[{action}] " in text
    assert set(build_model(demo_world()).move_actions) == set(MOVE_ACTIONS)


def test_seed_encoding_reproduces_section_10() -> None:
    text = build_model(demo_world(), encoding="seed").text
    for line in (
        "const int max_x = 76;",
        "const int max_y = 53;",
        "const int max_z = 29;",
        "step : [1..2] init 1;",
        "x_pos : [0..76] init 40;",
        "y_pos : [0..53] init 51;",
        "z_pos : [0..29] init 2;",
        "[change_pos] (step = 1)&(x_pos + 1 < max_x) -> (x_pos' = x_pos + 1)&(step' = 2);",
        "[change_pos] (step = 1)&(z_pos - 1 >= 0) -> (z_pos' = z_pos - 1)&(step' = 2);",
        "[check] (step = 2) -> (step' = 1);",
        "const int obj_0_min_x = 24;",
        "const int obj_0_min_y = 5;",
        "const int obj_0_max_x = 38;",
        "const int obj_0_max_y = 30;",
        "const int obj_0_max_z = 11;",
        "module obj_0",
        "formula goal = (x_pos=70 & y_pos=42 & z_pos=2);",
    ):
        assert line in text, line
    assert re.search(
        r"\[check\] !\(\(x_pos >= obj_0_min_x\)&.*\(z_pos <= obj_0_max_z\)\) -> true;", text
    )


def test_model_files_are_written(tmp_path: Path) -> None:
    model = build_model(demo_world())
    pm, props = model.write(tmp_path)
    assert pm.read_text() == model.text
    assert props.read_text().splitlines()[0] == model.objective


# -- obstacles ---------------------------------------------------------------------------


@settings(max_examples=60)
@given(
    st.lists(
        st.tuples(st.tuples(*[st.integers(0, 6)] * 3), st.tuples(*[st.integers(0, 3)] * 3)).map(
            lambda t: IndexBox(t[0], tuple(a + d for a, d in zip(t[0], t[1], strict=True)))
        ),
        max_size=6,
    )
)
def test_coalesce_keeps_the_union(boxes: list[IndexBox]) -> None:
    merged = coalesce(boxes)
    assert len(merged) <= len(set(boxes))
    union = {p for b in boxes for p in b.points()}
    assert {p for b in merged for p in b.points()} == union


def test_adjacent_boxes_merge_into_one() -> None:
    a = IndexBox((0, 0, 0), (2, 3, 1))
    b = IndexBox((3, 0, 0), (5, 3, 1))
    inner = IndexBox((1, 1, 0), (1, 2, 1))
    assert coalesce([a, b, inner]) == [IndexBox((0, 0, 0), (5, 3, 1))]


@settings(max_examples=40)
@given(case=world_cases(max_boxes=5))
def test_blocked_boxes_follow_the_box_to_grid_rule(case: dict) -> None:
    world = make_world(case)
    mask = blocked_mask(case["shape"], (0.0, 0.0, 0.0), ALPHA, case["boxes"])
    covered = {p for b in blocked_boxes(world) for p in b.points()}
    assert covered == {tuple(int(c) for c in p) for p in zip(*mask.nonzero(), strict=True)}


@settings(max_examples=30)
@given(case=world_cases(max_boxes=4))
def test_lean_state_space_is_the_reachable_free_points(tmp_path_factory, case: dict) -> None:
    world = make_world(case)
    mask = blocked_mask(case["shape"], (0.0, 0.0, 0.0), ALPHA, case["boxes"])
    vals, _ = storm_states(build_model(world).text, tmp_path_factory.mktemp("m"))
    states = {(v["x"], v["y"], v["z"]) for v in vals}
    assert states == set(bfs_distances(mask, case["start"]))


@settings(max_examples=20)
@given(case=world_cases(max_boxes=4))
def test_seed_free_states_are_the_reachable_free_points(tmp_path_factory, case: dict) -> None:
    # In the seed encoding, step 1 states are the points the drone stands on after a check.
    world = make_world(case)
    mask = blocked_mask(case["shape"], (0.0, 0.0, 0.0), ALPHA, case["boxes"])
    vals, _ = storm_states(build_model(world, encoding="seed").text, tmp_path_factory.mktemp("m"))
    states = {(v["x_pos"], v["y_pos"], v["z_pos"]) for v in vals if v["step"] == 1}
    assert states == set(bfs_distances(mask, case["start"]))


def test_check_model_follows_the_path(tmp_path: Path) -> None:
    world = demo_world()
    path = [(40, 51, 2), (41, 51, 2), (41, 50, 2), (41, 50, 3)]
    model = build_check_model(world, path)
    assert (
        "[north] wp=0" in model.text and "[west] wp=1" in model.text and "[up] wp=2" in model.text
    )
    vals, _ = storm_states(model.text, tmp_path)
    assert sorted((v["wp"], (v["x"], v["y"], v["z"])) for v in vals) == list(enumerate(path))


def test_check_model_rejects_jumps() -> None:
    with pytest.raises(ValueError, match="not one unit move"):
        build_check_model(demo_world(), [(40, 51, 2), (42, 51, 2)])
