"""The flight's audit: what was flown, measured against the whole scene after the fact.

The plan's guarantee is a claim about a model; the audit checks it where it matters, in
the scene the drone flew through. It reads only records: the trajectory (the built-in
simulator's own, dense one, or the controller's telemetry against a real AirSim), the
scene's objects over time and the certified paths from the event log. It never consults
the planner's world, so an obstacle the planner left out, a box that appeared between two
readings, or a drone that cut a corner shows up here even when the simulator flagged no
collision.

Figures (all in metres, times in simulated seconds since take-off):

* **clearance**: the smallest distance from the drone's centre to any object the scene
  held at that instant. Below the drone's radius the flight is `unsafe`.
* **separation**: the smallest distance between the drone's centre and another vehicle's,
  each track taken from its own API frame into the world frame. Below twice the radius
  (the two bodies touch) the flight is `unsafe`.
* **tracking error**: the largest distance from the drone to the certified segments it
  was following, from take-off to the mission's end: the union of the paths published
  so far for a path or a schedule; the grid lines (every unit move between grid points)
  for a policy, which decides its moves point by point. The grid's clearance argument
  (`verifly.world`) assumes this stays within the tracking tolerance.

Between two samples the drone is taken to move on the straight line joining them (the
samples are at most 0.05 simulated s apart in flight, so the chord is within a few
millimetres of the curve flown); the line is walked in steps of at most `STEP_M`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from verifly.jsondata import JsonObject
from verifly.triples import Index3, Vec3

STEP_M = 0.02  # the finest spacing the recorded line is walked in
NS = 1_000_000_000


@dataclass(frozen=True)
class SceneObject:
    """One object as the scene held it, world NED metres, over [appeared, removed)."""

    name: str
    lo: Vec3
    hi: Vec3
    appeared_ns: int | None = None  # None: there from the start
    removed_ns: int | None = None  # None: there to the end


@dataclass(frozen=True)
class VehicleTrack:
    """A vehicle's recorded positions in the world frame, in time order."""

    name: str
    ns: np.ndarray  # int64 nanoseconds
    pos: np.ndarray  # (n, 3) world NED metres


@dataclass(frozen=True)
class FlightRecord:
    """Everything the audit reads: vehicle tracks and the scene over time."""

    tracks: dict[str, VehicleTrack]
    objects: list[SceneObject]
    source: str  # "simulator" (its own trajectory) or "telemetry" (the controller's)


@dataclass(frozen=True)
class CertifiedPath:
    """A path a model checker certified, in NED metres, and when it was published."""

    published_ns: int
    points: list[Vec3]


@dataclass
class Audit:
    """The audit's figures and its verdict."""

    min_clearance_m: float | None = None
    min_clearance_object: str | None = None
    min_clearance_t: float | None = None
    min_separation_m: float | None = None
    min_separation_vehicle: str | None = None
    min_separation_t: float | None = None
    max_tracking_error_m: float | None = None
    max_tracking_error_t: float | None = None
    tracking_tolerance_m: float = 0.0
    tracking_exceeded: bool = False
    radius_m: float = 0.0
    required_separation_m: float = 0.0
    unsafe: bool = False
    reasons: list[str] = field(default_factory=list)
    objects: int = 0
    vehicles: int = 0
    samples: int = 0
    source: str = ""

    def to_dict(self) -> JsonObject:
        return asdict(self)


# -- reading the records ------------------------------------------------------------------


class _SceneHistory:
    """Objects as they come and go: each one's box and since when, ended into the past."""

    def __init__(self) -> None:
        self.live: dict[str, tuple[Vec3, Vec3, int | None]] = {}
        self.past: list[SceneObject] = []

    def put(self, name: str, lo: Vec3, hi: Vec3, at: int | None) -> None:
        self.end(name, at)
        self.live[name] = (lo, hi, at)

    def end(self, name: str, at: int | None) -> None:
        old = self.live.pop(name, None)
        if old is not None:
            self.past.append(SceneObject(name, old[0], old[1], old[2], at))

    def objects(self) -> list[SceneObject]:
        return self.past + [SceneObject(n, lo, hi, at) for n, (lo, hi, at) in self.live.items()]


def read_simulator_record(path: Path) -> FlightRecord:
    """The built-in simulator's trajectory file: tracks (world frame) and scene history.

    Tolerates a last line cut short (the simulator may still be writing).
    """
    starts: dict[str, Vec3] = {}
    raw: dict[str, list[tuple[int, Vec3]]] = {}
    scene = _SceneHistory()
    with Path(path).open(encoding="utf-8") as f:
        for line in f:
            try:
                obj = json.loads(line)
            except json.JSONDecodeError:
                continue  # a line still being written
            ns = int(obj.get("ns", round(float(obj.get("t", 0.0)) * NS)))
            kind = obj.get("event")
            if kind == "vehicle":
                starts[str(obj["vehicle"])] = _vec(obj["start"])
            elif kind == "scene":
                name, action = str(obj["name"]), obj.get("action")
                if action != "destroy" and "min" in obj:
                    at = None if action == "initial" else ns
                    scene.put(name, _vec(obj["min"]), _vec(obj["max"]), at)
                else:
                    scene.end(name, ns)
            elif kind is None and "pos" in obj:
                raw.setdefault(str(obj["vehicle"]), []).append((ns, _vec(obj["pos"])))
    tracks = {
        name: _track(name, pts, starts.get(name, (0.0, 0.0, 0.0))) for name, pts in raw.items()
    }
    return FlightRecord(tracks, scene.objects(), "simulator")


def telemetry_record(
    vehicle: str,
    samples: Iterable[tuple[float, Vec3, Vec3]],
    objects: Iterable[SceneObject],
) -> FlightRecord:
    """The controller's own readings (against a real AirSim): one track, the scene it listed."""
    pts = [(int(round(t * NS)), p) for t, p, _v in samples]
    tracks = {vehicle: _track(vehicle, pts, (0.0, 0.0, 0.0))} if pts else {}
    return FlightRecord(tracks, list(objects), "telemetry")


def _vec(v: Sequence[float]) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))


def _track(name: str, pts: list[tuple[int, Vec3]], start: Vec3) -> VehicleTrack:
    pts.sort(key=lambda p: p[0])
    ns = np.array([p[0] for p in pts], dtype=np.int64)
    pos = np.array([p[1] for p in pts], dtype=float).reshape(-1, 3) + np.asarray(start)
    return VehicleTrack(name, ns, pos)


# -- measuring ----------------------------------------------------------------------------


def densify(track: VehicleTrack, step: float = STEP_M) -> tuple[np.ndarray, np.ndarray]:
    """Times (ns, float) and positions along the recorded line, at most `step` apart."""
    if len(track.ns) < 2:
        return track.ns.astype(float), track.pos
    d = np.linalg.norm(np.diff(track.pos, axis=0), axis=1)
    pieces = np.maximum(1, np.ceil(d / step).astype(int))
    idx = np.repeat(np.arange(len(d)), pieces)
    frac = (np.arange(pieces.sum()) - np.repeat(np.cumsum(pieces) - pieces, pieces)) / np.repeat(
        pieces, pieces
    )
    t0, t1 = track.ns[:-1].astype(float), track.ns[1:].astype(float)
    times = np.concatenate([t0[idx] + (t1[idx] - t0[idx]) * frac, track.ns[-1:].astype(float)])
    pos = np.concatenate(
        [track.pos[:-1][idx] + (track.pos[1:][idx] - track.pos[:-1][idx]) * frac[:, None],
         track.pos[-1:]]
    )  # fmt: skip
    return times, pos


def box_distance(points: np.ndarray, lo: Sequence[float], hi: Sequence[float]) -> np.ndarray:
    """Distance from each point to an axis-aligned box (0 inside)."""
    gap = np.maximum(np.maximum(np.asarray(lo) - points, points - np.asarray(hi)), 0.0)
    return np.sqrt((gap * gap).sum(axis=1))


def segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from each point to the nearest of the segments a[k]-b[k]; (n,) array."""
    best = np.full(len(points), np.inf)
    ab = b - a
    length2 = np.maximum((ab * ab).sum(axis=1), 1e-18)
    for k in range(len(a)):  # segments are few: a path's straight runs
        u = np.clip(((points - a[k]) @ ab[k]) / length2[k], 0.0, 1.0)
        q = a[k] + u[:, None] * ab[k]
        best = np.minimum(best, np.linalg.norm(points - q, axis=1))
    return best


def straight_runs(points: Sequence[Vec3]) -> tuple[np.ndarray, np.ndarray]:
    """A polyline's maximal straight runs as segment ends (a, b); a lone point is one."""
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(p) == 1:
        return p.copy(), p.copy()
    keep = [0]
    for i in range(1, len(p) - 1):
        d0, d1 = p[i] - p[keep[-1]], p[i + 1] - p[i]
        if np.linalg.norm(np.cross(d0, d1)) > 1e-9 or float(d0 @ d1) < 0:
            keep.append(i)
    keep.append(len(p) - 1)
    ends = p[keep]
    return ends[:-1], ends[1:]


def lattice_distance(points: np.ndarray, to_grid: Callable[[np.ndarray], np.ndarray],
                     alpha_m: float) -> np.ndarray:  # fmt: skip
    """Distance from each point to the nearest grid line (the unit moves of a policy)."""
    g = to_grid(points)
    off = np.abs(g - np.round(g)) * alpha_m  # per axis, to the nearest grid plane
    sq = off * off
    total = sq.sum(axis=1)
    return np.sqrt(np.min(total[:, None] - sq, axis=1))  # a line runs along one axis


def audit_flight(
    record: FlightRecord,
    *,
    main: str,
    radius: float,
    tolerance: float,
    zero_ns: int | None,
    end_ns: int | None,
    start_ns: int | None = None,
    certified: Sequence[CertifiedPath] = (),
    lattice: tuple[Callable[[np.ndarray], np.ndarray], float] | None = None,
) -> Audit:
    """Measure clearance, separation and tracking from the records alone (module doc).

    `certified` are the paths a path or schedule flight followed; `lattice` (a map from
    world NED to fractional grid coordinates, and the grid step in metres) stands in for
    them when a policy decided the moves. Times are reported from take-off (`zero_ns`);
    tracking counts from the first move (`start_ns`, after the take-off's hold) to the
    mission's end (`end_ns`).
    """
    out = Audit(
        tracking_tolerance_m=tolerance, radius_m=radius, required_separation_m=2.0 * radius,
        objects=len(record.objects), vehicles=max(0, len(record.tracks) - 1),
        source=record.source,
    )  # fmt: skip
    track = record.tracks.get(main)
    if track is None or len(track.ns) == 0:
        return out
    flight = _Dense(*densify(track), zero=0 if zero_ns is None else zero_ns)
    out.samples = len(track.ns)
    _measure_clearance(out, record.objects, flight, radius)
    others = {n: t for n, t in record.tracks.items() if n != main and len(t.ns) > 0}
    _measure_separation(out, others, flight)
    first = start_ns if start_ns is not None else zero_ns
    _measure_tracking(out, flight, first, end_ns, certified, lattice, tolerance)
    return out


@dataclass(frozen=True)
class _Dense:
    """The main vehicle's densified track (`densify`) and the take-off time."""

    times: np.ndarray  # ns, float
    pos: np.ndarray  # world NED, metres
    zero: int  # take-off, ns

    def rel(self, ns: float) -> float:
        """Simulated seconds after take-off, rounded to the millisecond."""
        return round((ns - self.zero) / NS, 3)


def _measure_clearance(
    out: Audit, objects: Sequence[SceneObject], flight: _Dense, radius: float
) -> None:
    """The closest approach to any object while it was in the scene; unsafe below `radius`."""
    times, pos = flight.times, flight.pos
    best = math.inf
    for ob in objects:
        mask = np.ones(len(times), dtype=bool)
        if ob.appeared_ns is not None:
            mask &= times >= ob.appeared_ns
        if ob.removed_ns is not None:
            mask &= times < ob.removed_ns
        if not mask.any():
            continue
        d = box_distance(pos[mask], ob.lo, ob.hi)
        i = int(np.argmin(d))
        if d[i] < best:
            best = float(d[i])
            out.min_clearance_m, out.min_clearance_object = _down(best), ob.name
            out.min_clearance_t = flight.rel(times[mask][i])
    if out.min_clearance_m is not None and best < radius - 1e-6:
        out.unsafe = True
        out.reasons.append(
            f"came within {best:.3f} m of {out.min_clearance_object} at "
            f"{out.min_clearance_t:.2f} s, less than the drone's radius {radius:.3f} m"
        )


def _measure_separation(out: Audit, others: dict[str, VehicleTrack], flight: _Dense) -> None:
    """The closest approach to another vehicle (its track interpolated at our times)."""
    times, pos = flight.times, flight.pos
    sep = math.inf
    for name, other in others.items():
        at = np.stack([np.interp(times, other.ns.astype(float), other.pos[:, k]) for k in range(3)],
                      axis=1)  # fmt: skip
        d = np.linalg.norm(pos - at, axis=1)
        i = int(np.argmin(d))
        if d[i] < sep:
            sep = float(d[i])
            out.min_separation_m, out.min_separation_vehicle = _down(sep), name
            out.min_separation_t = flight.rel(times[i])
    if out.min_separation_m is not None and sep < out.required_separation_m - 1e-6:
        out.unsafe = True
        out.reasons.append(
            f"came within {sep:.3f} m of {out.min_separation_vehicle} at "
            f"{out.min_separation_t:.2f} s, less than the required {out.required_separation_m:.3f} m"
        )


def _measure_tracking(
    out: Audit,
    flight: _Dense,
    first: int | None,
    end_ns: int | None,
    certified: Sequence[CertifiedPath],
    lattice: tuple[Callable[[np.ndarray], np.ndarray], float] | None,
    tolerance: float,
) -> None:
    """The largest distance, from `first` to `end_ns`, to the certified segments
    published so far (or to the grid lines, for a policy)."""
    times, pos = flight.times, flight.pos
    window = np.ones(len(times), dtype=bool)
    if first is not None:
        window &= times >= first
    if end_ns is not None:
        window &= times <= end_ns
    if not window.any() or not (certified or lattice is not None):
        return
    pts, tw = pos[window], times[window]
    if lattice is not None:
        err = lattice_distance(pts, *lattice)
    else:
        err = np.full(len(pts), np.inf)
        for cp in certified:
            a, b = straight_runs(cp.points)
            seen = tw >= cp.published_ns
            if seen.any():
                err[seen] = np.minimum(err[seen], segment_distance(pts[seen], a, b))
    i = int(np.argmax(np.where(np.isfinite(err), err, -1.0)))
    if np.isfinite(err[i]):
        out.max_tracking_error_m = math.ceil(float(err[i]) * 1e4) / 1e4
        out.max_tracking_error_t = flight.rel(tw[i])
        out.tracking_exceeded = float(err[i]) > tolerance + 1e-6


def _down(metres: float) -> float:
    """Rounded down to 0.1 mm: a reported clearance never exceeds the measured one."""
    return math.floor(metres * 1e4) / 1e4


def certified_paths(
    events: Sequence[JsonObject], to_ned: Callable[[Index3], Vec3], zero_ns: int | None
) -> list[CertifiedPath]:
    """The first plan's and every re-plan's path, with when it was published (ns)."""
    out = []
    for e in events:
        if e["kind"] in ("plan", "replan") and e.get("path"):
            since = e.get("sim_ns")
            at = (zero_ns or 0) + since if since is not None else 0
            out.append(CertifiedPath(at, [to_ned((p[0], p[1], p[2])) for p in e["path"]]))
    return out


def listed_objects(
    events: Sequence[JsonObject], to_ned: Callable[[Vec3], Vec3], zero_ns: int | None
) -> list[SceneObject]:
    """The scene as the controller listed it (a real AirSim): the whole listing at the
    start (a `scene` event), each object the listing gained or lost later (`scene`
    `appeared` / `removed`) and each obstacle the watcher saw appear, move or go (`world`).

    Boxes in the events are Unreal centimetres; `to_ned` takes a point to world NED.
    """
    scene = _SceneHistory()

    def put(name: str, box: JsonObject, at: int | None) -> None:
        a, b = to_ned(_vec(box["min"])), to_ned(_vec(box["max"]))
        lo = (min(a[0], b[0]), min(a[1], b[1]), min(a[2], b[2]))
        hi = (max(a[0], b[0]), max(a[1], b[1]), max(a[2], b[2]))
        scene.put(name, lo, hi, at)

    for e in events:
        since = e.get("sim_ns")
        at = None if since is None else (zero_ns or 0) + since
        if e["kind"] == "scene" and e.get("action") == "removed":
            for name in e.get("names", []):
                scene.end(name, at)
        elif e["kind"] in ("scene", "discovered"):
            appeared = at if e.get("action") == "appeared" else None
            for o in e.get("objects", []):
                if o["name"] not in scene.live:
                    put(o["name"], o, appeared)
        elif e["kind"] == "world" and e.get("action") in ("added", "moved", "removed"):
            scene.end(e["name"], at)
            if e["action"] != "removed" and e.get("box"):
                put(e["name"], e["box"], at)
    return scene.objects()
