"""The scenario file: the one place user input is read and validated.

A scenario is TOML. At top level it takes the seed's example-input names exactly
(`discretization_factor`, `x_0 … z_max`, `start_*`, `goal_*`), all in Unreal centimetres
with z up; obstacles come from `objects_file` (the seed's line format, or a mesh by its
suffix, relative to the scenario), `point_cloud` (a scan) and inline `[[objects]]`
tables. A mesh or a scan becomes ordinary boxes here (`verifly.meshes.solid_boxes`: the
grid cells that meet it), so everything downstream sees boxes only. Further sections (`[planning]`, `[sim]`,
`[[vehicles]]`, `[[events]]`, `[fly]`, and the mission models `[battery]`,
`[[cost_areas]]`, `[[other_drones]]`, `[wind]`) are optional; a model feature is off
when its section is absent.

Validation collects every problem it can find before giving up, each with its key path
and, where the key can be found in the text, its line, and raises one `ScenarioError`.
Nothing downstream re-reads files: a `Scenario` is frozen and fully resolved.

One module though over 400 lines: every section's pydantic model and the one error path
that names the file, key and line live together, so no input is read anywhere else.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

from pydantic import (
    AllowInfNan,
    BaseModel,
    ConfigDict,
    Field,
    Strict,
    ValidationError,
    field_validator,
    model_validator,
)

from verifly.errors import ObjectFileError, ScenarioError
from verifly.memory import grid_memory_problem
from verifly.objectfile import MESH_SUFFIXES, read_object_file
from verifly.textfile import SCENARIO_LIMIT, UnreadableFile, read_text
from verifly.world import Box, Grid, Vec3

DEFAULT_OBJECT_PREFIX = "TemplateCube_Rounded_"
DEFAULT_MAX_STATES = 20_000_000
MAIN_VEHICLE = "SimpleFlight"  # AirSim's default multirotor name
# How far outside the box of operation a mesh's cells are kept, beyond the safety margin
# and the drone's radius: more than the tracking allowance `verifly.discovery` adds in
# any wind it models below 15 m/s gusts, so no part that can block a grid point or touch
# the drone is dropped.
MESH_PAD_CM = 1000.0
MESH_KEYS = ("mesh_units", "mesh_up", "mesh_offset")

# Numbers are strict (no "12" for 12, no true for 1) and finite; TOML arrays become tuples.
Num = Annotated[float, Strict(), AllowInfNan(False)]
Int = Annotated[int, Strict()]
Str = Annotated[str, Strict()]
Triple = tuple[Num, Num, Num]

# Values a command-line flag can set too: `verifly.options` validates the flag with
# the same type, so a flag and the file accept exactly the same values.
ClockSpeed = Annotated[Num, Field(gt=0, le=10_000)]  # simulated s per wall s
PhysicsStep = Annotated[Num, Field(ge=0.001, le=1)]  # s; below 1 ms the pacer cannot keep up
Duration = Annotated[Num, Field(gt=0)]  # s, positive and finite
MaxStates = Annotated[Int, Field(gt=0)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class ObjectSpec(_Strict):
    name: Str | None = None
    min: Triple
    max: Triple

    @model_validator(mode="after")
    def _ordered(self) -> ObjectSpec:
        for axis, a, b in zip("xyz", self.min, self.max, strict=True):
            if not a < b:
                raise ValueError(f"min {axis} ({a:g}) must be less than max {axis} ({b:g})")
        return self


class EventSpec(_Strict):
    """A scripted change of the scene at a simulated time (the seed's graph_updater)."""

    at: Num = Field(ge=0)
    relative_to: Literal["takeoff", "start"] = "takeoff"
    action: Literal["spawn", "move", "destroy"]
    name: Str
    min: Triple | None = None
    max: Triple | None = None

    @model_validator(mode="after")
    def _needs_box(self) -> EventSpec:
        if self.action in ("spawn", "move"):
            if self.min is None or self.max is None:
                raise ValueError(f"a {self.action} event needs min and max")
            for axis, a, b in zip("xyz", self.min, self.max, strict=True):
                if not a < b:
                    raise ValueError(f"min {axis} ({a:g}) must be less than max {axis} ({b:g})")
        elif self.min is not None or self.max is not None:
            raise ValueError("a destroy event takes no min or max")
        return self


class WindSettings(_Strict):
    """Physical wind in the simulator: steady NED m/s plus a seeded gust."""

    steady: Triple = (0.0, 0.0, 0.0)
    gust: Num = Field(default=0.0, ge=0)
    gust_period: Num = Field(default=2.0, gt=0)
    seed: Int = 0


class SimSettings(_Strict):
    """The built-in simulator. Speeds m/s, times s, lengths cm (like the rest of the file)."""

    clock_speed: ClockSpeed = 1.0
    physics_step: PhysicsStep = 0.01
    # SimpleFlight: VelocityPid kMaxLimit 6 m/s; tilt limit pi/5.5 gives g*tan = 6.3 m/s^2.
    max_speed: Num = Field(default=6.0, gt=0, le=100)
    max_acceleration: Num = Field(default=6.3, gt=0, le=100)
    drone_radius: Num = Field(default=30.0, ge=0, le=1000)
    command_timeout: Num | None = Field(default=None, gt=0)
    wind: WindSettings | None = None


class VehicleSpec(_Strict):
    name: Str = Field(min_length=1)
    start: Triple


class PlanningSettings(_Strict):
    engine: Literal["storm", "prism"] | None = None
    # auto: Storm on a numpy-built model (explicit) for plain worlds, lean text otherwise.
    encoding: Literal["auto", "lean", "seed", "explicit"] = "auto"
    prism_path: Str | None = None
    timeout: Duration = 120.0
    max_states: MaxStates = DEFAULT_MAX_STATES


class FlySettings(_Strict):
    """The mission controller."""

    velocity: Num = Field(default=5.0, gt=0, le=50)
    poll_interval: Num = Field(default=0.2, gt=0, le=60)
    object_pattern: Str = "TemplateCube.*|Cube.*"
    merging_distance: Num = Field(default=0.0, ge=0)
    discovery: Literal["scene", "voxel", "file"] = "scene"
    mission_timeout: Duration = 600.0
    rpc_timeout: Duration = 10.0
    # Simulated seconds per mission time step (one grid move, or one wait). None: the
    # rest-to-rest time of one grid move at the simulator's limits, with a margin.
    step_duration: Num | None = Field(default=None, gt=0, le=600)

    @field_validator("object_pattern")
    @classmethod
    def _regex(cls, v: str) -> str:
        try:
            re.compile(v)
        except re.error as exc:
            raise ValueError(f"not a regular expression: {exc}") from None
        return v


class FailsafeSettings(_Strict):
    """The controller's failsafes: how long to wait before each action (simulated s).

    Modelled on PX4 / ArduPilot: a lost link holds after `link_hold_after` (PX4's
    COM_OF_LOSS_T is 1 s), the controller reconnects with a back-off growing from
    `reconnect_backoff[0]` to `reconnect_backoff[1]` wall seconds, and gives the mission
    up as "land" after `link_land_after`. A failing engine holds the drone, retried every
    `engine_hold` seconds. Battery levels (in the battery model's units) warn, return to
    the nearest safe landing and land. Leaving the box of operation holds, then re-plans
    back in (`hold`) or lands (`land`).
    """

    link_hold_after: Num = Field(default=1.0, gt=0, le=3600)
    link_land_after: Num = Field(default=10.0, gt=0, le=86_400)
    reconnect_backoff: tuple[Num, Num] = (0.05, 1.0)
    engine_hold: Num = Field(default=1.0, gt=0, le=3600)
    battery_warn: Int | None = Field(default=None, ge=0)
    battery_return: Int | None = Field(default=None, ge=0)
    battery_land: Int | None = Field(default=None, ge=0)
    out_of_box_action: Literal["hold", "land"] = "hold"
    out_of_box_hold: Num = Field(default=2.0, gt=0, le=3600)
    max_move_failures: Int = Field(default=3, ge=1, le=1000)

    @model_validator(mode="after")
    def _ordered(self) -> FailsafeSettings:
        lo, hi = self.reconnect_backoff
        if not 0 < lo <= hi:
            raise ValueError("reconnect_backoff must be (initial, max) with 0 < initial <= max")
        if self.link_land_after < self.link_hold_after:
            raise ValueError("link_land_after must not be below link_hold_after")
        levels = [self.battery_warn, self.battery_return, self.battery_land]
        given = [v for v in levels if v is not None]
        if given != sorted(given, reverse=True):
            raise ValueError(
                "battery levels must be battery_warn >= battery_return >= battery_land"
            )
        return self


GridPoint = tuple[Int, Int, Int]


class BatterySettings(_Strict):
    """The battery module: one unit per move and per wait step; no move at zero."""

    capacity: Int = Field(gt=0, le=1_000_000)
    warn_level: Int | None = Field(default=None, ge=0)
    land_level: Int | None = Field(default=None, ge=0)


class CostAreaSpec(_Strict):
    """A box (Unreal cm) where every entered grid point costs `wait_steps` extra waits."""

    name: Str | None = None
    min: Triple
    max: Triple
    wait_steps: Int = Field(ge=1, le=10_000)

    @model_validator(mode="after")
    def _ordered(self) -> CostAreaSpec:
        for axis, a, b in zip("xyz", self.min, self.max, strict=True):
            if not a < b:
                raise ValueError(f"min {axis} ({a:g}) must be less than max {axis} ({b:g})")
        return self


class OtherDroneSpec(_Strict):
    """Another vehicle on a route of grid points, one point per time step.

    `known`: it follows the route exactly. `probabilistic`: each step it advances along
    the route with `p_advance`, hovers with `p_hover`, or with `p_drift` is blown to a
    free neighbour of its route point for that one step, keeping its progress (the three
    sum to 1). After the route's end it hovers there.
    `safety_distance` is in grid points (Chebyshev distance; 0 = not the same point).
    """

    name: Str = Field(min_length=1)
    grid_path: list[GridPoint] = Field(min_length=1)
    mode: Literal["known", "probabilistic"] = "known"
    safety_distance: Int = Field(default=0, ge=0, le=10)
    p_advance: Num = Field(default=1.0, ge=0, le=1)
    p_hover: Num = Field(default=0.0, ge=0, le=1)
    p_drift: Num = Field(default=0.0, ge=0, le=1)

    @model_validator(mode="after")
    def _route(self) -> OtherDroneSpec:
        for i, (a, b) in enumerate(zip(self.grid_path, self.grid_path[1:], strict=False)):
            if sum(abs(p - q) for p, q in zip(a, b, strict=True)) > 1:
                raise ValueError(f"grid_path[{i + 1}] {b} is more than one unit move from {a}")
        if self.mode == "probabilistic":
            total = self.p_advance + self.p_hover + self.p_drift
            if abs(total - 1.0) > 1e-9:
                raise ValueError(f"p_advance + p_hover + p_drift must be 1, got {total:g}")
        return self


class WindModelSettings(_Strict):
    """Wind in the planning model: a move succeeds with `success`, else it drifts.

    `perpendicular`: the rest is split evenly over the (up to four) unit moves at right
    angles to the intended one (along axes with more than one grid point). `downwind`:
    the rest goes one point along `direction`. A drift starts from where the drone was,
    not from the intended point; into an obstacle or out of the grid it is a crash.
    """

    success: Num = Field(gt=0, le=1)
    drift: Literal["perpendicular", "downwind"] = "perpendicular"
    direction: GridPoint | None = None

    @model_validator(mode="after")
    def _direction(self) -> WindModelSettings:
        if self.drift == "downwind" and (
            self.direction is None or sum(abs(c) for c in self.direction) != 1
        ):
            raise ValueError("downwind drift needs direction, a unit grid vector like [0, 1, 0]")
        return self


class ScenarioFile(_Strict):
    """The file's schema, checked before anything is resolved."""

    discretization_factor: Num = Field(gt=0)
    x_0: Num
    y_0: Num
    z_0: Num
    x_max: Num
    y_max: Num
    z_max: Num
    start_x: Num
    start_y: Num
    start_z: Num
    goal_x: Num
    goal_y: Num
    goal_z: Num
    name: Str | None = None
    description: Str | None = None
    objects_file: Str | None = None
    point_cloud: Str | None = None
    mesh_units: Literal["m", "cm", "mm"] = "m"
    mesh_up: Literal["z", "y"] = "z"
    mesh_offset: Triple = (0.0, 0.0, 0.0)  # cm, verifly's frame, added after units and up
    objects: list[ObjectSpec] = []
    box_safety_scaling: Num = Field(default=1.0, gt=0, le=100)
    safety_margin: Num = Field(default=0.0, ge=0)
    planning: PlanningSettings = PlanningSettings()
    sim: SimSettings = SimSettings()
    vehicles: list[VehicleSpec] = []
    events: list[EventSpec] = []
    fly: FlySettings = FlySettings()
    failsafe: FailsafeSettings = FailsafeSettings()
    battery: BatterySettings | None = None
    cost_areas: list[CostAreaSpec] = []
    other_drones: list[OtherDroneSpec] = []
    wind: WindModelSettings | None = None


@dataclass(frozen=True)
class NamedBox:
    """A scene object: a box in Unreal cm with the name the simulator gives it."""

    name: str
    min: Vec3
    max: Vec3

    @property
    def box(self) -> Box:
        return Box(self.min, self.max)


@dataclass(frozen=True)
class Scenario:
    """A validated, resolved scenario."""

    source: str
    discretization_factor: float
    origin: Vec3
    upper: Vec3
    start: Vec3
    goal: Vec3
    objects: tuple[NamedBox, ...]
    box_safety_scaling: float
    safety_margin: float
    planning: PlanningSettings
    sim: SimSettings
    vehicles: tuple[VehicleSpec, ...]  # the main drone (MAIN_VEHICLE at start) first
    events: tuple[EventSpec, ...]
    fly: FlySettings
    battery: BatterySettings | None = None
    cost_areas: tuple[CostAreaSpec, ...] = ()
    other_drones: tuple[OtherDroneSpec, ...] = ()
    wind: WindModelSettings | None = None
    failsafe: FailsafeSettings = FailsafeSettings()
    name: str = "scenario"
    description: str | None = None

    @property
    def grid(self) -> Grid:
        return Grid.from_bounds(self.discretization_factor, self.origin, self.upper)

    @property
    def boxes(self) -> list[Box]:
        return [o.box for o in self.objects]


# -- error reporting -------------------------------------------------------------------

Loc = tuple[int | str, ...]  # a key's place in the file, as pydantic reports it


def _loc_text(loc: Loc) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out or "(top level)"


def _line_of(text: str, loc: Loc) -> int | None:
    """Best-effort line of the key a location names (tomllib keeps no positions)."""
    lines = text.splitlines()
    start = 0
    table: str | None = None
    key: str | None = None
    for i, part in enumerate(loc):
        if isinstance(part, str) and i + 1 < len(loc) and isinstance(loc[i + 1], int):
            table = part
        elif isinstance(part, int) and table is not None:
            header = re.compile(rf"^\s*\[\[\s*{re.escape(table)}\s*\]\]")
            seen = -1
            for n in range(start, len(lines)):
                if header.match(lines[n]):
                    seen += 1
                    if seen == part:
                        start = n + 1
                        break
            else:
                return None
            table = None
        elif isinstance(part, str):
            header = re.compile(rf"^\s*\[\s*{re.escape(part)}\s*\]")
            for n in range(start, len(lines)):
                if header.match(lines[n]):
                    start = n + 1
                    break
            else:
                key = part
                break
            key = None
    if key is None:
        return start if start else None
    pattern = re.compile(rf"^\s*{re.escape(key)}\s*=")
    for n in range(start, len(lines)):
        if pattern.match(lines[n]):
            return n + 1
    return None


def _problems(exc: ValidationError, text: str) -> list[str]:
    out = []
    for err in exc.errors():
        loc = tuple(err["loc"])
        # pydantic appends the union member or model name to some locations; drop them.
        loc = tuple(p for p in loc if not (isinstance(p, str) and p[:1].isupper()))
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
            suggestion = _did_you_mean(str(loc[-1]), loc[:-1])
            if suggestion:
                msg += f" (did you mean {suggestion!r}?)"
        elif err["type"] == "finite_number":
            msg = "must be a finite number (NaN and infinity are not allowed)"
        where = _loc_text(loc)
        line = _line_of(text, loc)
        out.append(f"line {line}: {where}: {msg}" if line else f"{where}: {msg}")
    return out


def _did_you_mean(key: str, parent: Loc) -> str | None:
    import difflib

    model: type[BaseModel] = ScenarioFile
    for part in parent:
        if isinstance(part, int):
            continue
        field = model.model_fields.get(part)
        if field is None:
            return None
        ann = field.annotation
        args = getattr(ann, "__args__", ())
        candidates = [ann, *args]
        nxt = next(
            (c for c in candidates if isinstance(c, type) and issubclass(c, BaseModel)), None
        )
        if nxt is None:
            return None
        model = nxt
    close = difflib.get_close_matches(key, list(model.model_fields), n=1)
    return close[0] if close else None


# -- loading ---------------------------------------------------------------------------


def load_scenario(path: str | Path, *, max_states: int | None = None) -> Scenario:
    """Read, validate and resolve a scenario file."""
    p = Path(path)
    try:
        text = read_text(p, limit=SCENARIO_LIMIT)
    except FileNotFoundError:
        raise ScenarioError(str(p), ["file not found"]) from None
    except UnreadableFile as exc:
        raise ScenarioError(str(p), [str(exc)]) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(str(p), [f"not valid TOML: {exc}"]) from None
    return scenario_from_dict(
        data, source=str(p), base_dir=p.parent, text=text, max_states=max_states
    )


def scenario_from_dict(
    data: dict[str, object],  # parsed TOML: checked by the pydantic model below
    *,
    source: str = "<scenario>",
    base_dir: str | Path = ".",
    text: str = "",
    max_states: int | None = None,
) -> Scenario:
    """Validate and resolve a scenario given as a mapping (as TOML would parse it)."""
    try:
        raw = ScenarioFile.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(source, _problems(exc, text)) from None
    ck = _Checks(text, [])
    limit = max_states if max_states is not None else raw.planning.max_states
    _check_axes(ck, raw, limit)
    grid = None
    if not ck.problems:
        grid = Grid.from_bounds(raw.discretization_factor, _origin(raw), _upper(raw))
        if not _check_grid_size(ck, grid, limit):
            grid = None  # too big to voxelise a mesh on
    objects = _read_objects(ck, raw, Path(base_dir), grid)
    if grid is not None and not ck.problems:
        _check_ends(ck, raw, grid, objects)
        if not ck.problems:
            _check_other_drones(ck, raw, grid)
    names = [MAIN_VEHICLE, *(v.name for v in raw.vehicles), *(d.name for d in raw.other_drones)]
    if len(set(names)) != len(names):
        ck.problems.append(
            f"{ck.line('vehicles')}vehicles: vehicle names must be unique and not {MAIN_VEHICLE!r}"
        )
    if ck.problems:
        raise ScenarioError(source, ck.problems)
    return _resolve(raw, source, objects, _fly_settings(raw))


@dataclass
class _Checks:
    """The problems found so far, and the line of the scenario's text a key is on."""

    text: str
    problems: list[str]

    def line(self, *loc: int | str) -> str:
        """ "line N: " for the key at `loc`, or "" when the text does not say."""
        n = _line_of(self.text, loc)
        return f"line {n}: " if n else ""


def _origin(raw: ScenarioFile) -> Vec3:
    return (raw.x_0, raw.y_0, raw.z_0)


def _upper(raw: ScenarioFile) -> Vec3:
    return (raw.x_max, raw.y_max, raw.z_max)


def _start(raw: ScenarioFile) -> Vec3:
    return (raw.start_x, raw.start_y, raw.start_z)


def _goal(raw: ScenarioFile) -> Vec3:
    return (raw.goal_x, raw.goal_y, raw.goal_z)


def _check_axes(ck: _Checks, raw: ScenarioFile, limit: int) -> None:
    """Each axis of the box of operation has between 1 and `limit` grid points."""
    alpha, line = raw.discretization_factor, ck.line
    for axis, o, u in zip("xyz", _origin(raw), _upper(raw), strict=True):
        points = (u - o) / alpha
        if u <= o:
            ck.problems.append(
                f"{line(f'{axis}_max')}{axis}_max ({u:g}) must be greater than {axis}_0 ({o:g})"
            )
        elif not math.isfinite(points) or points > limit:
            ck.problems.append(
                f"{line(f'{axis}_max')}{axis}: ({axis}_max - {axis}_0) / discretization_factor is "
                f"{points:.3g} grid points, more than planning.max_states = {limit:,}"
            )
        elif math.floor(points) < 1:
            ck.problems.append(
                f"{line(f'{axis}_max')}{axis}_max - {axis}_0 ({u - o:g}) is smaller than "
                f"discretization_factor ({alpha:g}): no grid points on {axis}"
            )


def _is_mesh(objects_file: str | None) -> bool:
    return objects_file is not None and Path(objects_file).suffix.lower() in MESH_SUFFIXES


def _read_objects(
    ck: _Checks, raw: ScenarioFile, base_dir: Path, grid: Grid | None
) -> list[NamedBox]:
    """The objects file's boxes, the point cloud's, then the scenario's own; names made
    up where missing must not repeat. A mesh or a scan needs the grid (None: a problem
    with the grid is already reported, and it is not read)."""
    objects: list[NamedBox] = []
    if raw.objects_file is not None and not _is_mesh(raw.objects_file):
        obj_path = base_dir / raw.objects_file
        try:
            for box in read_object_file(obj_path):
                objects.append(NamedBox(f"{DEFAULT_OBJECT_PREFIX}{len(objects)}", box.min, box.max))
        except ObjectFileError as exc:
            ck.problems.append(f"{ck.line('objects_file')}objects_file: {exc}")
    solids = [("objects_file", raw.objects_file, "mesh") if _is_mesh(raw.objects_file) else None,
              ("point_cloud", raw.point_cloud, "points") if raw.point_cloud else None]  # fmt: skip
    for key, file, kind in (s for s in solids if s is not None):
        if grid is not None and file is not None:
            objects.extend(_solid_objects(ck, raw, key, base_dir / file, kind, grid))
    if not any(solids):
        for key in MESH_KEYS:
            if key in raw.model_fields_set:
                ck.problems.append(
                    f"{ck.line(key)}{key}: applies to a mesh objects_file "
                    f"({', '.join(MESH_SUFFIXES)}) or a point_cloud, and there is neither"
                )
    for spec in raw.objects:
        name = spec.name or f"{DEFAULT_OBJECT_PREFIX}{len(objects)}"
        objects.append(NamedBox(name, spec.min, spec.max))
    seen: set[str] = set()
    for i, obj in enumerate(objects):
        if obj.name in seen:
            ck.problems.append(
                f"{ck.line('objects', i, 'name')}objects: duplicate object name {obj.name!r}"
            )
        seen.add(obj.name)
    return objects


def _solid_objects(
    ck: _Checks, raw: ScenarioFile, key: str, path: Path, kind: str, grid: Grid
) -> list[NamedBox]:
    """A mesh's or a scan's covering boxes, named `<stem>_0001` on (a problem if unusable)."""
    from verifly.meshes import solid_boxes  # trimesh loads slowly: only when needed

    pad = MESH_PAD_CM + raw.safety_margin + raw.sim.drone_radius
    try:
        boxes = solid_boxes(
            path, grid, kind=kind, units=raw.mesh_units, up=raw.mesh_up,
            offset=raw.mesh_offset, pad=pad,
        )  # fmt: skip
    except ScenarioError as exc:
        ck.problems.append(f"{ck.line(key)}{key}: {exc}")
        return []
    stem = path.stem
    return [NamedBox(f"{stem}_{i:04d}", b.min, b.max) for i, b in enumerate(boxes, start=1)]


def _fly_settings(raw: ScenarioFile) -> FlySettings:
    """`fly`, with `<stem>_<digits>` (a mesh's or a scan's box names) added to the
    default object pattern, so scene discovery sees them. A pattern the file sets is
    kept as it is (`verifly.worldbuild` warns about the objects it misses)."""
    files = [raw.objects_file if _is_mesh(raw.objects_file) else None, raw.point_cloud]
    extra = [re.escape(Path(f).stem) + r"_\d+" for f in files if f]
    if not extra or "object_pattern" in raw.fly.model_fields_set:
        return raw.fly
    return raw.fly.model_copy(update={"object_pattern": "|".join([raw.fly.object_pattern, *extra])})


def _check_grid_size(ck: _Checks, grid: Grid, limit: int) -> bool:
    """The grid fits the limit and memory (else a problem, and False)."""
    if grid.size > limit:
        ck.problems.append(
            f"the grid has {grid.size:,} points ({grid.shape[0]} x {grid.shape[1]} x "
            f"{grid.shape[2]}), more than planning.max_states = {limit:,}; raise the limit "
            "or coarsen discretization_factor"
        )
        return False
    if (memory := grid_memory_problem(grid.size)) is not None:
        ck.problems.append(memory)
        return False
    return True


def _check_ends(ck: _Checks, raw: ScenarioFile, grid: Grid, objects: list[NamedBox]) -> None:
    """Start and goal are on the grid and not in an obstacle."""
    for label, point, key in (("start", _start(raw), "start_x"), ("goal", _goal(raw), "goal_x")):
        index = grid.nearest_index(point)
        if not grid.contains(index):
            ck.problems.append(
                f"{ck.line(key)}{label} ({point[0]:g}, {point[1]:g}, {point[2]:g}) is outside "
                f"the box of operation (grid point {index}, grid is {grid.shape})"
            )
            continue
        for obj in objects:
            rng = grid.box_range(obj.box.inflated(raw.box_safety_scaling, raw.safety_margin))
            if rng and all(lo <= i <= hi for i, lo, hi in zip(index, *rng, strict=True)):
                ck.problems.append(
                    f"{ck.line(key)}{label} grid point {index} is inside obstacle {obj.name!r} "
                    "(after inflation)"
                )
                break


def _check_other_drones(ck: _Checks, raw: ScenarioFile, grid: Grid) -> None:
    """Every other drone's route stays on the grid (the first point off it is named)."""
    for i, drone in enumerate(raw.other_drones):
        for j, point in enumerate(drone.grid_path):
            if not grid.contains(point):
                ck.problems.append(
                    f"{ck.line('other_drones', i, 'grid_path')}other_drones[{i}].grid_path[{j}] "
                    f"{tuple(point)} is outside the grid {grid.shape}"
                )
                break


def _resolve(raw: ScenarioFile, source: str, objects: list[NamedBox], fly: FlySettings) -> Scenario:
    """The checked file as a `Scenario`: vehicles with the main one first, a name."""
    start = _start(raw)
    grid = Grid.from_bounds(raw.discretization_factor, _origin(raw), _upper(raw))
    others = tuple(
        VehicleSpec(name=d.name, start=grid.point(d.grid_path[0])) for d in raw.other_drones
    )
    vehicles = (VehicleSpec(name=MAIN_VEHICLE, start=start), *raw.vehicles, *others)
    return Scenario(
        source=source,
        discretization_factor=raw.discretization_factor,
        origin=_origin(raw),
        upper=_upper(raw),
        start=start,
        goal=_goal(raw),
        objects=tuple(objects),
        box_safety_scaling=raw.box_safety_scaling,
        safety_margin=raw.safety_margin,
        planning=raw.planning,
        sim=raw.sim,
        vehicles=vehicles,
        events=tuple(raw.events),
        fly=fly,
        battery=raw.battery,
        cost_areas=tuple(raw.cost_areas),
        other_drones=tuple(raw.other_drones),
        wind=raw.wind,
        failsafe=raw.failsafe,
        name=raw.name or Path(source).stem,
        description=raw.description,
    )
