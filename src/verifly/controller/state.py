"""The mission's shared state: one lock, one condition, one owner per field.

Every field below is written by exactly one loop (its owner) and read by the others,
always with `cond` held; the only shared write is the stop reason, and the first writer
wins. Because there is a single lock, no thread can hold one lock while waiting for
another, so deadlock is impossible by construction (the seed's five mutexes needed a
fixed locking order for that). Nobody sleeps to poll a flag: a loop that has nothing to
do waits on `cond.wait_for(predicate, timeout)`, and every write ends with
`cond.notify_all()`, so it wakes as soon as its predicate may have changed. The
timeouts only bound the waits (every thread is guaranteed to look at `stopped` again).

Owners:

* watcher (world updater): `world`, `world_version`
* watcher and pilot, append-only through `record_telemetry`: `telemetry`, `samples`
* checker (path checker): `path`, `path_id`, `blocked`, `commit`, `replans`,
  `checked_version`, `plan` (the plan `path` comes from: its schedule or policy),
  `requests_served`
* pilot (flight control): `pilot_path_id`, `pilot_index`, `pilot_target`,
  `pilot_arrived`, `pilot_sending`, `pilot_segment`, `steps_flown`, `step_clock`,
  `time_step`, `waits_flown`, `replan_requests`, `pilot_point`
* traffic (one loop per other drone): `others[name]`
* anyone, once: `stop_reason`, `stop_message`

Events (`emit`) are appended under the same lock, numbered, written to the event log
as they happen, and handed to the main thread's progress display, which never runs on a
loop thread.
"""

from __future__ import annotations

import json
import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, TypedDict

from verifly.jsondata import JsonObject
from verifly.simclient import NS, Telemetry, to_ns
from verifly.world import Index3, World

if TYPE_CHECKING:
    from verifly.controller.timing import StepClock

# Why a mission stopped, and the exit code each maps to (see verifly.errors.ExitCode).
OUTCOMES = (
    "goal",
    "collision",
    "unreachable",
    "timeout",
    "connection",
    "engine",
    "interrupted",
    "error",
)


class OtherDrone(TypedDict):
    """Where another drone is, as its traffic loop last moved it."""

    step: int  # the time step it reached
    point: Index3
    progress: int  # its index along its route


RESERVED_EVENT_KEYS = frozenset({"seq", "t", "sim_t", "sim_ns", "kind"})


@dataclass(frozen=True)
class Event:
    """One happening of the mission, as logged (one JSON line each)."""

    seq: int
    t: float  # wall seconds since the mission started
    sim_t: float | None  # simulated seconds since take-off (at the newest reading)
    kind: str
    data: JsonObject = field(default_factory=dict)
    sim_ns: int | None = None  # the same, in the simulator's integer nanoseconds

    def to_dict(self) -> JsonObject:
        return {
            "seq": self.seq,
            "t": round(self.t, 4),
            "sim_t": None if self.sim_t is None else round(self.sim_t, 3),
            "sim_ns": self.sim_ns,
            "kind": self.kind,
            **self.data,
        }


STALL_WALL = 0.05  # wall s a time stamp may stay unchanged before the simulator counts as stopped
STALL_SIM = 0.1  # ... and at least this many simulated s at the nominal speed (slow clocks)
MIN_WAIT_WALL = 0.002  # wall s: the shortest wait for the simulator, so nobody spins


class MissionClock:
    """The simulator's clock as the controller sees it: its time stamps, read, never guessed.

    Time is the simulator's integer nanosecond `timestamp` (AirSim's `getMultirotorState`)
    at the newest reading (`observe`); every timed step, hold and flight time-out compares
    readings with deadlines in the same nanoseconds. The simulator may run slower than
    its nominal `clock_speed` (a loaded host, AirSim's own lag) or stop (`simPause`), and
    then so does every schedule here. `clock_speed` is used only to guess how long to
    wait (in wall seconds) before reading again (`wall_until`, `estimate_ns`): the guess is
    optimistic (never later than the simulator at nominal speed), and whoever acts on it
    first reads the simulator again. While the stamps stand still (paused) the estimate
    stands still too.
    """

    def __init__(self, clock_speed: float = 1.0) -> None:
        if not clock_speed > 0:
            raise ValueError("clock_speed must be positive")
        self.clock_speed = float(clock_speed)
        self._t0 = time.monotonic()
        self._stamp: int | None = None  # newest reading (ns)
        self._read_at = 0.0  # wall time of that reading
        self._changed_at = 0.0  # wall time the stamp took its current value
        self.zero_ns: int | None = None  # the simulator's stamp at take-off

    def wall(self) -> float:
        return time.monotonic() - self._t0

    def wall_for(self, sim_seconds: float) -> float:
        """Wall seconds `sim_seconds` take at the nominal speed (network bounds only)."""
        return sim_seconds / self.clock_speed

    def observe(self, stamp_ns: int) -> None:
        """A reading of the simulator's time stamp; older readings never move time back."""
        stamp = int(stamp_ns)
        now = self.wall()
        if self._stamp is None or stamp > self._stamp:
            self._stamp, self._changed_at = stamp, now
        self._read_at = now

    def sim_ns(self) -> int | None:
        """The simulator's time stamp at the newest reading (None before any)."""
        return self._stamp

    def stalled(self) -> bool:
        """The stamps stood still over readings `STALL_WALL` wall seconds (and `STALL_SIM`
        nominal simulated seconds) apart: the simulator is paused, or as good as."""
        if self._stamp is None:
            return False
        still = self._read_at - self._changed_at
        return still >= max(STALL_WALL, STALL_SIM / self.clock_speed)

    def estimate_ns(self) -> int | None:
        """A guess of the simulator's stamp now, for deciding when to look again."""
        if self._stamp is None:
            return None
        if self.stalled():
            return self._stamp
        # From when the stamp took its value: optimistic, so nobody acts late on it.
        return self._stamp + to_ns((self.wall() - self._changed_at) * self.clock_speed)

    def wall_until(self, target_ns: int, cap: float = 1.0) -> float:
        """Wall seconds to wait before reading again for `target_ns` (at most `cap`)."""
        guess = self.estimate_ns()
        if guess is None or self.stalled():
            return cap
        left = (target_ns - guess) / NS / self.clock_speed
        return min(cap, max(MIN_WAIT_WALL, left))

    def reached(self, target_ns: int) -> bool:
        """The newest reading is at or past `target_ns` (a fact, not a guess)."""
        return self._stamp is not None and self._stamp >= target_ns

    def since_takeoff_ns(self) -> int | None:
        """Simulated nanoseconds from take-off to the newest reading."""
        if self._stamp is None or self.zero_ns is None:
            return None
        return self._stamp - self.zero_ns

    def sim_now(self) -> float | None:
        """Simulated seconds since take-off at the newest reading (None before take-off)."""
        ns = self.since_takeoff_ns()
        return None if ns is None else ns / NS


class EventLog:
    """events.jsonl: one JSON object per line, flushed per event (a crash loses nothing)."""

    def __init__(self, path: Path | None) -> None:
        self.path = path
        self._file: IO[str] | None = None
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._file = path.open("w", encoding="utf-8")

    def write(self, event: Event) -> None:
        if self._file is not None:
            self._file.write(json.dumps(event.to_dict()) + "\n")
            self._file.flush()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


class MissionState:
    """The one shared object of a mission (see the module docstring for who owns what)."""

    def __init__(
        self,
        world: World,
        path: tuple[Index3, ...],
        *,
        clock: MissionClock,
        log: EventLog | None = None,
    ) -> None:
        self.cond = threading.Condition(threading.RLock())
        self.clock = clock
        self._log = log or EventLog(None)
        self.events: list[Event] = []
        # watcher
        self.world = world
        self.world_version = world.version
        self.telemetry: Telemetry | None = None
        self.samples: list[
            tuple[float, tuple[float, float, float], tuple[float, float, float]]
        ] = []
        # checker
        self.path: tuple[Index3, ...] = tuple(path)
        self.path_id = 0
        self.blocked = not path
        self.commit: Index3 | None = None  # where the drone stops while blocked
        self.replans = 0
        self.checked_version = world.version
        # pilot
        self.pilot_path_id = -1
        self.pilot_index = 0
        self.pilot_target: Index3 | None = None
        self.pilot_segment: tuple[int, int] | None = None  # (from, to) path indices in flight
        self.pilot_arrived = False
        # A move decided and not yet taken by the simulator: the checker sends a preempt
        # only once it is clear, so no move decided before a stop reaches the simulator
        # after it (the two loops talk to it on two connections; see `Pilot.fly`).
        self.pilot_sending = False
        self.steps_flown = 0
        # timed plans and policies: see verifly.controller.strategies
        self.plan: Any = None  # a planning.Plan; only its strategy reads its kind's fields
        self.requests_served = 0
        self.step_clock: StepClock | None = None  # once the pilot started the steps
        self.time_step = 0  # mission time steps begun (moves and waits alike)
        self.waits_flown = 0  # steps the drone hovered (plan waits, holds)
        self.replan_requests = 0  # the pilot's asks for a new plan (off the policy)
        self.pilot_point: Index3 | None = None  # grid point of the last arrival
        # traffic
        self.others: dict[str, OtherDrone] = {}  # by name
        # anyone, once
        self.stop_reason: str | None = None
        self.stop_message = ""

    # -- stopping -----------------------------------------------------------------------

    @property
    def stopped(self) -> bool:
        return self.stop_reason is not None

    def stop(self, reason: str, message: str = "") -> bool:
        """Ask every loop to end; the first reason given is the mission's outcome."""
        if reason not in OUTCOMES:
            raise ValueError(f"unknown stop reason {reason!r}")
        with self.cond:
            if self.stop_reason is not None:
                return False
            self.stop_reason, self.stop_message = reason, message
            self.emit("stop", reason=reason, message=message)
            self.cond.notify_all()
            return True

    # -- events -------------------------------------------------------------------------

    def emit(self, kind: str, /, **data: object) -> Event:
        """Record an event (takes the lock; callers may already hold it)."""
        clash = RESERVED_EVENT_KEYS.intersection(data)
        if clash:  # they would overwrite the event's own fields in events.jsonl
            raise ValueError(f"event {kind!r} data may not use {sorted(clash)}")
        with self.cond:
            clock = self.clock
            event = Event(
                len(self.events), clock.wall(), clock.sim_now(), kind, data,
                clock.since_takeoff_ns(),
            )  # fmt: skip
            self.events.append(event)
            self._log.write(event)
            self.cond.notify_all()
            return event

    def record_telemetry(self, tel: Telemetry) -> None:
        """Keep a reading for the trajectory and the progress display."""
        with self.cond:
            self.clock.observe(tel.stamp_ns)
            if self.telemetry is not None and tel.stamp_ns < self.telemetry.stamp_ns:
                return  # another loop recorded a newer reading meanwhile
            self.telemetry = tel
            if not self.samples or self.samples[-1][0] < tel.sim_time:
                self.samples.append((tel.sim_time, tel.position, tel.velocity))
            self.cond.notify_all()

    def rejoin_segment(self, position: tuple[float, float, float]) -> None:
        """Stopped part way along a straight segment (lock held): the pilot goes on from
        the segment's point nearest the drone, not back to where the segment began. The
        segment's points are all free, and so is the line through them."""
        if self.pilot_segment is None or self.pilot_path_id != self.path_id:
            return
        i, j = self.pilot_segment
        near = min(
            range(i, j + 1),
            key=lambda m: math.dist(position, self.world.grid_to_ned(self.path[m])),
        )
        self.steps_flown += near - i
        self.pilot_index = near
        self.pilot_segment = None

    def close(self) -> None:
        self._log.close()
