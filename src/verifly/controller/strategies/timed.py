"""Flying a timed plan: a mission plan's path on the mission's step clock.

A mission plan (battery, cost areas, known drones) says at which time step the drone is
at each path point and how many steps it hovers there (`times`, `waits`). The pilot
follows the path with the path strategy's code, one grid move at a time, starting each
move at the start of its planned step (`timing.StepClock`, on the simulator's stamps)
and hovering through the waits; every step spent (moves and waits alike) drains the
battery, which the battery failsafe watches. The checker re-checks the rest with
`planning.check` (waits, battery left and time step from the committed point on)
and re-plans with `planning.plan` from the committed point, the battery left and
the time step the drone will be at when the engine has answered. A hold breaks the
schedule, so after one the plan is made again rather than resumed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, ClassVar

from verifly.controller.strategies.base import FlightStrategy
from verifly.controller.strategies.path import PathStrategy
from verifly.planning import check, plan

if TYPE_CHECKING:
    from verifly.controller.checker import Checker
    from verifly.controller.context import MissionContext
    from verifly.controller.pilot import Pilot
    from verifly.controller.state import MissionState
    from verifly.controller.strategies.base import FlightPlan, FlightSummary
    from verifly.planning import CheckResult
    from verifly.world import Index3, World


def replan_mission(
    ctx: MissionContext,
    snap: World,
    start: Index3,
    *,
    step: int,
    battery_level: int | None,
    start_step: int,
    progress: Sequence[int] | None = None,
) -> tuple[FlightPlan, dict[str, object]]:
    """`planning.plan` from `start`, timed (`ctx.plan_wall`: the next re-plan's lead);
    `progress`: the probabilistic drones' (a composed policy)."""
    clock = ctx.state.clock
    t = clock.wall()
    new = plan(
        snap,
        ctx.features,
        ctx.engine,
        start=start,
        battery_level=battery_level,
        step=start_step,
        progress=progress,
        encoding=ctx.encoding,
        workdir=ctx.model_dir("new_path"),
        timeout=ctx.engine_timeout,
    )
    ctx.plan_wall = clock.wall() - t
    return new, {"start_step": step, "battery_level": battery_level}


class TimedStrategy(PathStrategy):
    """A mission plan: its path, each move at its planned time step, waits hovered."""

    name: ClassVar[str] = "timed"
    clocked: ClassVar[bool] = True
    resumes_after_hold: ClassVar[bool] = False  # the hold broke the schedule: re-plan

    def start(self, pilot: Pilot) -> None:
        FlightStrategy.start(self, pilot)  # the step clock, not the path's none

    def segments(self, pilot: Pilot) -> bool:
        return False  # one move per time step

    # -- the schedule ---------------------------------------------------------------------

    def due_stamp(self, pilot: Pilot) -> int | None:
        s, clock = pilot.state, pilot.state.step_clock
        if clock is None:
            return -1
        plan = s.plan
        i = 0 if s.path_id != s.pilot_path_id else s.pilot_index
        if i >= len(plan.times) - 1:
            return None
        if s.path_id == s.pilot_path_id and not s.pilot_arrived:
            return None  # rejoining: at once
        return int(clock.stamp(plan.times[i] + plan.waits[i]))

    def before_move(self, pilot: Pilot) -> None:
        """Book the hover before this move: the steps since the last arrival."""
        s = pilot.state
        assert s.step_clock is not None
        plan = s.plan
        i = s.pilot_index
        k = s.time_step
        planned = not pilot.returning()
        if planned and s.pilot_arrived and i < len(plan.times) - 1:
            k = max(k, plan.times[i] + plan.waits[i])
        if k > s.time_step:
            s.waits_flown += k - s.time_step
            s.emit("hovered", point=list(s.path[s.pilot_index]), steps=k - s.time_step,
                   from_step=s.time_step, battery_left=pilot.battery_left(k))  # fmt: skip
            s.time_step = k
            pilot.spend()
        s.time_step = k
        pilot.move_step = k

    def count_step(self, pilot: Pilot) -> None:
        pilot.state.time_step = pilot.move_step + 1

    def step_figures(self, pilot: Pilot) -> dict[str, object]:
        return {
            "step": pilot.state.time_step,
            "battery_left": pilot.battery_left(),
            "late": round(pilot.late, 3),
        }

    def after_step(self, pilot: Pilot) -> None:
        pilot.spend()

    def arrival_figures(self, pilot: Pilot) -> dict[str, object]:
        return {"time_steps": pilot.state.time_step, "battery_left": pilot.battery_left()}

    # -- the checker ----------------------------------------------------------------------

    def check_from(self, state: MissionState) -> tuple[int, Index3 | None]:
        return self.commit_point(state)

    def check(
        self, checker: Checker, snap: World, k: int, remaining: Sequence[Index3]
    ) -> CheckResult:
        """The mission check of the rest: its waits, the battery left, its time step."""
        s, ctx = checker.state, checker.ctx
        plan = s.plan
        step = plan.times[k] if k < len(plan.times) else s.time_step
        cap = ctx.battery_capacity
        return check(
            snap,
            ctx.features,
            ctx.engine,
            remaining,
            waits=plan.waits[k:],
            battery_level=None if cap is None else max(0, cap - step),
            step=step,
            workdir=ctx.model_dir("check"),
            timeout=ctx.engine_timeout,
        )

    def start_step(self, checker: Checker) -> int:
        """The time step a re-plan starts at: the drone's next step, plus the steps the
        engine may take meanwhile (twice the last call), so the plan is not late."""
        s, ctx = checker.state, checker.ctx
        if s.step_clock is None:
            return s.time_step
        now = s.clock.sim_ns()
        if now is None:
            now = s.step_clock.t0
        lead = ctx.plan_wall * s.clock.clock_speed * 2.0 / ctx.step_duration
        return max(s.time_step, s.step_clock.next_step(now)) + 1 + math.ceil(lead)

    def new_plan(
        self, checker: Checker, snap: World, start: Index3
    ) -> tuple[FlightPlan, dict[str, object]]:
        with checker.state.cond:
            step = self.start_step(checker)
        cap = checker.ctx.battery_capacity
        level = None if cap is None else max(0, cap - step)
        return replan_mission(
            checker.ctx, snap, start, step=step, battery_level=level, start_step=step
        )

    # -- the report -----------------------------------------------------------------------

    def figures(self, plan: FlightPlan) -> dict[str, object]:
        out = super().figures(plan)
        out["waits"], out["times"] = list(plan.waits), list(plan.times)
        return out

    def summary(self, state: MissionState, ctx: MissionContext) -> FlightSummary:
        return FlightStrategy.summary(self, state, ctx)  # on the step clock
