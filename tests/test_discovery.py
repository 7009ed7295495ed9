"""Obstacle discovery: scene cubes with known poses and scales, merging, inflation, voxels.

The expected boxes are computed here from the poses and scales the test chose (a Blocks
cube is a 1 m cube scaled about its centre), never taken from the code under test.
"""

from __future__ import annotations

import itertools
import random

import numpy as np
import pytest

from verifly.discovery import (
    TRACKING_TOLERANCE_CM,
    SceneSource,
    VoxelSource,
    diff,
    file_boxes,
    merge_close,
    mission_margin,
    mission_world,
    populate,
    voxel_runs,
)
from verifly.scenario import scenario_from_dict
from verifly.sim import Scene, SceneBox, Simulator
from verifly.simclient import AirSimClient
from verifly.world import Box

pytestmark = pytest.mark.timeout(60)

START_CM = (1000.0, 1000.0, 200.0)


def scenario(**extra: object) -> object:
    base: dict[str, object] = {
        "discretization_factor": 100,
        "x_0": 0, "y_0": 0, "z_0": 0,
        "x_max": 4000, "y_max": 3000, "z_max": 1500,
        "start_x": START_CM[0], "start_y": START_CM[1], "start_z": START_CM[2],
        "goal_x": 3500, "goal_y": 2500, "goal_z": 200,
    }  # fmt: skip
    base.update(extra)
    return scenario_from_dict(base)


def ned_centre(unreal_cm: tuple[float, float, float]) -> tuple[float, float, float]:
    """Where AirSim reports a centre given in Unreal cm (world NED m from the start)."""
    return (
        (unreal_cm[0] - START_CM[0]) / 100.0,
        (unreal_cm[1] - START_CM[1]) / 100.0,
        -(unreal_cm[2] - START_CM[2]) / 100.0,
    )


def expected_box(centre_cm: tuple[float, float, float], scale: tuple[float, float, float]) -> Box:
    half = [s * 100.0 / 2 for s in scale]
    return Box(
        tuple(c - h for c, h in zip(centre_cm, half, strict=True)),  # type: ignore[arg-type]
        tuple(c + h for c, h in zip(centre_cm, half, strict=True)),  # type: ignore[arg-type]
    )


def close(a: Box, b: Box, tol: float = 1e-6) -> bool:
    return all(abs(p - q) <= tol for p, q in zip((*a.min, *a.max), (*b.min, *b.max), strict=True))


CUBES = {
    # name: (centre in Unreal cm, scale)
    "TemplateCube_Rounded_1": ((2000.0, 1500.0, 400.0), (2.0, 3.0, 4.0)),
    "TemplateCube_Rounded_2": ((3000.0, 500.0, 150.0), (1.0, 1.0, 3.0)),
    "Cube_7": ((800.0, 2600.0, 600.0), (0.5, 4.0, 12.0)),
    "Sphere_1": ((1500.0, 1500.0, 500.0), (1.0, 1.0, 1.0)),  # not a cube: ignored
    "TemplateCube_Rounded_far": ((9000.0, 9000.0, 200.0), (1.0, 1.0, 1.0)),  # out of bounds
}


@pytest.fixture()
def cube_sim():  # type: ignore[no-untyped-def]
    boxes = tuple(SceneBox(n, ned_centre(c), s) for n, (c, s) in CUBES.items())
    with Simulator(Scene(boxes=boxes), port=0) as sim:
        client = AirSimClient(port=sim.port, rpc_timeout=5)
        try:
            yield sim, client
        finally:
            client.close()


def test_scene_cubes_become_boxes_from_pose_and_scale(cube_sim) -> None:  # type: ignore[no-untyped-def]
    _sim, client = cube_sim
    found = SceneSource(scenario()).read(client)
    assert set(found) == {"TemplateCube_Rounded_1", "TemplateCube_Rounded_2", "Cube_7"}
    for name, box in found.items():
        centre, scale = CUBES[name]
        assert close(box, expected_box(centre, scale)), name


def test_pattern_selects_objects(cube_sim) -> None:  # type: ignore[no-untyped-def]
    _sim, client = cube_sim
    sc = scenario(fly={"object_pattern": "Cube_.*"})
    assert set(SceneSource(sc).read(client)) == {"Cube_7"}


def test_object_just_outside_kept_when_its_margin_reaches_in(cube_sim) -> None:  # type: ignore[no-untyped-def]
    sim, client = cube_sim
    # Its face is 20 cm beyond x_max = 4000; a 120 cm drone on a 100 cm grid needs a
    # 30 cm margin (radius + tracking tolerance - grid clearance), which reaches in.
    with sim.world.lock:
        sim.world.spawn(
            "Cube_edge", SceneBox("Cube_edge", ned_centre((4070.0, 1500.0, 300.0)), (1.0, 1.0, 1.0))
        )
        sim.world.spawn(
            "Cube_out", SceneBox("Cube_out", ned_centre((4200.0, 1500.0, 300.0)), (1.0, 1.0, 1.0))
        )
    found = SceneSource(scenario(sim={"drone_radius": 120})).read(client)
    assert "Cube_edge" in found and "Cube_out" not in found


def test_merging_by_centre_distance_is_single_linkage_and_order_free() -> None:
    a = Box((0, 0, 0), (100, 100, 100))  # centre (50, 50, 50)
    b = Box((150, 0, 0), (250, 100, 100))  # centre 150 cm from a's
    c = Box((300, 0, 0), (400, 100, 100))  # 150 from b, 300 from a: joins through b
    d = Box((2000, 0, 0), (2100, 100, 100))
    boxes = {"a": a, "b": b, "c": c, "d": d}
    merged = merge_close(boxes, 160.0)
    assert set(merged) == {"a+b+c", "d"}
    assert close(merged["a+b+c"], Box((0, 0, 0), (400, 100, 100)))
    assert merge_close(boxes, 150.0) == {n: boxes[n] for n in sorted(boxes)}  # "closer than"
    for order in itertools.permutations(boxes):
        assert merge_close({n: boxes[n] for n in order}, 160.0) == merged
    assert merge_close(boxes, 0.0) == {n: boxes[n] for n in sorted(boxes)}


def test_merging_of_scene_objects(cube_sim) -> None:  # type: ignore[no-untyped-def]
    sim, client = cube_sim
    with sim.world.lock:  # a second cube 150 cm beside TemplateCube_Rounded_2
        sim.world.spawn(
            "TemplateCube_Rounded_3",
            SceneBox("TemplateCube_Rounded_3", ned_centre((3150.0, 500.0, 150.0)), (1.0, 1.0, 3.0)),
        )
    found = SceneSource(scenario(fly={"merging_distance": 200.0})).read(client)
    assert "TemplateCube_Rounded_2+TemplateCube_Rounded_3" in found
    union = found["TemplateCube_Rounded_2+TemplateCube_Rounded_3"]
    assert close(union, Box((2950.0, 450.0, 0.0), (3200.0, 550.0, 300.0)))


def test_inflation_margin_covers_the_drone_radius() -> None:
    # A 100 cm grid keeps free segments >= 100 cm from boxes: a 45 cm drone needs no more.
    sc = scenario(safety_margin=10.0, sim={"drone_radius": 45.0}, box_safety_scaling=1.5)
    assert mission_margin(sc) == 10.0
    # A drone wider than the grid's clearance gets the shortfall (radius + tolerance - alpha).
    wide = scenario(sim={"drone_radius": 150.0})
    assert mission_margin(wide) == pytest.approx(150.0 + TRACKING_TOLERANCE_CM - 100.0)
    world = mission_world(wide)
    box = Box((2000, 1000, 200), (2200, 1200, 400))  # 2 m cube, centre (2100, 1100, 300)
    populate(world, {"cube": box})
    m = 150.0 + TRACKING_TOLERANCE_CM - 100.0
    lo, hi = 2000 - m, 2200 + m
    blocked_x = [i for i in range(world.shape[0]) if world.blocked[i, 11, 3]]
    assert blocked_x == list(range(int(np.floor(lo / 100)), int(np.ceil(hi / 100)) + 1))
    # Every free point of that world is at least radius + tolerance from the box.
    free = np.argwhere(~world.blocked)
    pts = free * 100.0
    d = np.sqrt(
        sum(
            np.maximum(
                0, np.maximum(np.array(box.min)[k] - pts[:, k], pts[:, k] - np.array(box.max)[k])
            )
            ** 2
            for k in range(3)
        )
    )
    assert d.min() >= 150.0 + TRACKING_TOLERANCE_CM - 1e-9
    # And the scenario's own margin wins when it is the larger one.
    assert mission_margin(scenario(safety_margin=80.0)) == 80.0


def test_file_source_uses_the_scenarios_objects() -> None:
    sc = scenario(
        objects=[
            {"name": "tower", "min": [500, 500, 0], "max": [900, 900, 800]},
            {"name": "away", "min": [9000, 9000, 0], "max": [9100, 9100, 100]},
        ]
    )
    assert file_boxes(sc) == {"tower": Box((500, 500, 0), (900, 900, 800))}


def test_diff_reports_added_moved_removed() -> None:
    a, b = Box((0, 0, 0), (1, 1, 1)), Box((5, 5, 5), (6, 6, 6))
    old = {"keep": a, "move": a, "gone": a}
    new = {"keep": a, "move": b, "new": b}
    got = [(c.action, c.name) for c in diff(old, new)]
    assert got == [("removed", "gone"), ("moved", "move"), ("added", "new")]
    jitter = Box((0.1, 0, 0), (1.1, 1, 1))  # pose noise under half a centimetre
    assert diff({"x": a}, {"x": jitter}) == []


def test_voxel_runs_cover_exactly_the_occupied_cells() -> None:
    rng = random.Random(7)
    for _ in range(20):
        occ = np.zeros((7, 6, 5), dtype=bool)
        for _ in range(rng.randint(0, 5)):
            lo = [rng.randrange(n) for n in occ.shape]
            hi = [min(n - 1, v + rng.randrange(3)) for v, n in zip(lo, occ.shape, strict=True)]
            occ[lo[0] : hi[0] + 1, lo[1] : hi[1] + 1, lo[2] : hi[2] + 1] = True
        covered = np.zeros_like(occ, dtype=int)
        for (i0, j0, k0), (i1, j1, k1) in voxel_runs(occ):
            covered[i0 : i1 + 1, j0 : j1 + 1, k0 : k1 + 1] += 1
        assert np.array_equal(covered > 0, occ)
        assert covered.max(initial=0) <= 1  # disjoint


def test_voxel_grid_gives_the_same_boxes_as_the_scene(tmp_path) -> None:  # type: ignore[no-untyped-def]
    # Cubes with whole-metre faces fill whole 1 m cells, so the voxel grid sees them exactly.
    cubes = {
        "Cube_a": ((2000.0, 1550.0, 400.0), (2.0, 3.0, 4.0)),
        "Cube_b": ((3050.0, 550.0, 150.0), (1.0, 1.0, 3.0)),
    }
    boxes = tuple(SceneBox(n, ned_centre(c), s) for n, (c, s) in cubes.items())
    sc = scenario()
    # The simulator writes voxel grids only inside its output folder.
    with Simulator(Scene(boxes=boxes), port=0, out_dir=tmp_path) as sim:
        client = AirSimClient(port=sim.port, rpc_timeout=10)
        try:
            voxel = VoxelSource(sc, tmp_path / "grid.binvox").read(client)
            scene = SceneSource(sc).read(client)
        finally:
            client.close()
    assert (tmp_path / "grid.binvox").exists()
    got = sorted((b.min, b.max) for b in voxel.values())
    want = sorted((b.min, b.max) for b in scene.values())
    assert len(got) == len(want)
    for (gmin, gmax), (wmin, wmax) in zip(got, want, strict=True):
        assert np.allclose(gmin, wmin, atol=1e-6) and np.allclose(gmax, wmax, atol=1e-6)
    # The blocked masks agree too.
    w1, w2 = mission_world(sc), mission_world(sc)
    populate(w1, voxel)
    populate(w2, scene)
    assert np.array_equal(w1.blocked, w2.blocked)


def test_nan_pose_is_skipped(cube_sim) -> None:  # type: ignore[no-untyped-def]
    sim, client = cube_sim
    src = SceneSource(scenario())
    # An object listed but gone by the time its pose is asked for answers NaN.
    real_list = client.list_objects

    def listing(pattern: str) -> list[str]:
        return [*real_list(pattern), "TemplateCube_Rounded_ghost"]

    client.list_objects = listing  # type: ignore[method-assign]
    found = src.read(client)
    assert "TemplateCube_Rounded_ghost" not in found
    assert src.skipped == ["TemplateCube_Rounded_ghost"]
