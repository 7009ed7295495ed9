"""The fourth loop: other drones flown on the mission's clock (built-in simulator only).

One `Traffic` loop per other drone of the scenario, each on its own thread with its own
connection to that vehicle. At the start of every time step (`timing.StepClock`, the
clock the pilot keeps) it commands the drone's next point: the route's next point for
a `known` drone (one grid point per step, as the mission model assumes), or a draw of
the scenario's Markov chain for a `probabilistic` one (seeded, `DroneChain`).
A grid move lasts less than a step, so at every step boundary both drones are at rest
on their grid points. On real AirSim the other vehicles are flown by someone else, and
`MissionOptions.fly_others` is off.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

from verifly.controller.context import MissionContext
from verifly.controller.loop import Loop
from verifly.moves import MOVES
from verifly.simclient import NS
from verifly.triples import index3
from verifly.world import Index3, Vec3

if TYPE_CHECKING:
    from verifly.scenario import OtherDroneSpec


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
        self.route: tuple[Index3, ...] = tuple(index3(p) for p in route)
        self.mode = mode
        self.p_advance, self.p_hover = p_advance, p_hover
        self.free = free
        self.shape = shape
        self.rng = random.Random(seed)
        self.progress = 0
        self.at: Index3 = self.route[0]

    def step(self) -> tuple[int, Index3]:
        """Advance one time step; returns (progress, point)."""
        n, k = len(self.route), self.progress
        if k >= n - 1:
            self.at = self.route[-1]
        elif self.mode == "known":
            self.progress, self.at = k + 1, self.route[k + 1]
        else:
            r = self.rng.random()
            if r < self.p_advance:
                self.progress, self.at = k + 1, self.route[k + 1]
            elif r < self.p_advance + self.p_hover:
                self.at = self.route[k]
            else:
                self.at = self.rng.choice(self._neighbours(self.route[k]))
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
        return out or [index3(here)]


class Traffic(Loop):
    """Flies one other drone along its route (or chain), one grid point per step."""

    def __init__(self, ctx: MissionContext, spec: OtherDroneSpec, *, seed: int = 0) -> None:
        super().__init__(ctx)
        self.name = f"traffic-{spec.name}"
        self.spec = spec
        world = ctx.state.world.copy()
        route = tuple(index3(p) for p in spec.grid_path)
        self.chain = DroneChain(
            route,
            mode=spec.mode,
            p_advance=spec.p_advance,
            p_hover=spec.p_hover,
            free=world.is_free,
            shape=world.shape,
            seed=seed,
        )
        self.origin: Vec3 = world.grid_to_ned(route[0])
        self.next_step = 0
        self.at: Index3 = route[0]

    def setup(self) -> None:
        assert self.client is not None
        self.client.vehicle = self.spec.name
        self.client.enable_api(True)
        self.client.arm(True)
        with self.state.cond:
            self.state.others[self.spec.name] = {"step": 0, "point": self.at, "progress": 0}

    def _due(self) -> int | None:
        clock = self.state.step_clock
        done = self.spec.mode == "known" and self.chain.progress >= len(self.chain.route) - 1
        return None if clock is None or done else clock.stamp(self.next_step)

    def ready(self) -> bool:
        due = self._due()
        now = self.state.clock.estimate_ns()
        return due is not None and now is not None and now >= due

    def wait_timeout(self) -> float:
        due = self._due()
        return 1.0 if due is None else self.state.clock.wall_until(due)

    def act(self) -> None:
        assert self.client is not None
        s = self.state
        due = self._due()
        assert due is not None and s.step_clock is not None
        tel = self.client.telemetry()
        with s.cond:
            s.clock.observe(tel.stamp_ns)
        if tel.stamp_ns < due:
            return  # the simulator is not there yet (slow, or paused): wait on
        step = self.next_step
        progress, point = self.chain.step()
        if point != self.at:
            target = _local(self.state.world.grid_to_ned(point), self.origin)
            limit = 3.0 * s.step_clock.duration / NS  # simulated seconds
            expired = self.ctx.flight_expiry(self.client, limit, ours=False)
            self.client.move_to(target, self.ctx.velocity, math.inf, expired=expired)
        self.at = point
        self.next_step = step + 1
        with s.cond:
            s.others[self.spec.name] = {"step": step + 1, "point": point, "progress": progress}
            s.emit(
                "other_step",
                name=self.spec.name,
                step=step + 1,
                point=list(point),
                progress=progress,
                late=round((tel.stamp_ns - due) / NS, 3),
                due_ns=due,
                read_ns=tel.stamp_ns,
            )


def _local(ned: Vec3, origin: Vec3) -> Vec3:
    """World NED (origin at the main drone's start) to the other vehicle's own frame."""
    return (ned[0] - origin[0], ned[1] - origin[1], ned[2] - origin[2])
