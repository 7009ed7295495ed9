"""Flying a policy: wind and probabilistic drones, one decision per step.

A policy says what to do at every grid point (and, with a probabilistic drone, at every
progress of that drone), so the pilot decides once per time step from the grid point it
actually reached, not from where a path says it should be: a gust (injected by
`verifly.testing.gusts`) moves it to a neighbour, and it carries on from there. With
another drone sharing the clock it observes that drone's progress just before the step
(`observe`) and moves a fraction of a step early (`GUARD`); with wind alone it moves at
once. Where the policy has no move (off the policy, or its move is now blocked) it asks
the checker for a new plan; the checker makes a new policy on every world change too,
since the policy was computed for the world it was given.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar

from verifly.controller.strategies.base import Decision, MeasuredFlight
from verifly.controller.strategies.timed import replan_mission
from verifly.planning import progress_of
from verifly.trust import verify_path

if TYPE_CHECKING:
    from verifly.controller.checker import Checker
    from verifly.controller.pilot import Pilot
    from verifly.scenario import OtherDroneSpec
    from verifly.simclient import Telemetry
    from verifly.world import Index3, World


class PolicyStrategy(MeasuredFlight):
    """A policy: from wherever the drone is, the policy's move, once per time step."""

    name: ClassVar[str] = "policy"
    replans_on_change: ClassVar[bool] = True  # a world the policy was not computed for
    GUARD: ClassVar[float] = 0.15  # with another drone: observe and command this early

    def due_stamp(self, pilot: Pilot) -> int | None:
        s, clock = pilot.state, pilot.state.step_clock
        if clock is None:
            return -1
        if not s.plan.route:
            return None  # nothing else shares the clock (wind only): move at once
        return int(clock.stamp(s.time_step) - round(self.GUARD * clock.duration))

    def observe(self, pilot: Pilot) -> bool:
        """The other drone's progress, read just before the step (pilot thread)."""
        assert pilot.client is not None
        s = pilot.state
        plan = s.plan
        if not plan.route:
            return True
        other = _other_spec(pilot)
        if other is None:
            return True
        with s.cond:
            flown = s.others.get(other.name)
            # The model steps both drones together: when we fly the other drone too,
            # decide step k only once it has taken its steps up to k (after a stall both
            # loops run late, and we would act on a stale point).
            if flown is not None and flown["step"] < s.time_step:
                return False
        theirs = pilot.client.telemetry(vehicle=other.name).position
        origin = s.world.grid_to_ned(plan.route[0])
        world_ned = (theirs[0] + origin[0], theirs[1] + origin[1], theirs[2] + origin[2])
        pilot.other = s.world.ned_to_grid(world_ned)
        pilot.progress = progress_of(plan.route, pilot.other, pilot.progress)
        return True

    def decide(self, pilot: Pilot) -> Decision | None:
        """The policy's move from the grid point the drone is at (lock held)."""
        s = pilot.state
        plan = s.plan
        here = self.point_to_decide_from(pilot)
        if here is None:
            return None
        progress = pilot.progress if plan.route else None
        other = pilot.other if plan.encoding == "product" and plan.route else None
        nxt = plan.next_move(here, progress, other)
        if nxt is None or not s.world.is_free(nxt):
            s.replan_requests += 1
            s.emit("off_policy", point=list(here), progress=progress, step=s.time_step,
                   note="no policy move from here: asking for a new plan")  # fmt: skip
            s.cond.notify_all()
            return None
        pilot.move_step = s.time_step
        if nxt == here:
            s.time_step += 1
            s.waits_flown += 1
            s.emit("wait", point=list(here), step=s.time_step, progress=progress)
            return None
        s.pilot_target = nxt
        return nxt, "step"

    def landed(self, pilot: Pilot, target: Index3, kind: str, ok: bool, tel: Telemetry) -> None:
        """Where the drone actually is is its state (it may have drifted)."""
        self.emit_step(pilot, self.land_measured(pilot, tel), target)

    # -- the checker ----------------------------------------------------------------------

    def new_plan(self, checker: Checker, snap: World, start: Index3) -> tuple[Any, dict[str, Any]]:
        with checker.state.cond:
            step = checker.state.time_step
        return replan_mission(checker.ctx, snap, start, step=step, battery_level=None, start_step=0)

    def untrusted(self, world: World, plan: Any, start: Index3 | None) -> list[str]:
        """Every move the policy commands, wherever the drone is (and the other drone)."""
        if not plan.policy:  # a PolicyPlan's (`plan: Any`: the controller names no kind)
            return super().untrusted(world, plan, start)
        problems: list[str] = []
        for p, q in plan.policy.items():
            here = p[0] if isinstance(p[0], tuple) else p
            if tuple(q) != tuple(here):
                problems += verify_path(world, [here, q], None, None)
        return problems


def _other_spec(pilot: Pilot) -> OtherDroneSpec | None:
    """The probabilistic drone the policy shares the clock with, or None."""
    drones = getattr(pilot.ctx.features, "probabilistic_drones", ())
    return drones[0] if drones else None
