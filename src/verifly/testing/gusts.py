"""The wind model's gusts, injected between the pilot and the simulator.

The planning model's wind is a discrete event: a move "ends at a neighbour instead" with
probability 1 - success. The simulator's physical wind (`[sim.wind]`) pushes the drone
off its line, but its position controller brings it back to the commanded point, so it
never produces that event. To test a policy honestly in flight, `GustClient` injects the
model's drift between the controller and the simulator: it wraps the pilot's connection
and, with probability 1 - success per move (seeded), commands the drifted neighbour
instead (`drift_target`, the same distribution as `model.stochastic.drift_moves`: from
where the drone was, not from the intended point). The pilot is not told; it finds out
from telemetry, as it would from a real gust, and asks the policy for the move from where
it actually is. Chosen over a simulator-side gust because the simulator knows nothing
about grids or the model. Used by `verifly fly --gust-seed` and `verifly sweep --gusts
model`.
"""

from __future__ import annotations

import random
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from verifly.moves import MOVES
from verifly.simclient import AirSimClient
from verifly.world import Index3, Vec3, World

if TYPE_CHECKING:
    from verifly.scenario import WindModelSettings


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

    def __init__(self, world: World, wind: WindModelSettings, seed: int) -> None:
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
        taken: Callable[[], None] | None = None,
    ) -> bool:
        world = self.gusts.world
        here = world.ned_to_grid(self.telemetry().position)
        intended = world.ned_to_grid(ned)
        actual = self.gusts.deflect(here, intended)
        if actual != intended:
            ned = world.grid_to_ned(actual)
        return super().move_to(ned, velocity, timeout, expired, taken)


@dataclass
class GustyFactory:
    """The pilot's connection factory with gusts injected into its moves (a `ClientFactory`);
    the run summary reads `gusts` back from it (`controller.result`)."""

    host: str
    port: int
    gusts: Gusts
    rpc_timeout: float = 10.0

    def __call__(self) -> AirSimClient:
        c = GustClient(self.host, self.port, rpc_timeout=self.rpc_timeout)
        c.gusts = self.gusts
        return c


def gusty_factory(host: str, port: int, gusts: Gusts, *, rpc_timeout: float = 10.0) -> GustyFactory:
    """A factory for the pilot's connection, with gusts injected into its moves."""
    return GustyFactory(host, port, gusts, rpc_timeout)
