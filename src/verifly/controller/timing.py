"""The mission's time steps, the other drones' moves and the injected wind gusts.

Time steps. The issue-5 models count time in steps: one grid move, or one wait, per
step, for our drone and every other drone alike. In flight a rest-to-rest grid move
takes a variable simulated time, so a step is given a fixed duration `step_duration`
no shorter than one move (`default_step_duration`: the rest-to-rest time of one grid
spacing at the simulator's speed and acceleration limits, with a margin). Step `k`
begins at simulated time stamp `t0 + k * step_duration` (`StepClock`, integer
nanoseconds of the simulator's own `timestamp`, read, never estimated); the pilot starts
the moves of a timed plan there and simply does nothing (hovers) for its waits, and the
other drones' loop (`verifly.controller.traffic`) moves them on the same boundaries, so
both are at rest on their grid points at every boundary, as the model assumes.

Wind gusts. The planning model's wind is a discrete event: a move "ends at a
neighbour instead" with probability 1 - success. The simulator's physical wind
(`[sim.wind]`) pushes the drone off its line, but its position controller brings it
back to the commanded point, so it never produces that event. To test a policy
honestly in flight, `GustClient` injects the model's drift between the controller and
the simulator: it wraps the pilot's connection and, with probability 1 - success per
move (seeded), commands the drifted neighbour instead (`drift_target`, the same
distribution as `model.stochastic.drift_moves`: from where the drone was, not from the
intended point). The pilot is not told; it finds out from telemetry, as it would from
a real gust, and asks the policy for the move from where it actually is. Chosen over a
simulator-side gust because the simulator knows nothing about grids or the model.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from verifly.controller.client import AirSimClient, ClientFactory
from verifly.moves import MOVES
from verifly.world import Index3, Vec3, World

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


def nearest_point(world: World, ned: Vec3) -> Index3:
    """The grid point nearest to a NED position (relative to the main drone's start)."""
    return world.ned_to_grid(ned)


# -- injected gusts -----------------------------------------------------------------------


def drift_target(
    here: Index3,
    intended: Index3,
    shape: Index3,
    drift: str,
    direction: Sequence[int] | None,
    rng: random.Random,
) -> Index3:
    """Where a failed move from `here` towards `intended` ends (see the module doc)."""
    axis = next((k for k in range(3) if intended[k] != here[k]), None)
    if drift == "downwind":
        assert direction is not None
        d = tuple(int(c) for c in direction)
        return (here[0] + d[0], here[1] + d[1], here[2] + d[2])
    options = [m for m in MOVES if m.axis != axis and shape[m.axis] > 1]
    m = rng.choice(options)
    q = list(here)
    q[m.axis] += m.delta
    return (q[0], q[1], q[2])


class Gusts:
    """The seeded gust source of one mission: which moves drift, and where to."""

    def __init__(self, world: World, wind: Any, seed: int) -> None:
        self.world = world
        self.success = float(wind.success)
        self.drift = str(wind.drift)
        self.direction = tuple(wind.direction) if wind.direction is not None else None
        self.rng = random.Random(seed)
        self.moves = 0
        self.drifts: list[tuple[Index3, Index3, Index3]] = []  # (from, intended, actual)

    def deflect(self, here: Index3, intended: Index3) -> Index3:
        """The point the move actually goes to."""
        self.moves += 1
        if here == intended or self.rng.random() < self.success:
            return intended
        actual = drift_target(
            here, intended, self.world.shape, self.drift, self.direction, self.rng
        )
        self.drifts.append((here, intended, actual))
        return actual


class GustClient(AirSimClient):
    """The pilot's connection with the model's wind between it and the simulator."""

    gusts: Gusts

    def move_to(
        self,
        ned: Vec3,
        velocity: float,
        timeout: float,
        expired: Callable[[], bool] | None = None,
    ) -> bool:
        world = self.gusts.world
        here = world.ned_to_grid(self.telemetry().position)
        intended = world.ned_to_grid(ned)
        actual = self.gusts.deflect(here, intended)
        if actual != intended:
            ned = world.grid_to_ned(actual)
        return super().move_to(ned, velocity, timeout, expired)


def gusty_factory(
    host: str, port: int, gusts: Gusts, *, rpc_timeout: float = 10.0
) -> ClientFactory:
    """A factory for the pilot's connection, with gusts injected into its moves."""

    def make() -> AirSimClient:
        c = GustClient(host, port, rpc_timeout=rpc_timeout)
        c.gusts = gusts
        return c

    make.gusts = gusts  # type: ignore[attr-defined]
    return make


# -- the other drone as the scenario's Markov chain ----------------------------------------


class DroneChain:
    """One other drone's moves: its route exactly (`known`), or the scenario's chain.

    Same chain as `model.stochastic.drone_chain`: from progress k it advances with
    p_advance, hovers with p_hover, or is blown to a uniformly chosen free neighbour of
    route[k] for one step, keeping k; at the route's end it hovers for good.
    """

    def __init__(
        self,
        route: Sequence[Index3],
        *,
        mode: str = "known",
        p_advance: float = 1.0,
        p_hover: float = 0.0,
        free: Callable[[Index3], bool] | None = None,
        shape: Index3 | None = None,
        seed: int = 0,
    ) -> None:
        self.route = tuple(tuple(int(c) for c in p) for p in route)
        self.mode = mode
        self.p_advance, self.p_hover = p_advance, p_hover
        self.free = free
        self.shape = shape
        self.rng = random.Random(seed)
        self.progress = 0
        self.at: Index3 = self.route[0]  # type: ignore[assignment]

    def step(self) -> tuple[int, Index3]:
        """Advance one time step; returns (progress, point)."""
        n, k = len(self.route), self.progress
        if k >= n - 1:
            self.at = self.route[-1]  # type: ignore[assignment]
        elif self.mode == "known":
            self.progress, self.at = k + 1, self.route[k + 1]  # type: ignore[assignment]
        else:
            r = self.rng.random()
            if r < self.p_advance:
                self.progress, self.at = k + 1, self.route[k + 1]  # type: ignore[assignment]
            elif r < self.p_advance + self.p_hover:
                self.at = self.route[k]  # type: ignore[assignment]
            else:
                self.at = self.rng.choice(self._neighbours(self.route[k]))  # type: ignore[arg-type]
        return self.progress, self.at

    def _neighbours(self, here: Sequence[int]) -> list[Index3]:
        out: list[Index3] = []
        for m in MOVES:
            q = list(here)
            q[m.axis] += m.delta
            p = (q[0], q[1], q[2])
            inside = self.shape is None or 0 <= q[m.axis] < self.shape[m.axis]
            if inside and (self.free is None or self.free(p)):
                out.append(p)
        return out or [tuple(here)]  # type: ignore[list-item]
