"""Obstacle discovery (the seed's object_finder): scene objects, voxels, files.

Three sources give the world its boxes, all as raw (not inflated) boxes in Unreal
centimetres keyed by a stable name, so the world updater can diff one reading against the
next by name:

* **scene**: `simListSceneObjects(pattern)`, then each object's pose and scale. The
  Blocks environment's cubes are 1 m cubes scaled, so the box is the pose's position
  (the cube's centre, in AirSim's world NED frame whose origin is the drone's start) plus
  or minus half the scale times `cube_size_cm`. Rotations are ignored (axis-aligned).
* **voxel**: `simCreateVoxelGrid` over the box of operation, read back from its binvox
  file; occupied cells are grouped into a few boxes (greedy runs along x, then y, then z)
  so the model gets boxes, not thousands of cells.
* **file**: the scenario's objects (its `objects_file`, in the seed's object-file format,
  and `[[objects]]`).

Then, for every source: boxes that block no grid point once inflated are dropped (the
one rule, `verifly.world.obstacle_matters`: a box just past a face still blocks the
boundary row and is kept), and boxes whose *centres* are closer than `merging_distance`
are merged into their bounding box, as the seed's object finder merged them. Merging is
single-linkage over the original centres (union-find), so the result does not depend on
the order AirSim lists objects in, unlike merging pairwise and re-measuring from the
grown box.

Inflation is the World's job (`box_safety_scaling`, then a constant margin), and the
mission's world adds whatever margin the grid's own clearance lacks to cover the drone's
radius (`mission_margin`). Boxes
written out with `--write-objects` are the raw ones, so reading that file back with the
same scenario gives the same world. `worldbuild.discover_world` puts these pieces
together (source, world, ground) for `plan`, `check`, sweeps and `fly` alike.
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np

from verifly.errors import InputError, SimulatorError
from verifly.triples import index3, vec3
from verifly.world import Box, Vec3, World, ned_to_unreal, obstacle_matters

if TYPE_CHECKING:
    from verifly.scenario import Scenario
    from verifly.simclient import AirSimClient

log = logging.getLogger("verifly.discovery")

Source = Literal["scene", "voxel", "file"]
SOURCES: tuple[str, ...] = ("scene", "voxel", "file")


# How far (cm) the drone may stray from the straight segment between two grid points, in
# calm air. Held by the pilot (it comes to rest before each move, `Pilot.settle`) and
# measured by `bash run bench --safety`: 2.5 cm at most at 5 m/s on 25 to 200 cm grids.
TRACKING_TOLERANCE_CM = 10.0
# In the built-in simulator's gusts (`[sim.wind]`) the position controller lags the wind:
# measured (bench/bench_safety.py) 12, 26, 91 and 104 cm off the line in gusts of 0.5, 1,
# 2 and 3 m/s, 30 cm at turns in a steady 3 m/s. The allowance covers those figures.
GUST_ALLOWANCE_CM_PER_MS = 50.0
STEADY_ALLOWANCE_CM_PER_MS = 10.0


def tracking_tolerance_cm(scenario: Scenario) -> float:
    """How far the drone may stray from its segments in this scenario's air (cm)."""
    wind = scenario.sim.wind
    if wind is None:
        return TRACKING_TOLERANCE_CM
    steady = math.hypot(*wind.steady)
    return (
        TRACKING_TOLERANCE_CM
        + GUST_ALLOWANCE_CM_PER_MS * float(wind.gust)
        + STEADY_ALLOWANCE_CM_PER_MS * steady
    )


def mission_margin(scenario: Scenario) -> float:
    """The constant inflation margin (cm) that keeps the drone's whole body clear of boxes.

    The box-to-grid rule already keeps every unit segment between free grid points at
    least one grid step (alpha) from every box (see `verifly.world`). A drone of radius r
    that strays at most the tracking tolerance from its segment therefore clears every
    box when alpha >= r + tolerance; only the shortfall needs a margin. Inflating by the
    full radius on top of that would close gaps the drone fits through and make
    `verifly fly` see a different world from `verifly plan`. The tolerance grows in the
    simulator's gusts (`tracking_tolerance_cm`).
    """
    need = (
        scenario.sim.drone_radius + tracking_tolerance_cm(scenario) - scenario.discretization_factor
    )
    return max(float(scenario.safety_margin), need, 0.0)


def mission_world(scenario: Scenario) -> World:
    """The mission's world: the scenario's box of operation, no objects yet, radius covered."""
    grid = scenario.grid
    return World(
        grid,
        scenario.start,
        scenario.goal,
        box_safety_scaling=scenario.box_safety_scaling,
        safety_margin=mission_margin(scenario),
    )


GROUND_NAME = "ground"


def ground_box(scenario: Scenario) -> Box | None:
    """A slab that, once the world inflates it, blocks exactly the grid layers below the start.

    The drone starts on the ground (the built-in simulator puts the ground plane through
    the start, and a landed AirSim drone sits on its floor), so grid points below the
    start height cannot be flown to, even when the box of operation reaches lower (the
    seed's box starts at z 0 with the drone at z 2). None when there is nothing below.
    """
    grid = scenario.grid
    below = grid.nearest_index(scenario.start)[2]
    if below <= 0 or grid.nearest_index(scenario.goal)[2] < below:
        return None
    alpha, s, m = grid.alpha, scenario.box_safety_scaling, mission_margin(scenario)
    z0 = grid.origin[2]
    # Inflated top halfway between layer below-2 and below-1: ceil() then gives below-1.
    want = z0 + (below - 1) * alpha - alpha / 2.0
    bottom = z0 - 100.0 * alpha - 10.0 * m
    top = (2.0 * (want - m) - bottom * (1.0 - s)) / (1.0 + s)  # solves inflated top == want
    if top <= bottom:
        return None
    lo_x, lo_y = (o - 100.0 * alpha - 10.0 * m for o in grid.origin[:2])
    hi_x, hi_y = (u + 100.0 * alpha + 10.0 * m for u in scenario.upper[:2])
    return Box((lo_x, lo_y, bottom), (hi_x, hi_y, top))


def box_from_pose(
    centre_ned: Vec3, scale: Vec3, start_cm: Vec3, cube_size_cm: float = 100.0
) -> Box:
    """The Unreal-cm box of a scaled cube whose centre AirSim reports in world NED metres."""
    c = ned_to_unreal(centre_ned, start_cm)
    half = [abs(s) * cube_size_cm / 2.0 for s in scale]
    return Box(
        (c[0] - half[0], c[1] - half[1], c[2] - half[2]),
        (c[0] + half[0], c[1] + half[1], c[2] + half[2]),
    )


def matters(box: Box, scenario: Scenario, margin: float | None = None) -> bool:
    """Whether the box, inflated as the mission's world will, blocks any grid point.

    `verifly.world.obstacle_matters` is the rule; this applies the mission's scaling and
    margin. A box wholly outside the box of operation still matters when it blocks the
    boundary row.
    """
    m = mission_margin(scenario) if margin is None else margin
    return obstacle_matters(scenario.grid, box.inflated(scenario.box_safety_scaling, m))


def merge_close(boxes: Mapping[str, Box], distance: float) -> dict[str, Box]:
    """Merge boxes whose centres are closer than `distance` (single linkage, order-free).

    A merged box is named by its members joined with '+', in sorted order.
    """
    names = sorted(boxes)
    if distance <= 0 or len(names) < 2:
        return {n: boxes[n] for n in names}
    parent = list(range(len(names)))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    centres = np.array([boxes[n].center for n in names], dtype=float)
    for i in range(len(names)):
        d = np.linalg.norm(centres[i + 1 :] - centres[i], axis=1)
        for j in np.nonzero(d < distance)[0]:
            a, b = find(i), find(i + 1 + int(j))
            if a != b:
                parent[b] = a
    clusters: dict[int, list[str]] = {}
    for i, n in enumerate(names):
        clusters.setdefault(find(i), []).append(n)
    out: dict[str, Box] = {}
    for members in clusters.values():
        box = boxes[members[0]]
        for m in members[1:]:
            box = box.merged(boxes[m])
        out["+".join(members)] = box
    return dict(sorted(out.items()))


def finish(boxes: Mapping[str, Box], scenario: Scenario, merging_distance: float) -> dict[str, Box]:
    """Keep the boxes that matter (`matters`), then merge: what every source does.

    A box that blocks no grid point is left out, and the log says so. Merging only grows
    boxes, so every merged box still blocks the points its members blocked.
    """
    kept: dict[str, Box] = {}
    for name, box in boxes.items():
        if matters(box, scenario):
            kept[name] = box
        else:
            log.info("%s: %s blocks no grid point: left out", scenario.name, name)
    return merge_close(kept, merging_distance)


# -- voxel grids -------------------------------------------------------------------------


def voxel_runs(occupancy: np.ndarray) -> list[tuple[tuple[int, int, int], tuple[int, int, int]]]:
    """Cover the occupied cells with disjoint index boxes (inclusive lo, hi), greedily.

    Each box grows from its first free cell along x, then y, then z while the whole face
    is occupied and not yet covered; a cuboid obstacle becomes one box.
    """
    occ = np.asarray(occupancy, dtype=bool)
    todo = occ.copy()
    out = []
    nx, ny, nz = occ.shape
    for i, j, k in zip(*np.nonzero(todo), strict=True):
        if not todo[i, j, k]:
            continue
        i1 = i
        while i1 + 1 < nx and todo[i1 + 1, j, k]:
            i1 += 1
        j1 = j
        while j1 + 1 < ny and todo[i : i1 + 1, j1 + 1, k].all():
            j1 += 1
        k1 = k
        while k1 + 1 < nz and todo[i : i1 + 1, j : j1 + 1, k1 + 1].all():
            k1 += 1
        todo[i : i1 + 1, j : j1 + 1, k : k1 + 1] = False
        out.append(((int(i), int(j), int(k)), (int(i1), int(j1), int(k1))))
    return out


@dataclass(frozen=True)
class VoxelFrame:
    """Where AirSim's voxel grid sits: centre (world NED m), cell counts and resolution."""

    centre: Vec3
    size: tuple[int, int, int]  # metres per axis, as simCreateVoxelGrid takes them
    res: float

    @property
    def counts(self) -> tuple[int, int, int]:
        return index3(int(s / self.res) for s in self.size)

    @classmethod
    def covering(cls, scenario: Scenario, res: float | None = None) -> VoxelFrame:
        """A grid over the box of operation plus one cell on every side.

        `simCreateVoxelGrid` takes whole metres per axis and makes `int(size / res)`
        cells, cell i centred at `centre + (i - n//2) res`; the centre is chosen so that
        cell 0 is centred half a cell below the box's lower corner.
        """
        r = float(res) if res else scenario.discretization_factor / 100.0
        if not r > 0:
            raise InputError(f"voxel resolution must be positive, got {r}")
        sizes: list[int] = []
        centre_up: list[float] = []
        for lo_cm, hi_cm in zip(scenario.origin, scenario.upper, strict=True):
            lo, hi = lo_cm / 100.0, hi_cm / 100.0
            need = math.ceil((hi - lo) / r - 1e-9) + 2
            size = int(math.ceil(need * r - 1e-9))
            count = int(size / r + 1e-9)
            sizes.append(size)
            centre_up.append(lo - r / 2.0 + (count // 2) * r)
        s = [v / 100.0 for v in scenario.start]
        rel = [c - q for c, q in zip(centre_up, s, strict=True)]
        return cls((rel[0], rel[1], -rel[2]), index3(sizes), r)


def voxel_boxes(occupancy: np.ndarray, frame: VoxelFrame, start_cm: Vec3) -> dict[str, Box]:
    """Occupied cells of an AirSim voxel grid (indexed x, y, z-up) as named Unreal-cm boxes."""
    nx, ny, nz = occupancy.shape
    r = frame.res
    cx, cy, cz = frame.centre
    out: dict[str, Box] = {}
    for (i0, j0, k0), (i1, j1, k1) in voxel_runs(occupancy):
        # Cell centres in NED: centre + ((i - nx//2) r, (j - ny//2) r, -(k - nz//2) r).
        lo_ned = (
            cx + (i0 - nx // 2 - 0.5) * r,
            cy + (j0 - ny // 2 - 0.5) * r,
            cz - (k1 - nz // 2 + 0.5) * r,
        )
        hi_ned = (
            cx + (i1 - nx // 2 + 0.5) * r,
            cy + (j1 - ny // 2 + 0.5) * r,
            cz - (k0 - nz // 2 - 0.5) * r,
        )
        a, b = ned_to_unreal(lo_ned, start_cm), ned_to_unreal(hi_ned, start_cm)
        # Named by its cells, so the same obstacle keeps its name from one reading to the next.
        out[f"voxel_{i0}_{j0}_{k0}-{i1}_{j1}_{k1}"] = Box(
            vec3(min(p, q) for p, q in zip(a, b, strict=True)),
            vec3(max(p, q) for p, q in zip(a, b, strict=True)),
        )
    return out


# -- sources -----------------------------------------------------------------------------


class SceneSource:
    """Scene objects whose names match a pattern, as boxes (the seed's get_objects)."""

    def __init__(
        self, scenario: Scenario, pattern: str | None = None, cube_size_cm: float = 100.0
    ) -> None:
        self.scenario = scenario
        self.pattern = pattern or scenario.fly.object_pattern
        try:
            self._regex = re.compile(self.pattern)
        except re.error as exc:
            raise InputError(f"object pattern {self.pattern!r}: {exc}") from None
        self.cube_size_cm = cube_size_cm
        self.skipped: list[str] = []  # names whose pose stayed NaN on the last read

    def matches(self, name: str) -> bool:
        """Whether an object of this name is an obstacle (`fly.object_pattern`)."""
        return self._regex.fullmatch(name) is not None

    def raw(self, client: AirSimClient) -> dict[str, Box]:
        out: dict[str, Box] = {}
        self.skipped = []
        for name in client.list_objects(self.pattern):
            if not self.matches(name):
                continue  # real AirSim's regex semantics differ a little; be strict here
            got = client.object_box(name)
            if got is None:
                self.skipped.append(name)
                continue
            centre, scale = got
            out[name] = box_from_pose(centre, scale, self.scenario.start, self.cube_size_cm)
        return out

    def read(self, client: AirSimClient) -> dict[str, Box]:
        return finish(self.raw(client), self.scenario, self.scenario.fly.merging_distance)


def scene_listing(
    client: AirSimClient, start_cm: Vec3, names: Iterable[str] | None = None
) -> dict[str, Box]:
    """Scene objects as boxes (`names`, default every one the scene lists): what the
    flight's audit measures clearance against on a real AirSim (the built-in simulator
    records its own scene).

    The floor the drone stands on is left out: an object whose top is at or below the
    start's height and whose footprint holds the start.
    """
    out: dict[str, Box] = {}
    sx, sy, sz = start_cm
    for name in client.list_objects(".*") if names is None else names:
        got = client.object_box(name)
        if got is None:
            continue  # NaN pose (real AirSim): nothing to measure against
        box = box_from_pose(got[0], got[1], start_cm)
        under = box.min[0] <= sx <= box.max[0] and box.min[1] <= sy <= box.max[1]
        if under and box.max[2] <= sz + 1.0:
            continue
        out[name] = box
    return out


def box_dicts(boxes: Mapping[str, Box]) -> list[dict[str, object]]:
    """Named boxes as the events carry them (Unreal cm corners)."""
    return [{"name": n, "min": list(b.min), "max": list(b.max)} for n, b in boxes.items()]


class VoxelSource:
    """AirSim's voxel grid of the box of operation, read back from its binvox file.

    The file is written by the simulator, so it must be readable here: this works for a
    simulator on this machine (the built-in one, or AirSim on localhost).
    """

    min_poll_wall = 0.05  # s: each reading makes the simulator write a file

    def __init__(self, scenario: Scenario, path: Path, res: float | None = None) -> None:
        self.scenario = scenario
        self.path = Path(path).resolve()
        self.frame = VoxelFrame.covering(scenario, res)

    def raw(self, client: AirSimClient) -> dict[str, Box]:
        from verifly.sim import read_binvox

        self.path.parent.mkdir(parents=True, exist_ok=True)
        if not client.create_voxel_grid(
            self.frame.centre, self.frame.size, self.frame.res, str(self.path)
        ):
            raise SimulatorError(f"simCreateVoxelGrid could not write {self.path}")
        if not self.path.exists():
            raise SimulatorError(
                f"simCreateVoxelGrid wrote {self.path} on the simulator's machine, not here; "
                "voxel discovery needs the simulator on this machine"
            )
        _dims, _t, _s, occ = read_binvox(self.path)
        return voxel_boxes(occ, self.frame, self.scenario.start)

    def read(self, client: AirSimClient) -> dict[str, Box]:
        return finish(self.raw(client), self.scenario, self.scenario.fly.merging_distance)


def file_boxes(scenario: Scenario) -> dict[str, Box]:
    """The scenario's own objects, kept by the one rule and merged."""
    raw = {o.name: o.box for o in scenario.objects}
    return finish(raw, scenario, scenario.fly.merging_distance)


def populate(world: World, boxes: Mapping[str, Box]) -> dict[str, int]:
    """Add named boxes to a world; returns name -> object id."""
    return {name: world.add_object(box, name=name) for name, box in boxes.items()}


# -- changes -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Change:
    """One difference between two readings of the scene."""

    action: Literal["added", "moved", "removed"]
    name: str
    box: Box | None  # the new box (None when removed)
    old: Box | None = None


def diff(old: Mapping[str, Box], new: Mapping[str, Box]) -> list[Change]:
    """Objects added, moved (same name, different box) or removed, in a stable order."""
    out: list[Change] = []
    for name in sorted(set(old) - set(new)):
        out.append(Change("removed", name, None, old[name]))
    for name in sorted(new):
        if name not in old:
            out.append(Change("added", name, new[name]))
        elif _differs(old[name], new[name]):
            out.append(Change("moved", name, new[name], old[name]))
    return out


def _differs(a: Box, b: Box, tol: float = 0.5) -> bool:
    """More than half a centimetre apart at any corner (pose noise is not a move)."""
    return any(abs(p - q) > tol for p, q in zip((*a.min, *a.max), (*b.min, *b.max), strict=True))


def boxes_list(boxes: Iterable[Box]) -> list[Box]:
    return list(boxes)
