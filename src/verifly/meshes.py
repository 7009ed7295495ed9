"""Worlds from meshes and point clouds: which grid points a solid blocks.

The rule
--------
A grid point ``p`` is blocked by a solid ``S`` (a closed mesh's interior plus its
surface, or a point) when its L-infinity distance to ``S`` is less than ``alpha + m``,
``m`` being the world's safety margin: the open cube of half-width ``alpha + m`` about
``p`` meets ``S``. This is the box-to-grid rule of `verifly.world` carried over to any
solid. For a box ``[lo, hi]`` and margin 0, on one axis with ``u = (x - origin) / alpha``,
index ``i`` is within distance ``< 1`` (grid units) of ``[u_lo, u_hi]`` exactly when
``u_lo - 1 < i < u_hi + 1``, that is ``floor(u_lo) <= i <= ceil(u_hi)``: `Grid.box_range`,
boundary cases included (a face exactly on a grid point blocks that point and not the
next; a face just past it blocks the next one too). A margin is the L-infinity
inflation of the solid by ``m`` (for a box, ``Box.inflated(1, m)``: the box grown by
``m`` on every side), so it adds ``m`` to the distance. `Box.inflated`'s scaling is left
out: scaling a city mesh about its centre moves every building, which has no clear
meaning; scale the file with ``units`` instead.

Bounding ranges are computed in centimetres as `Grid.box_range` computes them
(``floor((v - m - origin) / alpha)``), so a box given as a mesh blocks bit for bit the
points `World` blocks for the same box wherever `Box.inflated`'s centre-and-half-size
arithmetic is exact (whole or dyadic coordinates, as the tests use); elsewhere the two
can differ only for a face within a rounding error of the rule's boundary.

How a mesh is voxelised
-----------------------
1. **Surface.** For each triangle, the points whose open cube meets it. By the
   separating-axis theorem (the cube and the triangle are convex polytopes) the cube
   meets the triangle iff their projections overlap on 13 axes: the three coordinate
   axes, the triangle's normal, and the nine cross products of its edges with the
   coordinate axes. The coordinate axes give the triangle's bounding index range
   (exact, as above); an axis parallel to a coordinate axis repeats one of those and is
   dropped, so axis-aligned faces are decided by the exact range alone. On each column
   ``(x, y)`` of the range, every other axis either bounds ``z`` to an open interval
   (when it has a z component) or passes or fails the whole column, so a triangle
   blocks one interval of ``z`` per column; triangles are batched by the size of their
   column range and the axes they need, so each batch is a handful of numpy ops.
2. **Interior.** A point left free by step 1 is at distance ``>= alpha`` from the
   surface, so it is inside the solid or outside it, and its winding number says which:
   the sum, over the triangles its column crosses above it, of +1 for a triangle facing
   up and -1 for one facing down. It counts the closed parts around the point, so
   buildings concatenated into one file may overlap. Each column is treated as passing
   at ``(x + eps, y + eps^2)`` (simulation of simplicity), so a column through an edge
   or a vertex of the projected mesh counts each crossing once, with every edge
   function computed from its two vertices in one canonical order: the two triangles
   sharing an edge agree on which side the column is. Crossings go into a per-column
   toggle array that is summed from the top down. Exact for closed, consistently wound
   meshes in exact arithmetic; in floating point a column within rounding of a
   projected vertex (not on it) could be miscounted, which no test has met.

Frames: the mesh is in verifly's Unreal frame (centimetres, x forward, y right, z up,
as the scenario's boxes), which `load_mesh` converts to.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import trimesh

from verifly.errors import ScenarioError
from verifly.objectfile import MESH_SUFFIXES
from verifly.world import Box, Grid, Vec3

__all__ = [
    "blocked_by_mesh",
    "blocked_by_points",
    "cell_boxes",
    "load_mesh",
    "load_point_cloud",
    "solid_boxes",
]

UNITS = {"m": 100.0, "cm": 1.0, "mm": 0.1}  # centimetres per unit
UPS = ("z", "y")
CLOUD_SUFFIXES = (".ply", ".npy", ".xyz")
# Elements per batched array (2 MB of float64): big enough that numpy's per-call cost
# vanishes, small enough that a batch's temporaries stay in cache and memory is bounded.
_BATCH = 1 << 18


# -- loading ------------------------------------------------------------------------------
def load_mesh(
    path: str | Path,
    *,
    units: str = "m",
    up: str = "z",
    offset: Sequence[float] = (0.0, 0.0, 0.0),
) -> trimesh.Trimesh:
    """A closed mesh file (OBJ, STL, PLY, glTF/GLB, OFF) in verifly's frame.

    Vertices are scaled from `units` ("m", "cm", "mm") to centimetres; a ``up="y"`` file
    (glTF's convention) is turned to z up by ``(x, y, z) -> (x, -z, y)``, as Blender's
    importer does; `offset` (centimetres, verifly's frame) is added last. Coordinates are
    otherwise taken as given, with no handedness flip. A scene's meshes are concatenated.
    Raises `ScenarioError` naming the file when it is not a mesh, is empty, or is not
    watertight (the interior of an open mesh is undefined; use a point cloud for scans).
    """
    name = Path(path).name
    scale, rotate, shift = _frame(name, units, up, offset)
    if not Path(path).is_file():
        raise ScenarioError(name, ["no such file"])
    if Path(path).suffix.lower() not in MESH_SUFFIXES:
        raise ScenarioError(name, [f"not a mesh file: use one of {', '.join(MESH_SUFFIXES)}"])
    try:
        loaded = trimesh.load(str(path), force="mesh", process=True)
    except Exception as exc:  # trimesh raises anything from ValueError to IndexError
        raise ScenarioError(name, [f"not a mesh: {_first_line(exc)}"]) from exc
    if not isinstance(loaded, trimesh.Trimesh):
        raise ScenarioError(name, [f"not a mesh: it holds a {type(loaded).__name__}"])
    # one vertex per position: texture seams would otherwise read as open edges
    loaded.merge_vertices(merge_tex=True, merge_norm=True)
    if len(loaded.faces) == 0:
        if Path(path).stat().st_size == 0:
            raise ScenarioError(name, ["empty file: no triangles"])
        if isinstance(_load_quietly(path), trimesh.PointCloud):
            raise ScenarioError(name, ["not a mesh: points but no triangles; use point_cloud"])
        raise ScenarioError(name, ["not a mesh: no triangles could be read from it"])
    problem = watertight_problem(loaded)
    if problem is not None:
        hint = "close the mesh or use point_cloud" if "open" in problem else "fix the normals"
        raise ScenarioError(name, [f"{problem}; {hint}"])
    vertices = _to_frame(np.asarray(loaded.vertices, dtype=np.float64), scale, rotate, shift)
    return trimesh.Trimesh(vertices, np.asarray(loaded.faces), process=False)


def load_point_cloud(
    path: str | Path,
    *,
    units: str = "m",
    up: str = "z",
    offset: Sequence[float] = (0.0, 0.0, 0.0),
) -> np.ndarray:
    """An (N, 3) float array of points from .ply, .npy (N x 3) or .xyz (3 text columns).

    Converted as `load_mesh` converts vertices. Raises `ScenarioError` naming the file
    when it holds no points, the wrong shape, or a non-finite coordinate.
    """
    name = Path(path).name
    scale, rotate, shift = _frame(name, units, up, offset)
    p = Path(path)
    if not p.is_file():
        raise ScenarioError(name, ["no such file"])
    suffix = p.suffix.lower()
    try:
        if suffix == ".npy":
            points = np.load(p, allow_pickle=False)
        elif suffix == ".xyz":
            points = np.loadtxt(p, dtype=np.float64, ndmin=2)
        elif suffix == ".ply":
            loaded = trimesh.load(str(p), process=False)
            if not hasattr(loaded, "vertices"):
                raise ValueError(f"it holds a {type(loaded).__name__}")
            points = np.asarray(loaded.vertices)
        else:
            raise ScenarioError(
                name, [f"not a point cloud file: use one of {', '.join(CLOUD_SUFFIXES)}"]
            )
    except ScenarioError:
        raise
    except Exception as exc:
        raise ScenarioError(name, [f"not a point cloud: {_first_line(exc)}"]) from exc
    points = np.asarray(points)
    if points.size == 0:
        raise ScenarioError(name, ["empty point cloud: no points"])
    if points.ndim != 2 or points.shape[1] != 3 or not np.issubdtype(points.dtype, np.number):
        raise ScenarioError(name, [f"not a point cloud: shape {points.shape}, expected (N, 3)"])
    points = points.astype(np.float64)
    if not np.isfinite(points).all():
        raise ScenarioError(name, ["not a point cloud: a coordinate is not finite"])
    return _to_frame(points, scale, rotate, shift)


def watertight_problem(mesh: trimesh.Trimesh) -> str | None:
    """Why a mesh does not bound a solid, or None.

    It bounds one when every edge is run as often one way as the other by its triangles:
    then the winding number is well defined (`_interior`). That is trimesh's watertight
    and winding-consistent, except that an edge may have four triangles, as where two
    buildings of one file touch along a wall's edge.
    """
    faces = np.asarray(mesh.faces, dtype=np.int64)
    a, b = faces.reshape(-1), faces[:, [1, 2, 0]].reshape(-1)
    key = np.minimum(a, b) * max(len(mesh.vertices), 1) + np.maximum(a, b)
    _, edge, uses = np.unique(key, return_inverse=True, return_counts=True)
    balance = np.bincount(edge.reshape(-1), weights=np.where(a < b, 1.0, -1.0))
    open_edges = int((uses == 1).sum())
    if open_edges:
        return f"not watertight: {open_edges} open edges"
    unbalanced = int((balance != 0).sum())
    if unbalanced:
        return f"inconsistent winding: {unbalanced} edges run the same way in two triangles"
    return None


def _frame(
    name: str, units: str, up: str, offset: Sequence[float]
) -> tuple[float, np.ndarray, np.ndarray]:
    problems = []
    if units not in UNITS:
        problems.append(f"unknown units {units!r}: use one of {', '.join(UNITS)}")
    if up not in UPS:
        problems.append(f"unknown up axis {up!r}: use one of {', '.join(UPS)}")
    shift = np.asarray(offset, dtype=np.float64)
    if shift.shape != (3,) or not np.isfinite(shift).all():
        problems.append(f"offset must be three finite numbers, not {offset!r}")
    if problems:
        raise ScenarioError(name, problems)
    rotate = np.eye(3) if up == "z" else np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
    return UNITS[units], rotate, shift


def _to_frame(v: np.ndarray, scale: float, rotate: np.ndarray, shift: np.ndarray) -> np.ndarray:
    return np.asarray((v * scale) @ rotate.T + shift, dtype=np.float64)


def _load_quietly(path: str | Path) -> object:
    try:
        return trimesh.load(str(path), process=False)
    except Exception:
        return None


def _first_line(exc: Exception) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


# -- boxes that cover the solid -----------------------------------------------------------
def solid_boxes(
    path: str | Path,
    grid: Grid,
    *,
    kind: str = "mesh",
    units: str = "m",
    up: str = "z",
    offset: Sequence[float] = (0.0, 0.0, 0.0),
    pad: float = 0.0,
) -> list[Box]:
    """The boxes a scenario gets for a mesh file (`kind="mesh"`) or a scan ("points").

    Loaded by `load_mesh` or `load_point_cloud` (`ScenarioError` naming the file), then
    covered by `cell_boxes`. The one place a scenario turns a file into boxes, so
    `plan`, `fly`, `check` and the simulator all get the same ones.
    """
    load = load_mesh if kind == "mesh" else load_point_cloud
    return cell_boxes(load(path, units=units, up=up, offset=offset), grid, pad)


def cell_boxes(solid: trimesh.Trimesh | np.ndarray, grid: Grid, pad: float = 0.0) -> list[Box]:
    """Boxes of whole grid cells that together cover a closed mesh or an (N, 3) point cloud.

    A cell is ``[i, i+1]^3`` in index space (centimetres ``origin + i * alpha``). A cell
    meets the mesh iff its centre is within L-infinity distance ``alpha / 2`` of the
    solid: `blocked_by_mesh` on the grid of cell centres with margin ``-alpha / 2``. The
    rule is strict (``< alpha / 2``), so a cell that only touches the solid on its
    boundary is left out; a solid is the closure of its interior, so the cells whose
    interiors it enters still cover it (the difference has measure zero). A point lies in
    the cell ``floor((p - origin) / alpha)``. The cells are merged by
    `verifly.model.regions.mask_boxes` into boxes, disjoint and sorted within each group
    of connected parts (`_parts`); boxes of two groups may overlap.

    By the box rule (`verifly.world`) such a box blocks exactly the corners of its cells
    (its faces lie on grid points). Those are exactly the points `blocked_by_mesh` blocks
    at margin 0: a corner of a cell whose interior holds a point ``q`` of the solid is
    closer than ``alpha`` to ``q``, and a grid point closer than ``alpha`` to the solid
    has solid interior in the open cube of half-width ``alpha`` about it, so in one of
    the eight cells it is a corner of. So the boxes cover the solid and block what the
    solid blocks. In floating point, a face computed as ``origin + i * alpha`` may round
    a hair past grid point ``i`` and block the next layer too: conservative by at most
    one grid step, never less. Only cells within `pad` cm (plus two cells) of the box of
    operation are looked at: farther parts of the solid block no grid point and stay
    out of the drone's reach.
    """
    from verifly.model.regions import mask_boxes  # model/ imports slowly; meshes rarely

    alpha = grid.alpha
    o = np.asarray(grid.origin, dtype=np.float64)
    n = np.asarray(grid.shape, dtype=np.int64)
    reach = 2 + int(np.ceil(max(pad, 0.0) / alpha))

    def cells(bounds: np.ndarray) -> tuple[np.ndarray, tuple[int, int, int]] | None:
        """First cell and shape of the cells that may meet `bounds`, within reach."""
        lo = np.floor((bounds[0] - o) / alpha).astype(np.int64) - 1
        hi = np.floor((bounds[1] - o) / alpha).astype(np.int64) + 1
        lo, hi = np.maximum(lo, -reach), np.minimum(hi, n - 2 + reach)
        if (lo > hi).any():
            return None
        size = hi - lo + 1
        return lo, (int(size[0]), int(size[1]), int(size[2]))

    masks: list[tuple[np.ndarray, np.ndarray]] = []  # (first cell, mask of cells)
    if isinstance(solid, trimesh.Trimesh):
        for part in _parts(solid, alpha):
            found = cells(np.asarray(part.bounds, dtype=np.float64))
            if found is not None:
                lo, shape = found
                centres = Grid(alpha, _vec3(o + (lo + 0.5) * alpha), shape)
                masks.append((lo, blocked_by_mesh(part, centres, -alpha / 2.0)))
    else:
        points = np.asarray(solid, dtype=np.float64).reshape(-1, 3)
        found = cells(np.stack([points.min(axis=0), points.max(axis=0)])) if len(points) else None
        if found is not None:
            lo, shape = found
            mask = np.zeros(shape, dtype=bool)
            cell = np.floor((points - o) / alpha).astype(np.int64) - lo
            inside = ((cell >= 0) & (cell < np.asarray(shape))).all(axis=1)
            mask[tuple(cell[inside].T)] = True
            masks.append((lo, mask))
    out = []
    for lo, mask in masks:
        for b in mask_boxes(mask):
            first = lo + np.asarray(b.lo)
            last = lo + np.asarray(b.hi) + 1
            out.append(Box(_vec3(o + first * alpha), _vec3(o + last * alpha)))
    return out


def _parts(mesh: trimesh.Trimesh, alpha: float) -> list[trimesh.Trimesh]:
    """The mesh cut into groups of its connected parts, each group voxelised on its own.

    A city is mostly air: each building on its own bounding box of cells costs its
    volume, not the town's. A cell meets the union iff it meets one part, so the parts'
    cells together are the mesh's. Parts joined by an edge stay together (every part of a
    closed surface is closed; a cavity's inner shell, alone, fills the cavity, which no
    flight can reach anyway: conservative). Neighbouring small parts are grouped while their joint
    bounding box stays within four times their own volumes (or 2^20 cells), so a scan of
    ten thousand pebbles is a few calls, not ten thousand.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    faces = np.asarray(mesh.faces, dtype=np.int64)
    if len(faces) == 0:
        return []
    t = len(faces)
    a, b = faces.reshape(-1), faces[:, [1, 2, 0]].reshape(-1)
    key = np.minimum(a, b) * max(len(mesh.vertices), 1) + np.maximum(a, b)
    _, edge = np.unique(key, return_inverse=True)
    size = t + int(edge.max()) + 1
    graph = coo_matrix((np.ones(3 * t), (np.repeat(np.arange(t), 3), t + edge.reshape(-1))),
                       shape=(size, size))  # fmt: skip
    _, labels = connected_components(graph, directed=False)
    labels = labels[:t]
    order = np.argsort(labels, kind="stable")
    starts = np.flatnonzero(np.r_[True, labels[order][1:] != labels[order][:-1]])
    groups = np.split(order, starts[1:])
    tri = np.asarray(mesh.vertices, dtype=np.float64)[faces]
    boxes = [(tri[g].min(axis=(0, 1)), tri[g].max(axis=(0, 1))) for g in groups]
    order_parts = sorted(range(len(groups)), key=lambda k: tuple(boxes[k][0]))

    def volume(lo: np.ndarray, hi: np.ndarray) -> float:
        return float(np.prod((hi - lo) / alpha + 3))

    out: list[trimesh.Trimesh] = []
    members: list[int] = []
    lo = hi = np.zeros(3)
    own = 0.0
    for k in order_parts:
        k_lo, k_hi = boxes[k]
        if members:
            j_lo, j_hi = np.minimum(lo, k_lo), np.maximum(hi, k_hi)
            joint_own = own + volume(k_lo, k_hi)
            if volume(j_lo, j_hi) <= max(4 * joint_own, float(1 << 20)):
                members.append(k)
                lo, hi, own = j_lo, j_hi, joint_own
                continue
            out.append(_submesh(mesh, faces, [groups[m] for m in members]))
        members, lo, hi, own = [k], k_lo, k_hi, volume(k_lo, k_hi)
    if members:
        out.append(_submesh(mesh, faces, [groups[m] for m in members]))
    return out


def _submesh(mesh: trimesh.Trimesh, faces: np.ndarray, groups: list[np.ndarray]) -> trimesh.Trimesh:
    """The faces of `groups` as a mesh of their own (vertices renumbered)."""
    picked = faces[np.concatenate(groups)]
    used, inverse = np.unique(picked.reshape(-1), return_inverse=True)
    vertices = np.asarray(mesh.vertices, dtype=np.float64)[used]
    return trimesh.Trimesh(vertices, inverse.reshape(-1, 3), process=False)


def _vec3(v: np.ndarray) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))


# -- the rule -----------------------------------------------------------------------------
def blocked_by_points(points: np.ndarray, grid: Grid, margin: float = 0.0) -> np.ndarray:
    """Boolean (W, D, H) mask of the grid points a point cloud blocks.

    Each point is a box of zero size: it blocks what `World` blocks for ``Box(q, q)``
    with the same margin.
    """
    _check_margin(margin, grid.alpha)
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    mask = np.zeros(grid.shape, dtype=bool)
    lo, hi = _index_range(pts, pts, grid, margin)
    keep = (lo <= hi).all(axis=1)
    _fill_boxes(mask, lo[keep], hi[keep])
    return mask


def blocked_by_mesh(mesh: trimesh.Trimesh, grid: Grid, margin: float = 0.0) -> np.ndarray:
    """Boolean (W, D, H) mask of the grid points a closed mesh blocks (the module's rule).

    The mesh must bound a solid (`watertight_problem`; ValueError otherwise) and be in
    verifly's frame (`load_mesh`).
    """
    _check_margin(margin, grid.alpha)
    problem = watertight_problem(mesh)
    if problem is not None:
        raise ValueError(f"blocked_by_mesh needs a closed mesh: {problem}")
    tri = np.asarray(mesh.vertices, dtype=np.float64)[np.asarray(mesh.faces)]
    mask = np.zeros(grid.shape, dtype=bool)
    _surface(mask, tri, grid, margin)
    mask |= _interior(tri, grid)
    return mask


def _check_margin(margin: float, alpha: float) -> None:
    """A margin shrinks the rule's cube to half-width ``alpha + margin``, which must be > 0.

    A negative margin asks which points lie closer than ``alpha + margin`` (less than a
    step): `cell_boxes` asks it of cell centres with ``-alpha / 2``. Both steps of the
    voxelisation hold for any positive half-width (the surface test is the same
    separating-axis test; a point it leaves free is outside the surface's reach, so its
    winding number decides).
    """
    if not (np.isfinite(margin) and margin > -alpha):
        raise ValueError(f"margin must be finite and > -alpha ({-alpha:g}), not {margin}")


def _index_range(
    vmin: np.ndarray, vmax: np.ndarray, grid: Grid, margin: float
) -> tuple[np.ndarray, np.ndarray]:
    """`Grid.box_range` of the boxes [vmin - m, vmax + m], clipped (lo > hi where empty)."""
    o = np.asarray(grid.origin, dtype=np.float64)
    n = np.asarray(grid.shape, dtype=np.int64)
    lo = np.floor((vmin - margin - o) / grid.alpha)
    hi = np.ceil((vmax + margin - o) / grid.alpha)
    lo = np.clip(lo, 0, n).astype(np.int64)  # clip as floats first: no overflow on cast
    hi = np.clip(hi, -1, n - 1).astype(np.int64)
    return lo, hi


def _surface(mask: np.ndarray, tri: np.ndarray, grid: Grid, margin: float) -> None:
    """Block the points within the rule's distance of any triangle (separating axes)."""
    vmin = np.minimum(np.minimum(tri[:, 0], tri[:, 1]), tri[:, 2])
    vmax = np.maximum(np.maximum(tri[:, 0], tri[:, 1]), tri[:, 2])
    lo, hi = _index_range(vmin, vmax, grid, margin)
    keep = (lo <= hi).all(axis=1)
    tri, lo, hi = tri[keep], lo[keep], hi[keep]
    if len(tri) == 0:
        return
    _, D, H = grid.shape
    u = (tri - np.asarray(grid.origin, dtype=np.float64)) / grid.alpha  # grid units
    h = 1.0 + margin / grid.alpha
    ax, ay, az = _oblique_axes(u)  # each (T, 10)
    p0, p1, p2 = (ax * u[:, v, 0, None] + ay * u[:, v, 1, None] + az * u[:, v, 2, None]
                  for v in range(3))  # fmt: skip
    reach = h * (np.abs(ax) + np.abs(ay) + np.abs(az))
    lower = np.minimum(np.minimum(p0, p1), p2) - reach
    upper = np.maximum(np.maximum(p0, p1), p2) + reach
    flip = az < 0  # make every z component >= 0
    ax, ay, az = np.where(flip, -ax, ax), np.where(flip, -ay, ay), np.abs(az)
    lower, upper = np.where(flip, -upper, lower), np.where(flip, -lower, upper)
    # an axis along x, y or z repeats the exact index range: drop it
    needed = (ax != 0).astype(np.int8) + (ay != 0) + (az != 0) >= 2
    bounds_z, bounds_column = needed & (az != 0), needed & (az == 0)
    inv_z = np.divide(1.0, az, out=np.zeros_like(az), where=bounds_z)
    bits = 1 << np.arange(10, dtype=np.int64)
    key = [hi[:, 0] - lo[:, 0], hi[:, 1] - lo[:, 1], bounds_z @ bits, bounds_column @ bits]
    for rows, (nx, ny, zbits, cbits) in _groups(key):
        nx, ny = nx + 1, ny + 1
        z_slots = [a for a in range(10) if zbits >> a & 1]
        c_slots = [a for a in range(10) if cbits >> a & 1]
        for part in _chunks(rows, nx * ny):
            lo_p, hi_p = lo[part], hi[part]
            xs = (lo_p[:, 0, None] + np.arange(nx)).astype(np.float64)
            ys = (lo_p[:, 1, None] + np.arange(ny)).astype(np.float64)
            z0 = lo_p[:, 2, None, None].astype(np.float64)
            z1 = hi_p[:, 2, None, None].astype(np.float64)
            zl = np.repeat(np.repeat(z0 - 1, nx, axis=1), ny, axis=2)
            zh = np.repeat(np.repeat(z1 + 1, nx, axis=1), ny, axis=2)
            ax_p, ay_p, inv_p = ax[part], ay[part], inv_z[part]
            lw_p, up_p = lower[part], upper[part]
            for a in z_slots:
                s = (ax_p[:, a, None] * xs)[:, :, None] + (ay_p[:, a, None] * ys)[:, None, :]
                inv = inv_p[:, a, None, None]
                np.maximum(zl, (lw_p[:, a, None, None] - s) * inv, out=zl)
                np.minimum(zh, (up_p[:, a, None, None] - s) * inv, out=zh)
            for a in c_slots:
                s = (ax_p[:, a, None] * xs)[:, :, None] + (ay_p[:, a, None] * ys)[:, None, :]
                outside = (s <= lw_p[:, a, None, None]) | (s >= up_p[:, a, None, None])
                np.copyto(zh, -np.inf, where=outside)
            # k is blocked when zl < k < zh: floor(zl) + 1 <= k <= ceil(zh) - 1
            k0 = np.maximum(np.floor(np.clip(zl, z0 - 1, z1 + 1)) + 1, z0).astype(np.int64)
            k1 = np.minimum(np.ceil(np.clip(zh, z0 - 1, z1 + 1)) - 1, z1).astype(np.int64)
            hit = k0 <= k1
            column = (xs[:, :, None] * D + ys[:, None, :]).astype(np.int64) * H
            _fill_runs(mask, (column + k0)[hit], (k1 - k0)[hit] + 1)


def _oblique_axes(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x, y, z components (T, 10) of the normal and the nine edge x coordinate-axis products."""
    e = [u[:, (i + 1) % 3] - u[:, i] for i in range(3)]
    n = np.cross(e[0], e[1])
    zero = np.zeros(len(u))
    # e x (1,0,0) = (0, ez, -ey); e x (0,1,0) = (-ez, 0, ex); e x (0,0,1) = (ey, -ex, 0)
    ax = [n[:, 0]] + [zero] * 3 + [-v[:, 2] for v in e] + [v[:, 1] for v in e]
    ay = [n[:, 1]] + [v[:, 2] for v in e] + [zero] * 3 + [-v[:, 0] for v in e]
    az = [n[:, 2]] + [-v[:, 1] for v in e] + [v[:, 0] for v in e] + [zero] * 3
    return np.stack(ax, axis=1), np.stack(ay, axis=1), np.stack(az, axis=1)


def _interior(tri: np.ndarray, grid: Grid) -> np.ndarray:
    """Points strictly inside the closed mesh, by winding number along z (see module doc).

    Points on or near the surface may come out either way: `_surface` blocks them.
    """
    W, D, H = grid.shape
    o = np.asarray(grid.origin, dtype=np.float64)
    u = (tri - o) / grid.alpha
    px, py = u[:, :, 0], u[:, :, 1]
    area2 = (px[:, 1] - px[:, 0]) * (py[:, 2] - py[:, 0]) - (py[:, 1] - py[:, 0]) * (
        px[:, 2] - px[:, 0]
    )
    x0 = np.ceil(np.clip(px.min(axis=1), -1, W)).astype(np.int64)
    x1 = np.floor(np.clip(px.max(axis=1), -1, W)).astype(np.int64)
    y0 = np.ceil(np.clip(py.min(axis=1), -1, D)).astype(np.int64)
    y1 = np.floor(np.clip(py.max(axis=1), -1, D)).astype(np.int64)
    x0, y0 = np.maximum(x0, 0), np.maximum(y0, 0)
    x1, y1 = np.minimum(x1, W - 1), np.minimum(y1, D - 1)
    keep = (area2 != 0) & (x0 <= x1) & (y0 <= y1)
    u, orient = u[keep], np.sign(area2[keep])
    x0, x1, y0, y1 = x0[keep], x1[keep], y0[keep], y1[keep]
    toggles = np.zeros((W, D, H + 1), dtype=np.int8)
    if len(u):
        # Edge i runs from vertex i to i+1, written in canonical (x, y) order a -> b.
        start, end = u, np.roll(u, -1, axis=1)
        forward = (start[..., 0] < end[..., 0]) | (
            (start[..., 0] == end[..., 0]) & (start[..., 1] < end[..., 1])
        )
        a = np.where(forward[..., None], start, end)
        b = np.where(forward[..., None], end, start)
        dx, dy = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
        # sign of E(a, b, p + (eps, eps^2)) when E(a, b, p) == 0
        tie = np.where(dy != 0, -np.sign(dy), 1.0)
        expect = orient[:, None] * np.where(forward, 1.0, -1.0)
        opposite_z = np.roll(u[..., 2], -2, axis=1)  # z of the vertex opposite edge i
        key = [x1 - x0, y1 - y0]
        for rows, (nx, ny) in _groups(key):
            nx, ny = nx + 1, ny + 1
            for part in _chunks(rows, nx * ny):
                xs = (x0[part, None] + np.arange(nx)).astype(np.float64)
                ys = (y0[part, None] + np.arange(ny)).astype(np.float64)
                inside = np.ones((len(part), nx, ny), dtype=bool)
                num = np.zeros((len(part), nx, ny))
                den = np.zeros((len(part), nx, ny))
                for e in range(3):
                    along = (dx[part, e, None] * (ys - a[part, e, 1, None]))[:, None, :]
                    across = (dy[part, e, None] * (xs - a[part, e, 0, None]))[:, :, None]
                    edge = along - across
                    side = np.sign(edge)
                    side = np.where(side == 0, tie[part, e, None, None], side)
                    inside &= side == expect[part, e, None, None]
                    weight = edge * (expect[part, e, None, None] * orient[part, None, None])
                    num += weight * opposite_z[part, e, None, None]
                    den += weight
                t, i, j = np.nonzero(inside)
                zc = num[t, i, j] / den[t, i, j]
                level = np.clip(np.ceil(np.clip(zc, -1, H + 1)), 0, H).astype(np.int64)
                flat = ((x0[part[t]] + i) * D + (y0[part[t]] + j)) * (H + 1) + level
                np.add.at(toggles.reshape(-1), flat, orient[part[t]].astype(np.int8))
    # the winding number of point k sums the crossings above it (levels > k); int8 wraps
    # modulo 256, exact while fewer than 128 parts nest around one point
    above = np.cumsum(toggles[:, :, ::-1], axis=2, dtype=np.int8)[:, :, ::-1]
    return above[:, :, 1:] != 0


# -- batching -----------------------------------------------------------------------------
def _groups(columns: list[np.ndarray]) -> list[tuple[np.ndarray, tuple[int, ...]]]:
    """Row indices grouped by equal values in every column, with those values."""
    if len(columns[0]) == 0:
        return []
    key = np.zeros(len(columns[0]), dtype=np.int64)
    for c in columns:  # mixed radix: one int64 sorts far faster than rows
        key = key * (int(c.max()) + 1) + c
    order = np.argsort(key, kind="stable")
    ordered = key[order]
    starts = np.flatnonzero(np.r_[True, ordered[1:] != ordered[:-1]])
    bounds = np.r_[starts, len(key)]
    return [
        (order[b0:b1], tuple(int(c[order[b0]]) for c in columns))
        for b0, b1 in zip(bounds[:-1], bounds[1:], strict=True)
    ]


def _chunks(rows: np.ndarray, per_row: int) -> list[np.ndarray]:
    step = max(1, _BATCH // max(per_row, 1))
    return [rows[i : i + step] for i in range(0, len(rows), step)]


def _fill_runs(mask: np.ndarray, start: np.ndarray, length: np.ndarray) -> None:
    """Set `length` consecutive flat elements of the mask from each `start`, vectorised."""
    if len(start) == 0:
        return
    flat = mask.reshape(-1)
    ends = np.cumsum(length)
    cuts = np.searchsorted(ends, np.arange(_BATCH * 8, int(ends[-1]), _BATCH * 8), side="left")
    for lo, hi in zip(np.r_[0, cuts], np.r_[cuts, len(length)], strict=True):
        if lo >= hi:
            continue
        n = length[lo:hi]
        first = np.cumsum(n) - n
        flat[np.repeat(start[lo:hi] - first, n) + np.arange(int(n.sum()))] = True


def _fill_boxes(mask: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
    """Set every inclusive index box [lo, hi] (clipped, non-empty) in the mask."""
    if len(lo) == 0:
        return
    size = hi - lo + 1
    per_box = size[:, 0] * size[:, 1]
    box = np.repeat(np.arange(len(lo)), per_box)
    local = np.arange(len(box)) - np.repeat(np.cumsum(per_box) - per_box, per_box)
    _, D, H = mask.shape
    x = lo[box, 0] + local // size[box, 1]
    y = lo[box, 1] + local % size[box, 1]
    _fill_runs(mask, (x * D + y) * H + lo[box, 2], size[box, 2])
