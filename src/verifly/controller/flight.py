"""Flight at the mission's speed: straight segments, braking, the time bound.

The pilot flies a plain path as straight segments (collinear grid moves merged, each one
`moveToPosition` to its end, which AirSim's path follower flies accelerating to the
requested speed and braking to stop at the end), not one grid move at a time from rest
to rest. A drone at speed cannot stop at once, so the checker's commitment is the stretch
it can no longer stop before (`stop_distance`), and the report compares the mission time
with the fastest the flown segments allow at the vehicle's limits (`min_segment_time`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

from verifly.triples import index3, vec3

Index3 = tuple[int, int, int]
Vec3 = tuple[float, float, float]

ARRIVE_TOLERANCE = 0.25  # m: within this of a grid point, the drone is at it


def dist(a: Sequence[float], b: Sequence[float]) -> float:
    """The straight-line distance between two points (m)."""
    return math.sqrt(sum((p - q) ** 2 for p, q in zip(a, b, strict=True)))


def _direction(a: Sequence[float], b: Sequence[float]) -> tuple[float, ...]:
    d = [q - p for p, q in zip(a, b, strict=True)]
    n = math.sqrt(sum(v * v for v in d))
    return tuple(v / n for v in d) if n else tuple(d)


def segment_end(path: Sequence[Index3], i: int, free: Callable[[Index3], bool]) -> int:
    """The last index j > i such that path[i..j] is one straight line of free points.

    Collinear grid moves merge into one segment; a turn, or a point not free in the
    current world, ends it (the pilot never commands a segment through a blocked point).
    """
    j = i + 1
    heading = _direction(path[i], path[j])
    while j + 1 < len(path) and free(path[j + 1]):
        if _direction(path[j], path[j + 1]) != heading:
            break
        j += 1
    return j


def min_segment_time(
    length: float, v_max: float, a_max: float, v_in: float = 0.0, v_out: float = 0.0
) -> float:
    """The fastest flight over one straight `length` (m) at the limits, entering at
    `v_in` and leaving at `v_out` (m/s; 0, 0: rest to rest).

    A trapezoidal velocity profile: accelerate at `a_max` to `v_max`, cruise, brake at
    `a_max`; when `length` is too short to reach `v_max` the profile is triangular,
    peaking at sqrt(a·length + (v_in² + v_out²)/2). No controller flying the segment
    within those limits can be faster, so this is a lower bound on its flight time.
    """
    if length <= 0:
        return 0.0
    v_in, v_out = min(v_in, v_max), min(v_out, v_max)
    v_out = min(v_out, math.sqrt(v_in * v_in + 2.0 * a_max * length))  # reachable
    v_in = min(v_in, math.sqrt(v_out * v_out + 2.0 * a_max * length))
    peak = math.sqrt(a_max * length + (v_in * v_in + v_out * v_out) / 2.0)
    if peak <= v_max:
        return (2.0 * peak - v_in - v_out) / a_max
    ramps = (2.0 * v_max * v_max - v_in * v_in - v_out * v_out) / (2.0 * a_max)
    return (2.0 * v_max - v_in - v_out) / a_max + (length - ramps) / v_max


def corner_speed(a_max: float, slack: float = 0.25) -> float:
    """The most speed a drone can carry into a right-angle turn and stay within `slack`
    (m) of the grid lines: it must shed its speed along the old line within `slack`,
    so sqrt(2·a·slack). The default is the controller's own "at a grid point" tolerance
    (the simulator's follower carries about 0.8 m/s round a turn, within 5 cm)."""
    return math.sqrt(2.0 * a_max * slack)


def straight_runs(points: Sequence[Sequence[float]]) -> list[float]:
    """Lengths of the straight runs of a polyline (collinear pieces merged)."""
    runs: list[float] = []
    heading: tuple[float, ...] | None = None
    for a, b in zip(points, points[1:], strict=False):
        n = math.dist(a, b)
        if n == 0:
            continue
        d = _direction(a, b)
        if heading is not None and all(abs(p - q) < 1e-9 for p, q in zip(d, heading, strict=True)):
            runs[-1] += n
        else:
            runs.append(n)
        heading = d
    return runs


def path_min_time(
    points: Sequence[Sequence[float]], v_max: float, a_max: float, v_turn: float | None = None
) -> float:
    """The minimum-time bound of a path flown as straight segments: from rest, through
    every turn at no more than `v_turn` (default `corner_speed(a_max)`; 0: rest to rest
    at every turn), to rest at its end."""
    runs = straight_runs(points)
    turn = corner_speed(a_max) if v_turn is None else v_turn
    last = len(runs) - 1
    return sum(
        min_segment_time(n, v_max, a_max, 0.0 if k == 0 else turn, 0.0 if k == last else turn)
        for k, n in enumerate(runs)
    )


def stop_distance(speed: float, a_max: float, reaction: float, v_max: float) -> float:
    """How far the drone flies before it can be at rest (m).

    During the `reaction` time (the age of the reading plus a re-check's latency) it
    may still speed up toward `v_max`; then it brakes at `a_max`: v·t + v²/2a.
    """
    v = min(max(v_max, speed), speed + a_max * reaction) if speed < v_max else speed
    return v * reaction + v * v / (2.0 * a_max)


def flown_points(events: Sequence[dict], to_ned: Callable[[Index3], Vec3]) -> list[Vec3]:
    """The path the drone flew, from the events: the first plan's start, every point it
    arrived at ("step"), and where a preempted move left it (it stopped there)."""
    pts: list[Vec3] = []
    for e in events:
        if e["kind"] == "plan" and not pts and e.get("path"):
            pts.append(to_ned(index3(e["path"][0])))
        elif e["kind"] == "step" and pts:
            pts.append(to_ned(index3(e["point"])))
        elif e["kind"] == "preempted" and pts and e.get("position"):
            pts.append(vec3(e["position"]))
    return pts


def flight_figures(
    events: Sequence[dict],
    samples: Sequence[tuple[float, Vec3, Vec3]],
    zero_s: float | None,
    to_ned: Callable[[Index3], Vec3],
    v_max: float,
    a_max: float,
) -> dict[str, float | None]:
    """Mission time (take-off to arrival, simulated s), average speed along the flown
    trajectory, and the minimum-time bound of the flown path at the vehicle's limits."""
    arrival = next((e for e in events if e["kind"] == "arrival"), None)
    out: dict[str, float | None] = {
        "mission_time_s": None, "average_speed": None, "min_time_bound_s": None,
        "time_ratio": None,
    }  # fmt: skip
    if arrival is None or arrival.get("sim_t") is None or zero_s is None:
        return out
    t_end = float(arrival["sim_t"])
    flown = [p for t, p, _ in samples if 0.0 <= t - zero_s <= t_end]
    length = sum(math.dist(a, b) for a, b in zip(flown, flown[1:], strict=False))
    bound = path_min_time(flown_points(events, to_ned), v_max, a_max)
    out["mission_time_s"] = round(t_end, 3)
    out["average_speed"] = round(length / t_end, 3) if t_end > 0 else None
    out["min_time_bound_s"] = round(bound, 3)
    out["time_ratio"] = round(t_end / bound, 3) if bound > 0 else None
    return out
