"""Meshes and point clouds on the grid: `verifly.meshes` against an oracle written here.

The rule: a grid point is blocked when its L-infinity distance to the solid (interior
plus surface) is less than ``alpha + margin``. The oracle computes that distance its own
way, not by separating axes: it samples each triangle on a barycentric lattice fine
enough that every point of the triangle is within ``step`` (L-infinity) of a sample, and
asks a k-d tree for the nearest sample (``d <= d_sampled <= d + step``); it decides
inside by the generalised winding number (solid angles), not by rays or parity. So a
point with ``d_sampled < r`` or inside must be blocked, one with ``d_sampled >= r + step``
and outside must be free, and only the thin band between is not asserted.

Exact cases (boxes, points) are compared bit for bit with `World`'s box-to-grid rule,
on dyadic coordinates where the arithmetic of both is exact and faces fall on grid
points.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from verifly.errors import ScenarioError
from verifly.meshes import blocked_by_mesh, blocked_by_points, load_mesh, load_point_cloud
from verifly.model.regions import IndexBox, mask_boxes
from verifly.world import Box, Grid, World

FEW = settings(max_examples=12)


# -- the oracle ---------------------------------------------------------------------------
def surface_samples(tri: np.ndarray, step: float) -> np.ndarray:
    """Points on the triangles with every surface point within `step` (L-inf) of one.

    The lattice ``v0 + (i e1 + j e2) / n`` (i + j <= n) cuts a triangle into small copies
    scaled by 1/n whose corners are samples; a point of a small triangle is no farther
    from any of its corners than the small triangle's longest edge (distance to a corner
    is convex, so its maximum is at a corner), which is ``longest / n <= step``.
    """
    out = []
    for a, b, c in tri:
        longest = max(np.abs(b - a).max(), np.abs(c - b).max(), np.abs(a - c).max())
        n = max(1, math.ceil(longest / step))
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        keep = i + j <= n
        i, j = i[keep] / n, j[keep] / n
        out.append(a + i[:, None] * (b - a) + j[:, None] * (c - a))
    return np.concatenate(out)


def winding(points: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Generalised winding number of each point (Van Oosterom and Strackee's solid angle)."""
    a = tri[None, :, 0] - points[:, None]
    b = tri[None, :, 1] - points[:, None]
    c = tri[None, :, 2] - points[:, None]
    la, lb, lc = (np.linalg.norm(v, axis=2) for v in (a, b, c))
    det = np.einsum("pti,pti->pt", a, np.cross(b, c))
    dot = lambda u, v: np.einsum("pti,pti->pt", u, v)  # noqa: E731
    den = la * lb * lc + dot(a, b) * lc + dot(a, c) * lb + dot(b, c) * la
    return np.asarray(2 * np.arctan2(det, den).sum(axis=1) / (4 * np.pi))


def grid_points(grid: Grid) -> np.ndarray:
    idx = np.stack(np.meshgrid(*(np.arange(n) for n in grid.shape), indexing="ij"), axis=-1)
    return np.asarray(grid.origin) + grid.alpha * idx.reshape(-1, 3).astype(np.float64)


def check_against_oracle(mesh: trimesh.Trimesh, grid: Grid, margin: float) -> float:
    assert mesh.is_watertight
    got = blocked_by_mesh(mesh, grid, margin).reshape(-1)
    tri = np.asarray(mesh.vertices)[np.asarray(mesh.faces)]
    pts = grid_points(grid)
    step = 0.03 * grid.alpha
    samples = surface_samples(tri, step)
    _, nearest = cKDTree(samples).query(pts, p=np.inf)
    dist = np.abs(samples[nearest] - pts).max(axis=1)  # the tree's own distance may round
    inside = np.abs(winding(pts, tri)) > 0.5
    r = grid.alpha + margin
    eps = 1e-9 * grid.alpha  # the samples themselves are rounded off the triangle
    must = inside | (dist < r - eps)
    must_not = ~inside & (dist >= r + step + eps)
    assert not (got & must_not).any(), f"should be free: {pts[got & must_not][:5]}"
    assert got[must].all(), f"should be blocked: {pts[must & ~got][:5]}"
    return float((~must & ~must_not).mean())  # the unasserted band


# -- random meshes ------------------------------------------------------------------------
def fraction() -> st.SearchStrategy[float]:
    """Offsets that put faces on grid points (quarters) as well as anywhere between."""
    return st.one_of(st.sampled_from([0.0, 0.25, 0.5]), st.floats(0, 1))


@st.composite
def grids(draw: st.DrawFn) -> tuple[Grid, float]:
    alpha = draw(st.sampled_from([1.0, 0.5, 2.0]) | st.floats(0.4, 2.5))
    origin = tuple(-draw(fraction()) * alpha for _ in range(3))
    shape = tuple(draw(st.integers(3, 9)) for _ in range(3))
    margin = draw(st.sampled_from([0.0, 0.0, 0.5 * alpha]) | st.floats(0, alpha))
    return Grid(alpha, (origin[0], origin[1], origin[2]), (shape[0], shape[1], shape[2])), margin


def placed(mesh: trimesh.Trimesh, grid: Grid, draw: st.DrawFn) -> trimesh.Trimesh:
    """The mesh moved to a random place over the grid (partly off it at times)."""
    span = np.asarray(grid.shape) * grid.alpha
    shift = np.asarray(grid.origin) + [draw(st.floats(-0.2, 1.0)) * s for s in span]
    mesh.apply_translation(shift - mesh.bounds[0])
    return mesh


def size(draw: st.DrawFn, grid: Grid) -> float:
    return draw(st.floats(0.3, 4.0)) * grid.alpha


def l_shape(w: float, d: float, cut: float, height: float) -> trimesh.Trimesh:
    """An L (two boxes sharing a face) as one closed prism, not two overlapping boxes."""
    xy = np.array([[0, 0], [w, 0], [w, cut], [cut, cut], [cut, d], [0, d]], dtype=float)
    faces = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 5]])
    return trimesh.creation.extrude_triangulation(xy, faces, height)


@given(data=st.data())
@FEW
def test_box(data: st.DataObject) -> None:
    grid, margin = data.draw(grids())
    extents = [size(data.draw, grid) for _ in range(3)]
    check_against_oracle(
        placed(trimesh.creation.box(extents=extents), grid, data.draw), grid, margin
    )


@given(data=st.data())
@FEW
def test_l_shape(data: st.DataObject) -> None:
    grid, margin = data.draw(grids())
    w, d, height = (size(data.draw, grid) + grid.alpha for _ in range(3))
    cut = data.draw(st.floats(0.2, 0.8)) * min(w, d)
    check_against_oracle(placed(l_shape(w, d, cut, height), grid, data.draw), grid, margin)


@given(data=st.data())
@FEW
def test_torus(data: st.DataObject) -> None:
    grid, margin = data.draw(grids())
    minor = data.draw(st.floats(0.2, 1.2)) * grid.alpha
    major = minor + data.draw(st.floats(0.5, 2.5)) * grid.alpha
    torus = trimesh.creation.torus(major, minor, major_sections=16, minor_sections=8)
    angles = [data.draw(st.floats(0, math.pi)) for _ in range(3)]
    torus.apply_transform(trimesh.transformations.euler_matrix(*angles))
    check_against_oracle(placed(torus, grid, data.draw), grid, margin)


@given(data=st.data())
@FEW
def test_rotated_cube(data: st.DataObject) -> None:
    grid, margin = data.draw(grids())
    cube = trimesh.creation.box(extents=[size(data.draw, grid)] * 3)
    angles = [data.draw(st.sampled_from([0.0, math.pi / 4]) | st.floats(0, math.pi)) for _ in "abc"]
    cube.apply_transform(trimesh.transformations.euler_matrix(*angles))
    check_against_oracle(placed(cube, grid, data.draw), grid, margin)


@given(data=st.data())
@FEW
def test_sphere(data: st.DataObject) -> None:
    grid, margin = data.draw(grids())
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=size(data.draw, grid) / 1.5)
    check_against_oracle(placed(sphere, grid, data.draw), grid, margin)


def test_the_oracle_is_not_vacuous() -> None:
    """A sphere's middle is blocked only through the interior; a far corner is free."""
    grid = Grid(1.0, (0.0, 0.0, 0.0), (9, 9, 9))
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=3.5)
    sphere.apply_translation((4, 4, 4))
    mask = blocked_by_mesh(sphere, grid)
    assert mask[4, 4, 4] and not mask[0, 0, 0]
    assert check_against_oracle(sphere, grid, 0.0) < 0.05


# -- exact agreement with World's box rule ------------------------------------------------
quarters = st.integers(-8, 40).map(lambda k: k / 4)


def box_mesh(lo: np.ndarray, hi: np.ndarray) -> trimesh.Trimesh:
    """A box mesh whose corners are exactly lo and hi (no scaling arithmetic)."""
    mesh = trimesh.creation.box(extents=(1, 1, 1))
    mesh.vertices = np.where(np.asarray(mesh.vertices) < 0, lo, hi)
    return mesh


@given(
    alpha=st.sampled_from([0.5, 1.0, 1.5, 2.0]),
    origin=st.tuples(quarters, quarters, quarters),
    corners=st.lists(st.tuples(quarters, quarters, quarters), min_size=2, max_size=6),
    margin=st.integers(0, 8).map(lambda k: k / 4),
)
def test_boxes_as_meshes_block_what_world_blocks(alpha, origin, corners, margin) -> None:  # type: ignore[no-untyped-def]
    grid = Grid(alpha, origin, (7, 6, 5))
    world = World(grid, origin, origin, 1.0, margin)
    meshes = []
    for a, b in zip(corners[::2], corners[1::2], strict=False):
        lo, hi = np.minimum(a, b), np.maximum(a, b) + 0.25
        world.add_object(Box(tuple(lo), tuple(hi)))
        meshes.append(box_mesh(lo, hi))
    # one file holding overlapping buildings: the winding number keeps them solid
    mesh = trimesh.util.concatenate(meshes)
    assert np.array_equal(blocked_by_mesh(mesh, grid, margin), world.blocked)


@given(
    alpha=st.sampled_from([0.5, 1.0, 1.5, 2.0]),
    origin=st.tuples(quarters, quarters, quarters),
    points=st.lists(st.tuples(quarters, quarters, quarters), min_size=0, max_size=8),
    margin=st.integers(0, 8).map(lambda k: k / 4),
)
def test_points_are_boxes_of_zero_size(alpha, origin, points, margin) -> None:  # type: ignore[no-untyped-def]
    grid = Grid(alpha, origin, (6, 5, 7))
    world = World(grid, origin, origin, 1.0, margin)
    for p in points:
        world.add_object(Box(p, p))
    got = blocked_by_points(np.asarray(points, dtype=float).reshape(-1, 3), grid, margin)
    assert np.array_equal(got, world.blocked)


def test_a_face_on_a_grid_point_blocks_that_point_and_not_the_next() -> None:
    grid = Grid(1.0, (0.0, 0.0, 0.0), (6, 6, 6))
    mask = blocked_by_mesh(box_mesh(np.array([2.0, 2, 2]), np.array([3.0, 3, 3])), grid)
    assert mask[2:4, 2:4, 2:4].all() and mask.sum() == 8
    nudged = blocked_by_mesh(box_mesh(np.array([2.0, 2, 2]), np.array([3.001, 3, 3])), grid)
    assert nudged[4, 2, 2] and nudged.sum() == 12


# -- mask_boxes ---------------------------------------------------------------------------
def cover(boxes: list[IndexBox], shape: tuple[int, ...]) -> np.ndarray:
    count = np.zeros(shape, dtype=int)
    for b in boxes:
        count[b.lo[0] : b.hi[0] + 1, b.lo[1] : b.hi[1] + 1, b.lo[2] : b.hi[2] + 1] += 1
    return count


@given(
    shape=st.tuples(*[st.integers(1, 6)] * 3),
    density=st.floats(0, 1),
    seed=st.integers(0, 2**32 - 1),
)
def test_mask_boxes_cover_the_mask_exactly_once(shape, density, seed) -> None:  # type: ignore[no-untyped-def]
    mask = np.random.default_rng(seed).random(shape) < density
    assert np.array_equal(cover(mask_boxes(mask), shape), mask.astype(int))


def test_mask_boxes_make_a_building_one_box() -> None:
    mask = np.zeros((20, 20, 10), dtype=bool)
    mask[2:7, 3:9, 0:6] = True
    mask[10:12, 10:19, 0:10] = True
    assert mask_boxes(mask) == [IndexBox((2, 3, 0), (6, 8, 5)), IndexBox((10, 10, 0), (11, 18, 9))]


def test_mask_boxes_of_a_mesh_cover_it() -> None:
    grid = Grid(1.0, (0.0, 0.0, 0.0), (12, 12, 12))
    torus = trimesh.creation.torus(4.0, 1.5)
    torus.apply_translation((6, 6, 6))
    mask = blocked_by_mesh(torus, grid)
    boxes = mask_boxes(mask)
    assert np.array_equal(cover(boxes, mask.shape), mask.astype(int))
    assert len(boxes) < mask.sum() / 4


# -- files --------------------------------------------------------------------------------
def test_load_mesh_converts_units_up_axis_and_offset(tmp_path: Path) -> None:
    box = trimesh.creation.box(bounds=[[0, 0, 0], [1, 2, 3]])
    box.export(tmp_path / "box.glb")
    mesh = load_mesh(tmp_path / "box.glb", units="m", up="y", offset=(10, 20, 30))
    # y up: (x, y, z) -> (x, -z, y); metres -> centimetres; then the offset
    assert np.allclose(mesh.bounds, [[10, -280, 30], [110, 20, 230]])
    box.export(tmp_path / "box.stl")
    assert np.allclose(
        load_mesh(tmp_path / "box.stl", units="mm").bounds, [[0, 0, 0], [0.1, 0.2, 0.3]]
    )


def test_load_mesh_concatenates_a_scene(tmp_path: Path) -> None:
    a = trimesh.creation.box(bounds=[[0, 0, 0], [1, 1, 1]])
    b = trimesh.creation.box(bounds=[[3, 0, 0], [4, 1, 1]])
    trimesh.Scene([a, b]).export(tmp_path / "two.glb")
    mesh = load_mesh(tmp_path / "two.glb", units="cm")
    assert len(mesh.faces) == 24 and np.allclose(mesh.bounds, [[0, 0, 0], [4, 1, 1]])


def test_load_point_cloud_formats(tmp_path: Path) -> None:
    pts = np.array([[0.0, 0, 0], [1, 2, 3], [0.5, 0.25, 4]])
    np.save(tmp_path / "p.npy", pts)
    np.savetxt(tmp_path / "p.xyz", pts)
    trimesh.PointCloud(pts).export(tmp_path / "p.ply")
    for name in ("p.npy", "p.xyz", "p.ply"):
        got = load_point_cloud(tmp_path / name, units="m", up="z", offset=(1, 0, 0))
        assert np.allclose(got, pts * 100 + [1, 0, 0]), name


def write_open_box(path: Path) -> None:
    box = trimesh.creation.box(extents=(1, 1, 1))
    trimesh.Trimesh(box.vertices, box.faces[:-2]).export(path)


@pytest.mark.parametrize(
    ("name", "make", "kwargs", "says"),
    [
        ("city.obj", write_open_box, {}, "city.obj: not watertight: 4 open edges; close the mesh"),
        ("empty.obj", lambda p: p.write_text(""), {}, "empty.obj: empty file"),
        ("comments.obj", lambda p: p.write_text("# nothing\n"), {}, "comments.obj: not a mesh"),
        ("noise.stl", lambda p: p.write_bytes(b"\x00\x01garbage" * 7), {}, "noise.stl: not a mesh"),
        ("noise.ply", lambda p: p.write_bytes(b"ply\nformat nonsense\n"), {}, "noise.ply: not a mesh"),
        ("scan.ply", lambda p: trimesh.PointCloud(np.eye(3)).export(p), {},
         "scan.ply: not a mesh: points but no triangles; use point_cloud"),
        ("notes.txt", lambda p: p.write_text("v 0 0 0\n"), {}, "notes.txt: not a mesh file"),
        ("box.obj", lambda p: trimesh.creation.box().export(p), {"units": "ft"},
         "box.obj: unknown units 'ft'"),
        ("box2.obj", lambda p: trimesh.creation.box().export(p), {"up": "x"},
         "box2.obj: unknown up axis 'x'"),
    ],
)  # fmt: skip
def test_bad_mesh_files_name_the_file(tmp_path: Path, name, make, kwargs, says) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / name
    make(path)
    with pytest.raises(ScenarioError) as err:
        load_mesh(path, **kwargs)
    assert str(err.value).startswith(says), str(err.value)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    ("name", "make", "says"),
    [
        ("p.npy", lambda p: np.save(p, np.zeros((4, 2))), "p.npy: not a point cloud: shape (4, 2)"),
        ("e.npy", lambda p: np.save(p, np.zeros((0, 3))), "e.npy: empty point cloud"),
        ("t.xyz", lambda p: p.write_text("1 2 x\n"), "t.xyz: not a point cloud"),
        ("n.xyz", lambda p: p.write_text("1 2 nan\n"), "n.xyz: not a point cloud: a coordinate"),
        ("c.csv", lambda p: p.write_text("1,2,3\n"), "c.csv: not a point cloud file"),
    ],
)  # fmt: skip
def test_bad_point_clouds_name_the_file(tmp_path: Path, name, make, says) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / name
    make(path)
    with pytest.raises(ScenarioError) as err:
        load_point_cloud(path)
    assert str(err.value).startswith(says), str(err.value)


def test_buildings_touching_along_an_edge_are_one_solid(tmp_path: Path) -> None:
    """Merged vertices give the shared edge four triangles: still a closed surface."""
    a, b = (
        box_mesh(np.zeros(3), np.ones(3) * 2),
        box_mesh(np.array([2.0, 2, 0]), np.array([4.0, 4, 2])),
    )
    trimesh.util.concatenate([a, b]).export(tmp_path / "touch.obj")
    mesh = load_mesh(tmp_path / "touch.obj", units="cm")
    assert len(mesh.vertices) == 14  # the two boxes share the edge's two corners
    grid = Grid(0.5, (0.25, 0.25, 0.25), (9, 9, 5))
    world = World(grid, (0, 0, 0), (0, 0, 0))
    world.add_object(Box((0, 0, 0), (2, 2, 2)))
    world.add_object(Box((2, 2, 0), (4, 4, 2)))
    assert np.array_equal(blocked_by_mesh(mesh, grid), world.blocked)


def test_a_flipped_face_is_named(tmp_path: Path) -> None:
    box = trimesh.creation.box()
    faces = np.asarray(box.faces).copy()
    faces[0] = faces[0][::-1]
    trimesh.Trimesh(box.vertices, faces, process=False).export(tmp_path / "flip.obj")
    with pytest.raises(ScenarioError, match=r"^flip.obj: inconsistent winding: 3 edges .*normals"):
        load_mesh(tmp_path / "flip.obj")


def test_an_empty_mesh_blocks_nothing() -> None:
    grid = Grid(1.0, (0.0, 0.0, 0.0), (3, 3, 3))
    empty = trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64))
    assert not blocked_by_mesh(empty, grid).any()
    assert not blocked_by_points(np.zeros((0, 3)), grid).any()


def test_blocked_by_mesh_refuses_an_open_mesh() -> None:
    box = trimesh.creation.box(extents=(1, 1, 1))
    open_box = trimesh.Trimesh(box.vertices, box.faces[:-2])
    with pytest.raises(ValueError, match="open edges"):
        blocked_by_mesh(open_box, Grid(1.0, (0.0, 0.0, 0.0), (3, 3, 3)))


@pytest.mark.parametrize("margin", [-0.5, -0.25, -0.9])
def test_a_negative_margin_shrinks_the_reach_below_a_step(margin: float) -> None:
    """Points closer than alpha + margin (< alpha) are blocked: `cell_boxes` asks -alpha/2."""
    grid = Grid(1.0, (0.0, 0.0, 0.0), (8, 8, 8))
    lo, hi = np.array([2.3, 1.7, 3.0]), np.array([4.6, 5.2, 4.5])
    got = blocked_by_mesh(box_mesh(lo, hi), grid, margin)
    idx = np.indices(grid.shape).reshape(3, -1).T.astype(float)
    dist = np.maximum(np.maximum(lo - idx, idx - hi), 0).max(axis=1)  # L-inf to the box
    assert np.array_equal(got.reshape(-1), dist < 1.0 + margin)


def test_a_margin_of_minus_a_step_is_refused() -> None:
    with pytest.raises(ValueError, match="margin must be finite and > -alpha"):
        blocked_by_mesh(
            box_mesh(np.zeros(3), np.ones(3)), Grid(1.0, (0.0, 0.0, 0.0), (3, 3, 3)), -1.0
        )
