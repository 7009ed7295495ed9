"""Simulated time: one clock, advanced in fixed physics steps.

Time is kept as a whole number of steps (no floating drift). `Pacer` turns elapsed wall
time into steps at `clock_speed` (AirSim's `ClockSpeed` setting), so a test at
clock_speed=100 flies a 60 s mission in well under a second of CPU-bound wall time. If the
host cannot keep up, the pacer drops the backlog instead of spiralling: the simulation then
runs slower than asked, never faster, and `lag_events` counts how often that happened.
Pausing (`simPause`) and `simContinueForTime` are handled here as well.

The `sim_speed` fault (`Faults.set(sim_speed=0.3)`, `verifly sim --fault-sim-speed`)
scales the pacer's speed below nominal, as a host that cannot keep up would, so the
controller's clock handling can be tested on purpose rather than by luck.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable


class SimClock:
    """Simulated seconds since the simulator started, counted in physics steps."""

    def __init__(self, step: float) -> None:
        if not step > 0:
            raise ValueError("physics step must be positive")
        self.step = step
        self.step_ns = round(step * 1e9)  # the time stamps are whole multiples of this
        if self.step_ns <= 0:
            raise ValueError("physics step must be at least a nanosecond")
        self.steps = 0
        self.paused = False
        self._run_until: int | None = None  # step count at which to pause again

    @property
    def now(self) -> float:
        return self.steps * self.step

    @property
    def now_ns(self) -> int:
        """AirSim's time stamps: integer nanoseconds (here: since simulator start), exact:
        a whole number of steps of `step_ns`, never a rounded float."""
        return self.steps * self.step_ns

    def steps_for(self, seconds: float) -> int:
        return max(0, int(math.ceil(seconds / self.step - 1e-9)))

    def pause(self, paused: bool) -> None:
        self.paused = bool(paused)
        self._run_until = None

    def continue_for(self, seconds: float) -> None:
        """Run for `seconds` of simulated time, then pause (AirSim's simContinueForTime)."""
        self.paused = False
        self._run_until = self.steps + self.steps_for(seconds)

    def allowed(self, wanted: int) -> int:
        """How many of `wanted` steps may run now (0 while paused)."""
        if self.paused:
            return 0
        if self._run_until is not None:
            return max(0, min(wanted, self._run_until - self.steps))
        return wanted

    def advance(self) -> None:
        """Count one step; pause when a continue-for period ends."""
        self.steps += 1
        if self._run_until is not None and self.steps >= self._run_until:
            self.paused = True
            self._run_until = None


class Pacer:
    """Converts wall time into a number of physics steps at `clock_speed`."""

    def __init__(
        self,
        clock_speed: float,
        step: float,
        max_lag: float = 0.1,
        wall: Callable[[], float] = time.monotonic,
    ) -> None:
        if not clock_speed > 0:
            raise ValueError("clock_speed must be positive")
        self.clock_speed = clock_speed
        self.step = step
        self.max_lag = max_lag  # wall seconds of backlog kept before dropping it
        self._wall = wall
        self._last = wall()
        self._budget = 0.0  # simulated seconds owed
        self.lag_events = 0

    def due(self) -> int:
        """Steps owed since the last call."""
        now = self._wall()
        self._budget += (now - self._last) * self.clock_speed
        self._last = now
        limit = self.max_lag * self.clock_speed
        if self._budget > limit:
            self._budget = limit
            self.lag_events += 1
        n = int(self._budget / self.step)
        self._budget -= n * self.step
        return n

    def refund(self, steps: int) -> None:
        """Give back steps that were due but not run (they run on the next call)."""
        self._budget += steps * self.step

    def hold(self) -> None:
        """Forget owed time (while paused, time must not pile up)."""
        self._budget = 0.0
        self._last = self._wall()
