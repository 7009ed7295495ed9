"""One rule for which obstacles matter: a box is in the world when it blocks a grid point.

The oracle here walks every grid point and applies the box-to-grid rule (floor the
inflated lower corner, ceil the upper) itself; discovery must keep exactly the boxes
that block one, wherever the box lies, and say in the log which it left out.
"""

from __future__ import annotations

import json
import logging
import math
from itertools import product

from hypothesis import given
from hypothesis import strategies as st

from verifly.cli.main import main
from verifly.discovery import file_boxes, matters, mission_margin
from verifly.scenario import load_scenario, scenario_from_dict
from verifly.scenarios import resolve
from verifly.world import Box
from verifly.worldbuild import discover_world

BASE = {
    "discretization_factor": 100,
    "x_0": 0, "y_0": 0, "z_0": 0, "x_max": 600, "y_max": 400, "z_max": 300,
    "start_x": 100, "start_y": 200, "start_z": 0, "goal_x": 500, "goal_y": 200, "goal_z": 0,
    "sim": {"drone_radius": 30},
}  # fmt: skip


def blocks_a_point(sc, box: Box) -> bool:  # type: ignore[no-untyped-def]
    """Brute force: some grid point lies in the inflated box's floor..ceil index range."""
    m = mission_margin(sc)
    s = sc.box_safety_scaling
    alpha, origin = sc.discretization_factor, sc.origin
    lo, hi = [], []
    for a in range(3):
        c, half = (box.min[a] + box.max[a]) / 2, (box.max[a] - box.min[a]) * s / 2 + m
        lo.append(math.floor((c - half - origin[a]) / alpha))
        hi.append(math.ceil((c + half - origin[a]) / alpha))
    shape = [math.floor((u - o) / alpha) for o, u in zip(origin, sc.upper, strict=True)]
    return any(
        all(lo[a] <= p[a] <= hi[a] for a in range(3)) for p in product(*(range(n) for n in shape))
    )


@given(
    lo=st.tuples(*[st.floats(-500, 900, allow_nan=False)] * 3),
    size=st.tuples(*[st.floats(1, 300, allow_nan=False)] * 3),
    scaling=st.floats(1.0, 1.5),
    margin=st.floats(0, 60),
)
def test_discovery_keeps_exactly_the_boxes_that_block_a_point(lo, size, scaling, margin) -> None:  # type: ignore[no-untyped-def]
    box = {"name": "TemplateCube_x", "min": list(lo),
           "max": [a + b for a, b in zip(lo, size, strict=True)]}  # fmt: skip
    data = {**BASE, "box_safety_scaling": scaling, "safety_margin": margin, "objects": [box]}
    try:
        sc = scenario_from_dict(data)
    except Exception:  # the box covers the start or the goal: not this test's business
        return
    b = Box(box["min"], box["max"])
    want = blocks_a_point(sc, b)
    assert matters(b, sc) is want
    assert ("TemplateCube_x" in file_boxes(sc)) is want
    found = discover_world(sc, "scene", ground=False)
    assert ("TemplateCube_x" in found.world.names.values()) is want
    assert bool(found.world.blocked.any()) is want


def test_a_wall_just_past_the_face_blocks_the_boundary_row() -> None:
    sc = load_scenario(resolve("edge_wall"))
    found = discover_world(sc)
    names = set(found.world.names.values())
    assert "TemplateCube_Rounded_outside" in names
    # The wall lies wholly at y < 0, outside the box of operation, yet row y = 0 is blocked.
    assert all(v < 0 for v in (found.boxes["TemplateCube_Rounded_outside"].max[1],))
    assert found.world.blocked[:, 0, :].all()


def test_a_box_that_blocks_nothing_is_left_out_and_logged(caplog) -> None:  # type: ignore[no-untyped-def]
    far = {"name": "TemplateCube_far", "min": [-600, 0, 0], "max": [-300, 400, 300]}
    sc = scenario_from_dict({**BASE, "objects": [far]})
    with caplog.at_level(logging.INFO, logger="verifly.discovery"):
        found = discover_world(sc, "scene", ground=False)
    assert "TemplateCube_far" not in found.world.names.values()
    assert any("TemplateCube_far blocks no grid point" in r.getMessage() for r in caplog.records)


def test_plan_json_lists_the_outside_wall_and_avoids_its_row(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    code = main(["plan", "edge_wall", "--json", "--out", str(tmp_path / "p")])
    doc = json.loads(capsys.readouterr().out)
    assert code == 0
    assert "TemplateCube_Rounded_outside" in doc["world"]["objects"]
    assert all(p[1] != 0 for p in doc["path"])


def test_gusts_grow_the_margin() -> None:
    """In the simulator's gusts the drone strays further from its lines (measured in
    bench_safety.py): the tolerance, and with it the margin, grows, so a 1 m corridor
    that a 30 cm drone flies in calm air is closed to it in 2 m/s gusts."""
    import tomllib
    from pathlib import Path

    from verifly.discovery import tracking_tolerance_cm
    from verifly.worldbuild import world_for

    corridor = Path(__file__).parent / "data" / "sweep_corridor.toml"
    data = tomllib.loads(corridor.read_text(encoding="utf-8"))
    calm = scenario_from_dict(data)
    gusty = scenario_from_dict({**data, "sim": {"wind": {"gust": 2.0}}})
    assert tracking_tolerance_cm(calm) == 10.0
    assert tracking_tolerance_cm(gusty) > tracking_tolerance_cm(calm) + 50.0
    assert mission_margin(gusty) > mission_margin(calm)
    start = world_for(calm).start_index
    assert world_for(calm).is_free(start)
    assert not world_for(gusty).is_free(start)
