"""Fault injection for the built-in simulator, so failsafes can be tested over loopback.

`Simulator.faults` is a `Faults` object; the server consults it in its transport and
dispatch layer, never in the simulation itself, so a fault looks to a client exactly
like a bad link or a hung server:

* `set(reply_drop=0.05, reply_delay=0.2, delay_share=1.0, seed=1)`: each reply is
  dropped (never sent) with probability `reply_drop`, and otherwise held back
  `reply_delay` wall seconds with probability `delay_share`. One seeded generator, drawn
  once per request in arrival order, so a run with the same requests sees the same faults.
* `drop_connections(refuse_for=0.0)`: close every client connection now, and close new
  ones as they arrive for `refuse_for` wall seconds (`math.inf`: for good).
* `freeze(seconds)`: the server thread stops for `seconds` (no replies, no physics), like
  a process that hangs.
* `set(sim_speed=0.3)`: the simulation runs at this fraction of its nominal clock speed
  (0 < sim_speed <= 1), as a host that cannot keep up makes it, or real AirSim under
  load; its time stamps say so, its nominal `clock_speed` does not. Pausing is
  AirSim's own `simPause` (served by the API, no fault needed).
* `set(link_hover_after=1.0, link_land_after=10.0)`: the vehicle side of a lost link, as
  PX4 does on offboard loss (COM_OF_LOSS_T): when no request at all has arrived for
  `link_hover_after` simulated seconds, vehicles under API control drop their command and
  hover; after `link_land_after` they land. Off (None) by default, since a client that
  simply goes quiet is not an error for the simulator.

`Simulator.restart()` (in server.py) stops and restarts the server on the same port,
keeping the simulated world.
"""

from __future__ import annotations

import math
import random
import threading
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from verifly.sim.physics import SimWorld

Verdict = tuple[bool, float]  # (drop the reply, delay in wall seconds)


class Responder(Protocol):
    """What a msgpack-rpc responder does: send the reply (a result or an error)."""

    async def set_result(self, value: object, error: object = None) -> None: ...
    async def set_error(self, error: object, value: object = None) -> None: ...


@dataclass
class FaultStats:
    """What the faults did so far (read by tests for their figures)."""

    requests: int = 0
    dropped: int = 0
    delayed: int = 0
    refused: int = 0
    connections_dropped: int = 0
    freezes: int = 0
    hovers: int = 0
    landings: int = 0


class Faults:
    """The fault settings of one simulator; thread-safe, all off until set."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._rng = random.Random(0)
        self.reply_drop = 0.0
        self.reply_delay = 0.0
        self.delay_share = 1.0
        self.link_hover_after: float | None = None
        self.link_land_after: float | None = None
        self.sim_speed = 1.0  # fraction of the nominal clock speed the simulation runs at
        self._refuse_until = 0.0
        self._last_request: float | None = None  # simulated time of the last request
        self._acted: set[tuple[str, str]] = set()  # (vehicle, action) since that request
        self.stats = FaultStats()
        # Set by the simulator while it serves: how to reach its loop and connections.
        self._schedule: Callable[[Callable[[], object]], None] | None = None
        self._close_streams: Callable[[], int] | None = None

    # -- settings -----------------------------------------------------------------------

    def set(
        self,
        *,
        reply_drop: float | None = None,
        reply_delay: float | None = None,
        delay_share: float | None = None,
        seed: int | None = None,
        link_hover_after: float | None = None,
        link_land_after: float | None = None,
        sim_speed: float | None = None,
    ) -> Faults:
        """Change some settings (None keeps a setting); returns self."""
        for name, value, lo, hi in (
            ("reply_drop", reply_drop, 0.0, 1.0),
            ("delay_share", delay_share, 0.0, 1.0),
            ("reply_delay", reply_delay, 0.0, 3600.0),
        ):
            if value is not None and not (isinstance(value, int | float) and lo <= value <= hi):
                raise ValueError(f"{name} must be a number in [{lo:g}, {hi:g}], got {value!r}")
        for name, value in (
            ("link_hover_after", link_hover_after),
            ("link_land_after", link_land_after),
        ):
            if value is not None and not (isinstance(value, int | float) and value > 0):
                raise ValueError(f"{name} must be positive, got {value!r}")
        if sim_speed is not None and not (
            isinstance(sim_speed, int | float) and 0 < sim_speed <= 1
        ):
            raise ValueError(f"sim_speed must be a fraction in (0, 1], got {sim_speed!r}")
        given = {
            "reply_drop": reply_drop,
            "reply_delay": reply_delay,
            "delay_share": delay_share,
            "link_hover_after": link_hover_after,
            "link_land_after": link_land_after,
            "sim_speed": sim_speed,
        }
        with self._lock:
            for name, value in given.items():
                if value is not None:
                    setattr(self, name, float(value))
            if seed is not None:
                self._rng = random.Random(seed)
        return self

    def clear(self) -> None:
        """Every reply fault off and connections accepted again (the link watchdog stays)."""
        with self._lock:
            self.reply_drop = self.reply_delay = 0.0
            self.delay_share = 1.0
            self._refuse_until = 0.0

    # -- actions ------------------------------------------------------------------------

    def drop_connections(self, refuse_for: float = 0.0) -> None:
        """Close every client connection; refuse new ones for `refuse_for` wall seconds."""
        if not refuse_for >= 0:
            raise ValueError(f"refuse_for must be >= 0, got {refuse_for!r}")
        with self._lock:
            self._refuse_until = time.monotonic() + refuse_for if refuse_for > 0 else 0.0
            if math.isinf(refuse_for):
                self._refuse_until = math.inf
        close = self._close_streams
        schedule = self._schedule
        if close is not None and schedule is not None:

            def drop() -> None:
                n = close()
                with self._lock:
                    self.stats.connections_dropped += n

            schedule(drop)

    def accept(self) -> None:
        """Accept connections again (ends `drop_connections(refuse_for=...)`)."""
        with self._lock:
            self._refuse_until = 0.0

    def freeze(self, seconds: float) -> None:
        """Stop the server thread for `seconds` wall seconds (returns at once)."""
        if not (isinstance(seconds, int | float) and 0 <= seconds <= 3600):
            raise ValueError(f"freeze seconds must be in [0, 3600], got {seconds!r}")
        schedule = self._schedule
        if schedule is None:
            return
        with self._lock:
            self.stats.freezes += 1
        schedule(lambda: time.sleep(seconds))

    # -- used by the server -------------------------------------------------------------

    def refusing(self) -> bool:
        with self._lock:
            refuse = time.monotonic() < self._refuse_until
            if refuse:
                self.stats.refused += 1
            return refuse

    def on_request(self, sim_now: float) -> Verdict:
        """Note a request (for the link watchdog) and draw its reply's fate."""
        with self._lock:
            self.stats.requests += 1
            self._last_request = sim_now
            self._acted.clear()
            drop = self.reply_drop > 0 and self._rng.random() < self.reply_drop
            if drop:
                self.stats.dropped += 1
                return True, 0.0
            delay = 0.0
            if self.reply_delay > 0 and self._rng.random() < self.delay_share:
                delay = self.reply_delay
                self.stats.delayed += 1
            return False, delay

    def watchdog(self, world: SimWorld) -> None:
        """Hover, then land, vehicles whose link went quiet (called with world.lock held)."""
        hover_after, land_after = self.link_hover_after, self.link_land_after
        if (hover_after is None and land_after is None) or self._last_request is None:
            return
        quiet = world.clock.now - self._last_request
        for name, v in world.vehicles.items():
            if not v.api_enabled or v.landed:
                continue
            if land_after is not None and quiet >= land_after:
                if (name, "land") not in self._acted:
                    self._acted.add((name, "land"))
                    self.stats.landings += 1
                    world.recorder.event(world.clock.now, "failsafe", vehicle=name, action="land")
                    world.land(name, 3600.0)
            elif (
                hover_after is not None
                and quiet >= hover_after
                and (name, "hover") not in self._acted
            ):
                self._acted.add((name, "hover"))
                if v.command is not None:
                    self.stats.hovers += 1
                    world.recorder.event(world.clock.now, "failsafe", vehicle=name, action="hover")
                    world.hover(name)


class FaultyResponder:
    """Wraps a msgpack-rpc responder: the reply is dropped or sent late, as drawn."""

    def __init__(
        self, inner: Responder, verdict: Verdict, sleep: Callable[[float], Awaitable[object]]
    ) -> None:
        self._inner = inner
        self._drop, self._delay = verdict
        self._sleep = sleep

    async def set_result(self, value: object, error: object = None) -> None:
        if self._drop:
            return
        if self._delay > 0:
            await self._sleep(self._delay)
        await self._inner.set_result(value, error)

    async def set_error(self, error: object, value: object = None) -> None:
        await self.set_result(value, error)
