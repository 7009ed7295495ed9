"""The mission's time steps on the simulator's clock.

The mission models count time in steps: one grid move, or one wait, per step, for our
drone and every other drone alike. In flight a rest-to-rest grid move takes a variable
simulated time, so a step is given a fixed duration `step_duration` no shorter than one
move (`default_step_duration`: the rest-to-rest time of one grid spacing at the
simulator's speed and acceleration limits, with a margin). Step `k` begins at simulated
time stamp `t0 + k * step_duration` (`StepClock`, integer nanoseconds of the simulator's
own `timestamp`, read, never estimated); the pilot starts the moves of a timed plan there
and simply does nothing (hovers) for its waits, and the other drones' loop
(`verifly.controller.traffic`) moves them on the same boundaries, so both are at rest on
their grid points at every boundary, as the model assumes. The model's wind gusts are
injected by `verifly.testing.gusts`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

STEP_MARGIN = 1.5  # step duration / one move's rest-to-rest time
STEP_SLACK = 0.3  # simulated seconds added for settling
REACTION_WALL = 0.1  # wall seconds the controller may take to start a step's move


def rest_to_rest(distance: float, speed: float, accel: float) -> float:
    """Simulated seconds to fly `distance` from rest to rest (trapezoidal profile)."""
    if distance <= 0:
        return 0.0
    if distance >= speed * speed / accel:
        return distance / speed + speed / accel
    return 2.0 * math.sqrt(distance / accel)


def default_step_duration(
    spacing_m: float, velocity: float, max_speed: float, accel: float, clock_speed: float = 1.0
) -> float:
    """One grid move with margin: what a time step must last at least.

    Besides the move and its settling (simulated time), a step must absorb the
    controller's reaction: reading the clock, deciding, sending the move. That is wall
    time (threads, RPCs), so it costs `REACTION_WALL x clock_speed` simulated seconds: a
    fixed simulated slack would leave a tenth of it at clock speed 10.
    """
    move = rest_to_rest(spacing_m, min(velocity, max_speed), accel)
    return STEP_MARGIN * move + STEP_SLACK + REACTION_WALL * clock_speed


@dataclass(frozen=True)
class StepClock:
    """Step k begins at simulator time stamp `t0 + k * duration` (integer nanoseconds)."""

    t0: int
    duration: int

    def __post_init__(self) -> None:
        if self.duration <= 0:
            raise ValueError("a time step must last a positive number of nanoseconds")

    def stamp(self, step: int) -> int:
        return self.t0 + step * self.duration

    def next_step(self, stamp: int) -> int:
        """The first step that begins at or after `stamp` (integer ceiling division)."""
        return -((self.t0 - stamp) // self.duration)
