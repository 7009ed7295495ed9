"""The world model: box of operation, grid, obstacles, and the frames between them.

Three frames meet here, and this module is the only code that converts between them:

* **Unreal** (the scenario and object files): centimetres, z up, as AirSim's editor shows.
* **Grid** (the PRISM model): integer indices; point ``p`` sits at ``origin + p * alpha``.
  Each axis has ``floor((max - origin) / alpha)`` points, ``0 … W-1``.
* **NED** (AirSim's API): metres relative to the drone's start, x north = Unreal x,
  y east = Unreal y, z down = -Unreal z.

The box-to-grid rule
--------------------
A box ``[lo, hi]`` (after inflation) blocks grid point ``p`` when, on every axis,
``floor((lo - origin) / alpha) <= p <= ceil((hi - origin) / alpha)``.

Why this is enough: take a unit move between two free points ``p`` and ``p + e_k``. If
the segment touched the box, every other axis would have its (fixed) coordinate inside
``[lo, hi]`` and so inside the blocked index range, and on axis ``k`` the segment
``[p, p+1]`` (in grid units) would meet ``[m, M] = [(lo-o)/a, (hi-o)/a]``, so
``p <= M`` and ``p + 1 >= m``. ``p`` free with ``p <= M <= ceil M`` forces
``p < floor m``, hence ``p + 1 <= floor m <= m``; with ``p + 1 >= m`` this means
``p + 1 = m = floor m``, which is blocked. So a unit move between free points never
crosses a box.

It gives more: the whole segment stays at least ``alpha`` from every box. A free point
is outside the blocked range on some axis ``j``, by at least one index, so at least
``alpha`` from the box along ``j``. If that axis is not the move's axis, every point of
the segment shares it. If it is, both ends are on the same side (``p <= floor m - 1``
and ``p + 1 >= ceil M + 1`` cannot both hold), so the segment is. A drone of radius
``r`` that tracks its segments within ``e`` is therefore clear of every box when
``alpha >= r + e``; the controller's inflation margin covers only the shortfall.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from verifly.scenario import Scenario

from verifly.triples import Index3, Vec3, index3, vec3

__all__ = ["Index3", "Vec3"]  # re-exported: the frames' types are named here too


@dataclass(frozen=True)
class Box:
    """An axis-aligned box in Unreal centimetres (the seed's object)."""

    min: Vec3
    max: Vec3

    def __post_init__(self) -> None:
        object.__setattr__(self, "min", vec3(self.min))
        object.__setattr__(self, "max", vec3(self.max))

    @property
    def center(self) -> Vec3:
        return vec3((a + b) / 2.0 for a, b in zip(self.min, self.max, strict=True))

    @property
    def size(self) -> Vec3:
        return vec3(b - a for a, b in zip(self.min, self.max, strict=True))

    def inflated(self, scaling: float = 1.0, margin: float = 0.0) -> Box:
        """Scale the box about its centre, then add `margin` on every side."""
        c, s = self.center, self.size
        half = [x * scaling / 2.0 + margin for x in s]
        return Box(
            vec3(ci - h for ci, h in zip(c, half, strict=True)),
            vec3(ci + h for ci, h in zip(c, half, strict=True)),
        )

    def merged(self, other: Box) -> Box:
        """The smallest box holding both (the seed's merge_objects)."""
        return Box(
            vec3(min(a, b) for a, b in zip(self.min, other.min, strict=True)),
            vec3(max(a, b) for a, b in zip(self.max, other.max, strict=True)),
        )

    def intersects(self, other: Box) -> bool:
        return all(
            a0 <= b1 and b0 <= a1
            for a0, a1, b0, b1 in zip(self.min, self.max, other.min, other.max, strict=True)
        )


@dataclass(frozen=True)
class Grid:
    """The discretised box of operation."""

    alpha: float
    origin: Vec3
    shape: Index3

    @classmethod
    def from_bounds(cls, alpha: float, origin: Vec3, upper: Vec3) -> Grid:
        shape = index3(math.floor((u - o) / alpha) for o, u in zip(origin, upper, strict=True))
        return cls(float(alpha), vec3(origin), shape)

    @property
    def size(self) -> int:
        return math.prod(self.shape)

    def contains(self, index: Index3) -> bool:
        return all(0 <= i < n for i, n in zip(index, self.shape, strict=True))

    def nearest_index(self, point: Vec3) -> Index3:
        """Nearest grid index of an Unreal point (may lie outside the grid)."""
        return index3(
            math.floor((p - o) / self.alpha + 0.5) for p, o in zip(point, self.origin, strict=True)
        )

    def point(self, index: Index3) -> Vec3:
        """Unreal centimetres of a grid point."""
        return vec3(o + i * self.alpha for i, o in zip(index, self.origin, strict=True))

    def box_range(self, box: Box) -> tuple[Index3, Index3] | None:
        """Inclusive index range a box blocks, clipped to the grid; None if none (see module doc)."""
        lo = [math.floor((v - o) / self.alpha) for v, o in zip(box.min, self.origin, strict=True)]
        hi = [math.ceil((v - o) / self.alpha) for v, o in zip(box.max, self.origin, strict=True)]
        lo_c = [max(0, v) for v in lo]
        hi_c = [min(n - 1, v) for v, n in zip(hi, self.shape, strict=True)]
        if any(a > b for a, b in zip(lo_c, hi_c, strict=True)):
            return None
        return index3(lo_c), index3(hi_c)


def obstacle_matters(grid: Grid, inflated: Box) -> bool:
    """Whether an (already inflated) obstacle blocks any grid point: the one rule.

    An obstacle is in the world when the box-to-grid rule gives it a grid point, wherever
    the box itself lies: a wall a few centimetres past a face of the box of operation
    blocks the boundary row (``ceil`` reaches it), so it must be planned around, and a
    box that blocks no point is at least one grid step beyond the outermost grid points
    on some axis, so no segment between grid points comes within a step of it.
    Discovery (scene, voxel, file), merging, `verifly check`, `plan`, `fly`, the
    re-check, sweeps and the cross-check all keep an obstacle by this function.
    """
    return grid.box_range(inflated) is not None


def unreal_to_ned(point_cm: Vec3, start_cm: Vec3) -> Vec3:
    """Unreal centimetres to AirSim API NED metres relative to the drone's start."""
    return (
        (point_cm[0] - start_cm[0]) / 100.0,
        (point_cm[1] - start_cm[1]) / 100.0,
        -(point_cm[2] - start_cm[2]) / 100.0,
    )


def ned_to_unreal(ned_m: Vec3, start_cm: Vec3) -> Vec3:
    """AirSim API NED metres (relative to the drone's start) to Unreal centimetres."""
    return (
        start_cm[0] + ned_m[0] * 100.0,
        start_cm[1] + ned_m[1] * 100.0,
        start_cm[2] - ned_m[2] * 100.0,
    )


@dataclass
class World:
    """The seed's GridGraph: grid, start, goal and obstacles by id.

    Obstacles are stored as given (Unreal cm); the blocked mask applies
    `box_safety_scaling` and `safety_margin` to each. The mask is kept as a per-point
    cover count, so adding, moving or removing one box only touches its own cells.
    Not thread-safe: the controller serialises changes.
    """

    grid: Grid
    start: Vec3
    goal: Vec3
    box_safety_scaling: float = 1.0
    safety_margin: float = 0.0
    objects: dict[int, Box] = field(default_factory=dict)
    names: dict[int, str] = field(default_factory=dict)
    next_obj_id: int = 0
    version: int = 0
    _cover: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._cover = np.zeros(self.grid.shape, dtype=np.uint16)
        initial, self.objects = dict(self.objects), {}
        for box in initial.values():
            self.add_object(box)

    # -- construction -----------------------------------------------------------------
    @classmethod
    def from_scenario(cls, scenario: Scenario) -> World:
        """The scenario's own objects as given, with its own margin: a planning fixture.

        Not the world `verifly plan` and `verifly fly` plan in (no discovery filter, no
        merging, no drone-radius margin, no ground): that is `worldbuild.world_for`.
        """
        grid = Grid.from_bounds(scenario.discretization_factor, scenario.origin, scenario.upper)
        world = cls(
            grid, scenario.start, scenario.goal, scenario.box_safety_scaling, scenario.safety_margin
        )
        for named in scenario.objects:
            world.add_object(Box(named.min, named.max), name=named.name)
        return world

    # -- objects (the seed's add_object / get_object_count) ------------------------------
    def inflate(self, box: Box) -> Box:
        return box.inflated(self.box_safety_scaling, self.safety_margin)

    def _apply(self, box: Box, delta: int) -> None:
        rng = self.grid.box_range(self.inflate(box))
        if rng is None:
            return
        (x0, y0, z0), (x1, y1, z1) = rng
        view = self._cover[x0 : x1 + 1, y0 : y1 + 1, z0 : z1 + 1]
        if delta > 0:
            view += np.uint16(delta)
        else:
            view -= np.uint16(-delta)

    def add_object(self, box: Box, name: str | None = None) -> int:
        """Add a box; returns its unique id."""
        obj_id = self.next_obj_id
        self.next_obj_id += 1
        self.objects[obj_id] = box
        self.names[obj_id] = name if name is not None else f"obj_{obj_id}"
        self._apply(box, +1)
        self.version += 1
        return obj_id

    def remove_object(self, obj_id: int) -> Box:
        box = self.objects.pop(obj_id)
        self.names.pop(obj_id, None)
        self._apply(box, -1)
        self.version += 1
        return box

    def move_object(self, obj_id: int, box: Box) -> None:
        """Replace an object's box, keeping its id."""
        old = self.objects[obj_id]
        self._apply(old, -1)
        self.objects[obj_id] = box
        self._apply(box, +1)
        self.version += 1

    def get_object_count(self) -> int:
        return len(self.objects)

    @property
    def object_count(self) -> int:
        return len(self.objects)

    def copy(self) -> World:
        """An independent copy (for planning on a snapshot while the world changes)."""
        other = World.__new__(World)
        other.grid, other.start, other.goal = self.grid, self.start, self.goal
        other.box_safety_scaling, other.safety_margin = self.box_safety_scaling, self.safety_margin
        other.objects, other.names = dict(self.objects), dict(self.names)
        other.next_obj_id, other.version = self.next_obj_id, self.version
        other._cover = self._cover.copy()
        return other

    # -- grid queries -----------------------------------------------------------------
    @property
    def shape(self) -> Index3:
        return self.grid.shape

    @property
    def blocked(self) -> np.ndarray:
        """Boolean mask of blocked grid points, shape (W, D, H)."""
        return self._cover > 0

    def fingerprint(self) -> str:
        """A short hash of what a planner sees: grid, start and goal points, blocked mask.

        Two worlds with the same fingerprint give every engine the same model, whatever
        objects (names, ids, exact corners) blocked their points.
        """
        h = hashlib.sha256()
        h.update(repr((self.grid, self.start_index, self.goal_index)).encode())
        h.update(np.packbits(self.blocked).tobytes())
        return h.hexdigest()[:16]

    def is_free(self, index: Index3) -> bool:
        return self.grid.contains(index) and self._cover[index] == 0

    def blocking_objects(self, index: Index3) -> list[int]:
        """Ids of the objects whose inflated box blocks a grid point."""
        hits = []
        for obj_id, box in self.objects.items():
            rng = self.grid.box_range(self.inflate(box))
            if rng and all(lo <= i <= hi for i, lo, hi in zip(index, *rng, strict=True)):
                hits.append(obj_id)
        return hits

    def reaches(self, box: Box) -> bool:
        """Whether `box`, inflated as this world inflates it, blocks any grid point.

        The one rule for which obstacles matter (`obstacle_matters`), with this world's
        scaling and margin.
        """
        return obstacle_matters(self.grid, self.inflate(box))

    def inflated_ranges(self) -> Iterator[tuple[int, Index3, Index3]]:
        """(id, lo, hi) inclusive grid ranges of every object that touches the grid."""
        for obj_id, box in self.objects.items():
            rng = self.grid.box_range(self.inflate(box))
            if rng is not None:
                yield obj_id, rng[0], rng[1]

    @property
    def start_index(self) -> Index3:
        return self.grid.nearest_index(self.start)

    @property
    def goal_index(self) -> Index3:
        return self.grid.nearest_index(self.goal)

    # -- frames (the seed's PRISM_to_AirSim_API and back) ------------------------------
    def grid_to_unreal(self, index: Index3) -> Vec3:
        return self.grid.point(index)

    def grid_to_ned(self, index: Index3) -> Vec3:
        """AirSim API position (NED metres from the drone's start) of a grid point."""
        return unreal_to_ned(self.grid.point(index), self.start)

    def ned_to_grid(self, ned_m: Vec3) -> Index3:
        """Nearest grid point (of the grid) to an AirSim API position.

        Clamped into the grid: a drone a little outside the box (a take-off climb over a
        one-layer world, an overshoot at the edge) is at the grid point it is nearest to.
        Whether it has left the box is a question for its position, not its grid point.
        """
        index = self.grid.nearest_index(ned_to_unreal(ned_m, self.start))
        return index3(min(max(i, 0), n - 1) for i, n in zip(index, self.grid.shape, strict=True))

    def ned_to_unreal(self, ned_m: Vec3) -> Vec3:
        return ned_to_unreal(ned_m, self.start)

    def unreal_to_ned(self, point_cm: Vec3) -> Vec3:
        return unreal_to_ned(point_cm, self.start)
