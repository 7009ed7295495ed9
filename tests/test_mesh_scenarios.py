"""Meshes and point clouds in scenarios: they become boxes that every command sees.

The boxes are whole grid cells meeting the solid (`verifly.meshes.cell_boxes`), so they
cover it physically and block every grid point within a step of it, and nothing more
than two steps away. The oracles here are the test's own: an exact L-infinity distance
to each primitive (a small linear programme), a breadth-first search over the world's
free points, and surface samples that must lie in the simulator's boxes.
"""

from __future__ import annotations

import shutil
import tomllib
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import trimesh
from scipy.optimize import linprog

import verifly
from verifly.cli.main import main
from verifly.meshes import blocked_by_mesh, blocked_by_points, load_mesh
from verifly.scenario import Scenario, load_scenario
from verifly.scenarios import large_dir, large_names, resolve
from verifly.sim.scene import Scene
from verifly.world import World, unreal_to_ned
from verifly.worldbuild import world_for

ALPHA = 50.0  # cm; the drone's radius plus tracking tolerance fit in a step: margin 0

BASE = {
    "discretization_factor": ALPHA,
    "x_0": 0.0, "y_0": 0.0, "z_0": 0.0,
    "x_max": 1000.0, "y_max": 1000.0, "z_max": 500.0,
    "start_x": 0.0, "start_y": 0.0, "start_z": 0.0,
    "goal_x": 950.0, "goal_y": 950.0, "goal_z": 0.0,
}  # fmt: skip


def primitives() -> list[tuple[np.ndarray, np.ndarray]]:
    """(transform, extents) of each box of the test city, in centimetres."""

    def at(centre: tuple[float, float, float], rot: np.ndarray | None = None) -> np.ndarray:
        t = np.eye(4) if rot is None else rot.copy()
        t[:3, 3] = centre
        return t

    rz = trimesh.transformations.rotation_matrix(0.6, [0, 0, 1])
    tilt = rz @ trimesh.transformations.rotation_matrix(0.3, [1, 0, 0])
    return [
        (at((230, 350, 200)), np.array([60.0, 700, 400])),  # a wall from y = 0
        (at((537.5, 650, 150)), np.array([75.0, 700, 400])),  # reaching below the ground
        (at((750, 150, 140)), np.array([100.0, 100, 80])),  # floating
        (at((350, 820, 160), tilt), np.array([150.0, 120, 260])),  # turned and tilted
    ]


def city_mesh() -> trimesh.Trimesh:
    parts = [trimesh.creation.box(extents=e, transform=t) for t, e in primitives()]
    return trimesh.util.concatenate(parts)


def linf_distance(p: np.ndarray, transform: np.ndarray, extents: np.ndarray) -> float:
    """min |p - q|_inf over q in the box: a linear programme in (u, t), q = R u + c."""
    r, c = transform[:3, :3], transform[:3, 3]
    # minimise t subject to  (R u + c - p)_i <= t  and  -(R u + c - p)_i <= t
    a = np.block([[r, -np.ones((3, 1))], [-r, -np.ones((3, 1))]])
    b = np.concatenate([p - c, c - p])
    bounds = [(-e / 2, e / 2) for e in extents] + [(0, None)]
    res = linprog(np.r_[0, 0, 0, 1.0], A_ub=a, b_ub=b, bounds=bounds, method="highs")
    assert res.status == 0, res.message
    return float(res.fun)


def write_scenario(folder: Path, **keys: Any) -> Path:
    data = {**BASE, **keys}
    lines = []
    for k, v in data.items():
        if isinstance(v, str):
            lines.append(f'{k} = "{v}"')
        elif isinstance(v, (list, tuple)):
            lines.append(f"{k} = [{', '.join(repr(float(x)) for x in v)}]")
        else:
            lines.append(f"{k} = {v!r}")
    path = folder / "scenario.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def bfs_moves(world: World) -> int | None:
    """Fewest unit moves from start to goal over the world's free points."""
    free = ~world.blocked
    start, goal = world.start_index, world.goal_index
    if not (free[start] and free[goal]):
        return None
    dist = {start: 0}
    queue = deque([start])
    while queue:
        p = queue.popleft()
        if p == goal:
            return dist[p]
        for axis in range(3):
            for d in (-1, 1):
                q = list(p)
                q[axis] += d
                t = (q[0], q[1], q[2])
                on_grid = all(0 <= v < n for v, n in zip(t, free.shape, strict=True))
                if on_grid and free[t] and t not in dist:
                    dist[t] = dist[p] + 1
                    queue.append(t)
    return None


def in_some_box(points_ned: np.ndarray, scene: Scene, tol: float = 1e-9) -> np.ndarray:
    lo = np.array([b.min for b in scene.boxes])
    hi = np.array([b.max for b in scene.boxes])
    p = points_ned[:, None, :]
    return ((p >= lo - tol) & (p <= hi + tol)).all(axis=2).any(axis=1)


@pytest.fixture(params=["glb", "obj", "stl"])
def mesh_scenario(request: pytest.FixtureRequest, tmp_path: Path) -> Path:
    city_mesh().export(tmp_path / f"town.{request.param}")
    return write_scenario(tmp_path, objects_file=f"town.{request.param}", mesh_units="cm")


def test_boxes_block_what_the_mesh_blocks_and_none_two_steps_away(mesh_scenario: Path) -> None:
    sc = load_scenario(mesh_scenario)
    assert sc.objects and all(o.name.startswith("town_") for o in sc.objects)
    assert sc.objects[0].name == "town_0001"
    mesh = load_mesh(next(mesh_scenario.parent.glob("town.*")), units="cm")
    world = world_for(sc)
    grid = world.grid
    assert not (blocked_by_mesh(mesh, grid) & ~world.blocked).any()  # a superset
    # and within two steps: distance < 2 alpha is blocked_by_mesh with margin alpha
    assert not (world.blocked & ~blocked_by_mesh(mesh, grid, ALPHA)).any()
    # in exact arithmetic the two are equal (`cell_boxes`); these faces are exact
    assert np.array_equal(world.blocked, blocked_by_mesh(mesh, grid))


def test_the_plan_keeps_a_step_from_the_solid_and_is_shortest(
    mesh_scenario: Path, tmp_path: Path
) -> None:
    plan = verifly.plan(mesh_scenario, out=tmp_path / "run")
    assert plan.reachable and plan.length is not None
    world = world_for(load_scenario(mesh_scenario))
    assert plan.length == bfs_moves(world)
    grid = world.grid
    for index in plan.path:
        p = np.asarray(grid.point(index))
        d = min(linf_distance(p, t, e) for t, e in primitives())
        assert d >= ALPHA - 1e-6, (index, d)


def test_the_simulator_holds_boxes_covering_the_mesh(mesh_scenario: Path) -> None:
    sc = load_scenario(mesh_scenario)
    scene = Scene.from_scenario(sc)
    assert {b.name for b in scene.boxes} == {o.name for o in sc.objects}
    mesh = city_mesh()
    samples, _ = trimesh.sample.sample_surface(mesh, 4000, seed=7)
    inside = np.array([t[:3, 3] for t, _ in primitives()])
    pts = np.vstack([samples, mesh.vertices, inside])
    ned = np.array([unreal_to_ned(tuple(p), sc.start) for p in pts])
    assert in_some_box(ned, scene).all()


def test_a_point_cloud_becomes_the_cells_its_points_are_in(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    points = np.vstack([
        rng.normal((4.0, 5.0, 2.0), 0.4, (300, 3)),  # metres
        rng.uniform((7.0, 1.0, 0.0), (8.0, 3.0, 3.0), (200, 3)),
    ])  # fmt: skip
    np.save(tmp_path / "scan.npy", points)
    sc = load_scenario(write_scenario(tmp_path, point_cloud="scan.npy", mesh_offset=[10, 0, 0]))
    cm = points * 100 + [10, 0, 0]
    boxes = np.array([[*o.min, *o.max] for o in sc.objects])
    held = (cm[:, None, :] >= boxes[None, :, :3]) & (cm[:, None, :] <= boxes[None, :, 3:])
    assert held.all(axis=2).any(axis=1).all()
    cells = {tuple(c) for c in np.floor(cm / ALPHA).astype(int).tolist()}
    volume = ((boxes[:, 3:] - boxes[:, :3]) / ALPHA).prod(axis=1).sum()
    assert round(float(volume)) == len(cells)  # disjoint boxes of exactly those cells
    world = world_for(sc, ground=False)
    assert not (blocked_by_points(cm, world.grid) & ~world.blocked).any()
    assert sc.fly.object_pattern.endswith(r"|scan_\d+")


def test_mesh_keys_convert_the_frame(tmp_path: Path) -> None:
    box = trimesh.creation.box(bounds=[[1, 0, 0], [2, 1, 3]])  # metres, y up
    box.export(tmp_path / "b.glb")
    sc = load_scenario(
        write_scenario(tmp_path, objects_file="b.glb", mesh_up="y", mesh_offset=[0, 500, 0])
    )
    # y up: (x, y, z) -> (x, -z, y): x 100..200, y 500-300..500, z 0..100
    lo = np.min([o.min for o in sc.objects], axis=0)
    hi = np.max([o.max for o in sc.objects], axis=0)
    assert np.allclose(lo, [100, 200, 0]) and np.allclose(hi, [200, 500, 100])


def write_open(p: Path) -> None:
    box = trimesh.creation.box(extents=(1, 1, 1))
    trimesh.Trimesh(box.vertices, box.faces[:-2]).export(p)


@pytest.mark.parametrize(
    ("keys", "make", "says"),
    [
        ({"objects_file": "open.obj"}, ("open.obj", write_open),
         "line 14: objects_file: open.obj: not watertight: 4 open edges"),
        ({"objects_file": "junk.stl"}, ("junk.stl", lambda p: p.write_bytes(b"\x00junk" * 9)),
         "line 14: objects_file: junk.stl: not a mesh"),
        ({"objects_file": "scan.ply"},
         ("scan.ply", lambda p: trimesh.PointCloud(np.eye(3)).export(p)),
         "line 14: objects_file: scan.ply: not a mesh: points but no triangles; use point_cloud"),
        ({"objects_file": "gone.glb"}, None, "line 14: objects_file: gone.glb: no such file"),
        ({"point_cloud": "p.npy"}, ("p.npy", lambda p: np.save(p, np.zeros((3, 2)))),
         "line 14: point_cloud: p.npy: not a point cloud: shape (3, 2)"),
        ({"mesh_units": "cm"}, None, "line 14: mesh_units: applies to a mesh objects_file"),
        ({"objects_file": "b.obj", "mesh_units": "ft"},
         ("b.obj", lambda p: trimesh.creation.box().export(p)), "line 15: mesh_units: Input"),
    ],
)  # fmt: skip
def test_a_bad_file_is_one_line_naming_file_and_key(  # type: ignore[no-untyped-def]
    tmp_path: Path, capsys: pytest.CaptureFixture[str], keys, make, says
) -> None:
    if make is not None:
        make[1](tmp_path / make[0])
    path = write_scenario(tmp_path, **keys)
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith(f"verifly check: error: {path}: {says}"), err


def test_the_same_boxes_for_every_command(mesh_scenario: Path) -> None:
    """check, plan and fly build the world from the scenario's boxes (one loader)."""
    sc = load_scenario(mesh_scenario)
    scene = Scene.from_scenario(sc)
    assert [b.name for b in scene.boxes] == [o.name for o in sc.objects]
    for source in ("scene", "file"):
        world = world_for(sc, source)
        assert sorted(world.names.values()) == sorted(o.name for o in sc.objects)


# -- the bundled city -----------------------------------------------------------------------
def coarse_city(folder: Path, alpha: float, extra: tuple[str, ...] = ()) -> Scenario:
    """The bundled city at a coarser step. At 5 or 10 m the streets close (a street is
    free only where wider than two steps), so start and goal move to the corners of the
    ring road, on the lowest grid layer (3 m up)."""
    src = large_dir()
    shutil.copy(src / "city.glb", folder / "city.glb")
    text = (src / "city.toml").read_text()
    z = tomllib.loads(text)["start_z"]
    keys = {"discretization_factor": alpha, "z_0": z, "goal_z": z,
            "start_x": 1000.0, "start_y": 1000.0, "goal_x": 99000.0, "goal_y": 99000.0}  # fmt: skip
    lines = [
        next((f"{k} = {v!r}" for k, v in keys.items() if line.startswith(f"{k} =")), line)
        for line in text.splitlines()
    ]
    (folder / "city.toml").write_text("\n".join([*lines, *extra]) + "\n")
    return load_scenario(folder / "city.toml")


def test_the_city_is_bundled_and_checks(tmp_path: Path) -> None:
    sc = coarse_city(tmp_path, 500.0)
    assert len(sc.objects) >= 400
    assert (large_dir() / "city.glb").stat().st_size < 4_000_000
    assert large_names() == ["city"] and resolve("city") == large_dir() / "city.toml"


def test_fly_across_the_coarse_city(tmp_path: Path) -> None:
    # 196 moves of 10 m, kept short: a quicker drone (12 m/s, 10 m/s^2), a coarser
    # physics step (48 cm per step at full speed, far inside the 10 m grid) and a scene
    # read every 5 s, not every 0.2 s (reading 938 objects is the flight's main cost)
    quick = ("[sim]", "max_speed = 12.0", "max_acceleration = 10.0", "physics_step = 0.04",
             "[fly]", "velocity = 10.0", "poll_interval = 5.0")  # fmt: skip
    sc = coarse_city(tmp_path, 1000.0, quick)
    result = verifly.fly(sc.source, clock_speed=20, out=tmp_path / "fly")
    assert result.outcome == "goal", result
