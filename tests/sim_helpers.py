"""Shared helpers for the simulator tests: a running server, clients, kinematics oracles.

Expected times are computed here from the scene's limits (a trapezoidal speed profile),
never copied from the implementation.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import cosysairsim

from verifly.sim import (
    Scene,
    SceneBox,
    SceneEvent,
    SimConfig,
    Simulator,
    TrajectorySample,
    VehicleParams,
    VehicleStart,
)

# Limits chosen by the tests (deliberately not the simulator's defaults).
MAX_SPEED = 8.0
MAX_ACCEL = 4.0
RADIUS = 0.5


def params(**kw: float) -> VehicleParams:
    base = {"max_speed": MAX_SPEED, "max_acceleration": MAX_ACCEL, "radius": RADIUS}
    base.update(kw)
    return VehicleParams(**base)  # type: ignore[arg-type]


def scene(
    boxes: tuple[SceneBox, ...] = (),
    vehicles: tuple[VehicleStart, ...] = (VehicleStart("SimpleFlight"),),
    clock_speed: float = 50.0,
    events: tuple[SceneEvent, ...] = (),
    **kw: object,
) -> Scene:
    vehicle = kw.pop("vehicle", params())
    return Scene(
        boxes=boxes,
        vehicles=vehicles,
        events=events,
        config=SimConfig(clock_speed=clock_speed, vehicle=vehicle, **kw),  # type: ignore[arg-type]
    )


@contextmanager
def running(s: Scene | None = None, **kw: object) -> Iterator[Simulator]:
    """A started simulator on a free loopback port, always stopped afterwards."""
    sim = Simulator(s or scene(), port=0, **kw)  # type: ignore[arg-type]
    sim.start()
    try:
        yield sim
    finally:
        sim.stop(timeout=5.0)
        assert not sim.running


def client(sim: Simulator) -> cosysairsim.MultirotorClient:
    return cosysairsim.MultirotorClient(ip="127.0.0.1", port=sim.port, timeout_value=15)


def ready(c: cosysairsim.MultirotorClient, vehicle: str = "") -> None:
    c.enableApiControl(True, vehicle)
    c.armDisarm(True, vehicle)


def sim_time(c: cosysairsim.MultirotorClient, vehicle: str = "") -> float:
    return c.getMultirotorState(vehicle).timestamp / 1e9


def stamp_ns(c: cosysairsim.MultirotorClient, vehicle: str = "") -> int:
    """The simulator's time stamp, exactly (integer nanoseconds): compare these for order."""
    stamp = c.getMultirotorState(vehicle).timestamp
    assert isinstance(stamp, int), f"timestamp {stamp!r} is not an integer"
    return stamp


def position_at(samples: list[TrajectorySample], ns: int) -> tuple[float, float, float]:
    """The recorded position at simulator instant `ns` (integer nanoseconds, compared
    exactly): linear between the samples around it, held before the first and after the
    last."""
    assert all(s.ns is not None for s in samples), "a trajectory without ns instants"
    if ns <= samples[0].ns:  # type: ignore[operator]
        return samples[0].pos
    for a, b in zip(samples, samples[1:], strict=False):
        if a.ns <= ns <= b.ns:  # type: ignore[operator]
            f = 0.0 if b.ns == a.ns else (ns - a.ns) / (b.ns - a.ns)  # type: ignore[operator]
            return tuple(p + f * (q - p) for p, q in zip(a.pos, b.pos, strict=True))  # type: ignore[return-value]
    return samples[-1].pos


def sim_ns(sim: Simulator) -> int:
    """The simulator's clock read in-process, in the API's integer nanoseconds."""
    w = sim.world
    assert w is not None
    with w.lock:
        return w.clock.now_ns


def position(c: cosysairsim.MultirotorClient, vehicle: str = "") -> tuple[float, float, float]:
    p = c.getMultirotorState(vehicle).kinematics_estimated.position
    return (p.x_val, p.y_val, p.z_val)


def travel_time(distance: float, speed: float, accel: float) -> float:
    """Rest-to-rest time over `distance` with speed and acceleration limits."""
    if distance <= 0:
        return 0.0
    if distance >= speed * speed / accel:  # reaches cruise speed
        return distance / speed + speed / accel
    return 2.0 * math.sqrt(distance / accel)


def time_to_cover(distance: float, speed: float, accel: float) -> float:
    """Time from rest to cover `distance` accelerating to `speed` (no braking)."""
    d_acc = speed * speed / (2 * accel)
    if distance <= d_acc:
        return math.sqrt(2 * distance / accel)
    return speed / accel + (distance - d_acc) / speed


def dist(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    return math.sqrt(sum((p - q) ** 2 for p, q in zip(a, b, strict=True)))


def wait_until(pred: Callable[[], bool], timeout: float = 5.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.005)
    return pred()


def take_off(c: cosysairsim.MultirotorClient, vehicle: str = "") -> None:
    ready(c, vehicle)
    c.takeoffAsync(vehicle_name=vehicle).join()


def last_done(sim: Simulator, command: str) -> dict:
    """The simulator's record of the last finished `command`: ok, took (sim s), t."""
    done = [e for e in sim.events("done") if e["command"] == command]
    assert done, f"no {command} finished"
    return done[-1]
