"""The simulator's world: named axis-aligned boxes, vehicle starts and timed events.

Frames. Everything here is in the *world NED frame*: metres, x north, y east, z down, with
its origin at the main vehicle's start (the scenario's `start`). That is the frame AirSim
reports scene objects in. Each vehicle's own API frame (its kinematics, its move targets)
is the world frame shifted by that vehicle's start, as in AirSim; for the main vehicle the
two coincide.

Boxes are what AirSim's Blocks cubes are: a 1 m cube scaled, so a box's scale *is* its size
in metres, and the box is axis aligned (rotations are ignored).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal, TypedDict, Unpack

import numpy as np

if TYPE_CHECKING:
    from verifly.scenario import Scenario

from verifly.triples import Vec3, vec3


@dataclass(frozen=True)
class SceneBox:
    """A named axis-aligned box: centre and size in world NED metres."""

    name: str
    center: Vec3
    size: Vec3

    def __post_init__(self) -> None:
        if any(not math.isfinite(v) for v in (*self.center, *self.size)):
            raise ValueError(f"box {self.name!r}: centre and size must be finite")
        if any(s < 0 for s in self.size):
            raise ValueError(f"box {self.name!r}: size must not be negative")

    @classmethod
    def from_corners(cls, name: str, a: Vec3, b: Vec3) -> SceneBox:
        """A box spanning two opposite corners given in any order."""
        lo = [min(p, q) for p, q in zip(a, b, strict=True)]
        hi = [max(p, q) for p, q in zip(a, b, strict=True)]
        center = vec3((p + q) / 2 for p, q in zip(lo, hi, strict=True))
        size = vec3(q - p for p, q in zip(lo, hi, strict=True))
        return cls(name, center, size)

    @property
    def min(self) -> Vec3:
        return vec3(c - s / 2 for c, s in zip(self.center, self.size, strict=True))

    @property
    def max(self) -> Vec3:
        return vec3(c + s / 2 for c, s in zip(self.center, self.size, strict=True))


@dataclass(frozen=True)
class SceneEvent:
    """A scripted change at a simulated time (the seed's graph updater).

    `at` is in simulated seconds after the simulator started (`relative_to="start"`) or after
    the main vehicle's first take-off command (`"takeoff"`). `spawn` adds (or replaces) the
    box, `move` changes an existing box's extent, `destroy` removes it.
    """

    at: float
    action: Literal["spawn", "move", "destroy"]
    name: str
    box: SceneBox | None = None
    relative_to: Literal["takeoff", "start"] = "start"


@dataclass(frozen=True)
class WindConfig:
    """Steady wind plus a seeded, smoothly varying gust (NED m/s)."""

    steady: Vec3 = (0.0, 0.0, 0.0)
    gust: float = 0.0
    gust_period: float = 2.0
    seed: int = 0


@dataclass(frozen=True)
class VehicleParams:
    """Point-mass limits of a multirotor.

    Defaults follow AirSim's SimpleFlight (AirLib simple_flight/firmware/Params.hpp):
    the velocity PID output is limited to 6 m/s (`VelocityPid::kMaxLimit`), and the tilt
    to pi/5.5 rad (`AngleLevelPid::max_limit`), which caps horizontal acceleration at
    g*tan(pi/5.5) = 6.3 m/s^2. The take-off climbs 3 m at 0.5 m/s as
    `MultirotorApiBase::takeoff` does. The radius is the generic quad's arm (0.2275 m,
    AirLib MultiRotorParams) plus a propeller, rounded to 0.3 m.
    """

    max_speed: float = 6.0
    max_acceleration: float = 9.80665 * math.tan(math.pi / 5.5)
    radius: float = 0.3
    takeoff_height: float = 3.0
    takeoff_speed: float = 0.5
    landing_speed: float = 1.0
    arrive_tolerance: float = 0.05
    command_timeout: float | None = None


@dataclass(frozen=True)
class SimConfig:
    """How the simulator runs: time, physics and disturbances."""

    clock_speed: float = 1.0
    physics_step: float = 0.01
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    wind: WindConfig | None = None
    record_interval: float = 0.05

    def __post_init__(self) -> None:
        if not self.clock_speed > 0:
            raise ValueError("clock_speed must be positive")
        if not self.physics_step > 0:
            raise ValueError("physics_step must be positive")


class SimConfigFields(TypedDict, total=False):
    """`SimConfig`'s fields as keywords: what `Scene.from_scenario` lets a caller override."""

    clock_speed: float
    physics_step: float
    vehicle: VehicleParams
    wind: WindConfig | None
    record_interval: float


@dataclass(frozen=True)
class VehicleStart:
    """A vehicle's name and start position in world NED metres."""

    name: str
    start: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Scene:
    """The initial world: boxes, vehicles (first = default), events and settings.

    `unreal_origin_cm` is the main start in Unreal centimetres when the scene came from a
    scenario; it lets `simGetObjectPose(..., ned=False)` answer in Unreal's frame.
    """

    boxes: tuple[SceneBox, ...] = ()
    vehicles: tuple[VehicleStart, ...] = (VehicleStart("SimpleFlight"),)
    events: tuple[SceneEvent, ...] = ()
    config: SimConfig = field(default_factory=SimConfig)
    unreal_origin_cm: Vec3 = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if not self.vehicles:
            raise ValueError("a scene needs at least one vehicle")
        names = [v.name for v in self.vehicles]
        if len(set(names)) != len(names) or "" in names:
            raise ValueError(f"vehicle names must be unique and non-empty: {names}")
        boxes = [b.name for b in self.boxes]
        if len(set(boxes)) != len(boxes):
            raise ValueError("box names must be unique")

    @classmethod
    def from_scenario(cls, scenario: Scenario, **overrides: Unpack[SimConfigFields]) -> Scene:
        """The scenario's scene: Unreal cm boxes become world NED metre boxes.

        The simulator uses the boxes as they are, without the planner's safety scaling or
        margin. `overrides` replace `SimConfig` fields (e.g. `clock_speed=50`).
        """
        from verifly.world import unreal_to_ned

        origin = vec3(scenario.start)

        def box(name: str, lo: Iterable[float], hi: Iterable[float]) -> SceneBox:
            return SceneBox.from_corners(
                name, unreal_to_ned(vec3(lo), origin), unreal_to_ned(vec3(hi), origin)
            )

        s = scenario.sim
        wind = None
        if s.wind is not None:
            wind = WindConfig(
                steady=vec3(s.wind.steady),
                gust=float(s.wind.gust),
                gust_period=float(s.wind.gust_period),
                seed=int(s.wind.seed),
            )
        params = VehicleParams(
            max_speed=float(s.max_speed),
            max_acceleration=float(s.max_acceleration),
            radius=float(s.drone_radius) / 100.0,
            command_timeout=None if s.command_timeout is None else float(s.command_timeout),
        )
        config_args: SimConfigFields = {
            "clock_speed": float(s.clock_speed),
            "physics_step": float(s.physics_step),
            "vehicle": params,
            "wind": wind,
        }
        config_args.update(overrides)
        events = []
        for e in scenario.events:
            b = None if e.min is None or e.max is None else box(e.name, e.min, e.max)
            events.append(SceneEvent(float(e.at), e.action, e.name, b, e.relative_to))
        return cls(
            boxes=tuple(box(o.name, o.min, o.max) for o in scenario.objects),
            vehicles=tuple(
                VehicleStart(v.name, unreal_to_ned(vec3(v.start), origin))
                for v in scenario.vehicles
            ),
            events=tuple(events),
            config=SimConfig(**config_args),
            unreal_origin_cm=origin,
        )


@dataclass(frozen=True)
class Contact:
    """A sphere touching a box: the box, the closest point on it and the outward normal."""

    name: str
    object_id: int
    impact_point: Vec3
    normal: Vec3
    penetration_depth: float


class ObjectStore:
    """The live boxes, with numpy arrays of their corners for fast sphere tests.

    Insertion order is kept (AirSim lists objects in a stable order); `object_id` is the
    position at spawn time, never reused.
    """

    def __init__(self, boxes: Iterable[SceneBox] = ()) -> None:
        self._boxes: dict[str, SceneBox] = {}
        self._ids: dict[str, int] = {}
        self._next_id = 0
        self._lo = np.zeros((0, 3))
        self._hi = np.zeros((0, 3))
        self._names: list[str] = []
        for b in boxes:  # one rebuild for them all: a city from a mesh has thousands
            self._add(b)
        self._rebuild()

    def __contains__(self, name: str) -> bool:
        return name in self._boxes

    def __len__(self) -> int:
        return len(self._boxes)

    def get(self, name: str) -> SceneBox | None:
        return self._boxes.get(name)

    def names(self) -> list[str]:
        return list(self._boxes)

    def boxes(self) -> list[SceneBox]:
        return list(self._boxes.values())

    def put(self, box: SceneBox) -> None:
        """Add or replace a box."""
        self._add(box)
        self._rebuild()

    def _add(self, box: SceneBox) -> None:
        if box.name not in self._ids:
            self._ids[box.name] = self._next_id
            self._next_id += 1
        self._boxes[box.name] = box

    def remove(self, name: str) -> bool:
        if self._boxes.pop(name, None) is None:
            return False
        self._ids.pop(name, None)
        self._rebuild()
        return True

    def unique_name(self, name: str) -> str:
        """`name`, or `name_1`, `name_2` ... if taken (AirSim renames clashing spawns)."""
        if name not in self._boxes:
            return name
        n = 1
        while f"{name}_{n}" in self._boxes:
            n += 1
        return f"{name}_{n}"

    def _rebuild(self) -> None:
        self._names = list(self._boxes)
        if self._names:
            self._lo = np.array([self._boxes[n].min for n in self._names], dtype=float)
            self._hi = np.array([self._boxes[n].max for n in self._names], dtype=float)
        else:
            self._lo = np.zeros((0, 3))
            self._hi = np.zeros((0, 3))

    def touching(self, p: Vec3, radius: float) -> list[str]:
        """Names of the boxes a sphere at `p` (world NED) overlaps or touches."""
        if not self._names:
            return []
        q = np.asarray(p, dtype=float)
        gap = np.maximum(np.maximum(self._lo - q, q - self._hi), 0.0)
        d2 = np.einsum("ij,ij->i", gap, gap)
        hit = np.nonzero(d2 <= radius * radius)[0]
        return [self._names[i] for i in hit]

    def contact(self, name: str, p: Vec3, radius: float) -> Contact:
        """Where a sphere at `p` meets box `name`: closest point, normal, depth."""
        b = self._boxes[name]
        closest = vec3(min(max(c, lo), hi) for c, lo, hi in zip(p, b.min, b.max, strict=True))
        d = [pc - cc for pc, cc in zip(p, closest, strict=True)]
        dist = math.sqrt(sum(v * v for v in d))
        if dist > 1e-12:
            normal = vec3(v / dist for v in d)
        else:  # centre inside the box: push out along the nearest face
            faces = [(p[i] - b.min[i], i, -1.0) for i in range(3)]
            faces += [(b.max[i] - p[i], i, 1.0) for i in range(3)]
            _, axis, sign = min(faces)
            normal = vec3(sign if i == axis else 0.0 for i in range(3))
        return Contact(
            name=name,
            object_id=self._ids[name],
            impact_point=closest,
            normal=normal,
            penetration_depth=max(0.0, radius - dist),
        )

    def occupancy(self, center: Vec3, counts: tuple[int, int, int], res: float) -> np.ndarray:
        """AirSim's voxel grid: cell (i, j, k) is occupied if its cube overlaps a box.

        Cell centres are `center + ((i - nx//2) res, (j - ny//2) res, -(k - nz//2) res)` in
        NED (k counts up, as Unreal's z does), exactly as AirSim's `createVoxelGrid` places
        them. Overlap is strict: a box merely touching a cell's face leaves it free.
        Returns a bool array shaped (nx, ny, nz).
        """
        nx, ny, nz = counts
        occ = np.zeros((nx, ny, nz), dtype=bool)
        if nx <= 0 or ny <= 0 or nz <= 0:
            return occ
        cx = center[0] + (np.arange(nx) - nx // 2) * res
        cy = center[1] + (np.arange(ny) - ny // 2) * res
        cz = center[2] - (np.arange(nz) - nz // 2) * res
        h = res / 2
        for b in self._boxes.values():
            lo, hi = b.min, b.max
            mx = (cx - h < hi[0]) & (cx + h > lo[0])
            my = (cy - h < hi[1]) & (cy + h > lo[1])
            mz = (cz - h < hi[2]) & (cz + h > lo[2])
            if mx.any() and my.any() and mz.any():
                occ |= mx[:, None, None] & my[None, :, None] & mz[None, None, :]
        return occ
